"""SVG crease patterns with the conventions of Origami Simulator.

* Assignment by stroke colour (after the CSS cascade: presentation attribute, then
  ``<style>`` rules by specificity, then the ``style`` attribute; stroke inherits):
  black boundary, red mountain, blue valley, green cut, yellow facet (flat, angle 0),
  magenta passive hinge (no target angle). Colours are compared as RGB values, so
  ``#F00``, ``#ff0000``, ``red`` and ``rgb(255,0,0)`` are one colour; like Origami
  Simulator, the name ``green`` means cut.
* Target fold angle = opacity x stroke-opacity x 180 degrees (ancestor opacities
  multiply), mountain negative, valley positive.
* Elements: path (every command, curves and arcs sampled at epsilon), line, rect, circle,
  ellipse, polygon, polyline, and ``use``; ancestor transforms applied; ``defs``, hidden
  and non-geometric elements skipped.
* Units: the root ``width``/``height`` over the ``viewBox`` give millimetres per user unit
  (CSS: 96 px per inch).

Parsing is lxml's (line numbers for every message); path data, shapes and transforms are
svgelements'.
"""
from __future__ import annotations

import logging
import math
import re
from pathlib import Path

import numpy as np
import svgelements as se
import tinycss2
from cssselect import GenericTranslator, SelectorError, parse as css_parse
from lxml import etree

from .model import Assignment, SourceRef
from ..errors import PatternError
from .builder import PhysicalScale, Stroke

log = logging.getLogger(__name__)

__all__ = ["read_svg_strokes", "classify_colour"]

MM_PER_PX = 25.4 / 96.0
#: Origami Simulator merges vertices closer than 3 px (user units).
MERGE_TOL_UNITS = 3.0
_SKIP = {
    "defs", "clipPath", "mask", "symbol", "marker", "pattern", "metadata", "title", "desc",
    "style", "script", "text", "image", "foreignObject", "linearGradient",
    "radialGradient", "filter", "namedview", "font", "view", "cursor",
}
_GROUPS = {"svg", "g", "a", "switch"}
_SHAPES = {"path", "line", "rect", "circle", "ellipse", "polygon", "polyline"}
_INHERITED = ("stroke", "stroke-opacity", "visibility", "color")
_PROPS = _INHERITED + ("opacity", "display")
_TRANSFORM_RE = re.compile(
    r"^\s*((matrix|translate|scale|rotate|skewX|skewY)\s*\([^()]*\)\s*,?\s*)*$"
)

_RGB_TO_ASSIGNMENT = {
    (0, 0, 0): Assignment.BOUNDARY,
    (255, 0, 0): Assignment.MOUNTAIN,
    (0, 0, 255): Assignment.VALLEY,
    (0, 255, 0): Assignment.CUT,
    (255, 255, 0): Assignment.FLAT,
    (255, 0, 255): Assignment.UNASSIGNED,
}
_NAMED = {
    "black": (0, 0, 0), "red": (255, 0, 0), "blue": (0, 0, 255), "lime": (0, 255, 0),
    "green": (0, 255, 0),  # Origami Simulator's reading, not CSS's #008000
    "yellow": (255, 255, 0), "magenta": (255, 0, 255), "fuchsia": (255, 0, 255),
    "white": (255, 255, 255), "gray": (128, 128, 128), "grey": (128, 128, 128),
}


def _parse_rgb(text: str) -> tuple[int, int, int] | None:
    """RGB of a CSS colour, or None when it is not one we can read exactly."""
    t = re.sub(r"\s+", "", text.lower())
    if t in _NAMED:
        return _NAMED[t]
    m = re.fullmatch(r"#([0-9a-f]{3}|[0-9a-f]{6})", t)
    if m:
        h = m.group(1)
        if len(h) == 3:
            h = "".join(c * 2 for c in h)
        return tuple(int(h[i : i + 2], 16) for i in (0, 2, 4))  # type: ignore[return-value]
    m = re.fullmatch(r"rgba?\(([^)]*)\)", t)
    if m:
        parts = m.group(1).split(",")
        if len(parts) in (3, 4):
            try:
                vals = [
                    round(float(p[:-1]) * 2.55) if p.endswith("%") else round(float(p))
                    for p in parts[:3]
                ]
            except ValueError:
                return None
            return tuple(vals)  # type: ignore[return-value]
    return None


def classify_colour(text: str) -> Assignment | None:
    """Assignment for a stroke colour, None for colours Origami Simulator rejects."""
    rgb = _parse_rgb(text)
    return None if rgb is None else _RGB_TO_ASSIGNMENT.get(rgb)


def _local(tag) -> str:
    return etree.QName(tag).localname if isinstance(tag, str) else ""


def _describe(el) -> str:
    ident = el.get("id")
    return f"<{_local(el.tag)} id='{ident}'>" if ident else f"<{_local(el.tag)}>"


def _style_attr(text: str | None) -> dict[str, str]:
    out: dict[str, str] = {}
    if not text:
        return out
    for decl in tinycss2.parse_blocks_contents(text, skip_whitespace=True, skip_comments=True):
        if decl.type == "declaration":
            out[decl.lower_name] = tinycss2.serialize(decl.value).strip()
    return out


