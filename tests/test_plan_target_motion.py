"""The plan's target motion: uniform steps, folded again adaptively when the last pose jumps."""
from __future__ import annotations

from types import SimpleNamespace

import pytest

from stringfold.planner import load_pattern
from stringfold.planner.errors import PatternError
from stringfold.planner.mesh.meshing import mesh_pattern
from stringfold.planner.motion.folding import FoldSettings
from stringfold.planner.plan.options import PlanOptions
from stringfold.planner.plan.target_motion import JUMP_RATIO, last_pose_jump, target_motion


def _motion(folds):
    return SimpleNamespace(metrics=[{"mean_abs_fold_angle_deg": f} for f in folds])


def test_last_pose_jump_is_the_last_step_over_the_median_step():
    assert last_pose_jump(_motion([0, 5, 10, 15, 20])) == pytest.approx(1.0)
    # a motion that lagged its drive and caught up in its final iterations
    assert last_pose_jump(_motion([0, 3, 6, 9, 12, 27])) == pytest.approx(5.0)
    assert last_pose_jump(_motion([0, 0, 0, 0])) == 0.0  # nothing folds
    assert last_pose_jump(_motion([0, 10, 40])) == 0.0   # too few poses to tell


def test_unknown_motion_steps_are_refused_before_any_work():
    with pytest.raises(PatternError, match="motion steps 'fast'.*auto, uniform, adaptive"):
        PlanOptions(motion_steps="fast").check("builtin:curved-pleat")


@pytest.fixture(scope="module")
def crease():
    return mesh_pattern(load_pattern("builtin:curved-crease", epsilon=16.0), 16.0)


def test_a_motion_that_does_not_jump_keeps_its_uniform_steps(crease):
    _, motion, _, stepping = target_motion(crease.pattern, crease, FoldSettings(poses=6))
    assert stepping["steps"] == "uniform" and not motion.settings.adaptive
    assert stepping["last_pose_jump"] <= JUMP_RATIO and "why" not in stepping


def test_a_motion_whose_last_pose_jumps_is_folded_again_adaptively(crease, monkeypatch):
    import stringfold.planner.plan.target_motion as tm

    monkeypatch.setattr(tm, "JUMP_RATIO", 0.0)  # as if every motion's last pose jumped
    _, motion, _, stepping = target_motion(crease.pattern, crease, FoldSettings(poses=6))
    assert stepping["steps"] == "adaptive" and motion.settings.adaptive
    jump = stepping["last_pose_jump"]
    assert jump > 0 and f"{jump:.1f} times its median step" in stepping["why"]
    assert len(motion.t) == 6 and motion.metrics[-1]["mean_abs_fold_angle_deg"] > 0


@pytest.mark.slow
def test_sphere_strip_lags_in_uniform_steps():
    """On the default mesh the uniform motion's last pose catches up with its drive at once
    (measured: adaptive steps have no such jump, README)."""
    pattern = load_pattern("builtin:sphere-strip")
    motion = target_motion(pattern, mesh_pattern(pattern), FoldSettings(poses=21), "uniform")[1]
    assert last_pose_jump(motion) > JUMP_RATIO
    fold = [m["mean_abs_fold_angle_deg"] for m in motion.metrics]
    assert fold[-1] - fold[-2] > 10.0  # degrees of mean fold in the last step
