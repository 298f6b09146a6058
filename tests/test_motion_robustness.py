"""The drive of creases with different targets, iterating a stretched step back, and
creases that follow the sheet (issue 13: every pattern folds within the strain limit)."""
from __future__ import annotations

import math

import numpy as np

from stringfold.planner import load_pattern
from stringfold.planner.mesh.meshing import mesh_pattern
from stringfold.planner.motion.drive import DriveContext
from stringfold.planner.motion.folding import (FoldSettings, MotionStop, build_model, crease_drive,
                                               fold_motion)

WATERBOMB = "origamisimulator/Bases_waterbombBase.svg"


def _mesh(source, edge):
    return mesh_pattern(load_pattern(source, epsilon=edge), edge)


def test_proportional_drive_sets_every_crease_at_the_same_fraction_of_its_target():
    mesh = _mesh("builtin:sphere-strip", 12.0)  # valleys 60 deg, mountains 90 deg
    angles = {}
    for drive in ("proportional", "equal"):
        s = FoldSettings(drive=drive)
        model, _ = build_model(mesh, s)
        target, folds, _ = crease_drive(mesh, model, s)
        ctx = DriveContext(model, 0, None, None, np.sign(target), np.abs(target), folds, 1.0, s)
        ctx.set_drive(math.radians(45))
        a = np.degrees(np.abs(model.alpha[folds]))
        t = np.degrees(np.abs(target[folds]))
        angles[drive] = (a[np.isclose(t, 60)], a[np.isclose(t, 90)])
    valleys, mountains = angles["proportional"]
    assert np.allclose(valleys, 30) and np.allclose(mountains, 45)
    valleys, mountains = angles["equal"]
    assert np.allclose(valleys, 45) and np.allclose(mountains, 45)


def test_sphere_strip_folds_to_its_targets_within_the_strain_limit():
    motion = fold_motion(_mesh("builtin:sphere-strip", 12.0), FoldSettings(poses=3))
    assert motion.stop is MotionStop.TARGET_REACHED
    assert all(p["max_rel_edge_change"] <= 0.01 for p in motion.metrics)
    for c in motion.metrics[-1]["creases"]:
        assert abs(abs(c["mean_deg"]) - (60 if c["assignment"] == "V" else 90)) < 5


def test_rigidly_foldable_waterbomb_folds_far_with_its_creases_following(shared_patterns):
    mesh = _mesh(str(shared_patterns / WATERBOMB), 40.0)
    motion = fold_motion(mesh, FoldSettings(poses=3))
    assert all(p["max_rel_edge_change"] <= 0.01 for p in motion.metrics)
    assert "followed the sheet" in motion.stop_reason
    assert motion.metrics[-1]["mean_abs_fold_angle_deg"] > 90  # was 46 deg, stopped on strain
    assert np.isfinite(motion.vertices).all()
