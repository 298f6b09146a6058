"""Metrics of one pose of the target motion (``motion.json``'s ``poses``)."""
from __future__ import annotations

import math

import numpy as np

from ..mesh.meshing import CreaseMesh
from ..sim.collision import vertex_face_pairs
from ..sim.primo import PrismModel, RigidState

__all__ = ["pose_metrics"]


def pose_metrics(mesh: CreaseMesh, model: PrismModel, state: RigidState, V: np.ndarray,
                 exclude: float, search: float | None = None) -> tuple[dict, np.ndarray]:
    """Metrics of one pose, and the fold angle of every mesh edge (deg, NaN off creases).

    Keys: ``max_rel_edge_change``, ``mean_rel_edge_change`` (edge lengths between the
    averaged vertices against rest), ``rel_area_change``, ``mean_abs_fold_angle_deg``
    (length-weighted over M/V crease edges), ``creases`` (per folding crease: id,
    assignment, min/mean/max fold angle in degrees, valley positive),
    ``min_clearance_mm`` (smallest vertex-face distance between parts that are not
    neighbours on the flat sheet, i.e. further than ``exclude`` apart there, among the
    pairs within ``search`` mm, the contact barrier's candidate radius in
    :func:`fold_motion`; None when no such pair is that close), ``energy``.
    """
    rest = mesh.edge_lengths()
    now = np.linalg.norm(V[mesh.edges[:, 1]] - V[mesh.edges[:, 0]], axis=1)
    rel = np.abs(now / rest - 1)
    p = V[mesh.faces]
    area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum()
    inner_angle = np.degrees(model.fold_angles(state))
    per_edge = np.full(len(mesh.edges), np.nan)
    per_edge[model.edge_index] = inner_angle
    crease = mesh.edge_crease[model.edge_index]
    length = rest[model.edge_index]
    creases, folding = [], np.zeros(len(crease), bool)
    for c in mesh.pattern.creases:
        if not c.assignment.folds:
            continue
        on = crease == c.id
        folding |= on
        if on.any():
            a = inner_angle[on]
            creases.append({"id": c.id, "assignment": c.assignment.value,
                            "min_deg": round(float(a.min()), 4),
                            "mean_deg": round(float(np.average(a, weights=length[on])), 4),
                            "max_deg": round(float(a.max()), 4)})
    mean_abs = float(np.average(np.abs(inner_angle[folding]), weights=length[folding])) if folding.any() else 0.0
    # The barrier's candidate pairs (vertex-face within ``search``, not neighbours at
    # rest) give the clearance: a search as wide as the neighbourhood itself cost 0.2 s
    # per pose at 5k faces, for a number that says "no contact near".
    _, _, dist = vertex_face_pairs(V, mesh.faces, mesh.vertices,
                                   2 * exclude if search is None else search, exclude)
    clearance = float(dist.min()) if len(dist) else math.inf
    metrics = {
        "max_rel_edge_change": float(rel.max()),
        "mean_rel_edge_change": float(rel.mean()),
        "rel_area_change": float(area / mesh.area - 1),
        "mean_abs_fold_angle_deg": round(mean_abs, 4),
        "creases": creases,
        "min_clearance_mm": None if not math.isfinite(clearance) else round(clearance, 6),
        "energy": float(model.energy(state)),
    }
    return metrics, per_edge
