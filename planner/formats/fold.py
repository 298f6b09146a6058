"""FOLD 1.2 (JSON) export: the one FOLD writer, for patterns, meshes, motions and plans.

Lengths in millimetres (``frame_unit: "mm"``), fold angles in degrees (FOLD's
``edges_foldAngle``: valley positive). stringfold's own fields carry the ``stringfold:``
prefix. Reading FOLD files is import, in :mod:`stringfold.planner.patterns.fold`.

=========================  ==========================================================
function                   file
=========================  ==========================================================
:func:`pattern_to_fold`    ``pattern.fold``: the crease pattern (object)
:func:`mesh_to_fold`       ``mesh.fold``: the meshed crease pattern, panel edges F
:func:`motion_fold`        ``motion.fold``: the mesh and a foldedForm frame per pose
:func:`plan_fold`          ``plan.fold``: the mesh with holes, strings, loops and anchor,
                           a frame per target pose and per simulated row
=========================  ==========================================================

Frames of a motion (``file_frames``; FOLD numbers them from 1, frame 0 being the file's own
crease-pattern frame, which every one inherits from): ``frame_classes`` ``["foldedForm",
"stringfold:target"]`` for a pose of the target motion and ``["foldedForm",
"stringfold:simulated"]`` for a row of the simulated schedule, a ``frame_title`` saying
which pose it is, ``stringfold:sequence`` (``"target"`` / ``"simulated"``) and
``stringfold:index`` (0-based within its sequence), and its own ``edges_foldAngle``: the
target motion's achieved angles, and for a simulated frame the angles measured from its
simulated vertices (:func:`measured_fold_angle_deg`), never the target's. The file's
``stringfold:sequences`` lists each sequence's first and last frame number, the key that
orders it and its unit.
"""
from __future__ import annotations

import json
import logging
import math

import numpy as np

__all__ = ["folded_frame", "measured_fold_angle_deg", "mesh_to_fold", "motion_fold",
           "pattern_to_fold", "plan_fold", "SEQUENCES"]

logger = logging.getLogger(__name__)

#: sequence name -> (the key of its frames that orders them, its unit, what a frame is)
SEQUENCES = {
    "target": ("stringfold:t", "fold progress, 0 flat .. 1 the last target pose",
               "target pose"),
    "simulated": ("stringfold:time_s", "s", "simulated schedule row"),
}


def _header(classes: list[str]) -> dict:
    return {"file_spec": 1.2, "file_creator": "stringfold", "file_classes": classes}


def _crease_pattern_frame() -> dict:
    return {"frame_classes": ["creasePattern"], "frame_attributes": ["2D"], "frame_unit": "mm"}


def folded_frame(vertices: np.ndarray, fold_angle_deg: np.ndarray | None = None,
                 **fields) -> dict:
    """A ``foldedForm`` frame that inherits from frame 0.

    Parameters
    ----------
    vertices : (n, 3) float
        The pose's vertices, mm.
    fold_angle_deg : (e,) float, optional
        The pose's dihedral per edge, degrees (NaN written as 0).
    **fields
        More keys, written in order after those (``stringfold:`` ones are passed as a
        dict with ``**{...}``).
    """
    frame = {"frame_classes": ["foldedForm"], "frame_parent": 0, "frame_inherit": True,
             "frame_attributes": ["3D"], "frame_unit": "mm",
             "vertices_coords": np.round(vertices, 6).tolist()}
    if fold_angle_deg is not None:
        frame["edges_foldAngle"] = np.round(np.nan_to_num(fold_angle_deg, nan=0.0), 4).tolist()
    frame.update(fields)
    return frame


def _sequence_frames(name: str, vertices: np.ndarray, angles_deg: np.ndarray,
                     fields: list[dict]) -> list[dict]:
    """The foldedForm frames of one sequence (see the module docstring)."""
    key, unit, what = SEQUENCES[name]
    p = len(vertices)
    frames = []
    for i, (V, a, extra) in enumerate(zip(vertices, angles_deg, fields)):
        value = extra[key]
        when = f"t = {value:.4f}" if unit != "s" else f"{value:.3f} s"
        frame = folded_frame(V, a, **{"stringfold:sequence": name, "stringfold:index": i,
                                      **extra})
        frame["frame_classes"] = ["foldedForm", f"stringfold:{name}"]
        frame["frame_title"] = f"{what} {i + 1} of {p} ({when})"
        frames.append(frame)
    return frames


