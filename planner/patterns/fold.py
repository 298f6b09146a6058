"""FOLD 1.1 / 1.2 import and FOLD 1.2 export of crease patterns.

Import reads ``vertices_coords``, ``edges_vertices``, ``edges_assignment``,
``edges_foldAngle`` (degrees, valley positive), ``frame_unit`` and ``file_frames`` (with
``frame_parent`` / ``frame_inherit``). The crease-pattern frame is the first whose
``frame_classes`` include ``creasePattern`` (or the one asked for). A frame with 3D
coordinates that are not flat (a folded form) is unfolded face by face into the plane
when it has ``faces_vertices``.

Export writes a FOLD 1.2 crease-pattern frame in millimetres; what FOLD has no field for is
under the ``stringfold:`` namespace:

``stringfold:edges_crease``       crease id of each edge
``stringfold:edges_target_deg``   target fold angle in degrees, null where none
``stringfold:epsilon_mm``         curve sampling distance
``stringfold:source``             what the pattern was loaded from
"""
from __future__ import annotations

import json
import math
from collections import Counter, deque
from pathlib import Path

import numpy as np
import svgelements as se

from .limits import DEFAULT_LIMITS, ImportLimits, LimitError
from .model import Assignment, SourceRef
from ..errors import PatternError
from .builder import PhysicalScale, Stroke

__all__ = ["read_fold_strokes"]

_UNIT_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4, "pt": 25.4 / 72, "um": 1e-3,
            "nm": 1e-6, "px": 25.4 / 96}
_ASSIGN = {a.value: a for a in Assignment}


def _array_item_lines(text: str, key: str) -> list[int] | None:
    """Line number of each item of the top-level JSON array ``key`` (for messages)."""
    start = text.find(f'"{key}"')
    if start < 0:
        return None
    i = text.find("[", start)
    if i < 0:
        return None
    lines, depth, in_str, esc, line = [], 0, False, False, text.count("\n", 0, i) + 1
    item_open = False
    for ch in text[i:]:
        if ch == "\n":
            line += 1
        if in_str:
            esc = (ch == "\\") and not esc
            if ch == '"' and not esc:
                in_str = False
            continue
        if ch == '"':
            in_str = True
            if depth == 1 and not item_open:
                lines.append(line)
                item_open = True
            continue
        if ch in "[{":
            depth += 1
            if depth == 2 and not item_open:
                lines.append(line)
                item_open = True
        elif ch in "]}":
            depth -= 1
            if depth == 0:
                break
        elif ch == "," and depth == 1:
            item_open = False
        elif depth == 1 and not ch.isspace() and not item_open:
            lines.append(line)
            item_open = True
    return lines


def _frame(doc: dict, index: int, name: str) -> dict:
    frames = [doc] + list(doc.get("file_frames") or [])
    if not 0 <= index < len(frames):
        raise PatternError(f"frame {index} requested, the file has {len(frames)}", name)
    frame = dict(frames[index])
    seen = {index}
    cur = frames[index]
    while index > 0 and cur.get("frame_inherit") and "frame_parent" in cur:
        parent = cur["frame_parent"]
        if not isinstance(parent, int) or parent in seen or not 0 <= parent < len(frames):
            raise PatternError(f"frame {index} has a bad frame_parent {parent!r}", name)
        seen.add(parent)
        for k, v in frames[parent].items():
            frame.setdefault(k, v)
        cur = frames[parent]
    return frame


def _pick_frame(doc: dict, requested: int | None) -> int:
    if requested is not None:
        return requested
    frames = [doc] + list(doc.get("file_frames") or [])
    for i, f in enumerate(frames):
        if "creasePattern" in (f.get("frame_classes") or []):
            return i
    return 0


