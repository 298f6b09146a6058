"""The files of a plan folder, all made from one :class:`~planner.plan_document.PlanRecord`
(``plan.json`` + ``plan.npz``), so ``stringfold export`` writes exactly what
``stringfold plan`` wrote.

=================  =========  ===========================================================
file               format     contents
=================  =========  ===========================================================
plan.json          json       the plan (``"schema": "stringfold.plan/1"``)
plan.npz           (always)   mesh and poses the other files are made from
schedule.csv       csv        ``time_s,loop,length_mm,rate_mm_s,cut_length_mm``: loop is
                              the thread's name (``L1`` ...), length_mm the pulled length
                              on the sheet, cut_length_mm the thread to cut
                              (:mod:`.schedule_csv`)
plan.fold          fold       FOLD 1.2: frame 0 the meshed crease pattern with holes,
                              strings, loops and anchor under ``stringfold:``; then the
                              ``target`` sequence (a foldedForm frame per target pose) and
                              the ``simulated`` one (a frame per schedule row, its fold
                              angles measured from the simulated sheet)
target.glb         glb        the target motion: one mesh, a morph target per pose and an
                              animation over fold progress, stretched to the schedule's
                              duration (s), metres (:func:`.gltf.motion_glb`)
simulated.glb      glb        the simulated motion of the chosen schedule, likewise, its
                              keyframes at the schedule's seconds
report.html        html       the operator's page (:mod:`planner.plan_report`)
target_poses.glb,  glb-poses  the static option (``stringfold export --format glb-poses``):
simulated_poses               a node per pose (``target_NNN`` ...), in place, metres
.glb                          (:func:`.gltf.poses_glb`); not written by ``plan``
=================  =========  ===========================================================

Every exporter returns bytes and everything is computed before the first file is written,
by the atomic writer: an interrupted run leaves no half-written file. :func:`export_plan`
first checks what the plan means (:func:`.plan_checks.check_plan`: non-negative lengths,
increasing times, rates that follow from the lengths, ...) and writes nothing from a plan
that fails, naming the field.
"""
from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

from ..errors import PatternError
from .atomic import json_bytes, write_files
from .fold import plan_fold
from .gltf import PROGRESS_SECONDS, SHEET_COLOUR, SIMULATED_COLOUR, motion_glb, poses_glb, \
    progress_times
from .plan_checks import check_plan
from .plan_formats import EXPORT_FORMATS
from .plan_files import NPZ_KEYS, PlanRecord, npz_bytes, plan_arrays, plan_document
from .schedule_csv import plan_schedule_csv

__all__ = ["PLAN_EXPORTERS", "OPTIONAL_EXPORTERS", "EXPORT_FORMATS", "save_plan", "export_plan",
           "plan_motion_glb"]

logger = logging.getLogger(__name__)


def _json(record: PlanRecord) -> bytes:
    return json_bytes(record.doc)


def _keyframe_times(record: PlanRecord, kind: str) -> tuple[np.ndarray, str]:
    """Keyframe times (s) of the plan's ``kind`` motion and what they are."""
    z = record.arrays
    sched = np.asarray(record.doc["schedule"]["time_s"], dtype=float)
    duration = float(sched[-1] - sched[0]) if len(sched) > 1 else 0.0
    duration = duration if duration > 0 else PROGRESS_SECONDS
    if kind == "simulated":
        times = np.asarray(z["simulated_time_s"], dtype=float)
        if len(times) < 2 or np.all(np.diff(times) > 0):
            return times, "the schedule's seconds"
        logger.warning("the schedule's times do not increase: simulated.glb's keyframes "
                       "are at fold progress x %.3g s instead", duration)
        return progress_times(z["simulated_t"], duration), f"fold progress x {duration:g} s"
    return progress_times(z["target_t"], duration), f"fold progress x {duration:g} s"


def plan_motion_glb(record: PlanRecord, kind: str) -> bytes:
    """``target.glb`` or ``simulated.glb``: the plan's motion as one animated mesh.

    Parameters
    ----------
    record : PlanRecord
        The plan, with its arrays (``plan.npz``).
    kind : {"target", "simulated"}
        Which motion: the target poses, keyframed at fold progress times the schedule's
        duration, or the simulated rows of the chosen schedule, at its seconds.
    """
    z = record.arrays
    colour = SHEET_COLOUR if kind == "target" else SIMULATED_COLOUR
    times, what = _keyframe_times(record, kind)
    return motion_glb(z[f"{kind}_vertices"], z["faces"], times, kind, colour,
                      t=z[f"{kind}_t"],
                      extras={"stringfold:source": record.doc["source"],
                              "stringfold:motion": kind, "stringfold:keyframes": what})


