"""The prism model of a crease mesh for a motion: its heights and free hinges from the
crease assignments, the crease drive's targets and the face held fixed."""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ..mesh.meshing import CreaseMesh
from ..patterns.model import Assignment
from ..sim.primo import PrismModel

if TYPE_CHECKING:
    from .folding import FoldSettings

__all__ = ["build_model", "crease_drive", "default_pin_face"]


def crease_drive(mesh: CreaseMesh, model: PrismModel, s: "FoldSettings"):
    """Per interior edge: signed target (rad), whether it folds; the largest uncapped target."""
    crease = mesh.edge_crease[model.edge_index]
    target = np.zeros(len(crease))
    folds = np.zeros(len(crease), bool)
    uncapped = 0.0
    for c in mesh.pattern.creases:
        on = crease == c.id
        if c.assignment.folds:
            ang = c.fold_angle
            if ang is None:
                ang = math.radians(s.default_target_deg) * (1 if c.assignment is Assignment.VALLEY else -1)
            # The assignment decides the direction, the file's angle the amount.
            sign = 1.0 if c.assignment is Assignment.VALLEY else -1.0
            mag = abs(ang)
            uncapped = max(uncapped, mag)
            if s.max_angle_deg is not None:
                mag = min(mag, math.radians(s.max_angle_deg))
            target[on] = sign * mag
            folds[on] = True
    return target, folds, uncapped


def default_pin_face(mesh: CreaseMesh) -> int:
    """The face nearest the centre of the sheet (held fixed by default)."""
    centre = mesh.vertices[:, :2].mean(axis=0)
    fc = mesh.vertices[mesh.faces, :2].mean(axis=1)
    return int(np.argmin(np.linalg.norm(fc - centre, axis=1)))


def build_model(mesh: CreaseMesh, s: "FoldSettings") -> tuple[PrismModel, float]:
    """The prism model of a mesh with the settings' heights (and the mean edge length)."""
    mean_edge = float(mesh.edge_lengths().mean())
    is_fold = np.zeros(len(mesh.edges), bool)
    bend = np.ones(len(mesh.edges))
    for c in mesh.pattern.creases:
        on = mesh.edge_crease == c.id
        if c.assignment.folds:
            is_fold |= on
        elif c.assignment is Assignment.UNASSIGNED:
            bend[on] = 0.0
    height = s.height * mean_edge * np.where(is_fold, s.crease_height, 1.0)
    model = PrismModel(mesh.vertices, mesh.faces, mesh.edges, mesh.edge_faces, height, bend, s.lam)
    return model, mean_edge
