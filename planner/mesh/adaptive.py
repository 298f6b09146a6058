"""The target motion on an adaptively remeshed sheet: a pilot motion on the uniform mesh,
a sizing field from its folded pose, the sheet meshed again, and the motion on that mesh
(``--remesh`` of ``stringfold fold`` and ``stringfold plan``; see :mod:`.remesh`).

The motion's lengths are relative to the mean edge length (prism height, contact distances,
:class:`~planner.motion.folding.FoldSettings`); a remeshed sheet has another mean edge, so
they are rescaled to keep the pilot's absolute values (mm): both motions model the same
sheet.
"""
from __future__ import annotations

import dataclasses
import logging
import time

from ..patterns.model import CreasePattern
from .meshing import CreaseMesh
from .remesh import RemeshSettings, make_record, remesh_pattern, sizing_from_pose

log = logging.getLogger(__name__)

__all__ = ["remeshed_motion", "same_sheet_settings"]


def same_sheet_settings(settings, pilot_mesh: CreaseMesh, mesh: CreaseMesh):
    """``settings`` (FoldSettings) for ``mesh`` with the pilot mesh's absolute prism height
    and contact distances (they are relative to the mean edge length)."""
    r = float(pilot_mesh.edge_lengths().mean()) / float(mesh.edge_lengths().mean())
    return dataclasses.replace(settings, height=settings.height * r,
                               contact_distance=settings.contact_distance * r,
                               contact_exclude=settings.contact_exclude * r)


def remeshed_motion(pattern: CreasePattern, pilot_mesh: CreaseMesh, settings=None,
                    remesh: RemeshSettings | None = None, progress=None, pilot_motion=None):
    """Fold, remesh from the folded pose, fold again.

    Parameters
    ----------
    pattern : CreasePattern
    pilot_mesh : CreaseMesh
        The uniform mesh (``mesh_pattern``) the pilot motion runs on.
    settings : FoldSettings, optional
        Of both motions (rescaled for the remeshed one, :func:`same_sheet_settings`).
    remesh : RemeshSettings, optional
    progress : callable, optional
        ``progress(done, total, info)`` of :func:`~planner.motion.folding.fold_motion`;
        ``info["pass"]`` is ``"pilot"`` or ``"remeshed"``.
    pilot_motion : FoldingMotion, optional
        A motion of ``pilot_mesh`` to size from instead of computing one.

    Returns
    -------
    mesh : CreaseMesh
        The remeshed sheet.
    motion : FoldingMotion
        Its target motion.
    record : RemeshRecord
    pilot_motion : FoldingMotion
    """
    from ..motion.folding import FoldSettings, fold_motion

    s = settings or FoldSettings()
    r = remesh or RemeshSettings()
    r.check(pattern.source)

    def tagged(name):
        if progress is None:
            return None
        return lambda done, total, info: progress(done, total, {**info, "pass": name})

    if pilot_motion is None:
        pilot_motion = fold_motion(pilot_mesh, s, tagged("pilot"))
    t0 = time.perf_counter()
    sizing = sizing_from_pose(pilot_mesh, pilot_motion.vertices[r.pose], r)
    mesh = remesh_pattern(pattern, sizing, pilot_mesh.min_angle_deg, pilot_mesh.edge_length,
                          r.max_passes)
    t_remesh = time.perf_counter() - t0
    last = pilot_motion.metrics[-1]
    record = make_record(pilot_mesh, mesh, sizing, r, {
        "seconds": round(pilot_motion.seconds, 3), "stop_reason": pilot_motion.stop_reason,
        "max_strain": max(m["max_rel_edge_change"] for m in pilot_motion.metrics),
        "mean_fold_deg": last["mean_abs_fold_angle_deg"], "remesh_seconds": round(t_remesh, 3)})
    log.info("remeshed %s: %d faces before, %d after (edge lengths %.3g to %.3g mm, %.2g deg "
             "per edge, isotropic) in %.2f s", pattern.source, record.faces_before,
             record.faces_after, *record.sizing_mm, record.angle_deg, t_remesh)
    motion = fold_motion(mesh, same_sheet_settings(s, pilot_mesh, mesh), tagged("remeshed"))
    return mesh, motion, record, pilot_motion

