"""Anchor strings: a thread from a point of the sheet straight to a fixed hole (issue 14).

The paper folds its Apricot with threads pulled down through a hole in the table. Here a
thread may run from one actuation point to a fixed anchor: the winch below pulls that
point towards the hole, which is its actuation mode. Where the holes are (``--anchors``):

* ``below`` (default): one hole, the plan's anchor below the folded model (on the threads'
  side: the centroid of the final target pose, moved half the sheet diagonal along the
  mean normal of that side; :func:`~stringfold.planner.plan.loops.place_anchor`);
* ``grid:MM``: a base plate of holes on a square grid of that spacing, in the plane
  through that anchor square to the same direction; each point's candidate hole is the one
  nearest below its position in the final target pose;
* ``none``: no anchor strings.

Each actuation point gives at most one candidate anchor string, pruned along the motion
like a string between two points (it must leave its point on the threads' side and pass
through no face). With threads on both sides (``--side both``) each side has its holes
(``below``: one beyond each side), the front's numbered first, and a point may have an
anchor string on either side. In a plan an anchor is an end id after the actuation points (string
``(p, a + h)`` with ``a`` points ties point ``p`` to hole ``h``), and a mesh-vertex id after
the mesh's vertices in thread segments (:mod:`~stringfold.planner.sim.string_lengths`).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ..errors import PatternError

log = logging.getLogger(__name__)

__all__ = ["Anchors", "parse_anchors", "place_anchors", "anchor_name"]

ANCHOR_MODES = ("below", "grid", "none")


def anchor_name(h: int) -> str:
    """Holes of the base plate are named ``H1``, ``H2``, ... (the rigging table)."""
    return f"H{h + 1}"


@dataclass
class Anchors:
    """The fixed holes threads may run to.

    Attributes
    ----------
    position : (h, 3) float
        Hole positions in the target motion's frame (mm).
    grid_index : (h, 2) int
        Grid coordinates of each hole on the plate (``below``: ``[0, 0]``).
    mode : str
    spacing : float or None
        Grid spacing (mm).
    """

    position: np.ndarray
    grid_index: np.ndarray
    mode: str
    spacing: float | None = None

    def __len__(self) -> int:
        return len(self.position)

    def document(self) -> dict:
        return {"mode": self.mode, "spacing_mm": self.spacing,
                "holes": [{"id": anchor_name(h), "xyz_mm": np.round(p, 4).tolist(),
                           "grid": [int(i) for i in g]}
                          for h, (p, g) in enumerate(zip(self.position, self.grid_index))]}


def parse_anchors(spec: str) -> tuple[str, float | None]:
    """``(mode, spacing)`` of an ``--anchors`` spec; PatternError for a bad one."""
    name, _, arg = str(spec).partition(":")
    if name in ("below", "none") and not arg:
        return name, None
    if name == "grid":
        try:
            value = float(arg)
        except ValueError:
            value = float("nan")
        if value > 0 and np.isfinite(value):
            return "grid", value
    raise PatternError(f"bad --anchors {spec!r}: use below, grid:MM (a base plate with holes "
                       "MM apart) or none")


def _plate_axes(direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit axes spanning the plane normal to ``direction`` (x first, then y)."""
    ref = np.array([1.0, 0.0, 0.0]) if abs(direction[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = ref - direction * (ref @ direction)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(direction, e1)


def place_anchors(spec: str, below: np.ndarray, direction: np.ndarray,
                  final_points: np.ndarray) -> tuple[Anchors, np.ndarray]:
    """The holes, and each point's candidate hole.

    Parameters
    ----------
    spec : str
        ``below``, ``grid:MM`` or ``none`` (module docstring).
    below : (3,) float
        The anchor below the model (mm).
    direction : (3,) float
        Unit direction from the model towards it (the threads' side).
    final_points : (a, 3) float
        The actuation points at the final target pose.

    Returns
    -------
    anchors : Anchors
        Only the holes some point uses (``none``: no holes).
    hole_of_point : (a,) int
        Index into ``anchors`` per point, -1 for none.
    """
    mode, spacing = parse_anchors(spec)
    a = len(final_points)
    if mode == "none" or a == 0:
        return Anchors(np.zeros((0, 3)), np.zeros((0, 2), int), mode, spacing), np.full(a, -1)
    if mode == "below":
        return (Anchors(np.asarray(below, float)[None].copy(), np.zeros((1, 2), int), mode),
                np.zeros(a, int))
    d = np.asarray(direction, float) / max(np.linalg.norm(direction), 1e-300)
    e1, e2 = _plate_axes(d)
    rel = final_points - below
    grid = np.stack([np.rint(rel @ e1 / spacing), np.rint(rel @ e2 / spacing)], axis=1).astype(int)
    cells, hole_of_point = np.unique(grid, axis=0, return_inverse=True)
    position = below + spacing * (cells[:, :1] * e1 + cells[:, 1:] * e2)
    log.info("anchors: %d holes of a base plate at %g mm spacing used by %d points", len(cells),
             spacing, a)
    return Anchors(position, cells, mode, spacing), hole_of_point.ravel()
