"""SVG crease patterns with the conventions of Origami Simulator.

* Assignment by stroke colour (after the CSS cascade: presentation attribute, then
  ``<style>`` rules by specificity, then the ``style`` attribute; stroke inherits):
  black boundary, red mountain, blue valley, green cut, yellow facet (flat, angle 0),
  magenta passive hinge (no target angle). Colours are read by svgelements' colour model
  and compared as RGB values, so ``#F00``, ``#ff0000ff``, ``red``, ``rgb(255,0,0)`` and
  ``hsl(0,100%,50%)`` are one colour; like Origami Simulator, the name ``green`` means
  cut. Other colours (``darkred``, ``orange``) are reported, with the nearest one.
* Target fold angle = opacity x stroke-opacity x the stroke colour's alpha x 180 degrees
  (ancestor opacities multiply), mountain negative, valley positive.
* Elements: path (every command, curves and arcs sampled at epsilon), line, rect, circle,
  ellipse, polygon, polyline, and ``use``; ancestor transforms applied; ``defs``, hidden
  and non-geometric elements skipped.
* Units: the root ``width``/``height`` over the ``viewBox`` give millimetres per user unit
  (CSS: 96 px per inch).
* An element that draws nothing (``<path d="M 10,10"/>``, a zero-size shape) is passed on
  with no segments: the builder skips it with a warning naming it (an error with
  ``strict``).
* Limits (:class:`~.limits.ImportLimits`): more shape elements (``<use>`` instances
  included) than ``max_elements``, or more coordinate pairs in path and point data than
  ``max_segments``, is refused with the count before any geometry is parsed.

Parsing is lxml's (line numbers for every message); path data, shapes and transforms are
svgelements'.
"""
from __future__ import annotations

import functools
import logging
import math
import re
from pathlib import Path

import numpy as np
import svgelements as se
import tinycss2
from cssselect import GenericTranslator, SelectorError, parse as css_parse
from lxml import etree

from .limits import DEFAULT_LIMITS, ImportLimits, LimitError
from .model import Assignment, SourceRef
from ..errors import PatternError
from .builder import PhysicalScale, Stroke

log = logging.getLogger(__name__)

__all__ = ["read_svg_strokes", "classify_colour", "parse_colour"]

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
_ASSIGNMENT_COLOUR = {
    Assignment.BOUNDARY: "black", Assignment.MOUNTAIN: "red", Assignment.VALLEY: "blue",
    Assignment.CUT: "green", Assignment.FLAT: "yellow", Assignment.UNASSIGNED: "magenta",
}
_HEX_RE = re.compile(r"#(?:[0-9a-f]{3,4}|[0-9a-f]{6}|[0-9a-f]{8})")
_FUNC_RE = re.compile(r"(rgba?|hsla?)\((.*)\)", re.S)
_SHAPE_TAG_RE = re.compile(rb"<(?:[\w.-]+:)?(?:path|line|rect|circle|ellipse|polygon|polyline)[\s/>]")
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


def _colour_note(text: str) -> str:
    """What an unknown stroke colour is, for the warning."""
    rgba = parse_colour(text)
    if rgba is None:
        return "not a colour" if text.strip().lower() not in ("none", "transparent") else ""
    r, g, b, _ = rgba
    near = min(_RGB_TO_ASSIGNMENT, key=lambda c: sum((x - y) ** 2 for x, y in zip(c, (r, g, b))))
    a = _RGB_TO_ASSIGNMENT[near]
    return f"rgb({r},{g},{b}); nearest: {_ASSIGNMENT_COLOUR[a]} = {a.name.lower()}"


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


def read_svg_strokes(path: str | Path, *, strict: bool = False,
                     limits: ImportLimits | None = None):
    """Read an SVG file into strokes.

    Parameters
    ----------
    path : str or Path
    strict : bool
        Unknown stroke colours are an error instead of a warning.
    limits : ImportLimits, optional
        Default :data:`~.limits.DEFAULT_LIMITS`.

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
    limits = DEFAULT_LIMITS if limits is None else limits
    # Shape tags counted in the bytes, before a tree (which takes ~20x the file) is built.
    n_tags = len(_SHAPE_TAG_RE.findall(data))
    if n_tags > limits.max_elements:
        raise LimitError("shape elements (<path>, <line>, <rect>, ... tags)", n_tags,
                         limits.max_elements, "max_elements", name)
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

    n_shapes = sum(1 for _ in root.iter(*_SHAPES))
    if n_shapes > limits.max_elements:
        raise LimitError("shape elements", n_shapes, limits.max_elements, "max_elements", name)
    # Path and point data: an upper bound of the segments, counted before parsing.
    n_pairs = 0
    for el in root.iter("path", "polyline", "polygon"):
        text = el.get("d" if el.tag == "path" else "points")
        if text:
            n_pairs += _NUMBER_RE.subn("", text)[1] // 2
    if n_pairs > limits.max_segments:
        raise LimitError("coordinate pairs in path and point data", n_pairs,
                         limits.max_segments, "max_segments", name)

    physical, warnings = _physical_scale(root)
    cascade = _Cascade(root, name)
    ids = {el.get("id"): el for el in root.iter() if isinstance(el.tag, str) and el.get("id")}
    strokes: list[Stroke] = []
    unknown: dict[str, SourceRef] = {}
    unknown_count: dict[str, int] = {}
    drawn = [0]  # shape elements reached, <use> instances included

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
        drawn[0] += 1
        if drawn[0] > limits.max_elements:
            raise LimitError("shape elements drawn (<use> instances included; counted so far)",
                             drawn[0], limits.max_elements, "max_elements", ref)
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
        if tag == "line":  # the common case, without building a path
            ends = [total.point_in_matrix_space(tuple(_length(el, a, ref, 0.0) for a in pair))
                    for pair in (("x1", "y1"), ("x2", "y2"))]
            subpaths = [[se.Line(*ends)]]
        else:
            path = _shape_path(el, tag, ref) * total
            path.reify()
            subpaths = _subpath_segments(path)
        angle = None
        if assignment is Assignment.FLAT:
            angle = 0.0
        elif assignment.folds:
            stroke_op = _opacity(props.get("stroke-opacity"), ref, "stroke-opacity")
            alpha = parse_colour(stroke_text)[3]
            angle = math.pi * op * stroke_op * alpha
            if assignment is Assignment.MOUNTAIN:
                angle = -angle
        if not subpaths:  # draws nothing: the builder names it in a warning
            strokes.append(Stroke([], assignment, angle, ref))
        for segs in subpaths:
            strokes.append(Stroke(segs, assignment, angle, ref))

    walk(root, se.Matrix(), {}, 1.0, 0)

    if unknown:
        def note(c):
            extra = _colour_note(c)
            return f"{c!r} ({extra + ', ' if extra else ''}{unknown_count[c]}x, first {unknown[c]})"

        listing = ", ".join(note(c) for c in unknown)
        if strict:
            first = next(iter(unknown.values()))
            raise PatternError(f"unknown stroke colours (--strict): {listing}", first)
        msg = f"ignored elements with unknown stroke colours: {listing}"
        warnings.append(msg)
        log.warning("%s: %s", name, msg)
    return strokes, physical, warnings
