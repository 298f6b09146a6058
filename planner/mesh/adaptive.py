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
from dataclasses import asdict, dataclass, field

import numpy as np

from ..errors import PatternError
from ..patterns.model import CreasePattern
from .meshing import CreaseMesh
from .remesh import RemeshSettings, SizingField, remesh_pattern, sizing_from_pose

log = logging.getLogger(__name__)

__all__ = ["RemeshRecord", "describe_remesh", "make_record", "remeshed_motion",
           "remesh_from_record", "same_sheet_settings"]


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
                          r.max_passes, r.anisotropic)
    t_remesh = time.perf_counter() - t0
    last = pilot_motion.metrics[-1]
    record = make_record(pilot_mesh, mesh, sizing, r, {
        "seconds": round(pilot_motion.seconds, 3), "stop_reason": pilot_motion.stop_reason,
        "max_strain": max(m["max_rel_edge_change"] for m in pilot_motion.metrics),
        "mean_fold_deg": last["mean_abs_fold_angle_deg"], "remesh_seconds": round(t_remesh, 3)})
    log.info("remeshed %s: %d faces before, %d after (edge lengths %.3g to %.3g mm, %.2g deg "
             "per edge, %s) in %.2f s", pattern.source, record.faces_before,
             record.faces_after, *record.sizing_mm, record.angle_deg,
             "anisotropic" if r.anisotropic else "isotropic", t_remesh)
    motion = fold_motion(mesh, same_sheet_settings(s, pilot_mesh, mesh), tagged("remeshed"))
    return mesh, motion, record, pilot_motion


@dataclass
class RemeshRecord:
    """What a remesh did, and enough to make the same mesh again.

    Attributes
    ----------
    faces_before, faces_after : int
        Faces of the pilot (uniform) mesh and of the remeshed one.
    sizing_mm : (float, float)
        Smallest and largest edge length the field asked for (mm).
    clamp_mm : (float, float)
        The field's clamps ``min_edge``, ``max_edge`` (mm).
    angle_deg : float
        Normal turn per edge the field was made for (chosen by the face budget if one was
        given).
    anisotropic : bool
        Whether the mesh follows the field's anisotropy (False: isotropic meshing of the
        smaller principal size, see :mod:`.remesh`).
    pilot : dict
        ``edge_length``, ``min_angle_deg``, ``faces``, ``seconds`` of the pilot mesh and
        motion, its ``stop_reason``, ``max_strain`` and ``mean_fold_deg``.
    settings : dict
        The :class:`RemeshSettings`.
    sizes_mm : (n, 2) float
        The principal sizes at every pilot vertex (mm), ascending.
    directions : (n, 2) float
        The flat direction of the first principal size: with the pilot mesh and the sizes,
        the field the remeshed sheet was made from.
    """

    faces_before: int
    faces_after: int
    sizing_mm: tuple
    clamp_mm: tuple
    angle_deg: float
    pilot: dict
    settings: dict
    sizes_mm: np.ndarray = field(repr=False, default=None)
    directions: np.ndarray = field(repr=False, default=None)
    anisotropic: bool = False

    def describe(self) -> str:
        """One line for the user: faces before and after, the sizes, the pilot's figures."""
        return describe_remesh(self.summary())

    def summary(self, with_field: bool = False) -> dict:
        """JSON-ready; with ``with_field`` also ``sizes_mm`` and ``directions`` (full
        precision, for :func:`remesh_from_record`)."""
        d = {"faces_before": self.faces_before, "faces_after": self.faces_after,
             "sizing_mm": [round(float(x), 6) for x in self.sizing_mm],
             "clamp_mm": [round(float(x), 6) for x in self.clamp_mm],
             "angle_deg": round(float(self.angle_deg), 6), "anisotropic": self.anisotropic,
             "pilot": self.pilot, "settings": self.settings}
        if with_field:
            d["sizes_mm"] = self.sizes_mm.tolist()
            d["directions"] = self.directions.tolist()
        return d


def describe_remesh(doc: dict) -> str:
    """The line of :meth:`RemeshRecord.describe` from its summary (a plan.json's
    ``inputs.remesh``)."""
    p = doc["pilot"]
    text = (f"remeshed {doc['faces_before']} faces to {doc['faces_after']} (edge lengths "
            f"{doc['sizing_mm'][0]:.2f} to {doc['sizing_mm'][1]:.2f} mm, "
            f"{'anisotropic' if doc['anisotropic'] else 'isotropic'})")
    if "mean_fold_deg" in p:
        text += (f"; the uniform mesh folded in {p['seconds']:.1f} s to a mean of "
                 f"{p['mean_fold_deg']:.1f} deg, max relative edge change "
                 f"{100 * p['max_strain']:.2f}%")
    return text


def make_record(pilot_mesh: CreaseMesh, mesh: CreaseMesh, sizing: SizingField,
                settings: RemeshSettings, pilot: dict) -> RemeshRecord:
    """The :class:`RemeshRecord` of a remesh."""
    used = sizing.sizes if settings.anisotropic else sizing.iso
    return RemeshRecord(len(pilot_mesh.faces), len(mesh.faces), (float(used.min()), float(used.max())),
                        (sizing.min_edge, sizing.max_edge), sizing.angle_deg,
                        {"edge_length": float(pilot_mesh.edge_length),
                         "min_angle_deg": float(pilot_mesh.min_angle_deg),
                         "faces": int(len(pilot_mesh.faces)), **pilot},
                        asdict(settings), sizing.sizes.copy(), sizing.directions.copy(),
                        bool(settings.anisotropic))


def remesh_from_record(pattern: CreasePattern, pilot_mesh: CreaseMesh, record: dict) -> CreaseMesh:
    """The remeshed sheet of a record (``RemeshRecord.summary(with_field=True)``) again.

    Parameters
    ----------
    pattern : CreasePattern
    pilot_mesh : CreaseMesh
        ``mesh_pattern(pattern, record["pilot"]["edge_length"], record["pilot"]["min_angle_deg"])``.
    record : dict

    Raises
    ------
    PatternError
        When the pilot mesh is not the record's (another pattern or meshing options).
    """
    sizes = np.asarray(record["sizes_mm"], dtype=float).reshape(-1, 2)
    if len(sizes) != len(pilot_mesh.vertices) or len(pilot_mesh.faces) != record["faces_before"]:
        raise PatternError("the remesh record was made on another mesh: give the same pattern "
                           "and meshing options", pattern.source)
    sizing = SizingField(pilot_mesh.vertices[:, :2].copy(), sizes,
                         np.asarray(record["directions"], dtype=float).reshape(-1, 2),
                         record["clamp_mm"][0], record["clamp_mm"][1], record["angle_deg"])
    return remesh_pattern(pattern, sizing, pilot_mesh.min_angle_deg, pilot_mesh.edge_length,
                          record["settings"].get("max_passes", 8), bool(record["anisotropic"]))
