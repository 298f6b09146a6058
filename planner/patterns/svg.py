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
svgelements'. Colours are in :mod:`.svg_colours`, the CSS cascade in :mod:`.svg_css`, the
element geometry in :mod:`.svg_shapes`.
"""
from __future__ import annotations

import logging
import math
import re
from pathlib import Path

import svgelements as se
from lxml import etree

from .limits import DEFAULT_LIMITS, ImportLimits, LimitError
from .model import Assignment, SourceRef
from ..errors import PatternError
from .builder import PhysicalScale, Stroke
from .svg_colours import classify_colour, colour_note, parse_colour
from .svg_css import INHERITED, Cascade
from .svg_shapes import length_attr, opacity_value, shape_path, subpath_segments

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
_TRANSFORM_RE = re.compile(
    r"^\s*((matrix|translate|scale|rotate|skewX|skewY)\s*\([^()]*\)\s*,?\s*)*$"
)
_SHAPE_TAG_RE = re.compile(rb"<(?:[\w.-]+:)?(?:path|line|rect|circle|ellipse|polygon|polyline)[\s/>]")
_NUMBER_RE = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def _local(tag) -> str:
    return etree.QName(tag).localname if isinstance(tag, str) else ""


def _describe(el) -> str:
    ident = el.get("id")
    return f"<{_local(el.tag)} id='{ident}'>" if ident else f"<{_local(el.tag)}>"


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
    cascade = Cascade(root, name)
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
        props.update({k: v for k, v in own.items() if k in INHERITED})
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
            shift = se.Matrix(f"translate({length_attr(el, 'x', ref, 0.0)},{length_attr(el, 'y', ref, 0.0)})")
            walk(target, shift * local * matrix, props,
                 opacity * opacity_value(own.get("opacity"), ref, "opacity"), depth + 1)
            return
        total = local * matrix
        op = opacity * opacity_value(own.get("opacity"), ref, "opacity")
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
            ends = [total.point_in_matrix_space(tuple(length_attr(el, a, ref, 0.0) for a in pair))
                    for pair in (("x1", "y1"), ("x2", "y2"))]
            subpaths = [[se.Line(*ends)]]
        else:
            path = shape_path(el, tag, ref) * total
            path.reify()
            subpaths = subpath_segments(path)
        angle = None
        if assignment is Assignment.FLAT:
            angle = 0.0
        elif assignment.folds:
            stroke_op = opacity_value(props.get("stroke-opacity"), ref, "stroke-opacity")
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
            extra = colour_note(c)
            return f"{c!r} ({extra + ', ' if extra else ''}{unknown_count[c]}x, first {unknown[c]})"

        listing = ", ".join(note(c) for c in unknown)
        if strict:
            first = next(iter(unknown.values()))
            raise PatternError(f"unknown stroke colours (--strict): {listing}", first)
        msg = f"ignored elements with unknown stroke colours: {listing}"
        warnings.append(msg)
        log.warning("%s: %s", name, msg)
    return strokes, physical, warnings