def _unfold(coords: np.ndarray, faces: list[list[int]], name: str, tol: float) -> np.ndarray:
    """Lay a folded form's faces flat, face by face across shared edges.

    Each face keeps its counter-clockwise vertex order; a vertex reached through two paths
    of faces must land on one point (the folded form must be developable).
    """
    n = len(coords)
    flat = np.full((n, 2), np.nan)
    local = []
    for f in faces:
        p = coords[f]
        normal = np.zeros(3)
        for a, b in zip(p, np.roll(p, -1, axis=0)):  # Newell's method
            normal += np.cross(a, b)
        if np.linalg.norm(normal) == 0:
            raise PatternError("a face of the folded form has no area", name)
        normal /= np.linalg.norm(normal)
        u = p[1] - p[0]
        u /= np.linalg.norm(u)
        v = np.cross(normal, u)
        local.append(np.stack([(p - p[0]) @ u, (p - p[0]) @ v], axis=1))
    edge_faces: dict[tuple[int, int], list[int]] = {}
    for fi, f in enumerate(faces):
        for a, b in zip(f, f[1:] + f[:1]):
            edge_faces.setdefault((min(a, b), max(a, b)), []).append(fi)
    placed = np.zeros(len(faces), bool)
    flat[faces[0]] = local[0]
    placed[0] = True
    queue = deque([0])
    while queue:
        fi = queue.popleft()
        f = faces[fi]
        for a, b in zip(f, f[1:] + f[:1]):
            for fj in edge_faces[(min(a, b), max(a, b))]:
                if placed[fj]:
                    continue
                g = faces[fj]
                ia, ib = g.index(a), g.index(b)
                la, lb = local[fj][ia], local[fj][ib]
                da, db = lb - la, flat[b] - flat[a]
                ang = math.atan2(db[1], db[0]) - math.atan2(da[1], da[0])
                rot = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
                pts = (local[fj] - la) @ rot.T + flat[a]
                known = ~np.isnan(flat[g, 0])
                if known.any() and np.abs(flat[np.array(g)[known]] - pts[known]).max() > tol:
                    raise PatternError(
                        "the folded form does not unfold flat (it is not developable); "
                        "give a file with a crease-pattern frame", name)
                flat[g] = np.where(known[:, None], flat[g], pts)
                placed[fj] = True
                queue.append(fj)
    if not placed.all():
        raise PatternError("the folded form's faces are not connected by shared edges: "
                           "cannot unfold it into one sheet", name)
    return flat


