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

Every exporter returns bytes and everything is computed before the first file is written,
by the atomic writer: an interrupted run leaves no half-written file.
"""
from __future__ import annotations

import json
from pathlib import Path

from .atomic import json_bytes, write_files
from .fold import plan_fold
from .gltf import SHEET_COLOUR, SIMULATED_COLOUR, poses_glb
from .plan_files import NPZ_KEYS, PlanRecord, npz_bytes, plan_arrays, plan_document
from .schedule_csv import plan_schedule_csv

__all__ = ["PLAN_EXPORTERS", "EXPORT_FORMATS", "save_plan", "export_plan"]


def _json(record: PlanRecord) -> bytes:
    return json_bytes(record.doc)


def _glb(record: PlanRecord, kind: str) -> bytes:
    colour = SHEET_COLOUR if kind == "target" else SIMULATED_COLOUR
    return poses_glb(record.arrays[f"{kind}_vertices"], record.arrays["faces"], kind, colour)


def _report(record: PlanRecord) -> bytes:
    from .report import report_html

    return report_html(record).encode()


#: file name -> (writer(record) -> bytes, description)
PLAN_EXPORTERS = {
    "plan.json": (_json, "the plan (schema stringfold.plan/1; mm, s, deg)"),
    "schedule.csv": (plan_schedule_csv, "time_s,loop,length_mm,rate_mm_s per scheduled time and loop"),
    "plan.fold": (plan_fold, "FOLD 1.2: crease pattern with holes, strings, loops, anchor; "
                             "target and simulated poses (mm)"),
    "target.glb": (lambda r: _glb(r, "target"),
                   "target motion, node per pose (glTF binary, mm)"),
    "simulated.glb": (lambda r: _glb(r, "simulated"),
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
