"""``builtin:sphere-strip``: globe gores on a strip, after the paper's sphere CP and Nautilus.

The paper's Nautilus (Kilian et al. 2017, section 5) is folded from a sphere crease
pattern, in which parts bounded by curved folds map to globe gores, warped from a
rectangle to a trapezoid so that it folds to a spiral, and analysed in sections of six
consecutive *segments* (a segment is the region between two consecutive mountain folds).
This pattern is our own parametric counterpart, not a copy of that CP.

In the unwarped strip (``warp=0``) segment k spans u in [k s, (k + 1) s] and v in
[-H/2, H/2]. Its gore is the lens between the two curved valley folds

    u = (k + 1/2) s -+ g(v),   g(v) = gore * (s / 2) * cos(latitude * 2 v / H),

widest at the equator (v = 0) and narrowing towards the top and bottom edges like a globe
gore, whose meridian half-width goes with the cosine of the latitude. Between two gores
is a tuck, narrowest at the equator, folded in half by a straight mountain at the segment
boundary u = k s (k = 1 .. segments - 1; the strip's two ends are the boundary mountains
where sections join). Folding the valleys and mountains together draws the gores' edges
towards each other, more near the poles where the tucks are wide than at the equator, so
the gores bow out and the strip curls round like the surface of a globe.

``warp > 0`` maps the strip conformally by w = (exp(kappa z) - 1) / kappa (z = u + i v,
kappa = ln(1 + warp) / s): the rectangle becomes a trapezoid whose slanted sides (the top
and bottom edges) are straight lines through one apex and whose ends are arcs about it;
the mountains become arcs about the apex too. Every segment is then the previous one
scaled by 1 + warp about the apex, so the folded strip is self-similar: a spiral. The
result is scaled so that the strip's middle line keeps its length, segments * width; at
warp = 0 the map is the identity.
"""
from __future__ import annotations

import logging
import math

import numpy as np
import svgelements as se

from .builder import Stroke
from .curves import hermite_beziers
from .model import Assignment, SourceRef

log = logging.getLogger(__name__)

__all__ = ["sphere_strip", "Warp"]

NAME = "builtin:sphere-strip"
#: Bezier pieces per gore fold and per mountain or end.
PIECES = 12


def _check(key: str, value: float, lo: float, hi: float, lo_open=False, hi_open=False):
    bad = (value <= lo if lo_open else value < lo) or (value >= hi if hi_open else value > hi)
    if bad or not math.isfinite(value):
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        raise ValueError(f"{key}={value:g} is out of range: {key} must be in {lb}{lo:g}, {hi:g}{rb}")


class Warp:
    """The conformal warp w = (exp(kappa z) - 1) / kappa of the strip (identity at kappa 0).

    Parameters
    ----------
    kappa : float
        Growth rate (1/mm): lengths grow by exp(kappa * du) along the strip.
    scale : float
        Factor on the result (the pattern keeps the strip's length along its middle).
    """

    def __init__(self, kappa: float, scale: float = 1.0):
        self.kappa = float(kappa)
        self.scale = float(scale)

    def __call__(self, u: np.ndarray, v: np.ndarray, du: np.ndarray, dv: np.ndarray):
        """Points and derivatives of the warped curve (u(t), v(t)).

        Parameters
        ----------
        u, v : (m,) float
            The curve in strip coordinates (mm).
        du, dv : (m,) float
            Their derivatives along the curve's parameter.

        Returns
        -------
        points, tangents : (m, 2) float
            Warped points (mm) and derivatives (mm per unit of the parameter).
        """
        z = np.asarray(u, float) + 1j * np.asarray(v, float)
        dz = np.asarray(du, float) + 1j * np.asarray(dv, float)
        if self.kappa == 0.0:
            w, dw = z, dz
        else:
            e = np.exp(self.kappa * z)
            w, dw = (e - 1.0) / self.kappa, e * dz
        w, dw = w * self.scale, dw * self.scale
        return np.c_[w.real, w.imag], np.c_[dw.real, dw.imag]


