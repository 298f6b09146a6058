"""Files of a folding motion, written by :func:`save_motion` into one folder.

``motion.npz`` (numpy, lengths in mm, angles in degrees), keys:

=====================  ===============  ===============================================
key                    shape            meaning
=====================  ===============  ===============================================
t                      (p,)             fold progress of each pose, 0 flat .. 1 last
drive_deg              (p,)             drive angle at each pose
vertices               (p, n, 3)        vertex positions (mm)
face_rotation          (p, f, 3, 3)     rigid transform of each face: x -> R x + t
face_translation       (p, f, 3)
fold_angle_deg         (p, e)           achieved dihedral per mesh edge, valley
                                        positive, NaN on the boundary
rest_vertices          (n, 3)           the flat sheet (mm)
faces                  (f, 3)           counter-clockwise from +z
edges                  (e, 2)
edge_crease            (e,)             crease id, -1 inside panels
edge_faces             (e, 2)           faces beside each edge, -1 on the boundary
max_rel_edge_change    (p,)             and the other scalar metrics of motion.json
=====================  ===============  ===============================================

``motion.glb``: glTF 2.0 in metres: one mesh ``target`` whose morph targets are the poses
and one animation that plays them, keyframe ``k`` at fold progress ``t_k`` times
:data:`~.gltf.PROGRESS_SECONDS` (10 s for the whole fold; the exact ``t`` per keyframe in
the animation's ``extras``), :func:`~.gltf.motion_glb`.
``motion.fold``: FOLD 1.2, frame 0 the meshed crease pattern, one ``foldedForm`` frame
per pose of the ``target`` sequence (``frame_classes`` ``["foldedForm",
"stringfold:target"]``, ``stringfold:t``, ``stringfold:drive_deg``, achieved
``edges_foldAngle``).
``motion.json``: :meth:`FoldingMotion.summary` (settings, ``stop_reason``, ``seconds``,
``faces``, ``vertices``, and a list ``poses`` with ``t``, ``max_rel_edge_change``,
``mean_abs_fold_angle_deg``, ``min_clearance_mm``, per-crease angles, ...).

Every exporter returns bytes; :func:`save_motion` writes them with the atomic writer, so an
interrupted run leaves nothing half-written.
"""
from __future__ import annotations

import io
import json
import logging
from pathlib import Path

import numpy as np

from ..motion.folding import FoldingMotion
from .atomic import json_bytes, write_files
from .fold import motion_fold
from .gltf import PROGRESS_SECONDS, SHEET_COLOUR, motion_glb, progress_times

__all__ = ["MOTION_EXPORTERS", "save_motion", "load_motion", "load_motion_npz"]

logger = logging.getLogger(__name__)

SCALAR_METRICS = ("max_rel_edge_change", "mean_rel_edge_change", "rel_area_change",
                  "mean_abs_fold_angle_deg", "min_clearance_mm", "energy")


def _npz(motion: FoldingMotion) -> bytes:
    m = motion.mesh
    arrays = {
        "t": motion.t, "drive_deg": motion.drive_deg, "vertices": motion.vertices,
        "face_rotation": motion.R, "face_translation": motion.trans,
        "fold_angle_deg": motion.fold_angle_deg, "rest_vertices": m.vertices, "faces": m.faces,
        "edges": m.edges, "edge_crease": m.edge_crease, "edge_faces": m.edge_faces,
    }
    for key in SCALAR_METRICS:
        arrays[key] = np.array([np.nan if p[key] is None else p[key] for p in motion.metrics])
    # uncompressed: doubles barely compress (12.0 MB deflated, 13.5 MB stored at 5.1k
    # faces and 21 poses) and deflating took 0.7 s of a 20 s fold
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _glb(motion: FoldingMotion) -> bytes:
    t = np.asarray(motion.t, dtype=float)
    times, what = progress_times(t), f"fold progress x {PROGRESS_SECONDS:g} s"
    if len(t) > 1 and np.any(np.diff(t) <= 0):  # poses at one progress: one per second
        logger.warning("the motion's fold progress does not increase: motion.glb plays one "
                       "pose per second instead")
        times, what = np.arange(len(t), dtype=float), "pose number x 1 s"
    return motion_glb(motion.vertices, motion.mesh.faces, times, "target", SHEET_COLOUR, t=t,
                      extras={"stringfold:source": motion.mesh.pattern.source,
                              "stringfold:motion": "target", "stringfold:keyframes": what})


def _json(motion: FoldingMotion) -> bytes:
    doc = motion.summary()
    doc["files"] = {name: desc for name, (_, desc) in MOTION_EXPORTERS.items()}
    return json_bytes(doc)


#: file name -> (writer returning bytes, description)
MOTION_EXPORTERS = {
    "motion.npz": (_npz, "poses, transforms, fold angles and metrics (numpy; mm, deg)"),
    "motion.glb": (_glb, "the motion as one mesh with a morph target per pose and an animation "
                         "over fold progress x 10 s (glTF binary, m)"),
    "motion.fold": (motion_fold, "FOLD 1.2: the crease pattern and one foldedForm frame per pose (mm)"),
    "motion.json": (_json, "metrics per pose, settings, stop reason, timings"),
}


def save_motion(motion: FoldingMotion, folder: str | Path) -> list[Path]:
    """Write every file of :data:`MOTION_EXPORTERS` into ``folder`` (created if needed)."""
    data = {name: writer(motion) for name, (writer, _) in MOTION_EXPORTERS.items()}
    return write_files(folder, data)


def load_motion(folder: str | Path, mesh) -> FoldingMotion:
    """A motion written by :func:`save_motion`, checked against ``mesh``.

    Raises
    ------
    PatternError
        When the folder has no motion or it was computed on another mesh.
    """
    from dataclasses import fields

    from ..errors import PatternError
    from ..motion.folding import FoldSettings, MotionStop

    folder = Path(folder)
    npz, js = folder / "motion.npz", folder / "motion.json"
    if not npz.exists() or not js.exists():
        raise PatternError("no motion.npz and motion.json here (run 'stringfold fold' first)",
                           str(folder))
    a = load_motion_npz(npz)
    meta = json.loads(js.read_text())
    if a["faces"].shape != mesh.faces.shape or not np.array_equal(a["faces"], mesh.faces) \
            or not np.allclose(a["rest_vertices"], mesh.vertices, atol=1e-9):
        raise PatternError("the motion was computed on another mesh: give the same pattern "
                           "and meshing options as to 'stringfold fold'", str(folder))
    known = {f.name for f in fields(FoldSettings)}
    settings = FoldSettings(**{k: v for k, v in meta.get("settings", {}).items() if k in known})
    metrics = meta.get("poses", [])
    return FoldingMotion(mesh=mesh, t=a["t"], drive_deg=a["drive_deg"], R=a["face_rotation"],
                         trans=a["face_translation"], vertices=a["vertices"], metrics=metrics,
                         stop_reason=meta.get("stop_reason", ""), seconds=meta.get("seconds", 0.0),
                         settings=settings, fold_angle_deg=a["fold_angle_deg"],
                         stop=MotionStop(meta.get("stop", MotionStop.TARGET_REACHED.value)))


def load_motion_npz(path: str | Path) -> dict[str, np.ndarray]:
    """The arrays of a ``motion.npz`` (see the table above)."""
    with np.load(path) as data:
        return {k: data[k] for k in data.files}
