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
"""
from __future__ import annotations

import json
import math

import numpy as np

__all__ = ["folded_frame", "mesh_to_fold", "motion_fold", "pattern_to_fold", "plan_fold"]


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
    the meshed crease pattern, one foldedForm frame per pose (``stringfold:t``,
    ``stringfold:drive_deg``, the achieved ``edges_foldAngle``)."""
    doc = mesh_to_fold(motion.mesh)
    doc["file_classes"] = ["singleModel", "animation"]
    doc["file_frames"] = [
        folded_frame(V, motion.fold_angle_deg[i], **{"stringfold:t": float(motion.t[i]),
                                                      "stringfold:drive_deg": float(motion.drive_deg[i])})
        for i, V in enumerate(motion.vertices)]
    return (json.dumps(doc) + "\n").encode()


def plan_fold(record) -> bytes:
    """``plan.fold`` of a :class:`~stringfold.planner.formats.plan_files.PlanRecord`: the
    crease pattern with the rigging, the target and the simulated poses."""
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
    frames = [folded_frame(V, z["target_fold_angle_deg"][i],
                           **{"stringfold:kind": "target", "stringfold:t": float(z["target_t"][i])})
              for i, V in enumerate(z["target_vertices"])]
    frames += [folded_frame(V, **{
        "stringfold:kind": "simulated", "stringfold:t": float(z["simulated_t"][i]),
        "stringfold:time_s": float(z["simulated_time_s"][i]),
        "stringfold:loop_lengths_mm": np.round(z["simulated_lengths_mm"][i], 4).tolist()})
        for i, V in enumerate(z["simulated_vertices"])]
    doc["file_frames"] = frames
    return (json.dumps(doc) + "\n").encode()