def read_fold_strokes(path: str | Path, *, frame: int | None = None,
                      limits: ImportLimits | None = None):
    """Read a FOLD file into strokes (one straight stroke per edge).

    An edge joining a vertex to itself draws nothing: it is passed on with no segments,
    and the builder skips it with a warning (an error with ``strict``). More edges than
    ``limits.max_elements`` are refused with the count.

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
        text = Path(path).read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise PatternError(f"cannot read file: {exc.strerror}", name) from None
    except UnicodeDecodeError:
        raise PatternError("not a text file (FOLD is JSON)", name) from None
    if not text.strip():
        raise PatternError("the file is empty", name)
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise PatternError(f"malformed JSON: {exc.msg} (column {exc.colno})",
                           f"{name}:{exc.lineno}") from None
    if not isinstance(doc, dict):
        raise PatternError("a FOLD file holds a JSON object", name)
    index = _pick_frame(doc, frame)
    fr = _frame(doc, index, name)
    warnings: list[str] = []

    line_tables: dict[str, list[int] | None] = {}

    def ref(key: str, i: int) -> SourceRef:
        if key not in line_tables:  # scanned once per key, only when needed
            line_tables[key] = _array_item_lines(text, key) if index == 0 else None
        lines = line_tables[key]
        line = lines[i] if lines and i < len(lines) else None
        return SourceRef(name, f"{key}[{i}]" + (f" of frame {index}" if index else ""), line)

    coords_raw = fr.get("vertices_coords")
    edges_raw = fr.get("edges_vertices")
    if not isinstance(coords_raw, list) or not coords_raw:
        raise PatternError("no vertices_coords: not a crease pattern", name)
    faces_raw = fr.get("faces_vertices")
    if (edges_raw is None and isinstance(faces_raw, list) and faces_raw
            and all(isinstance(f, list) and all(isinstance(x, int) for x in f) for f in faces_raw)):
        # Faces only: their sides are the edges; sides of one face are the boundary.
        sides = Counter(tuple(sorted((a, b))) for f in faces_raw for a, b in zip(f, f[1:] + f[:1]))
        edges_raw = [list(e) for e in sides]
        if fr.get("edges_assignment") is None:
            fr["edges_assignment"] = ["B" if k == 1 else "U" for k in sides.values()]
        warnings.append("no edges_vertices: edges taken from faces_vertices "
                        "(sides of one face B, others U)")
    if not isinstance(edges_raw, list) or not edges_raw:
        raise PatternError("no edges_vertices: not a crease pattern", name)
    limits = DEFAULT_LIMITS if limits is None else limits
    if len(edges_raw) > limits.max_elements:
        raise LimitError("edges", len(edges_raw), limits.max_elements, "max_elements", name)
    dim = 0
    for i, c in enumerate(coords_raw):
        if (not isinstance(c, list) or len(c) not in (2, 3)
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in c)):
            raise PatternError("a vertex is [x, y] or [x, y, z] numbers", ref("vertices_coords", i))
        if not all(math.isfinite(x) for x in c):
            raise PatternError("coordinates are not finite (NaN or infinity)", ref("vertices_coords", i))
        dim = max(dim, len(c))
    coords = np.array([list(c) + [0.0] * (3 - len(c)) for c in coords_raw], dtype=float)
    n = len(coords)
    for i, e in enumerate(edges_raw):
        if not isinstance(e, list) or len(e) != 2 or not all(isinstance(x, int) and not isinstance(x, bool) for x in e):
            raise PatternError("an edge is a pair of vertex indices", ref("edges_vertices", i))
        for x in e:
            if not 0 <= x < n:
                raise PatternError(f"edge refers to vertex {x}, but there are {n} vertices "
                                   f"(0 to {n - 1})", ref("edges_vertices", i))
    edges = np.array(edges_raw, dtype=int)
    assign_raw = fr.get("edges_assignment")
    if assign_raw is None:
        assign_raw = ["U"] * len(edges)
        warnings.append("no edges_assignment: every edge read as U (unassigned)")
    if not isinstance(assign_raw, list) or len(assign_raw) != len(edges):
        raise PatternError(f"edges_assignment has {len(assign_raw) if isinstance(assign_raw, list) else 'no'} "
                           f"entries for {len(edges)} edges", name)
    assignments = []
    for i, a in enumerate(assign_raw):
        key = a.upper() if isinstance(a, str) else a
        if key not in _ASSIGN:
            raise PatternError(f"unknown assignment {a!r} (expected one of B M V F U C J)",
                               ref("edges_assignment", i))
        assignments.append(_ASSIGN[key])
    target = fr.get("stringfold:edges_target_deg")
    angles_raw = target if target is not None else fr.get("edges_foldAngle")
    angle_key = "stringfold:edges_target_deg" if target is not None else "edges_foldAngle"
    if angles_raw is not None and (not isinstance(angles_raw, list) or len(angles_raw) != len(edges)):
        raise PatternError(f"{angle_key} does not have one entry per edge", name)
    crease_key = fr.get("stringfold:edges_crease")
    if crease_key is not None and (not isinstance(crease_key, list) or len(crease_key) != len(edges)):
        raise PatternError("stringfold:edges_crease does not have one entry per edge", name)

    # Flat or folded?
    z = coords[:, 2]
    if dim == 3 and np.ptp(z) > 1e-9 * max(1.0, np.ptp(coords[:, :2])):
        faces = fr.get("faces_vertices")
        if not isinstance(faces, list) or not faces:
            raise PatternError("3D coordinates (a folded form) and no faces_vertices to unfold "
                               "it; give a file with a crease-pattern frame", name)
        for i, f in enumerate(faces):
            if not isinstance(f, list) or len(f) < 3 or not all(isinstance(x, int) and 0 <= x < n for x in f):
                raise PatternError("a face is a list of 3 or more vertex indices",
                                   ref("faces_vertices", i))
        xy = _unfold(coords, faces, name, 1e-6 * max(1.0, float(np.ptp(coords))))
        if np.isnan(xy[np.unique(edges)]).any():
            raise PatternError("an edge's vertex is on no face: cannot unfold", name)
        warnings.append(f"frame {index} is a folded form: unfolded it face by face")
    else:
        xy = coords[:, :2]

    unit = fr.get("frame_unit", "unit")
    if unit in _UNIT_MM:
        physical = PhysicalScale(_UNIT_MM[unit], f"FOLD frame_unit {unit!r}")
    else:
        physical = PhysicalScale(None, f"FOLD frame_unit {unit!r}")

    strokes = []
    for i, (u, v) in enumerate(edges):
        a = assignments[i]
        angle = None
        if angles_raw is not None:
            x = angles_raw[i]
            if x is not None:
                if not isinstance(x, (int, float)) or isinstance(x, bool) or not math.isfinite(x):
                    raise PatternError(f"fold angle {x!r} is not a finite number", ref(angle_key, i))
                angle = math.radians(x)
        if a.held_flat:
            angle = 0.0
        elif not a.folds:
            angle = None
        key = crease_key[i] if crease_key is not None else None
        # An edge from a vertex to itself draws nothing: no segments.
        segs = [se.Line(tuple(xy[u]), tuple(xy[v]))] if u != v else []
        strokes.append(Stroke(segs, a, angle, ref("edges_vertices", i), key))
    return strokes, physical, warnings
