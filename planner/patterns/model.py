"""The crease-pattern model: a flat sheet with creases, in millimetres.

Conventions (kept through import, folding and export):

* Units are millimetres for lengths and radians for angles.
* The sheet lies in the plane z = 0 with +y up and +z towards the operator, who looks at the
  printed side of the pattern as it is drawn (SVG's downward y axis is flipped on import).
  A valley fold rises towards the operator (positive fold angle), a mountain fold moves
  away (negative), as in FOLD and Origami Simulator.
* The sheet's bounding box starts at the origin, so hole positions measured from the
  sheet's lower-left corner are plain coordinates.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Assignment", "SourceRef", "Crease", "CreasePattern"]


class Assignment(str, enum.Enum):
    """Crease assignment, with FOLD's one-letter codes."""

    MOUNTAIN = "M"
    VALLEY = "V"
    FLAT = "F"  # facet / triangulation edge: held flat
    UNASSIGNED = "U"  # passive hinge: free to fold either way
    CUT = "C"  # the sheet is cut along it
    BOUNDARY = "B"
    JOIN = "J"  # FOLD 1.2 "join": faces joined, held flat

    @property
    def folds(self) -> bool:
        """True for creases driven to a fold angle (M and V)."""
        return self in (Assignment.MOUNTAIN, Assignment.VALLEY)

    @property
    def held_flat(self) -> bool:
        return self in (Assignment.FLAT, Assignment.JOIN)


#: Order in which assignments are listed in reports.
ASSIGNMENT_ORDER = ("M", "V", "F", "U", "C", "J", "B")


@dataclass(frozen=True)
class SourceRef:
    """Where a piece of geometry came from, for error messages and round trips."""

    file: str
    element: str  # e.g. "<path id='p3'>" or "edge 12"
    line: int | None = None

    def __str__(self) -> str:
        where = f"{self.file}:{self.line}" if self.line is not None else self.file
        return f"{where}: {self.element}"


@dataclass(frozen=True)
class Crease:
    """One crease polyline of the pattern.

    A crease is a maximal chain of pattern edges of one assignment and target angle that
    continues smoothly through its interior vertices; a curve is one crease however finely
    it is sampled, and straight creases meeting at a corner are two.

    Attributes
    ----------
    id : int
        Index in ``CreasePattern.creases``.
    assignment : Assignment
    fold_angle : float or None
        Target fold angle in radians (valley positive, mountain negative); ``None`` for
        hinges, cuts and the boundary.
    vertices : (k,) int
        Indices into ``CreasePattern.vertices``, in order along the crease.
    closed : bool
        True for a closed loop (first vertex repeated at the end of ``vertices``).
    sources : tuple of SourceRef
        The input elements the crease was drawn with.
    """

    id: int
    assignment: Assignment
    fold_angle: float | None
    vertices: np.ndarray
    closed: bool
    sources: tuple[SourceRef, ...]


