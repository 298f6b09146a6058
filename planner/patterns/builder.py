"""From drawn strokes in file units to a :class:`CreasePattern` in millimetres.

Every importer (SVG, FOLD, the built-in patterns) produces :class:`Stroke` objects: one
continuous drawn line with its assignment, target angle and source, made of svgelements
segments (lines, Beziers, arcs) in the file's units. :func:`build_pattern` then

1. finds the sheet's extent from the boundary strokes and the scale to millimetres
   (``width`` or ``scale`` given by the user, else the importer's physical unit);
2. samples curved segments at arc-length spacing ``epsilon`` (mm); straight segments keep
   their two ends (the mesher subdivides them);
3. nodes the segments into a planar graph (merge near vertices, split crossings);
4. groups edges into creases and polygonises the boundary into the sheet outline;
5. checks that every crease lies on the sheet.

Leniency, each with a warning naming the elements (an error with ``strict``): an element
that draws nothing (no segments, or zero length) is skipped; a pattern with creases but no
boundary gets the outline of its creases' outer face, or else their convex hull, as its
boundary, and the creases lying on that outline become boundary edges. Files larger than
the :class:`~.limits.ImportLimits` are refused, with the count, before the work that
would take long.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import shapely
import svgelements as se

from .limits import DEFAULT_LIMITS, ImportLimits, LimitError
from .model import Assignment, Crease, CreasePattern, SourceRef
from ..errors import PatternError
from .edge_chains import chain_edges
from .noding import COLLAPSE_MAX_TOLS, OverlapError, PairLimitError, node_segments
from .sheet_outline import crease_outline, outline_edges, polygonize_outline
from .skipped_elements import LIST_AT_MOST, listing, skip_empty  # noqa: F401 (LIST_AT_MOST: re-exported)
from .stroke_sampling import CoarseStrokes, SegmentBudget, stroke_polyline

log = logging.getLogger(__name__)

__all__ = ["Stroke", "PhysicalScale", "build_pattern", "DEFAULT_CORNER_ANGLE_DEG"]

#: Turn (degrees) above which a polyline vertex is a corner between two creases.
DEFAULT_CORNER_ANGLE_DEG = 30.0
#: Default curve sampling distance, as a fraction of the sheet diagonal; it is also the
#: default mesh edge length (the paper's use of epsilon).
DEFAULT_EPSILON_REL = 0.025
#: Default vertex merge tolerance, as a fraction of the sheet diagonal, where the file
#: format has no convention of its own (SVG has Origami Simulator's 3 px).
DEFAULT_MERGE_REL = 1e-4
#: Elements shorter than this fraction of the sheet diagonal are zero-length: they draw
#: nothing (skipped with a warning; an error with ``strict``).
ZERO_LENGTH_REL = 1e-9
#: Sheet width assumed when a file has no physical unit and the user gave none (mm).
DEFAULT_SHEET_WIDTH_MM = 200.0


@dataclass
class Stroke:
    """One continuous drawn line of a pattern file.

    Attributes
    ----------
    segments : list of svgelements segments
        ``Line``, ``Close``, ``CubicBezier``, ``QuadraticBezier`` or ``Arc`` in file units,
        transforms already applied; empty for an element that draws nothing (skipped with
        a warning).
    assignment : Assignment
    fold_angle : float or None
        Target angle in radians, valley positive.
    source : SourceRef
    crease_key : int or None
        When the file says which crease an edge belongs to (our own FOLD field), edges
        with different keys are never chained together.
    """

    segments: list
    assignment: Assignment
    fold_angle: float | None
    source: SourceRef
    crease_key: int | None = None


@dataclass(frozen=True)
class PhysicalScale:
    """What an importer knows of the file's unit.

    ``mm_per_unit`` is None when the file has no physical unit; ``note`` says where the
    value came from, for the report. ``merge_tol_units`` is the format's own vertex merge
    distance in file units, if it has one.
    """

    mm_per_unit: float | None
    note: str
    merge_tol_units: float | None = None



def build_pattern(
    strokes: list[Stroke],
    *,
    source: str,
    physical: PhysicalScale,
    flip_y: bool,
    width: float | None = None,
    scale: float | None = None,
    epsilon: float | None = None,
    merge_tol: float | None = None,
    corner_angle_deg: float = DEFAULT_CORNER_ANGLE_DEG,
    warnings: list[str] | None = None,
    strict: bool = False,
    limits: ImportLimits | None = None,
) -> CreasePattern:
    """Turn strokes into a crease pattern in millimetres.

    Parameters
    ----------
    strokes : list of Stroke
    source : str
        The file (or built-in name), for messages.
    physical : PhysicalScale
        The importer's knowledge of the unit.
    flip_y : bool
        True for y-down files (SVG): the pattern is shown as drawn, seen from +z.
    width, scale : float, optional
        Sheet width in mm, or mm per file unit; at most one.
    epsilon : float, optional
        Curve sampling distance in mm; default 2.5% of the sheet diagonal.
    merge_tol : float, optional
        Vertex merge distance in mm; default the format's own (SVG: 3 px, as in Origami
        Simulator), else 0.01% of the sheet diagonal, at most epsilon / 3.
    corner_angle_deg : float
        Turn above which a polyline vertex ends a crease.
    strict : bool
        Elements that draw nothing and a missing boundary are errors, not warnings.
    limits : ImportLimits, optional
        Largest pattern accepted (default :data:`~.limits.DEFAULT_LIMITS`).

    Raises
    ------
    PatternError
        Also :class:`~.limits.LimitError` for a pattern over the limits.
    """
    warnings = list(warnings or [])
    limits = DEFAULT_LIMITS if limits is None else limits
    if width is not None and scale is not None:
        raise PatternError("give either --width or --scale, not both", source)
    for value, name in ((width, "--width"), (scale, "--scale"), (epsilon, "--epsilon"),
                        (merge_tol, "--merge-tol")):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise PatternError(f"{name} must be a positive number of mm, got {value}", source)
    if not strokes:
        raise PatternError("no crease or boundary elements found", source)

    coarse = CoarseStrokes(strokes)
    finite = np.isfinite(coarse.points).all(axis=1)
    if not finite.all():
        raise PatternError("coordinates are not finite (NaN or infinity)",
                           strokes[coarse.owner[np.flatnonzero(~finite)[0]]].source)
    # Zero length relative to the drawing's size (the scale is not known yet).
    length = coarse.lengths()
    if len(coarse.points):
        lo_hi = coarse.extent(np.ones(len(strokes), bool))
        zero = ZERO_LENGTH_REL * math.hypot(*(lo_hi[2:] - lo_hi[:2]))
    else:
        zero = 0.0
    keep = skip_empty(strokes, length, zero, strict, warnings)
    if not keep.any():
        raise PatternError("no crease or boundary element draws anything", source)
    if not keep.all():
        strokes = [s for s, k in zip(strokes, keep) if k]
        coarse = CoarseStrokes(strokes)
    is_b_stroke = np.array([s.assignment is Assignment.BOUNDARY for s in strokes])
    boundary = [s for s, b in zip(strokes, is_b_stroke) if b]
    if not boundary and strict:
        raise PatternError(
            "no sheet boundary (--strict): no element is drawn as boundary "
            "(black stroke in SVG, assignment 'B' in FOLD)", source)
    xmin, ymin, xmax, ymax = coarse.extent(is_b_stroke if boundary else np.ones(len(strokes), bool))
    w_units = xmax - xmin
    if not w_units > 0 or not (ymax - ymin) > 0:
        if boundary:
            raise PatternError("the sheet boundary encloses no area", boundary[0].source)
        raise PatternError(
            "no sheet boundary: no element is drawn as boundary (black stroke in SVG, "
            "assignment 'B' in FOLD), and the creases span no area to take an outline from",
            source,
        )

    if scale is not None:
        mm_per_unit, scale_note = scale, f"--scale {scale} mm per unit"
    elif width is not None:
        mm_per_unit, scale_note = width / w_units, f"--width {width} mm"
    elif physical.mm_per_unit is not None:
        mm_per_unit, scale_note = physical.mm_per_unit, physical.note
    else:
        mm_per_unit = DEFAULT_SHEET_WIDTH_MM / w_units
        scale_note = (
            f"{physical.note}; assumed a sheet width of {DEFAULT_SHEET_WIDTH_MM:g} mm "
            "(set --width or --scale)"
        )
        warnings.append(f"no physical unit in the file: {scale_note}")
    diag_mm = math.hypot(w_units, ymax - ymin) * mm_per_unit
    eps = epsilon if epsilon is not None else DEFAULT_EPSILON_REL * diag_mm
    if merge_tol is not None:
        tol = merge_tol
    else:
        tol = (physical.merge_tol_units * mm_per_unit if physical.merge_tol_units is not None
               else DEFAULT_MERGE_REL * diag_mm)
        tol = min(tol, eps / 3)  # never merge neighbouring curve samples
    if tol >= eps:
        raise PatternError(
            f"the merge tolerance ({tol:g} mm) must be smaller than the sampling distance "
            f"epsilon ({eps:g} mm)",
            source,
        )
    log.debug("scale %.6g mm/unit (%s), epsilon %.4g mm, merge %.4g mm",
              mm_per_unit, scale_note, eps, tol)

    # Sample every stroke in millimetres: straight strokes are their coarse points (each
    # segment's two ends), curves are sampled at epsilon.
    step_units = eps / mm_per_unit
    budget = SegmentBudget(limits.max_segments)
    polylines = []
    for k, s in enumerate(strokes):
        if all(isinstance(seg, (se.Line, se.Close)) for seg in s.segments):
            budget.take(len(s.segments), s.source)
            c = coarse.parts[k]
            polylines.append(np.concatenate([c[:1], c[1::2]]))
        else:
            polylines.append(stroke_polyline(s, step_units, budget))
    owner = np.repeat(np.arange(len(polylines)), [len(q) for q in polylines])
    pts = (np.concatenate(polylines) - [xmin, ymax if flip_y else ymin]) * mm_per_unit
    if flip_y:
        pts[:, 1] = -pts[:, 1]
    d = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    keep = (owner[1:] == owner[:-1]) & (d > 0)
    p0, p1, seg_stroke = pts[:-1][keep], pts[1:][keep], owner[:-1][keep]

    # Creases are chains of one (assignment, angle) class.
    cls_keys = [(s.assignment.value, None if s.fold_angle is None else round(s.fold_angle, 9))
                for s in strokes]
    uniq = {k: i for i, k in enumerate(dict.fromkeys(cls_keys))}
    stroke_class = np.array([uniq[k] for k in cls_keys])
    try:
        # A stretch shared by two crossing creases shorter than half the sampling
        # distance is below what the mesh resolves: kept once, with a warning.
        g = node_segments(p0, p1, tol, stroke_class[seg_stroke],
                          max_pairs=limits.max_segment_pairs,
                          collapse_len=max(COLLAPSE_MAX_TOLS * tol, 0.5 * eps))
    except PairLimitError as exc:
        raise LimitError(
            f"pairs of segments with overlapping bounding boxes ({len(p0):,} segments)",
            exc.count, exc.limit, "max_segment_pairs", source, estimated=exc.estimated,
        ) from None
    except OverlapError as exc:
        a, b = (strokes[seg_stroke[i]] for i in exc.segments)
        x, y = exc.point
        where = a.source if a.source == b.source else f"{a.source} and {b.source}"
        if exc.sin_angle > 1e-3:
            angle = math.degrees(math.asin(min(exc.sin_angle, 1.0)))
            raise PatternError(
                f"nearly overlapping creases ({a.assignment.value} and {b.assignment.value}): "
                f"they cross at {angle:.2g} degrees and run closer than the merge tolerance "
                f"({tol:.3g} mm) for about {2 * tol / exc.sin_angle:.3g} mm near "
                f"({x:.3f}, {y:.3f}) mm, where other creases cross them (set a smaller "
                "--merge-tol)",
                where,
            ) from None
        raise PatternError(
            f"overlapping collinear creases ({a.assignment.value} and {b.assignment.value}) "
            f"near ({x:.3f}, {y:.3f}) mm",
            where,
        ) from None
    vertices, edges = g.vertices, g.edges
    edge_stroke = seg_stroke[g.edge_segment]
    if g.duplicates:
        pairs = {(seg_stroke[a], seg_stroke[b]) for a, b in g.duplicates}
        kept, dropped = (strokes[i].source for i in min(pairs))
        warnings.append(
            f"{len(g.duplicates)} segments drawn twice were kept once (first: {dropped} "
            f"repeats {kept})"
        )
    if g.collapsed:
        pairs = {(seg_stroke[a], seg_stroke[b]) for a, b in g.collapsed}
        kept, dropped = (strokes[i].source for i in min(pairs))
        n = len(g.collapsed)
        msg = (f"{n} short stretch{'es' if n != 1 else ''} where crossings closer than the "
               f"merge tolerance ({tol:.3g} mm) merged {'were' if n != 1 else 'was'} kept on "
               f"one crease (first: {dropped} on {kept})")
        warnings.append(msg)
        log.warning("%s: %s", source, msg)

    edge_bnd = np.zeros(len(edges), bool)  # crease edges read as boundary
    if not boundary:
        ring, how = crease_outline(vertices, edges, tol)
        if ring is None:
            raise PatternError(
                "no sheet boundary: no element is drawn as boundary (black stroke in SVG, "
                f"assignment 'B' in FOLD), and {how} to take an outline from", source)
        on_ring, new = outline_edges(vertices, edges, ring, tol / 8)
        strokes = list(strokes) + [Stroke(
            [], Assignment.BOUNDARY, None,
            SourceRef(source, f"sheet boundary added on import ({how})"))]
        b_key = (Assignment.BOUNDARY.value, None)
        uniq.setdefault(b_key, len(uniq))
        stroke_class = np.r_[stroke_class, uniq[b_key]]
        is_b_stroke = np.r_[is_b_stroke, True]
        edges = np.concatenate([edges, new])
        edge_stroke = np.concatenate([edge_stroke, np.full(len(new), len(strokes) - 1)])
        edge_bnd = np.r_[on_ring, np.zeros(len(new), bool)]
        turned = list(dict.fromkeys(strokes[i].source for i in edge_stroke[np.flatnonzero(on_ring)]))
        msg = f"no sheet boundary in the file: its boundary is {how}"
        if turned:
            n = len(turned)
            msg += (f"; {n} element{'s' if n != 1 else ''} lying on it became boundary: "
                    + listing(turned))
        if len(new):
            msg += f"; {len(new)} boundary edge{'s' if len(new) != 1 else ''} added"
        warnings.append(msg)
        log.warning("%s: %s", source, msg)

    # The sheet: faces enclosed by the boundary edges.
    is_b = is_b_stroke[edge_stroke] | edge_bnd
    b_idx = np.flatnonzero(is_b)
    outer, holes, status, pieces = polygonize_outline(vertices, edges[b_idx], tol)
    if outer is None:
        raise PatternError(
            "the sheet boundary is not closed: boundary elements do not form a loop "
            f"(gaps larger than the merge tolerance {tol:.3g} mm? set --merge-tol)",
            boundary[0].source if boundary else source,
        )
    if (status == 2).any():
        e = b_idx[np.flatnonzero(status == 2)[0]]
        x, y = vertices[edges[e]].mean(axis=0)
        raise PatternError(
            f"boundary element lies outside the sheet or does not close its outline near "
            f"({x:.3f}, {y:.3f}) mm (gap larger than the merge tolerance {tol:.3g} mm? "
            "set --merge-tol)",
            strokes[edge_stroke[e]].source,
        )
    if pieces > 1:
        raise PatternError(f"the boundary encloses {pieces} separate sheets; one is expected",
                           source)
    edge_class = stroke_class[edge_stroke]
    if edge_bnd.any():
        edge_class = edge_class.copy()
        edge_class[edge_bnd] = uniq[(Assignment.BOUNDARY.value, None)]
    inner_b = b_idx[status == 1]
    edge_flat = np.zeros(len(edges), bool)
    if len(inner_b):
        # Boundary-coloured lines inside the sheet hold it flat there, as in Origami
        # Simulator, where they are plain edges with no fold.
        edge_flat[inner_b] = True
        edge_class = edge_class.copy()
        edge_class[inner_b] = len(uniq)
        first = strokes[edge_stroke[inner_b[0]]].source
        warnings.append(
            f"{len(inner_b)} boundary-coloured segments lie inside the sheet (first: "
            f"{first}); they are read as flat (F) creases"
        )

    keys = np.array([-1 if s.crease_key is None else s.crease_key for s in strokes])
    force = keys[edge_stroke] if (keys >= 0).any() else None
    chains = chain_edges(vertices, edges, edge_class,
                         math.radians(corner_angle_deg), edge_stroke, force)
    # Deterministic order: by the first input stroke, then position along it.
    chains.sort(key=lambda c: (int(edge_stroke[c[2]].min()), int(c[2].min())))
    creases: list[Crease] = []
    for cid, (vchain, closed, eids) in enumerate(chains):
        es = edge_stroke[eids]
        if (es == es[0]).all():
            s_ids = [int(es[0])]
        else:
            ids, first_at = np.unique(es, return_index=True)
            s_ids = [int(i) for i in ids[np.argsort(first_at)]]  # in order along the crease
        first = strokes[s_ids[0]]
        if edge_flat[eids[0]]:
            assignment, angle = Assignment.FLAT, 0.0
        elif edge_bnd[eids[0]]:
            assignment, angle = Assignment.BOUNDARY, None
        else:
            assignment, angle = first.assignment, first.fold_angle
        creases.append(Crease(cid, assignment, angle, vchain, closed,
                              tuple(strokes[i].source for i in s_ids)))
    # Edges in crease order, each from one chain vertex to the next.
    all_v = np.concatenate([c[0] for c in chains])
    n_v = np.array([len(c[0]) for c in chains])
    inner = np.ones(len(all_v) - 1, bool)
    inner[np.cumsum(n_v)[:-1] - 1] = False  # the step from one chain to the next
    edges_out = np.stack([all_v[:-1][inner], all_v[1:][inner]], axis=1)
    edge_crease = np.repeat(np.arange(len(chains)), n_v - 1)

    # Every crease on the sheet.
    sheet = shapely.Polygon(outer, holes)
    inside = shapely.buffer(sheet, tol)
    shapely.prepare(inside)
    used = np.unique(edges_out)
    ok = shapely.contains_xy(inside, vertices[used, 0], vertices[used, 1])
    if not ok.all():
        v = used[np.flatnonzero(~ok)[0]]
        e = np.flatnonzero((edges_out == v).any(axis=1))[0]
        c = creases[edge_crease[e]]
        x, y = vertices[v]
        raise PatternError(
            f"crease lies outside the sheet at ({x:.3f}, {y:.3f}) mm", c.sources[0]
        )
    # Crease edges must not cross the boundary (both ends inside but passing a hole).
    mids = 0.5 * (vertices[edges_out[:, 0]] + vertices[edges_out[:, 1]])
    ok = shapely.contains_xy(inside, mids[:, 0], mids[:, 1])
    if not ok.all():
        c = creases[edge_crease[np.flatnonzero(~ok)[0]]]
        raise PatternError("crease crosses a hole in the sheet", c.sources[0])

    # Number vertices by first appearance along the creases (drops unused ones): the same
    # creases give the same numbering, so a FOLD round trip returns the same graph.
    flat_v = edges_out.ravel()
    _, first_at = np.unique(flat_v, return_index=True)
    used = flat_v[np.sort(first_at)]
    remap = np.full(len(vertices), -1)
    remap[used] = np.arange(len(used))
    creases = [Crease(c.id, c.assignment, c.fold_angle, remap[c.vertices], c.closed, c.sources)
               for c in creases]
    log.info("%s: %d creases, %d vertices, scale %s", source, len(creases), len(used),
             scale_note)
    shift = outer.min(axis=0)  # the sheet's lower-left corner at the origin
    return CreasePattern(
        vertices=vertices[used] - shift,
        edges=remap[edges_out],
        edge_crease=edge_crease,
        creases=creases,
        outline=outer - shift,
        holes=[h - shift for h in holes],
        epsilon=float(eps),
        source=source,
        warnings=warnings,
        scale_note=scale_note,
        merge_tol=float(tol),
    )
