"""Schedules checked by simulation: per-string threads track the target."""
from __future__ import annotations

import numpy as np
import pytest

from stringfold.planner import load_pattern
from stringfold.planner.motion.folding import FoldSettings, fold_motion
from stringfold.planner.mesh.meshing import mesh_pattern
from stringfold.planner.plan.validation import per_string_loops, target_thread_lengths, validate_schedule
from stringfold.planner.plan.schedules import per_loop_schedule, uniform_schedule
from stringfold.planner.strings.planning import StringOptions, plan_strings
from stringfold.planner import hausdorff_rel


@pytest.fixture(scope="module")
def planned():
    pattern = load_pattern("builtin:curved-pleat?pleats=3", epsilon=8.0)
    mesh = mesh_pattern(pattern, 8.0)
    motion = fold_motion(mesh, FoldSettings(max_angle_deg=80, poses=11))
    plan = plan_strings(pattern, mesh, motion, StringOptions(omega=0.01, solutions=1))
    pairs = plan.pairs[plan.solutions[0].strings]
    loops = per_string_loops(pairs)
    lengths = target_thread_lengths(loops, plan.points.vertex, motion.vertices)
    return pattern, mesh, motion, plan, loops, lengths


def test_target_thread_lengths_are_the_string_lengths(planned):
    pattern, mesh, motion, plan, loops, lengths = planned
    V = motion.vertices[-1]
    a, b = plan.points.vertex[loops[0].points]
    assert lengths[-1, 0] == pytest.approx(np.linalg.norm(V[a] - V[b]))
    assert (lengths[-1] < lengths[0]).all()  # the target shortens every selected string


@pytest.mark.slow
def test_per_string_schedule_tracks_the_target_better_than_uniform_pull(planned):
    pattern, mesh, motion, plan, loops, lengths = planned
    t = motion.t[1:]
    per = validate_schedule(mesh, motion, loops, plan.points.vertex,
                            per_loop_schedule(t, lengths[1:], max_speed=5.0))
    uni = validate_schedule(mesh, motion, loops, plan.points.vertex,
                            uniform_schedule(motion.t, lengths, step_fraction=0.01, max_speed=5.0))
    flat = hausdorff_rel(motion.vertices[-1], motion.vertices[0], pattern.diagonal)
    assert per.hausdorff_rel_max < 0.5 * flat  # it folds, and into the target's shape
    assert per.accepted  # within 5% of the diagonal at every matched time
    assert per.hausdorff_rel_max < uni.hausdorff_rel_max


def test_props_for_strings_that_end_too_short():
    from stringfold.planner.plan.validation import find_props

    props = find_props(np.array([100.0, 50.0, 80.0]), np.array([99.95, 44.0, 70.0]), tol=0.5)
    assert props == [(1, 50.0), (2, 80.0)]


@pytest.mark.slow
def test_props_fix_the_uniform_pull(planned):
    from stringfold.planner.plan.validation import find_props

    pattern, mesh, motion, plan, loops, lengths = planned
    sched = uniform_schedule(motion.t, lengths, step_fraction=0.01, max_speed=5.0)
    plain = validate_schedule(mesh, motion, loops, plan.points.vertex, sched)
    props = find_props(lengths[-1], plain.simulated.loop_lengths[-1], tol=0.5)
    assert props  # the uniform pull overshoots some strings
    propped = validate_schedule(mesh, motion, loops, plan.points.vertex, sched, props=props)
    # With the spacers in, no propped string ends shorter than its prop (within the
    # spacer's capped stiffness), where without them they overshot.
    final = propped.simulated.loop_lengths[-1]
    before = plain.simulated.loop_lengths[-1]
    for k, length in props:
        assert final[k] > length - 1.0 and final[k] > before[k]


@pytest.mark.slow
def test_rounds_lower_omega_until_the_schedule_validates(planned):
    from stringfold.planner.plan.pipeline import PlanOptions, plan_rounds

    pattern, mesh, motion, plan, loops, lengths = planned
    opts = PlanOptions(strings=StringOptions(omega=0.3, solutions=1, side="front"),
                       threshold=1e-9, rounds=2)
    sps, results, chosen, anchor = plan_rounds(pattern, mesh, motion, opts)
    assert len(sps) == 2  # rejected: every round ran, omega lowered
    assert {r.omega for r in results} <= {0.3, 0.3 * 0.25} and results[-1].omega == 0.3 * 0.25
    h = [r.validation.hausdorff_rel_max for r in results]
    assert results[chosen].validation.hausdorff_rel_max == min(h)
    assert not results[chosen].validation.accepted
    # auto (the default side): after the missed rounds on one side, one more on both sides
    opts = PlanOptions(strings=StringOptions(omega=0.3, solutions=1), threshold=1e-9, rounds=2)
    sps, results, chosen, anchor = plan_rounds(pattern, mesh, motion, opts)
    sides = [sp.candidates.side for sp in sps]
    assert "both" not in sides[:2] and sides[2] == "both"
    assert [sp.omega for sp in sps] == [0.3, 0.3 * 0.25, 0.3]
    opts = PlanOptions(strings=StringOptions(omega=0.3, solutions=1), threshold=1.0, rounds=3)
    sps, results, chosen, anchor = plan_rounds(pattern, mesh, motion, opts)
    assert len(sps) == 1 and chosen == 0 and results[0].validation.accepted


def test_row_substeps_split_only_the_rows_far_above_the_usual_change():
    from stringfold.planner.plan.simulation import row_substeps

    steady = np.linspace(100.0, 80.0, 6)[:, None] * np.ones((1, 2))
    assert row_substeps(steady, 1.5).tolist() == [1] * 6
    jump = np.r_[steady, [[40.0, 79.0]]]  # the last row changes thread 0 by 40 mm, the rest 4
    assert row_substeps(jump, 1.5).tolist() == [1] * 6 + [7]  # ceil(40 / (1.5 * 4))
    assert row_substeps(jump, 0.0).tolist() == [1] * 7  # 0: every row in one step


@pytest.mark.slow
def test_a_schedule_row_that_jumps_is_followed_in_sub_steps(planned):
    """A schedule that reaches the last pose in one big row (as a target motion whose last
    pose catches up with its drive does): pulled in one step of two iterations the sheet
    is left behind; in sub-steps of the usual size it folds into the last pose."""
    import dataclasses

    from stringfold.planner.plan.sim_settings import SimSettings

    pattern, mesh, motion, plan, loops, lengths = planned
    rows = [1, 2, 3, len(motion.t) - 1]
    sched = per_loop_schedule(motion.t[rows], lengths[rows], max_speed=5.0)
    one = validate_schedule(mesh, motion, loops, plan.points.vertex, sched,
                            settings=dataclasses.replace(SimSettings(), substep_ratio=0.0))
    sub = validate_schedule(mesh, motion, loops, plan.points.vertex, sched)
    assert one.hausdorff_rel[-1] > 0.05  # left behind
    assert sub.hausdorff_rel[-1] < 0.5 * one.hausdorff_rel[-1]
    assert sub.accepted
