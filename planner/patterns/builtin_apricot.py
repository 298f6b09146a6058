"""``builtin:apricot``: a rotationally symmetric curved-fold flower, after Mitani's designs.

The sheet is a regular polygon with one petal per corner. A petal is bounded by a curved
valley crease across its corner (the petal's base: the petal rises towards the operator)
and a curved mountain crease nearer the corner (the tip, which turns back out). Both
creases run from edge to edge, bulging towards the centre, so no crease ends inside the
sheet and the centre stays one flat panel; the petals are corner flaps that the fold
bends into cylinders about the chord of their base. Folding all petals together closes
them around the centre like a fruit (the paper's Apricot, Kilian et al. 2017, section 5,
is folded from a CP by Jun Mitani; this pattern is our own parametric counterpart, not a
copy of that CP).

Geometry of one petal at corner C with interior angle theta, bisector b (towards the
centre) and edge direction e across it: a crease reaching ``q`` along both edges from C
is the parabola

    p(t) = C + d(t) b + t W e,   t in [-1, 1],   W = q sin(theta / 2),
    d(t) = h + (a - h)(1 - t^2), h = q cos(theta / 2), a = bulge * h,

through its two ends on the edges, with its apex at distance ``a`` from C.
"""
from __future__ import annotations

import logging
import math

import numpy as np
import shapely

from .builder import Stroke
from .curves import hermite_beziers, polygon_lines
from .model import Assignment, SourceRef

log = logging.getLogger(__name__)

__all__ = ["apricot", "apricot_creases"]

NAME = "builtin:apricot"
#: Bezier pieces per crease (Hermite interpolation of the parabola: exact for a parabola).
PIECES = 8


def _check(key: str, value: float, lo: float, hi: float, lo_open=False, hi_open=False):
    bad = (value <= lo if lo_open else value < lo) or (value >= hi if hi_open else value > hi)
    if bad or not math.isfinite(value):
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        raise ValueError(f"{key}={value:g} is out of range: {key} must be in {lb}{lo:g}, {hi:g}{rb}")


def _polygon(petals: int, radius: float) -> np.ndarray:
    """(n, 2) float: corners of the regular n-gon of circumradius ``radius`` (mm), one on top."""
    phi = math.pi / 2 + 2 * math.pi * np.arange(petals) / petals
    return radius * np.c_[np.cos(phi), np.sin(phi)]


def apricot_creases(petals: int, radius: float, depth: float, bulge: float, tip: float):
    """The sheet outline and the petals' crease curves.

    Parameters
    ----------
    petals : int
        Number of petals (polygon corners), n.
    radius : float
        Circumradius of the sheet polygon (mm).
    depth : float
        How far the valley crease reaches along each edge from the corner, over the edge.
    bulge : float
        Apex distance from the corner over the ends' distance (1 is a straight crease).
    tip : float
        The mountain crease's reach over the valley's.

    Returns
    -------
    corners : (n, 2) float
        The sheet polygon, counter-clockwise (mm).
    valleys, mountains : list of (points (m, 2), tangents (m, 2), dt)
        One Hermite description per petal (see :func:`planner.patterns.curves.hermite_beziers`).
    """
    corners = _polygon(petals, radius)
    edge = float(np.linalg.norm(corners[1] - corners[0]))
    theta = math.pi * (petals - 2) / petals  # interior angle
    t = np.linspace(-1.0, 1.0, PIECES + 1)
    dt = 2.0 / PIECES

    def curve(c: np.ndarray, q: float):
        b = -c / np.linalg.norm(c)                      # towards the centre
        e = np.array([-b[1], b[0]])
        h = q * math.cos(theta / 2)
        w = q * math.sin(theta / 2)
        a = bulge * h
        d = h + (a - h) * (1 - t ** 2)
        dd = -2 * (a - h) * t
        pts = c + d[:, None] * b + (t * w)[:, None] * e
        tan = dd[:, None] * b + w * e[None, :]
        return pts, tan, dt

    valleys = [curve(c, depth * edge) for c in corners]
    mountains = [curve(c, tip * depth * edge) for c in corners]
    return corners, valleys, mountains


def apricot(petals=5, radius=100.0, depth=0.3, bulge=1.6, tip=0.5, angle=90.0, tip_angle=45.0):
    """Strokes of ``builtin:apricot`` (lengths mm, angles degrees; see the module docstring).

    Keys: petals (integer, 3 to 12), radius (mm, > 0), depth (0 to 0.5, exclusive), bulge
    (1 to 3), tip (0 to 0.9, exclusive below), angle (valley target, 0 to 180 degrees),
    tip_angle (mountain target, 0 to 180 degrees).
    """
    if petals != int(petals):
        raise ValueError(f"petals={petals:g} is not an integer: petals must be an integer in [3, 12]")
    petals = int(petals)
    _check("petals", petals, 3, 12)
    _check("radius", radius, 0.0, math.inf, lo_open=True, hi_open=True)
    _check("depth", depth, 0.0, 0.5, lo_open=True, hi_open=True)
    _check("bulge", bulge, 1.0, 3.0)
    _check("tip", tip, 0.0, 0.9, lo_open=True)
    _check("angle", angle, 0.0, 180.0, lo_open=True)
    _check("tip_angle", tip_angle, 0.0, 180.0, lo_open=True)
    corners, valleys, mountains = apricot_creases(petals, radius, depth, bulge, tip)

    sheet = shapely.Polygon(corners)
    lines = [shapely.LineString(v[0]) for v in valleys]
    for i, line in enumerate(lines):
        interior = line.interpolate(0.5, normalized=True)
        if not sheet.contains(interior):
            raise ValueError(f"bulge={bulge:g} puts petal {i + 1}'s base outside the sheet; "
                             "lower bulge or depth")
    for i in range(petals):
        for j in range(i + 1, petals):
            if lines[i].intersects(lines[j]):
                raise ValueError(f"depth={depth:g} with bulge={bulge:g} makes the bases of "
                                 f"petals {i + 1} and {j + 1} cross; lower depth or bulge")

    ref = lambda what: SourceRef(NAME, what)  # noqa: E731
    strokes = [Stroke(polygon_lines(corners), Assignment.BOUNDARY, None, ref("sheet"))]
    for i, (v, m) in enumerate(zip(valleys, mountains)):
        strokes.append(Stroke(hermite_beziers(*v), Assignment.VALLEY, math.radians(angle),
                              ref(f"petal {i + 1} base")))
        strokes.append(Stroke(hermite_beziers(*m), Assignment.MOUNTAIN, -math.radians(tip_angle),
                              ref(f"petal {i + 1} tip")))
    log.debug("apricot: %d petals, radius %.1f mm", petals, radius)
    return strokes
