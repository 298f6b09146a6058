"""The files of a plan folder, all made from one :class:`~planner.plan_document.PlanRecord`
(``plan.json`` + ``plan.npz``), so ``stringfold export`` writes exactly what
``stringfold plan`` wrote.

=================  =======  =============================================================
file               format   contents
=================  =======  =============================================================
plan.json          json     the plan (``"schema": "stringfold.plan/1"``)
plan.npz           (always) mesh and poses the other files are made from
schedule.csv       csv      ``time_s,loop,length_mm,rate_mm_s``; loop k is ``Lk``
plan.fold          fold     FOLD 1.2: frame 0 the meshed crease pattern with holes, strings,
                            loops and anchor under ``stringfold:``; then one foldedForm
                            frame per target pose and one per simulated row
target.glb         glb      the target motion, a node per pose (``target_NNN``), mm
simulated.glb      glb      the simulated motion of the chosen schedule (``simulated_NNN``)
report.html        html     the operator's page (:mod:`planner.plan_report`)
=================  =======  =============================================================

Every file is written to a temporary name and renamed: an interrupted run leaves no
half-written file.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .atomic import write_files
from ..plan.schedules import schedule_csv_text
from .plan_files import NPZ_KEYS, PlanRecord, npz_bytes, plan_arrays, plan_document

__all__ = ["PLAN_EXPORTERS", "EXPORT_FORMATS", "schedule_csv", "plan_fold", "save_plan",
           "export_plan"]


def schedule_csv(record: PlanRecord) -> bytes:
    """``time_s,loop,length_mm,rate_mm_s``, one row per scheduled time and loop, with the
    figures of ``plan.json``."""
    s = record.doc["schedule"]
    return schedule_csv_text(s["time_s"], s["length_mm"], s["rate_mm_s"]).encode()


def plan_fold(record: PlanRecord) -> bytes:
    """FOLD 1.2 with the crease pattern, the rigging and every pose."""
    d, z = record.doc, record.arrays
    sol = record.solution
    angles = np.nan_to_num(z["target_fold_angle_deg"], nan=0.0)
    doc = {
        "file_spec": 1.2, "file_creator": "stringfold",
        "file_classes": ["singleModel", "animation"],
        "frame_title": f"stringfold plan of {d['source']}",
        "frame_classes": ["creasePattern"], "frame_attributes": ["2D"], "frame_unit": "mm",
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
        "file_frames": [],
    }
    for i, V in enumerate(z["target_vertices"]):
        doc["file_frames"].append({
            "frame_classes": ["foldedForm"], "frame_parent": 0, "frame_inherit": True,
            "frame_attributes": ["3D"], "frame_unit": "mm",
            "vertices_coords": np.round(V, 6).tolist(),
            "edges_foldAngle": np.round(angles[i], 4).tolist(),
            "stringfold:kind": "target", "stringfold:t": float(z["target_t"][i])})
    for i, V in enumerate(z["simulated_vertices"]):
        doc["file_frames"].append({
            "frame_classes": ["foldedForm"], "frame_parent": 0, "frame_inherit": True,
            "frame_attributes": ["3D"], "frame_unit": "mm",
            "vertices_coords": np.round(V, 6).tolist(),
            "stringfold:kind": "simulated", "stringfold:t": float(z["simulated_t"][i]),
            "stringfold:time_s": float(z["simulated_time_s"][i]),
            "stringfold:loop_lengths_mm": np.round(z["simulated_lengths_mm"][i], 4).tolist()})
    return (json.dumps(doc) + "\n").encode()


def _glb(record: PlanRecord, key: str, prefix: str) -> bytes:
    import trimesh
    from trimesh.visual.material import PBRMaterial

    scene = trimesh.Scene()
    colour = [230, 220, 200, 255] if prefix == "target" else [200, 215, 235, 255]
    material = PBRMaterial(baseColorFactor=colour, doubleSided=True, metallicFactor=0.0,
                           roughnessFactor=0.9)
    for i, V in enumerate(record.arrays[key]):
        tm = trimesh.Trimesh(V, record.arrays["faces"], process=False)
        tm.visual = trimesh.visual.TextureVisuals(material=material)
        name = f"{prefix}_{i:03d}"
        scene.add_geometry(tm, node_name=name, geom_name=name)
    return scene.export(file_type="glb")


def _json(record: PlanRecord) -> bytes:
    return (json.dumps(record.doc, indent=1) + "\n").encode()


def _report(record: PlanRecord) -> bytes:
    from .report import report_html

    return report_html(record).encode()


#: file name -> (writer(record) -> bytes, description)
PLAN_EXPORTERS = {
    "plan.json": (_json, "the plan (schema stringfold.plan/1; mm, s, deg)"),
    "schedule.csv": (schedule_csv, "time_s,loop,length_mm,rate_mm_s per scheduled time and loop"),
    "plan.fold": (plan_fold, "FOLD 1.2: crease pattern with holes, strings, loops, anchor; "
                             "target and simulated poses (mm)"),
    "target.glb": (lambda r: _glb(r, "target_vertices", "target"),
                   "target motion, node per pose (glTF binary, mm)"),
    "simulated.glb": (lambda r: _glb(r, "simulated_vertices", "simulated"),
                      "simulated motion of the chosen schedule (glTF binary, mm)"),
    "report.html": (_report, "the operator's page: pattern, strings, motion, validation, "
                             "props, schedule, rigging"),
}

#: ``stringfold export --format`` -> files it writes
EXPORT_FORMATS = {"csv": ["schedule.csv"], "json": ["plan.json"], "fold": ["plan.fold"],
                  "glb": ["target.glb", "simulated.glb"], "html": ["report.html"]}


def export_plan(record: PlanRecord, folder: str | Path, names: list[str]) -> list[Path]:
    """Write the files ``names`` (keys of :data:`PLAN_EXPORTERS`) of a plan."""
    blobs = {name: PLAN_EXPORTERS[name][0](record) for name in names}
    return write_files(folder, blobs)


def save_plan(plan, folder: str | Path) -> tuple[PlanRecord, list[Path]]:
    """Write every file of a freshly computed plan; returns its record and the paths.

    Everything is computed before the first file is written.
    """
    files = {name: desc for name, (_, desc) in PLAN_EXPORTERS.items()}
    files["plan.npz"] = "arrays the other files are made from: " + ", ".join(NPZ_KEYS)
    record = PlanRecord(json.loads(json.dumps(plan_document(plan, files))), plan_arrays(plan))
    blobs = {"plan.npz": npz_bytes(record.arrays)}
    blobs.update({name: writer(record) for name, (writer, _) in PLAN_EXPORTERS.items()})
    return record, write_files(folder, blobs)
