"""Stroke colours of SVG crease patterns, by Origami Simulator's conventions: any CSS
colour read by svgelements' colour model and compared as RGB, black boundary, red
mountain, blue valley, green (the name too) cut, yellow facet, magenta passive hinge.

:mod:`.svg` re-exports :func:`parse_colour` and :func:`classify_colour`.
"""
from __future__ import annotations

import functools
import math
import re

import svgelements as se

from .model import Assignment

__all__ = ["classify_colour", "colour_note", "parse_colour"]

_RGB_TO_ASSIGNMENT = {
    (0, 0, 0): Assignment.BOUNDARY,
    (255, 0, 0): Assignment.MOUNTAIN,
    (0, 0, 255): Assignment.VALLEY,
    (0, 255, 0): Assignment.CUT,
    (255, 255, 0): Assignment.FLAT,
    (255, 0, 255): Assignment.UNASSIGNED,
}
_ASSIGNMENT_COLOUR = {
    Assignment.BOUNDARY: "black", Assignment.MOUNTAIN: "red", Assignment.VALLEY: "blue",
    Assignment.CUT: "green", Assignment.FLAT: "yellow", Assignment.UNASSIGNED: "magenta",
}
_HEX_RE = re.compile(r"#(?:[0-9a-f]{3,4}|[0-9a-f]{6}|[0-9a-f]{8})")
_FUNC_RE = re.compile(r"(rgba?|hsla?)\((.*)\)", re.S)
_NUMBER_RE = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
_HUE_UNITS = {"deg": 1.0, "grad": 0.9, "rad": 180.0 / math.pi, "turn": 360.0}


def _function_colour(name: str, inner: str) -> tuple[str, float | None] | None:
    """``rgb()``/``hsl()`` in the comma form svgelements reads (CSS 4's space and slash
    forms, hue units and fractional channels rewritten) and the alpha as written (None
    when absent; svgelements keeps it in 8 bits), or None when malformed."""
    parts = [x for x in re.split(r"\s*[,/]\s*|\s+", inner.strip()) if x]
    if len(parts) not in (3, 4):
        return None
    out, alpha = [], None
    for i, x in enumerate(parts):
        pct = x.endswith("%")
        num = x[:-1] if pct else x
        unit = ""
        if i == 0 and name.startswith("hsl"):
            m = re.fullmatch(r"(.*?)(deg|grad|rad|turn)?", num)
            num, unit = m.group(1), m.group(2) or ""
        if not _NUMBER_RE.fullmatch(num):
            return None
        v = float(num)
        if not math.isfinite(v):
            return None
        if unit:
            v *= _HUE_UNITS[unit]
        if i == 3:
            alpha = min(max(v / 100 if pct else v, 0.0), 1.0)
            out.append(f"{alpha:.6g}")
        elif name.startswith("rgb") and not pct:
            out.append(str(int(round(min(max(v, 0.0), 255.0)))))
        else:
            out.append(f"{v:.6g}%" if pct else f"{v:.6g}")
    spec = f"{name}({','.join(out)})"
    # Only what svgelements' patterns read whole (its parser falls back to black): rgb()
    # all numbers or all percentages, hsl() with percentages for saturation and lightness.
    if not any(r.fullmatch(spec) for r in (se.REGEX_COLOR_RGB, se.REGEX_COLOR_RGB_PERCENT,
                                           se.REGEX_COLOR_HSL)):
        return None
    return spec, alpha


@functools.lru_cache(maxsize=1024)
def parse_colour(text: str) -> tuple[int, int, int, float] | None:
    """``(r, g, b, alpha)`` of a CSS colour by svgelements' colour model, or None.

    Every CSS form is read: names (``darkred``), ``#rgb``, ``#rgba``, ``#rrggbb``,
    ``#rrggbbaa``, ``rgb()``/``rgba()`` in numbers or percentages, ``hsl()``/``hsla()``,
    with commas or CSS 4 spaces and slashes. As in Origami Simulator, the name ``green``
    is pure green (the cut colour), not CSS's ``#008000``. ``none``, ``transparent`` and
    anything malformed give None (svgelements itself reads unknown text as black).
    """
    t = text.strip().lower()
    if not t or t in ("none", "transparent"):
        return None
    if t == "green":
        return (0, 255, 0, 1.0)
    alpha = None
    if t.startswith("#"):
        if not _HEX_RE.fullmatch(t):
            return None
        spec = t
    elif (m := _FUNC_RE.fullmatch(t)) is not None:
        parsed = _function_colour(m.group(1), m.group(2))
        if parsed is None:
            return None
        spec, alpha = parsed
    elif re.fullmatch(r"[a-z]+", t):
        spec = t
        # svgelements' lookup answers black for a name it does not know.
        if t != "black" and se.Color.parse_color_lookup(t) == se.Color.rgb_to_int(0, 0, 0):
            return None
    else:
        return None
    try:
        c = se.Color(spec)
    except (ValueError, TypeError):
        return None
    if c.value is None:
        return None
    return (c.red, c.green, c.blue, c.alpha / 255.0 if alpha is None else alpha)


def classify_colour(text: str) -> Assignment | None:
    """Assignment for a stroke colour (its RGB, whatever the alpha), None for colours
    Origami Simulator rejects."""
    rgba = parse_colour(text)
    return None if rgba is None else _RGB_TO_ASSIGNMENT.get(rgba[:3])


def colour_note(text: str) -> str:
    """What an unknown stroke colour is, for the warning."""
    rgba = parse_colour(text)
    if rgba is None:
        return "not a colour" if text.strip().lower() not in ("none", "transparent") else ""
    r, g, b, _ = rgba
    near = min(_RGB_TO_ASSIGNMENT, key=lambda c: sum((x - y) ** 2 for x, y in zip(c, (r, g, b))))
    a = _RGB_TO_ASSIGNMENT[near]
    return f"rgb({r},{g},{b}); nearest: {_ASSIGNMENT_COLOUR[a]} = {a.name.lower()}"
