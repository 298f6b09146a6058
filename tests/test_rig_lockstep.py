"""A fold on the lockstep bus (virtual clock, no pty): it completes, folds the sheet into
the target, gives the same log, reel and final positions every time, and never reads or
waits on the wall clock; the demo's rehearsal gives the same figures twice."""
from __future__ import annotations

import time

import numpy as np
import pytest

from stringfold.firmware_sim.lockstep import LockstepBus
from stringfold.firmware_sim.winch_plant import WinchSettings, plant_from_plan
from stringfold.planner import hausdorff_rel
from stringfold.rig import FoldRunner, MotorsBus, Reg, SafetyEnvelope, Winch
from stringfold.rig.demo import rehearse

BAUD = 1_000_000


def _no_wall_clock(monkeypatch):
    def refuse(*_args):
        raise AssertionError("the wall clock was read or slept on")

    monkeypatch.setattr(time, "sleep", refuse)
    monkeypatch.setattr(time, "monotonic", refuse)


def _fold(small_plan):
    """Prepare, home, run the small plan, let the sheet settle: (log, final ticks, torque,
    plant snapshot, virtual seconds)."""
    _, record, folder = small_plan
    sched = record.schedule
    ids = list(range(1, sched.lengths.shape[1] + 1))
    plant = plant_from_plan(folder, ids, WinchSettings(period_s=0.1))  # the demo's sheet step
    with LockstepBus.from_ids(ids, baud=BAUD, plant=plant) as sim, \
            MotorsBus(sim.port_handler(), ids, baud=BAUD, time_source=sim.clock) as bus:
        runner = FoldRunner(bus, [Winch(i, k) for k, i in enumerate(ids)],
                            SafetyEnvelope(max_reel_mm=30, max_speed_mm_s=6))
        runner.prepare()
        runner.home()
        log = runner.run(sched, loop_names=record.doc["schedule"]["loops"])
        final = bus.sync_read(Reg.PRESENT_POSITION, num_retry=2)
        torque = [sim.servo(i).torque_on for i in ids]
        sim.clock.sleep(0.5)  # the sheet settles under the stopped winches
        return log, final, torque, plant.snapshot(), sim.clock.now()


@pytest.mark.slow
def test_a_fold_on_the_lockstep_bus_is_the_same_twice_and_never_reads_the_wall(
        small_plan, monkeypatch):
    plan, record, _ = small_plan
    _no_wall_clock(monkeypatch)
    first = _fold(small_plan)
    second = _fold(small_plan)
    log, final, torque, snap, t_end = first
    sched = record.schedule
    reel = sched.lengths[0] - sched.lengths[-1]
    assert log.completed and log.stop_reason == "completed" and not any(torque)
    assert log.max_tracking_error_mm.max() < 1.0  # mm, whole run
    np.testing.assert_allclose(snap["reeled_mm"], reel, atol=0.2)
    np.testing.assert_allclose(log.present_mm[-1], reel, atol=0.2)
    assert hausdorff_rel(plan.motion.vertices[-1], snap["vertices"], plan.pattern.diagonal) < 0.05
    # the run takes the schedule's time on the bus's clock, at the default 100 Hz (it was
    # 20 Hz before issue 11), every cycle on the grid and none late
    duration = float(sched.time_s[-1] - sched.time_s[0])
    assert duration <= log.time_s[-1] < duration + 2.0
    np.testing.assert_allclose(np.diff(log.time_s), 0.01, atol=1e-9)
    assert log.control_hz == 100 and log.overruns == 0
    # the same, value for value
    log2, final2, torque2, snap2, t_end2 = second
    assert log2.to_csv() == log.to_csv()
    assert final2 == final and torque2 == torque and t_end2 == t_end
    np.testing.assert_array_equal(snap2["reeled_mm"], snap["reeled_mm"])
    np.testing.assert_array_equal(snap2["vertices"], snap["vertices"])


@pytest.mark.slow
def test_the_demo_rehearsal_on_the_lockstep_bus_gives_the_same_figures_twice(small_plan):
    _, record, folder = small_plan
    runs = [rehearse(folder, record) for _ in range(2)]
    for r in runs:
        assert r["clock"].startswith("virtual")
        assert r["completed"] and r["stop_reason"] == "completed"
        assert r["hausdorff_rel_to_final_target"] < 0.05
        assert r["reeled_mm"] == pytest.approx(r["planned_reel_mm"], abs=0.2)
    a, b = ({k: v for k, v in r.items() if k not in ("seconds", "log", "vertices", "frames")}
            for r in runs)
    assert a == b  # cycles, stop reason, reel, tension, distance to the target ...
    assert runs[0]["log"].to_csv() == runs[1]["log"].to_csv()
    np.testing.assert_array_equal(runs[0]["vertices"], runs[1]["vertices"])
    for x, y in zip(runs[0]["frames"], runs[1]["frames"]):  # the rehearsal.glb poses
        np.testing.assert_array_equal(x, y)
