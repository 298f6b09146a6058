"""Smooth curves for the parametric patterns, as cubic Bezier pieces the builder samples.

A built-in pattern describes a crease by a parametric curve p(t) in millimetres; it is
handed to :func:`planner.patterns.builder.build_pattern` as cubic Bezier pieces (Hermite
interpolation of the curve and its derivative at evenly spaced parameters), so the
builder samples it at the pattern's ``epsilon`` like a drawn curve.
"""
from __future__ import annotations

import numpy as np
import svgelements as se

__all__ = ["hermite_beziers", "polygon_lines"]


def hermite_beziers(points: np.ndarray, tangents: np.ndarray, dt: float) -> list:
    """Cubic Beziers through ``points`` with the derivative ``tangents`` there.

    Parameters
    ----------
    points : (m, 2) float
        The curve at m >= 2 evenly spaced parameters t_0 < ... < t_{m-1} (mm).
    tangents : (m, 2) float
        dp/dt at the same parameters (mm per unit of t).
    dt : float
        Parameter spacing t_{i+1} - t_i.

    Returns
    -------
    list of svgelements.CubicBezier
        m - 1 pieces; piece i runs from ``points[i]`` to ``points[i + 1]``.
    """
    p = np.asarray(points, dtype=float)
    d = np.asarray(tangents, dtype=float) * (dt / 3.0)
    if p.ndim != 2 or p.shape[1] != 2 or len(p) < 2 or d.shape != p.shape:
        raise ValueError("hermite_beziers needs (m, 2) points and tangents with m >= 2")
    c1 = p[:-1] + d[:-1]
    c2 = p[1:] - d[1:]
    return [se.CubicBezier(tuple(a), tuple(b), tuple(c), tuple(e))
            for a, b, c, e in zip(p[:-1], c1, c2, p[1:])]


def polygon_lines(corners: np.ndarray) -> list:
    """The closed polygon through ``corners`` ((k, 2) float, mm) as ``k`` Lines."""
    c = np.asarray(corners, dtype=float)
    return [se.Line(tuple(a), tuple(b)) for a, b in zip(c, np.roll(c, -1, axis=0))]