class _Cascade:
    """CSS properties of each element from ``<style>`` sheets."""

    def __init__(self, root, name: str):
        self.rules: dict[object, list[tuple[tuple, int, dict[str, str]]]] = {}
        order = 0
        for style in root.iter("style"):
            text = style.text or ""
            for rule in tinycss2.parse_stylesheet(text, skip_whitespace=True, skip_comments=True):
                if rule.type != "qualified-rule":
                    continue
                prelude = tinycss2.serialize(rule.prelude).strip()
                decls = _style_attr(tinycss2.serialize(rule.content))
                try:
                    selectors = css_parse(prelude)
                except SelectorError:
                    log.warning("%s:%s: ignored CSS selector %r", name, style.sourceline, prelude)
                    continue
                for sel in selectors:
                    xpath = GenericTranslator().selector_to_xpath(sel)
                    for el in root.xpath(xpath):
                        self.rules.setdefault(el, []).append((sel.specificity(), order, decls))
                    order += 1

    def props(self, el) -> dict[str, str]:
        out: dict[str, str] = {}
        for key in _PROPS:  # presentation attributes: lowest precedence
            if el.get(key) is not None:
                out[key] = el.get(key).strip()
        for _, _, decls in sorted(self.rules.get(el, []), key=lambda r: (r[0], r[1])):
            out.update({k: v for k, v in decls.items() if k in _PROPS})
        out.update({k: v for k, v in _style_attr(el.get("style")).items() if k in _PROPS})
        return out


def _length(el, attr: str, ref: SourceRef, default: float | None = None) -> float:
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


def _opacity(value: str | None, ref: SourceRef, name: str) -> float:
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


def _shape_path(el, tag: str, ref: SourceRef) -> se.Path:
    try:
        if tag == "path":
            d = el.get("d", "")
            return se.Path(d) if d.strip() else se.Path()
        if tag == "line":
            return se.Path(se.SimpleLine(*(_length(el, a, ref, 0.0) for a in ("x1", "y1", "x2", "y2"))))
        if tag == "rect":
            w, h = _length(el, "width", ref, 0.0), _length(el, "height", ref, 0.0)
            if w <= 0 or h <= 0:
                return se.Path()
            rx = el.get("rx")
            ry = el.get("ry")
            rx_v = _length(el, "rx", ref, 0.0) if rx is not None else None
            ry_v = _length(el, "ry", ref, 0.0) if ry is not None else None
            rx_v = ry_v if rx_v is None else rx_v
            ry_v = rx_v if ry_v is None else ry_v
            return se.Path(se.Rect(_length(el, "x", ref, 0.0), _length(el, "y", ref, 0.0),
                                   w, h, rx_v or 0.0, ry_v or 0.0))
        if tag == "circle":
            r = _length(el, "r", ref, 0.0)
            if r <= 0:
                return se.Path()
            return se.Path(se.Circle(_length(el, "cx", ref, 0.0), _length(el, "cy", ref, 0.0), r))
        if tag == "ellipse":
            rx, ry = _length(el, "rx", ref, 0.0), _length(el, "ry", ref, 0.0)
            if rx <= 0 or ry <= 0:
                return se.Path()
            return se.Path(se.Ellipse(_length(el, "cx", ref, 0.0), _length(el, "cy", ref, 0.0), rx, ry))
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


def _subpath_segments(path: se.Path) -> list[list]:
    out = []
    for sub in path.as_subpaths():
        segs = [s for s in sub if not isinstance(s, se.Move)]
        segs = [s for s in segs if not (isinstance(s, se.Close) and s.start == s.end)]
        if segs:
            out.append(segs)
    return out


def _physical_scale(root) -> tuple[PhysicalScale, list[str]]:
    notes: list[str] = []
    vb = root.get("viewBox")
    width = root.get("width")
    height = root.get("height")
    vb_vals = None
    if vb:
        try:
            vb_vals = [float(x) for x in re.split(r"[\s,]+", vb.strip())]
        except ValueError:
            vb_vals = None
        if vb_vals is not None and (len(vb_vals) != 4 or vb_vals[2] <= 0 or vb_vals[3] <= 0):
            vb_vals = None
    def to_mm(text):
        if text is None or text.strip().endswith("%"):
            return None
        try:
            return float(se.Length(text.strip()).value(ppi=96)) * MM_PER_PX
        except Exception:
            return None
    w_mm, h_mm = to_mm(width), to_mm(height)
    if vb_vals and w_mm:
        s = w_mm / vb_vals[2]
        if h_mm and abs(h_mm / vb_vals[3] - s) > 0.01 * s:
            notes.append("SVG width/height and viewBox have different aspect ratios; "
                         "the horizontal scale is used")
        return PhysicalScale(s, f"SVG width {width} over viewBox width {vb_vals[2]:g} "
                                f"(96 px per inch): {s:.6g} mm per unit",
                             MERGE_TOL_UNITS), notes
    # Without a viewBox (or a physical width), one user unit is one CSS pixel.
    return PhysicalScale(MM_PER_PX, "SVG user units as CSS px (96 per inch)", MERGE_TOL_UNITS), notes


