"""The real-time winch plant (``firmware_sim.winch_keyframes``): the sheet solved to rest,
the tensions between two solves from a keyframe the bus side evaluates.

No wall clock is asserted: the keyframe is a pure function of the shaft angle, the bus time
and the fault schedule; the process plant's exchange is awaited through ``call`` (the child
answers in order).
"""
from __future__ import annotations

import numpy as np
import pytest

from stringfold.firmware_sim.faults import FaultSchedule
from stringfold.firmware_sim.plant import Plant
from stringfold.firmware_sim.plant_process import ProcessPlant
from stringfold.firmware_sim.winch_keyframes import TensionKeyframe


def _keyframe(**kw) -> TensionKeyframe:
    base = dict(t_solved=1.0, ramp_s=0.5, tension_n=np.array([4.0, 2.0]),
                previous_n=np.array([2.0, 2.0]), reeled_mm=np.array([1.0, 1.0]),
                stalled=np.array([False, False]), excess_mm=np.zeros(2),
                thread_of={1: [0], 2: [1]}, angle0={1: 0.0, 2: 0.0}, radius_mm=10.0, sense=1.0,
                stall_stiffness_n_mm=50.0)
    base.update(kw)
    return TensionKeyframe(**base)


def test_a_keyframe_moves_the_tension_from_the_last_solve_to_this_one_over_the_solve():
    k = _keyframe()
    angle = 0.1  # 1 mm reeled on a 10 mm spool: where the solve was
    assert k.tension_at(1, angle, 2.0) == pytest.approx(2.0)   # received now: the last one
    assert k.tension_at(1, angle, 2.25) == pytest.approx(3.0)  # half the ramp
    assert k.tension_at(1, angle, 9.0) == pytest.approx(4.0)   # then this solve's
    # reeling on past the solve's lengths adds nothing while the sheet follows
    assert k.tension_at(1, angle + 0.05, 9.0) == pytest.approx(4.0)
    assert k.tension_at(3, angle, 9.0) == 0.0  # no thread
    # the torque is the tension on the spool, against reeling in
    assert k.load_torque(1, angle, 0.0, 9.0) == pytest.approx(-4.0 * 0.01)


def test_a_thread_the_sheet_could_not_follow_takes_what_is_reeled_since_on_its_spring():
    k = _keyframe(stalled=np.array([True, False]), excess_mm=np.array([0.2, 0.0]), ramp_s=0.0)
    angle = 0.1
    assert k.tension_at(1, angle, 5.0) == pytest.approx(4.0 + 50.0 * 0.2)
    assert k.tension_at(1, angle + 0.01, 5.0) == pytest.approx(4.0 + 50.0 * (0.2 + 0.1))
    assert k.tension_at(2, angle + 0.01, 5.0) == pytest.approx(2.0)  # the other follows


def test_a_broken_thread_and_a_snag_act_at_once_from_the_fault_schedule():
    faults = FaultSchedule.from_dict({"events": [
        {"type": "broken_thread", "servo": 1, "at_s": 3.0},
        {"type": "snag", "servo": 2, "at_s": 6.0, "duration_s": 1.0}]})
    k = _keyframe(ramp_s=0.0)
    angle = 0.1
    assert k.tension_at(1, angle, 2.9, faults) == pytest.approx(4.0)
    assert k.tension_at(1, angle, 3.1, faults) == 0.0
    # a snag holds the sheet: reeling stretches every thread from the solve's lengths on
    assert k.tension_at(2, angle + 0.01, 5.9, faults) == pytest.approx(2.0)
    assert k.tension_at(2, angle + 0.01, 6.5, faults) == pytest.approx(2.0 + 50.0 * 0.1)
    assert k.tension_at(2, angle + 0.01, 7.5, faults) == pytest.approx(2.0)


class _ModelPlant(Plant):
    """Answers each step after it with a keyframe whose tension is the step count (N)."""

    answers_after_step = True

    def __init__(self) -> None:
        super().__init__()
        self.steps = 0
        self.angle0: dict[int, float] = {}

    def load_torque(self, servo_id, shaft_angle_rad, shaft_velocity_rad_s, t):
        self.angle0.setdefault(servo_id, shaft_angle_rad)
        return 123.0  # not used by the proxy once a model came

    def step(self, t):
        self.steps += 1

    def torque_model(self):
        n = float(self.steps)
        return _keyframe(tension_n=np.array([n, n]), previous_n=np.array([n, n]),
                         angle0=dict(self.angle0), ramp_s=0.0)

    def snapshot(self):
        return {"steps": self.steps}


def test_a_process_plant_evaluates_the_childs_torque_model_on_the_bus_side():
    proxy = ProcessPlant(_ModelPlant()).start()
    try:
        assert proxy.load_torque(1, 0.0, 0.0, 0.0) == 0.0  # nothing from the child yet
        proxy.load_torque(2, 0.0, 0.0, 0.0)
        proxy.step(0.0)
        assert proxy.snapshot()["steps"] == 1  # the child answered in order: model in
        # evaluated here, for any angle and time, until the next answer
        assert proxy.load_torque(1, 0.5, 0.0, 0.1) == pytest.approx(-1.0 * 0.01)
        proxy.load_torque(2, 0.5, 0.0, 0.1)
        proxy.step(0.1)
        assert proxy.snapshot()["steps"] == 2
        assert proxy.load_torque(1, 0.5, 0.0, 0.2) == pytest.approx(-2.0 * 0.01)
    finally:
        proxy.close()


@pytest.mark.slow
def test_the_equilibrium_plant_folds_the_schedule_and_keeps_the_sheet_at_rest(small_plan):
    """The equilibrium plant stepped at a few schedule rows (as a slow host would): the
    sheet comes to rest, its tensions are those of a sheet at rest, the fold ends near the
    plan's target; where nothing changed a step does no work."""
    from stringfold.firmware_sim.winch_plant import (
        WinchSettings,
        dry_run_summary,
        plant_from_plan,
        shaft_angle_for,
    )

    plan, record, out = small_plan
    q = len(plan.solution.loops)
    ids = list(range(1, q + 1))
    plant = plant_from_plan(out, ids, WinchSettings(equilibrium=True, max_iterations=12))
    lengths = np.asarray(record.doc["schedule"]["length_mm"], dtype=float)
    rows = np.linspace(0, len(lengths) - 1, 6).round().astype(int)
    for k, row in enumerate(rows):
        reel = lengths[0] - lengths[row]
        for sid, js in plant.thread_of.items():
            plant.load_torque(sid, shaft_angle_for(float(reel[js[0]]), plant.settings), 0.0, k)
        plant.step(float(k))
        model = plant.torque_model()
        assert model is not None and np.isfinite(model.tension_n).all()
        assert (model.tension_n >= 0).all()
    iterations = plant.iterations
    plant.step(10.0)  # the same lengths, the sheet at rest: nothing to do
    assert plant.iterations == iterations
    summary = dry_run_summary(plant)
    assert summary["plant_solves_at_rest"] >= 1
    assert summary["hausdorff_rel_to_final_target"] < 0.05