def _sequences_index(counts: list[tuple[str, int]]) -> dict:
    """``stringfold:sequences``: per sequence its first and last FOLD frame number."""
    out, first = {}, 1
    for name, count in counts:
        key, unit, _ = SEQUENCES[name]
        out[name] = {"frames": [first, first + count - 1], "count": count, "key": key,
                     "unit": unit}
        first += count
    return out


def measured_fold_angle_deg(vertices: np.ndarray, faces: np.ndarray,
                            edges: np.ndarray) -> np.ndarray:
    """The dihedral angle at every mesh edge, measured from vertex positions.

    The convention of the target motion's ``fold_angle_deg`` (and FOLD's
    ``edges_foldAngle``): 0 flat, valley positive (the faces' front normals turn towards
    each other), mountain negative, in (-180, 180]. For each edge ``(a, b)``, face i is the
    one whose counter-clockwise corners run a -> b, face j the other; the angle is
    ``-atan2((n_i x n_j) . x, n_i . n_j)`` with ``x`` the unit vector a -> b.

    Parameters
    ----------
    vertices : (p, n, 3) or (n, 3) float
        Vertex positions, mm (any length unit).
    faces : (f, 3) int
        Triangles, counter-clockwise from +z on the flat sheet.
    edges : (e, 2) int
        The mesh's edges.

    Returns
    -------
    (p, e) or (e,) float
        Degrees; NaN on boundary edges (one face) and at degenerate faces.
    """
    V = np.asarray(vertices, dtype=float)
    F = np.asarray(faces, dtype=np.int64)
    E = np.asarray(edges, dtype=np.int64)
    n = V.shape[-2]
    a, b = F.ravel(), F[:, [1, 2, 0]].ravel()
    face = np.repeat(np.arange(len(F)), 3)
    key = E[:, 0] * n + E[:, 1]
    order = np.argsort(key)
    sorted_key = key[order]

    def edge_of(k):
        i = np.clip(np.searchsorted(sorted_key, k), 0, len(sorted_key) - 1)
        return np.where(sorted_key[i] == k, order[i], -1)

    left, right = np.full(len(E), -1), np.full(len(E), -1)
    fwd, bwd = edge_of(a * n + b), edge_of(b * n + a)
    left[fwd[fwd >= 0]] = face[fwd >= 0]
    right[bwd[bwd >= 0]] = face[bwd >= 0]
    inner = np.flatnonzero((left >= 0) & (right >= 0))
    normal = np.cross(V[..., F[:, 1], :] - V[..., F[:, 0], :], V[..., F[:, 2], :] - V[..., F[:, 0], :])
    with np.errstate(invalid="ignore", divide="ignore"):
        normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
        x = V[..., E[inner, 1], :] - V[..., E[inner, 0], :]
        x /= np.linalg.norm(x, axis=-1, keepdims=True)
    ni, nj = normal[..., left[inner], :], normal[..., right[inner], :]
    s = np.einsum("...i,...i->...", np.cross(ni, nj), x)
    c = np.einsum("...i,...i->...", ni, nj)
    out = np.full(V.shape[:-2] + (len(E),), np.nan)
    out[..., inner] = -np.degrees(np.arctan2(s, c))
    return out


def pattern_to_fold(pattern, creator: str = "stringfold") -> dict:
    """FOLD 1.2 object of a :class:`~stringfold.planner.patterns.model.CreasePattern`, mm."""
    target = pattern.edge_fold_angle
    target_deg = [None if np.isnan(t) else round(math.degrees(t), 9) for t in target]
    doc = _header(["singleModel"])
    doc["file_creator"] = creator
    doc.update(_crease_pattern_frame())
    doc.update({
        "vertices_coords": np.round(pattern.vertices, 9).tolist(),
        "edges_vertices": pattern.edges.tolist(),
        "edges_assignment": pattern.edge_assignment.tolist(),
        "edges_foldAngle": [0.0 if t is None else t for t in target_deg],
        "stringfold:edges_crease": pattern.edge_crease.tolist(),
        "stringfold:edges_target_deg": target_deg,
        "stringfold:epsilon_mm": pattern.epsilon,
        "stringfold:source": pattern.source,
    })
    return doc