def read_svg_strokes(path: str | Path, *, strict: bool = False):
    """Read an SVG file into strokes.

    Parameters
    ----------
    path : str or Path
    strict : bool
        Unknown stroke colours are an error instead of a warning.

    Returns
    -------
    strokes : list of Stroke
    physical : PhysicalScale
    warnings : list of str

    Raises
    ------
    PatternError
    """
    name = str(path)
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise PatternError(f"cannot read file: {exc.strerror}", name) from None
    if not data.strip():
        raise PatternError("the file is empty", name)
    parser = etree.XMLParser(resolve_entities=False, no_network=True, huge_tree=True,
                             remove_comments=True)
    try:
        root = etree.fromstring(data, parser)
    except etree.XMLSyntaxError as exc:
        line = exc.lineno if exc.lineno else None
        msg = exc.msg if hasattr(exc, "msg") else str(exc)
        raise PatternError(f"malformed XML: {msg}", f"{name}:{line}" if line else name) from None
    # Work on local names so CSS selectors and lookups ignore namespaces.
    for el in root.iter():
        if isinstance(el.tag, str):
            el.tag = etree.QName(el.tag).localname
    if root.tag != "svg":
        raise PatternError(f"not an SVG file: the root element is <{root.tag}>", f"{name}:{root.sourceline}")

    physical, warnings = _physical_scale(root)
    cascade = _Cascade(root, name)
    ids = {el.get("id"): el for el in root.iter() if isinstance(el.tag, str) and el.get("id")}
    strokes: list[Stroke] = []
    unknown: dict[str, SourceRef] = {}
    unknown_count: dict[str, int] = {}

    def walk(el, matrix: se.Matrix, inherited: dict[str, str], opacity: float, depth: int):
        if not isinstance(el.tag, str):
            return
        tag = el.tag
        if tag in _SKIP or depth > 64:
            return
        ref = SourceRef(name, _describe(el), el.sourceline)
        props = dict(inherited)
        own = cascade.props(el)
        props.update({k: v for k, v in own.items() if k in _INHERITED})
        if own.get("display", "").strip() == "none":
            return
        transform = el.get("transform")
        local = se.Matrix()
        if transform:
            if not _TRANSFORM_RE.match(transform):
                raise PatternError(f"malformed transform {transform!r}", ref)
            try:
                local = se.Matrix(transform)
            except Exception:
                raise PatternError(f"malformed transform {transform!r}", ref) from None
        if tag == "use":
            href = el.get("{http://www.w3.org/1999/xlink}href") or el.get("href")
            target = ids.get(href[1:]) if href and href.startswith("#") else None
            if target is None:
                raise PatternError(f"<use> refers to an unknown element {href!r}", ref)
            shift = se.Matrix(f"translate({_length(el, 'x', ref, 0.0)},{_length(el, 'y', ref, 0.0)})")
            walk(target, shift * local * matrix, props,
                 opacity * _opacity(own.get("opacity"), ref, "opacity"), depth + 1)
            return
        total = local * matrix
        op = opacity * _opacity(own.get("opacity"), ref, "opacity")
        if tag in _GROUPS:
            for child in el:
                walk(child, total, props, op, depth + 1)
            return
        if tag not in _SHAPES:
            return
        if props.get("visibility", "visible") in ("hidden", "collapse"):
            return
        stroke_text = props.get("stroke")
        if stroke_text is None or stroke_text.strip().lower() in ("none", "transparent"):
            return
        if stroke_text.strip().lower() == "currentcolor":
            stroke_text = props.get("color", "black")
        assignment = classify_colour(stroke_text)
        if assignment is None:
            key = stroke_text.strip()
            unknown.setdefault(key, ref)
            unknown_count[key] = unknown_count.get(key, 0) + 1
            return
        path = _shape_path(el, tag, ref) * total
        path.reify()
        subpaths = _subpath_segments(path)
        if not subpaths:
            raise PatternError("zero-length element (it draws nothing)", ref)
        angle = None
        if assignment is Assignment.FLAT:
            angle = 0.0
        elif assignment.folds:
            stroke_op = _opacity(props.get("stroke-opacity"), ref, "stroke-opacity")
            angle = math.pi * op * stroke_op
            if assignment is Assignment.MOUNTAIN:
                angle = -angle
        for segs in subpaths:
            strokes.append(Stroke(segs, assignment, angle, ref))

    walk(root, se.Matrix(), {}, 1.0, 0)

    if unknown:
        listing = ", ".join(f"{c!r} ({unknown_count[c]}x, first {unknown[c]})" for c in unknown)
        if strict:
            first = next(iter(unknown.values()))
            raise PatternError(f"unknown stroke colours (--strict): {listing}", first)
        msg = f"ignored elements with unknown stroke colours: {listing}"
        warnings.append(msg)
        log.warning("%s: %s", name, msg)
    return strokes, physical, warnings
