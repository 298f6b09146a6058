"""The winch plant: emulated spools reeling a plan's threads fold the simulated sheet."""
from __future__ import annotations

import numpy as np
import pytest

from planner import load_pattern
from planner.errors import PatternError
from planner.plan_export import save_plan
from planner.plan_pipeline import PlanOptions, make_plan
from planner.string_planning import StringOptions
from planner.string_simulation import hausdorff_rel

from firmware_sim.faults import FaultSchedule
from firmware_sim.winch_plant import WinchSettings, plant_from_plan, shaft_angle_for


@pytest.fixture(scope="module")
def small_plan(tmp_path_factory):
    pattern = load_pattern("builtin:curved-pleat?pleats=3", epsilon=12.0)
    plan = make_plan(pattern, PlanOptions(strings=StringOptions(omega=0.01, solutions=1), rounds=1),
                     edge_length=12.0, compare=False)
    out = tmp_path_factory.mktemp("plan")
    record, _ = save_plan(plan, out)
    return plan, record, out


def _reel(plant, record, rows=None, t0=0.0, dt=0.1, angle0=None):
    """Turn every winch along the plan's schedule, stepping the plant at each row."""
    L = np.array(record.doc["schedule"]["length_mm"])
    s = plant.settings
    ids = sorted(plant.thread_of, key=plant.thread_of.get)
    angle0 = angle0 or {sid: 0.3 * sid for sid in ids}  # arbitrary start angles
    torques = []
    for i in (range(len(L)) if rows is None else rows):
        t = t0 + i * dt
        row = []
        for sid in ids:
            k = plant.thread_of[sid]
            theta = angle0[sid] + shaft_angle_for(L[0, k] - L[i, k], s)
            row.append(plant.load_torque(sid, theta, 0.0, t))
        torques.append(row)
        plant.step(t)
    return np.array(torques)


@pytest.mark.slow
def test_winches_reeling_the_schedule_fold_the_sheet_into_the_target(small_plan):
    plan, record, out = small_plan
    q = len(plan.solution.loops)
    plant = plant_from_plan(out, list(range(1, q + 1)), WinchSettings(iterations=2))
    before = plant.snapshot()["vertices"]
    torques = _reel(plant, record)
    snap = plant.snapshot()
    target = plan.motion.vertices[-1]
    diag = plan.pattern.diagonal
    assert hausdorff_rel(target, snap["vertices"], diag) < 0.05  # as the plan's validation
    assert hausdorff_rel(target, before, diag) > 0.08  # and it did fold
    L = np.array(record.doc["schedule"]["length_mm"])
    assert snap["reeled_mm"] == pytest.approx(L[0] - L[-1], abs=1e-9)
    # the threads pull: tension against reeling in, within what the thread model allows
    assert (torques[-1] <= 0).all() and (torques[-1] < 0).any()
    assert snap["tension_n"].max() < 3 * plant.settings.tension_n


@pytest.mark.slow
def test_a_snag_stalls_the_sheet_and_a_broken_thread_goes_slack(small_plan):
    plan, record, out = small_plan
    q = len(plan.solution.loops)
    faults = FaultSchedule.from_dict({"events": [
        {"type": "snag", "servo": 1, "at_s": 0.0},
        {"type": "broken_thread", "servo": 2, "at_s": 0.0}]})
    plant = plant_from_plan(out, list(range(1, q + 1)))
    plant.faults = faults
    start = plant.snapshot()["vertices"]
    torques = _reel(plant, record)
    snap = plant.snapshot()
    np.testing.assert_allclose(snap["vertices"], start)  # blocked: the sheet does not move
    # reeling in against the blocked sheet stretches the thread: the load keeps rising
    # past the tension of a freely folding sheet, for every thread that shortens enough
    assert torques[-1, 0] < torques[len(torques) // 2, 0] < 0
    assert snap["tension_n"][0] > 2 * plant.settings.tension_n
    assert snap["slack"][1] and snap["tension_n"][1] == 0 and torques[-1, 1] == 0


@pytest.mark.slow
def test_fewer_winches_than_threads_leave_the_rest_slack(small_plan, caplog):
    plan, record, out = small_plan
    plant = plant_from_plan(out, [7])
    assert plant.thread_of == {7: 0}
    assert plant.snapshot()["slack"][1:].all() and "stay slack" in caplog.text
    assert plant.load_torque(8, 1.0, 0.0, 0.0) == 0.0  # a servo without a thread: no load


def test_a_folder_without_a_plan_is_refused(tmp_path):
    with pytest.raises(PatternError, match="no plan.json"):
        plant_from_plan(tmp_path, [1])
