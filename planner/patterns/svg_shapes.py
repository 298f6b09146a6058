"""SVG element geometry: lengths and opacities of attributes, shapes (path, line, rect,
circle, ellipse, polygon, polyline) as svgelements paths, and their drawn subpaths.
"""
from __future__ import annotations

import math
import re

import numpy as np
import svgelements as se

from .model import SourceRef
from ..errors import PatternError

__all__ = ["length_attr", "opacity_value", "shape_path", "subpath_segments"]


def length_attr(el, attr: str, ref: SourceRef, default: float | None = None) -> float:
    raw = el.get(attr)
    if raw is None:
        if default is None:
            raise PatternError(f"missing attribute {attr!r}", ref)
        return default
    raw = raw.strip()
    if raw.endswith("%"):
        raise PatternError(f"percentage length {attr}={raw!r} is not supported", ref)
    try:
        value = float(raw)
    except ValueError:
        try:
            value = float(se.Length(raw).value(ppi=96))
        except Exception:
            raise PatternError(f"attribute {attr}={raw!r} is not a length", ref) from None
    if not math.isfinite(value):
        raise PatternError(f"coordinates are not finite: {attr}={raw!r}", ref)
    return value


def opacity_value(value: str | None, ref: SourceRef, name: str) -> float:
    if value is None:
        return 1.0
    v = value.strip()
    try:
        x = float(v[:-1]) / 100 if v.endswith("%") else float(v)
    except ValueError:
        raise PatternError(f"{name}={value!r} is not a number", ref) from None
    if not math.isfinite(x):
        raise PatternError(f"{name}={value!r} is not finite", ref)
    return min(max(x, 0.0), 1.0)


def shape_path(el, tag: str, ref: SourceRef) -> se.Path:
    try:
        if tag == "path":
            d = el.get("d", "")
            return se.Path(d) if d.strip() else se.Path()
        if tag == "line":
            return se.Path(se.SimpleLine(*(length_attr(el, a, ref, 0.0) for a in ("x1", "y1", "x2", "y2"))))
        if tag == "rect":
            w, h = length_attr(el, "width", ref, 0.0), length_attr(el, "height", ref, 0.0)
            if w <= 0 or h <= 0:
                return se.Path()
            rx = el.get("rx")
            ry = el.get("ry")
            rx_v = length_attr(el, "rx", ref, 0.0) if rx is not None else None
            ry_v = length_attr(el, "ry", ref, 0.0) if ry is not None else None
            rx_v = ry_v if rx_v is None else rx_v
            ry_v = rx_v if ry_v is None else ry_v
            return se.Path(se.Rect(length_attr(el, "x", ref, 0.0), length_attr(el, "y", ref, 0.0),
                                   w, h, rx_v or 0.0, ry_v or 0.0))
        if tag == "circle":
            r = length_attr(el, "r", ref, 0.0)
            if r <= 0:
                return se.Path()
            return se.Path(se.Circle(length_attr(el, "cx", ref, 0.0), length_attr(el, "cy", ref, 0.0), r))
        if tag == "ellipse":
            rx, ry = length_attr(el, "rx", ref, 0.0), length_attr(el, "ry", ref, 0.0)
            if rx <= 0 or ry <= 0:
                return se.Path()
            return se.Path(se.Ellipse(length_attr(el, "cx", ref, 0.0), length_attr(el, "cy", ref, 0.0), rx, ry))
        if tag in ("polyline", "polygon"):
            text = el.get("points", "")
            nums = re.findall(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|nan|inf", text, re.I)
            if len(nums) % 2:
                raise PatternError("odd number of coordinates in 'points'", ref)
            pts = np.array([float(x) for x in nums]).reshape(-1, 2)
            if not np.isfinite(pts).all():
                raise PatternError("coordinates are not finite (NaN or infinity)", ref)
            if len(pts) == 0:
                return se.Path()
            cls = se.Polygon if tag == "polygon" else se.Polyline
            return se.Path(cls(*[tuple(p) for p in pts]))
    except PatternError:
        raise
    except Exception as exc:
        raise PatternError(f"malformed geometry ({type(exc).__name__}: {exc})", ref) from None
    raise AssertionError(tag)


def subpath_segments(path: se.Path) -> list[list]:
    out = []
    for sub in path.as_subpaths():
        segs = [s for s in sub if not isinstance(s, se.Move)]
        segs = [s for s in segs if not (isinstance(s, se.Close) and s.start == s.end)]
        if segs:
            out.append(segs)
    return out