@dataclass
class CreasePattern:
    """A flat sheet and its creases, as a planar straight-line graph in millimetres.

    Attributes
    ----------
    vertices : (n, 2) float
        Graph vertices in mm: crease samples, endpoints and intersections.
    edges : (m, 2) int
        Graph edges, each on exactly one crease.
    edge_crease : (m,) int
        Crease id of each edge.
    creases : list of Crease
    outline : (k, 2) float
        The sheet's outer boundary, counter-clockwise, not closed.
    holes : list of (k, 2) float
        Inner boundaries (holes in the sheet), clockwise.
    epsilon : float
        Sampling distance of curved creases in mm.
    source : str
        What the pattern was loaded from.
    warnings : list of str
    scale_note : str
        Where the scale to millimetres came from.
    merge_tol : float
        Vertices closer than this (mm) were merged on import.
    """

    vertices: np.ndarray
    edges: np.ndarray
    edge_crease: np.ndarray
    creases: list[Crease]
    outline: np.ndarray
    holes: list[np.ndarray]
    epsilon: float
    source: str
    warnings: list[str] = field(default_factory=list)
    scale_note: str = ""
    merge_tol: float = 0.0
    units: str = "mm"

    # -- derived quantities -------------------------------------------------------------
    @property
    def edge_assignment(self) -> np.ndarray:
        """(m,) str: FOLD assignment letter of each edge."""
        letters = np.array([c.assignment.value for c in self.creases], dtype="<U1")
        return letters[self.edge_crease]

    @property
    def edge_fold_angle(self) -> np.ndarray:
        """(m,) float: target fold angle of each edge in radians, NaN where none."""
        angles = np.array(
            [np.nan if c.fold_angle is None else c.fold_angle for c in self.creases]
        )
        return angles[self.edge_crease]

    @property
    def bbox(self) -> np.ndarray:
        """(4,) float: ``[xmin, ymin, xmax, ymax]`` of the sheet in mm."""
        return np.concatenate([self.outline.min(axis=0), self.outline.max(axis=0)])

    @property
    def diagonal(self) -> float:
        lo, hi = self.outline.min(axis=0), self.outline.max(axis=0)
        return float(np.linalg.norm(hi - lo))

    @property
    def area(self) -> float:
        """Sheet area in mm^2 (outline minus holes)."""
        return _ring_area(self.outline) - sum(abs(_ring_area(h)) for h in self.holes)

    def crease_points(self, crease: Crease | int) -> np.ndarray:
        """(k, 2) float: the sampled polyline of a crease in mm."""
        c = self.creases[crease] if isinstance(crease, (int, np.integer)) else crease
        return self.vertices[c.vertices]

    def crease_lengths(self) -> np.ndarray:
        """(c,) float: length of each crease in mm."""
        seg = np.linalg.norm(
            self.vertices[self.edges[:, 1]] - self.vertices[self.edges[:, 0]], axis=1
        )
        return np.bincount(self.edge_crease, weights=seg, minlength=len(self.creases))

    def counts_by_assignment(self) -> dict[str, int]:
        """Number of crease polylines per assignment letter (absent letters omitted)."""
        counts: dict[str, int] = {}
        for c in self.creases:
            counts[c.assignment.value] = counts.get(c.assignment.value, 0) + 1
        return {k: counts[k] for k in ASSIGNMENT_ORDER if k in counts}

    def intersections(self) -> np.ndarray:
        """(p,) int: vertices where two or more creases (not both boundary) meet.

        Interior crossings, T-junctions and crease ends on the boundary all count; corners
        where only boundary creases meet do not.
        """
        if len(self.edges) == 0:
            return np.zeros(0, dtype=int)
        v = self.edges.ravel()
        c = np.repeat(self.edge_crease, 2)
        pairs = np.unique(np.stack([v, c], axis=1), axis=0)
        n_creases = np.bincount(pairs[:, 0], minlength=len(self.vertices))
        not_b = np.array([cr.assignment is not Assignment.BOUNDARY for cr in self.creases])
        n_interior = np.bincount(
            pairs[:, 0], weights=not_b[pairs[:, 1]], minlength=len(self.vertices)
        )
        return np.flatnonzero((n_creases >= 2) & (n_interior >= 1))

    def crease_endpoints(self) -> np.ndarray:
        """(p,) int: end vertices of the open creases that are not boundary."""
        ends = [
            c.vertices[[0, -1]]
            for c in self.creases
            if not c.closed and c.assignment is not Assignment.BOUNDARY
        ]
        return np.unique(np.concatenate(ends)) if ends else np.zeros(0, dtype=int)

    def summary(self) -> dict:
        """JSON-ready description, as printed by ``stringfold inspect --json``."""
        lengths = self.crease_lengths()
        by_len: dict[str, float] = {}
        for c, length in zip(self.creases, lengths):
            by_len[c.assignment.value] = by_len.get(c.assignment.value, 0.0) + float(length)
        bbox = self.bbox
        return {
            "source": self.source,
            "units": self.units,
            "sheet_bbox_mm": [round(float(x), 6) + 0.0 for x in bbox],
            "sheet_size_mm": [round(float(bbox[2] - bbox[0]), 6), round(float(bbox[3] - bbox[1]), 6)],
            "sheet_area_mm2": round(self.area, 6),
            "holes": len(self.holes),
            "scale": self.scale_note,
            "epsilon_mm": self.epsilon,
            "merge_tol_mm": self.merge_tol,
            "creases_by_assignment": self.counts_by_assignment(),
            "crease_length_mm_by_assignment": {
                k: round(by_len[k], 6) for k in ASSIGNMENT_ORDER if k in by_len
            },
            "creases": [
                {
                    "id": c.id,
                    "assignment": c.assignment.value,
                    "fold_angle_deg": None
                    if c.fold_angle is None
                    else round(float(np.degrees(c.fold_angle)), 6),
                    "length_mm": round(float(lengths[c.id]), 6),
                    "points": int(len(c.vertices)),
                    "closed": c.closed,
                    "source": str(c.sources[0]) if c.sources else None,
                }
                for c in self.creases
            ],
            "intersections": len(self.intersections()),
            "intersection_points_mm": np.round(self.vertices[self.intersections()], 6).tolist(),
            "vertices": int(len(self.vertices)),
            "edges": int(len(self.edges)),
            "warnings": list(self.warnings),
        }


def _ring_area(ring: np.ndarray) -> float:
    """Signed shoelace area of a closed ring given without its repeated first point."""
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))
