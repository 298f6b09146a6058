"""Actuation points: where strings may be attached (paper section 4, "Initialization").

Crease points lie on the folding (mountain and valley) creases: their endpoints, their
intersections with other creases, and samples along them, either equidistant at a spacing
or by iterative midpoints (level 1: the midpoint, level 2: quarter points, ...). Each
point is a mesh vertex on its crease chain. Panel and boundary points
(:mod:`~stringfold.planner.strings.sheet_points`) may be added to them.

Sampling specs (``--sampling``): comma-separated parts, the crease sampling first:
``endpoints``, ``midpoints`` (= ``midpoints:1``), ``midpoints:K``, ``spacing:MM``; then
optionally ``panels:MM`` (a hexagonal grid on the panels at that spacing), ``boundary:MM``
(points along the outline at that spacing) and ``margin:MM`` (least distance of a panel
point from creases and the edge, and of a boundary point from the crease points; default
a quarter of the panel spacing, at least 2 mm). Each of these lengths may be given in
percent of the sheet diagonal instead (``panels:12%``). Example:
``midpoints,panels:25,boundary:40``.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ..errors import PatternError
from ..mesh.meshing import CreaseMesh

log = logging.getLogger(__name__)

__all__ = ["ActuationPoints", "SamplingSpec", "actuation_points", "parse_sampling",
           "parse_sampling_spec"]

#: Least hole margin (mm) when none is given: a punched 1-2 mm hole needs about that much paper.
MIN_MARGIN_MM = 2.0


@dataclass
class ActuationPoints:
    """Attachment points of the strings.

    Attributes
    ----------
    vertex : (a,) int
        Mesh vertex of each point.
    position : (a, 2) float
        Position on the flat sheet (mm).
    kind : list of str
        ``endpoint``, ``intersection`` or ``sample`` (on a crease), ``panel`` or
        ``boundary``.
    crease : (a,) int
        A folding crease through the point, -1 for panel and boundary points.
    """

    vertex: np.ndarray
    position: np.ndarray
    kind: list[str]
    crease: np.ndarray

    def __len__(self) -> int:
        return len(self.vertex)


@dataclass(frozen=True)
class SamplingSpec:
    """A parsed ``--sampling`` spec (see the module docstring); lengths in mm."""

    crease_mode: str
    crease_value: float
    panels: float | None = None
    boundary: float | None = None
    margin: float | None = None

    def hole_margin(self) -> float:
        if self.margin is not None:
            return self.margin
        return max(MIN_MARGIN_MM, 0.25 * self.panels) if self.panels else MIN_MARGIN_MM


_SAMPLING_HELP = ("use endpoints, midpoints[:K] or spacing:MM, optionally followed by "
                  ",panels:MM ,boundary:MM ,margin:MM (MM or a percentage of the diagonal, e.g. 10%)")


def parse_sampling_spec(spec: str, diagonal: float = 1.0) -> SamplingSpec:
    """The parts of a sampling spec, percentages of the sheet ``diagonal`` (mm) turned into
    mm; raises PatternError naming the bad part."""
    parts = [p.strip() for p in spec.split(",")]
    mode, value = parse_sampling(parts[0])
    extra: dict[str, float] = {}
    for part in parts[1:]:
        name, _, arg = part.partition(":")
        scale = 1.0
        if arg.endswith("%"):
            arg, scale = arg[:-1], diagonal / 100.0
        try:
            number = float(arg) * scale
        except ValueError:
            number = float("nan")
        if name not in ("panels", "boundary", "margin") or name in extra or not number > 0 \
                or not np.isfinite(number):
            raise PatternError(f"bad part {part!r} of --sampling {spec!r}: {_SAMPLING_HELP} "
                               "(each once, a positive length in mm or % of the diagonal)")
        extra[name] = number
    return SamplingSpec(mode, value, extra.get("panels"), extra.get("boundary"), extra.get("margin"))


def parse_sampling(spec: str) -> tuple[str, float]:
    """``(mode, value)`` of the crease part of a sampling spec; raises PatternError for a bad one."""
    if "," in spec:
        return parse_sampling(spec.split(",")[0].strip())
    name, _, arg = spec.partition(":")
    try:
        if name == "endpoints" and not arg:
            return "midpoints", 0
        if name == "midpoints":
            level = int(arg) if arg else 1
            if level < 0 or level > 8:
                raise ValueError
            return "midpoints", level
        if name == "spacing":
            value = float(arg)
            if not value > 0:
                raise ValueError
            return "spacing", value
    except ValueError:
        pass
    raise PatternError(f"bad --sampling {spec!r}: {_SAMPLING_HELP}")


def actuation_points(mesh: CreaseMesh, sampling: str = "midpoints") -> ActuationPoints:
    """Actuation points of a mesh's folding creases.

    Parameters
    ----------
    mesh : CreaseMesh
    sampling : str
        See the module docstring.
    """
    from .sheet_points import boundary_vertices, panel_vertices

    spec = parse_sampling_spec(sampling, mesh.pattern.diagonal)
    mode, value = spec.crease_mode, spec.crease_value
    pattern = mesh.pattern
    inter = set(mesh.pattern_vertex[pattern.intersections()].tolist())
    chosen: dict[int, tuple[str, int]] = {}
    P = mesh.vertices[:, :2]
    for c, chain in zip(pattern.creases, mesh.crease_chains):
        if not c.assignment.folds or len(chain) < 2:
            continue
        seg = np.linalg.norm(np.diff(P[chain], axis=0), axis=1)
        arc = np.r_[0.0, np.cumsum(seg)]
        total = arc[-1]
        if mode == "midpoints":
            frac = np.arange(1, 2**value) / 2**value if value else np.zeros(0)
        else:
            n = int(np.floor(total / value + 1e-9))
            frac = np.arange(1, n) * value / total if n > 1 else np.zeros(0)
            frac = frac[frac < 1]
        picks = [(int(chain[0]), "endpoint"), (int(chain[-1]), "endpoint")] if not c.closed else []
        picks += [(int(v), "intersection") for v in chain if int(v) in inter]
        if len(frac):
            idx = np.abs(arc[None, :] - (frac * total)[:, None]).argmin(axis=1)
            picks += [(int(chain[i]), "sample") for i in idx]
        for v, kind in picks:
            if v not in chosen or (kind != "sample" and chosen[v][0] == "sample"):
                chosen[v] = (kind, c.id)
    n_crease = len(chosen)
    margin = spec.hole_margin()
    if spec.panels:
        for v in panel_vertices(mesh, spec.panels, margin).tolist():
            chosen.setdefault(int(v), ("panel", -1))
    if spec.boundary:
        avoid = np.array(sorted(chosen), dtype=int)
        for v in boundary_vertices(mesh, spec.boundary, margin, avoid).tolist():
            chosen.setdefault(int(v), ("boundary", -1))
    if spec.panels or spec.boundary:
        kinds = [k for k, _ in chosen.values()]
        log.info("actuation points: %d on creases, %d on panels, %d on the boundary (margin %.3g mm)",
                 n_crease, kinds.count("panel"), kinds.count("boundary"), margin)
    verts = np.array(sorted(chosen), dtype=int)
    if len(verts) < 2:
        raise PatternError("fewer than two actuation points: the pattern needs mountain or "
                           "valley creases", pattern.source)
    return ActuationPoints(verts, P[verts].copy(), [chosen[v][0] for v in verts],
                           np.array([chosen[v][1] for v in verts]))