def sphere_strip(segments=6, warp=0.0, width=40.0, height=120.0, gore=0.7, latitude=45.0,
                 angle=60.0, mountain=90.0):
    """Strokes of ``builtin:sphere-strip`` (lengths mm, angles degrees; see the module docstring).

    Keys: segments (integer, 1 to 30), warp (growth per segment, 0 to 1), width (one
    segment's width at warp 0, mm, > 0), height (mm, > 0), gore (gore width at the equator
    over the segment's, 0 to 0.95), latitude (reached at the top and bottom edges, 0 to 85
    degrees), angle (the gore valleys' target, 0 to 180 degrees), mountain (the mountains'
    target, 0 to 180 degrees).
    """
    if segments != int(segments):
        raise ValueError(f"segments={segments:g} is not an integer: segments must be an "
                         "integer in [1, 30]")
    segments = int(segments)
    _check("segments", segments, 1, 30)
    _check("warp", warp, 0.0, 1.0)
    _check("width", width, 0.0, math.inf, lo_open=True, hi_open=True)
    _check("height", height, 0.0, math.inf, lo_open=True, hi_open=True)
    _check("gore", gore, 0.0, 0.95, lo_open=True)
    _check("latitude", latitude, 0.0, 85.0, lo_open=True)
    _check("angle", angle, 0.0, 180.0, lo_open=True)
    _check("mountain", mountain, 0.0, 180.0, lo_open=True)
    s, H = float(width), float(height)
    kappa = math.log1p(warp) / s
    # Keep the strip's length along its middle line (v = 0) at segments * width.
    grow = math.expm1(kappa * segments * s)
    f = Warp(kappa, segments * s * kappa / grow if kappa > 0 else 1.0)
    lat = math.radians(latitude)
    half = H / 2.0
    ref = lambda what: SourceRef(NAME, what)  # noqa: E731

    t = np.linspace(-1.0, 1.0, PIECES + 1)   # along the height, v = t H / 2
    dt = 2.0 / PIECES
    zeros = np.zeros_like(t)
    v, dv = t * half, np.full_like(t, half)

    def vertical(u0: float, sign: float = 0.0):
        """A curve u = u0 + sign * g(v) over the full height, warped."""
        g = gore * s / 2.0 * np.cos(lat * t)
        dg = -gore * s / 2.0 * lat * np.sin(lat * t)
        return f(u0 + sign * g, v, sign * dg, dv)

    strokes = []
    # The sheet: bottom and top edges (straight lines through the apex after the warp),
    # then the two ends (arcs about the apex; straight at warp 0).
    L = segments * s
    ends = np.array([0.0, L])
    for yy, what in ((-half, "bottom edge"), (half, "top edge")):
        pts, _ = f(ends, np.full(2, yy), np.zeros(2), np.zeros(2))
        strokes.append(Stroke([se.Line(tuple(pts[0]), tuple(pts[1]))], Assignment.BOUNDARY,
                              None, ref(what)))
    for u0, what in ((0.0, "left end"), (L, "right end")):
        pts, tan = f(np.full_like(t, u0), v, zeros, dv)
        segs = (hermite_beziers(pts, tan, dt) if warp > 0
                else [se.Line(tuple(pts[0]), tuple(pts[-1]))])
        strokes.append(Stroke(segs, Assignment.BOUNDARY, None, ref(what)))
    for k in range(segments):
        for sign, side in ((-1.0, "left"), (1.0, "right")):
            pts, tan = vertical((k + 0.5) * s, sign)
            strokes.append(Stroke(hermite_beziers(pts, tan, dt), Assignment.VALLEY,
                                  math.radians(angle), ref(f"segment {k + 1} gore {side}")))
        if k > 0:
            pts, tan = vertical(k * s)
            strokes.append(Stroke(hermite_beziers(pts, tan, dt), Assignment.MOUNTAIN,
                                  -math.radians(mountain), ref(f"mountain {k}")))
    log.debug("sphere-strip: %d segments, warp %.3g", segments, warp)
    return strokes