def mesh_to_fold(mesh) -> dict:
    """FOLD 1.2 crease-pattern frame of a :class:`~stringfold.planner.mesh.meshing.CreaseMesh`
    (mm): panel edges are F, boundary edges B."""
    letters = np.array([c.assignment.value for c in mesh.pattern.creases] + ["F"], dtype="<U1")
    assignment = letters[mesh.edge_crease]
    boundary = mesh.edge_faces[:, 1] < 0
    assignment = np.where(boundary & (mesh.edge_crease < 0), "B", assignment)
    angles = np.array([0.0 if c.fold_angle is None else math.degrees(c.fold_angle)
                       for c in mesh.pattern.creases] + [0.0])
    doc = _header(["singleModel"])
    doc.update(_crease_pattern_frame())
    doc.update({
        "vertices_coords": np.round(mesh.vertices[:, :2], 9).tolist(),
        "faces_vertices": mesh.faces.tolist(),
        "edges_vertices": mesh.edges.tolist(),
        "edges_assignment": assignment.tolist(),
        "edges_foldAngle": np.round(angles[mesh.edge_crease], 9).tolist(),
        "stringfold:edges_crease": mesh.edge_crease.tolist(),
        "stringfold:source": mesh.pattern.source,
    })
    return doc


def motion_fold(motion) -> bytes:
    """``motion.fold`` of a :class:`~stringfold.planner.motion.folding.FoldingMotion`: frame 0
    the meshed crease pattern, one foldedForm frame per pose of the ``target`` sequence
    (``stringfold:t``, ``stringfold:drive_deg``, the achieved ``edges_foldAngle``)."""
    doc = mesh_to_fold(motion.mesh)
    doc["file_classes"] = ["singleModel", "animation"]
    doc["stringfold:sequences"] = _sequences_index([("target", len(motion.t))])
    doc["file_frames"] = _sequence_frames(
        "target", motion.vertices, motion.fold_angle_deg,
        [{"stringfold:t": float(motion.t[i]), "stringfold:drive_deg": float(motion.drive_deg[i])}
         for i in range(len(motion.t))])
    return (json.dumps(doc) + "\n").encode()


def plan_fold(record) -> bytes:
    """``plan.fold`` of a :class:`~stringfold.planner.formats.plan_files.PlanRecord`: the
    crease pattern with the rigging, then the ``target`` sequence (a frame per target pose)
    and the ``simulated`` one (a frame per row of the chosen schedule, its fold angles
    measured from the simulated sheet), told apart by ``frame_classes``,
    ``stringfold:sequence`` and the file's ``stringfold:sequences``."""
    d, z = record.doc, record.arrays
    sol = record.solution
    doc = _header(["singleModel", "animation"])
    doc["frame_title"] = f"stringfold plan of {d['source']}"
    doc.update(_crease_pattern_frame())
    doc.update({
        "vertices_coords": np.round(z["rest_vertices"][:, :2], 9).tolist(),
        "faces_vertices": z["faces"].tolist(), "edges_vertices": z["edges"].tolist(),
        "edges_assignment": z["edge_assignment"].tolist(),
        "edges_foldAngle": np.round(z["edge_target_deg"], 9).tolist(),
        "stringfold:edges_crease": z["edge_crease"].tolist(),
        "stringfold:source": d["source"],
        "stringfold:schema": d["schema"],
        "stringfold:holes": [{"id": h["id"], "u": h["u"],
                              "vertex": int(z["point_vertex"][h["id"]])} for h in record.holes],
        "stringfold:strings": sol["strings"], "stringfold:loops": sol["loops"],
        "stringfold:anchor_mm": d["anchor_mm"], "stringfold:side": d["side"],
    })
    p, k = len(z["target_t"]), len(z["simulated_t"])
    doc["stringfold:sequences"] = _sequences_index([("target", p), ("simulated", k)])
    frames = _sequence_frames("target", z["target_vertices"], z["target_fold_angle_deg"],
                              [{"stringfold:kind": "target", "stringfold:t": float(z["target_t"][i])}
                               for i in range(p)])
    measured = measured_fold_angle_deg(z["simulated_vertices"], z["faces"], z["edges"])
    frames += _sequence_frames("simulated", z["simulated_vertices"], measured, [{
        "stringfold:kind": "simulated", "stringfold:t": float(z["simulated_t"][i]),
        "stringfold:time_s": float(z["simulated_time_s"][i]),
        "stringfold:loop_lengths_mm": np.round(z["simulated_lengths_mm"][i], 4).tolist()}
        for i in range(k)])
    doc["file_frames"] = frames
    return (json.dumps(doc) + "\n").encode()