def _poses_glb(record: PlanRecord, kind: str) -> bytes:
    colour = SHEET_COLOUR if kind == "target" else SIMULATED_COLOUR
    return poses_glb(record.arrays[f"{kind}_vertices"], record.arrays["faces"], kind, colour,
                     extras={"stringfold:source": record.doc["source"],
                             "stringfold:motion": kind})


def _report(record: PlanRecord) -> bytes:
    """report.html, its near-edge hole flag at plan.json's ``inputs.hole_margin_mm`` (``plan
    --hole-margin``) when there is one, else at the plan's own hole margin."""
    from .report import report_html

    margin = (record.doc.get("inputs") or {}).get("hole_margin_mm")
    return report_html(record, hole_margin=margin).encode()


#: file name -> (writer(record) -> bytes, description)
PLAN_EXPORTERS = {
    "plan.json": (_json, "the plan (schema stringfold.plan/1; mm, s, deg)"),
    "schedule.csv": (plan_schedule_csv, "time_s,loop,length_mm,rate_mm_s,cut_length_mm per "
                                        "scheduled time and thread (L1 ...; length_mm the "
                                        "pulled length on the sheet, cut_length_mm the thread "
                                        "to cut)"),
    "plan.fold": (plan_fold, "FOLD 1.2: crease pattern with holes, strings, loops, anchor; "
                             "target and simulated poses (mm)"),
    "target.glb": (lambda r: plan_motion_glb(r, "target"),
                   "target motion: one mesh, a morph target per pose, an animation over fold "
                   "progress (glTF binary, m)"),
    "simulated.glb": (lambda r: plan_motion_glb(r, "simulated"),
                      "simulated motion of the chosen schedule: one mesh, a morph target per "
                      "row, an animation at the schedule's seconds (glTF binary, m)"),
    "report.html": (_report, "the operator's page: pattern, strings, motion, validation, "
                             "props, schedule, rigging"),
}

#: files only ``stringfold export`` writes, on request: file name -> (writer, description)
OPTIONAL_EXPORTERS = {
    "target_poses.glb": (lambda r: _poses_glb(r, "target"),
                         "target motion, a static node per pose, in place (glTF binary, m)"),
    "simulated_poses.glb": (lambda r: _poses_glb(r, "simulated"),
                            "simulated motion, a static node per row, in place (glTF binary, m)"),
}



def export_plan(record: PlanRecord, folder: str | Path, names: list[str],
                where: str = "plan.json") -> list[Path]:
    """Write the files ``names`` (keys of :data:`PLAN_EXPORTERS` or
    :data:`OPTIONAL_EXPORTERS`) of a plan, after checking what it means.

    Parameters
    ----------
    record : PlanRecord
        The plan read back.
    folder : path
        Where to write (must exist).
    names : list of str
        The files.
    where : str
        The plan's file, named in errors.

    Raises
    ------
    PatternError
        The plan fails :func:`~.plan_checks.check_plan` (nothing is written), naming the
        field.
    """
    check_plan(record, where)
    writers = {**PLAN_EXPORTERS, **OPTIONAL_EXPORTERS}
    unknown = [n for n in names if n not in writers]
    if unknown:
        raise PatternError(f"no such plan file: {', '.join(unknown)}", str(folder))
    blobs = {name: writers[name][0](record) for name in names}
    return write_files(folder, blobs)


def save_plan(plan, folder: str | Path) -> tuple[PlanRecord, list[Path]]:
    """Write every file of a freshly computed plan; returns its record and the paths.

    Everything is computed before the first file is written.
    """
    files = {name: desc for name, (_, desc) in PLAN_EXPORTERS.items()}
    files["plan.npz"] = "arrays the other files are made from: " + ", ".join(NPZ_KEYS)
    record = PlanRecord(json.loads(json.dumps(plan_document(plan, files))), plan_arrays(plan))
    try:
        check_plan(record)
    except PatternError as exc:  # the planner's own figures: written, but said
        logger.warning("the new plan fails its export check: %s", exc)
    blobs = {"plan.npz": npz_bytes(record.arrays)}
    blobs.update({name: writer(record) for name, (writer, _) in PLAN_EXPORTERS.items()})
    return record, write_files(folder, blobs)
