"""Parametric crease patterns of our own, selectable as ``builtin:NAME?key=value&...``.

All are drawn in millimetres, y up, with the sheet's lower-left corner at the origin.

``builtin:curved-pleat``    curved pleats running bottom to top, alternating M/V
                           (after Mitani's wavy pleats); keys: width, height, pleats,
                           amplitude (fraction of the width), angle (target, degrees)
``builtin:curved-crease``  one curved valley crease, bottom to top; keys: width, height,
                           bulge (fraction of the width), angle
``builtin:straight-crease`` one straight valley crease across the middle; keys: width,
                           height, angle
``builtin:apricot``        after the paper's Apricot (a Mitani design): a regular polygon
                           with one petal per corner, bounded by a curved valley (base) and a
                           curved mountain (tip); keys: petals, radius, depth, bulge, tip,
                           angle, tip_angle (:mod:`.builtin_apricot`)
``builtin:sphere-strip``   after the paper's Nautilus: globe gores bounded by curved valley
                           folds, tucks between them, straight mountains between segments;
                           keys: segments, warp, width, height, gore, latitude, angle,
                           mountain (:mod:`.builtin_sphere_strip`)
"""
from __future__ import annotations

import math
from urllib.parse import parse_qsl

import svgelements as se

from .model import Assignment, SourceRef
from ..errors import PatternError
from .builder import PhysicalScale, Stroke
from .builtin_apricot import apricot
from .builtin_sphere_strip import sphere_strip

__all__ = ["BUILTIN_PATTERNS", "read_builtin_strokes"]

PREFIX = "builtin:"


def _rect(w: float, h: float, ref: SourceRef) -> list[Stroke]:
    corners = [(0.0, 0.0), (w, 0.0), (w, h), (0.0, h)]
    return [
        Stroke([se.Line(a, b)], Assignment.BOUNDARY, None, ref)
        for a, b in zip(corners, corners[1:] + corners[:1])
    ]


def _wave(x0: float, h: float, a: float) -> list:
    """One period of an S-curve from (x0, 0) to (x0, h) as four cubic Beziers.

    Each quarter-period piece bulges by ``a`` at its middle (4/3 a control offset).
    """
    c = 4.0 * a / 3.0
    q = h / 2.0
    segs = []
    for k, sign in ((0, -1.0), (1, 1.0)):
        y0 = k * q
        segs.append(se.CubicBezier((x0, y0), (x0 + sign * c, y0 + q / 3), (x0 + sign * c, y0 + 2 * q / 3), (x0, y0 + q)))
    return segs


def curved_pleat(width=150.0, height=150.0, pleats=5, amplitude=0.1, angle=90.0):
    pleats = int(pleats)
    if pleats < 1:
        raise ValueError("pleats must be at least 1")
    spacing = width / (pleats + 1)
    # The pleats are translates of one curve, so they never cross; they must stay on the sheet.
    if not 0 <= amplitude * width < spacing:
        raise ValueError("amplitude times width must be below the pleat spacing "
                         "(width / (pleats + 1)) so the pleats stay on the sheet")
    strokes = _rect(width, height, SourceRef("builtin:curved-pleat", "sheet"))
    for i in range(pleats):
        assignment = Assignment.MOUNTAIN if i % 2 == 0 else Assignment.VALLEY
        target = math.radians(angle) * (-1 if assignment is Assignment.MOUNTAIN else 1)
        ref = SourceRef("builtin:curved-pleat", f"pleat {i + 1}")
        strokes.append(Stroke(_wave(spacing * (i + 1), height, amplitude * width), assignment, target, ref))
    return strokes


def curved_crease(width=150.0, height=150.0, bulge=0.15, angle=90.0):
    if not 0 <= bulge < 0.5:
        raise ValueError("bulge must be in [0, 0.5)")
    c = 4.0 * bulge * width / 3.0
    x0 = width / 2.0
    seg = se.CubicBezier((x0, 0.0), (x0 + c, height / 3), (x0 + c, 2 * height / 3), (x0, height))
    strokes = _rect(width, height, SourceRef("builtin:curved-crease", "sheet"))
    strokes.append(Stroke([seg], Assignment.VALLEY, math.radians(angle),
                          SourceRef("builtin:curved-crease", "crease")))
    return strokes


def straight_crease(width=150.0, height=100.0, angle=90.0):
    strokes = _rect(width, height, SourceRef("builtin:straight-crease", "sheet"))
    seg = se.Line((width / 2, 0.0), (width / 2, height))
    strokes.append(Stroke([seg], Assignment.VALLEY, math.radians(angle),
                          SourceRef("builtin:straight-crease", "crease")))
    return strokes


BUILTIN_PATTERNS = {
    "curved-pleat": curved_pleat,
    "curved-crease": curved_crease,
    "straight-crease": straight_crease,
    "apricot": apricot,
    "sphere-strip": sphere_strip,
}


def read_builtin_strokes(spec: str):
    """Strokes of ``builtin:NAME?key=value&...`` (lengths in mm, angles in degrees)."""
    body = spec[len(PREFIX):]
    name, _, query = body.partition("?")
    if name not in BUILTIN_PATTERNS:
        raise PatternError(f"unknown built-in pattern {name!r}; available: "
                           + ", ".join(PREFIX + k for k in BUILTIN_PATTERNS), spec)
    func = BUILTIN_PATTERNS[name]
    params = {}
    allowed = func.__code__.co_varnames[: func.__code__.co_argcount]
    for key, value in parse_qsl(query, keep_blank_values=True, strict_parsing=False):
        if key not in allowed:
            raise PatternError(f"unknown parameter {key!r}; {name} takes {', '.join(allowed)}", spec)
        try:
            params[key] = float(value)
        except ValueError:
            raise PatternError(f"parameter {key}={value!r} is not a number", spec) from None
        if not math.isfinite(params[key]):
            raise PatternError(f"parameter {key}={value!r} is not finite", spec)
    try:
        strokes = func(**params)
    except ValueError as exc:
        raise PatternError(str(exc), spec) from None
    return strokes, PhysicalScale(1.0, "built-in pattern in mm"), []
