"""Closed-loop tracking on the emulated rig: a camera (rendering the simulated sheet) paces
the run, holding the winches while a snag blocks the sheet and resuming after it.

The rig is the lockstep bus: the run, the camera's grabs (inline, once a period) and the
pace all read its virtual clock, so where the snag lands and how long the winches are
held are the same on an idle or a loaded machine.
"""
from __future__ import annotations

import dynamixel_sdk  # noqa: F401  (required: the rig's bus)
import numpy as np
import pytest

from stringfold.calibration.camera_model import CameraModel
from stringfold.calibration.closed_loop import CameraWatch, TrackingPace
from stringfold.calibration.marker_placement import layout_for_plan
from stringfold.calibration.sheet_tracking import SheetTracker
from stringfold.calibration.synthetic_camera import look_at, render_sheet
from stringfold.firmware_sim.faults import FaultSchedule
from stringfold.firmware_sim.lockstep import LockstepBus
from stringfold.firmware_sim.winch_plant import plant_from_plan
from stringfold.planner import hausdorff_rel
from stringfold.rig import FoldRunner, MotorsBus, SafetyEnvelope, Winch
from stringfold.rig.errors import RunStopped

BAUD = 1_000_000
CAMERA = CameraModel([[900.0, 0, 320.0], [0, 900.0, 240.0], [0, 0, 1]], [0.0] * 5, (640, 480))


def _rig_run(small_plan, faults=None, **pace_kw):
    plan, record, folder = small_plan
    sched = record.schedule
    ids = list(range(1, sched.lengths.shape[1] + 1))
    plant = plant_from_plan(folder, ids)
    tracker = SheetTracker(CAMERA, layout_for_plan(record), record)
    centre = record.arrays["rest_vertices"].mean(axis=0)
    R, t = look_at(centre + [0.0, -200.0, 420.0], centre)
    faces = record.arrays["faces"]

    def grab():  # the camera: what it would see of the simulated sheet now
        return render_sheet(plant.snapshot()["vertices"], faces, tracker.layout, CAMERA, R, t,
                            supersample=1, noise_sigma=1.0, seed=0)

    with LockstepBus.from_ids(ids, baud=BAUD, return_delay=0, plant=plant, faults=faults
                              ) as sim, \
            MotorsBus(sim.port_handler(), ids, baud=BAUD, time_source=sim.clock) as bus, \
            CameraWatch(grab, tracker, period_s=0.1, time_source=sim.clock) as watch:
        assert not watch.in_thread
        # the snag's stall spring pulls beyond the default 15 N tension limit, where the
        # emulated servo stalls at its current limit and trips Overload after 1 s: these
        # tests are about the pace, so the limit is the XM430's 1 A of before (178 N)
        runner = FoldRunner(bus, [Winch(i, k) for k, i in enumerate(ids)],
                            SafetyEnvelope(max_reel_mm=30, max_speed_mm_s=6, max_tension_n=180))
        runner.prepare()
        runner.home()
        pace = TrackingPace(watch, sched, **pace_kw)
        try:
            run_log = runner.run(sched, pace=pace)
        except RunStopped as exc:
            run_log = exc.run_log
        sim.clock.sleep(0.5)  # the sheet settles under the stopped winches
        torque = [sim.servo(i).torque_on for i in ids]
    return plan, run_log, pace, plant.snapshot(), torque


@pytest.mark.slow
def test_the_camera_holds_the_winches_through_a_snag_and_the_fold_completes(small_plan):
    duration = float(small_plan[1].schedule.time_s[-1])
    faults = FaultSchedule.from_dict({"events": [
        {"type": "snag", "servo": 1, "at_s": 1.5, "duration_s": 2.5}]})
    plan, run_log, pace, snap, torque = _rig_run(small_plan, faults)
    assert run_log.completed and not any(torque)
    # the schedule's clock was held while the sheet was blocked: the run took longer
    wall, sched_s = run_log.time_s, run_log.schedule_s
    assert wall[-1] > duration + 1.0
    held = [r for r in pace.history if r[2] == 0.0]
    assert held, "the pace never held the winches"
    lags = [r[4] for r in pace.history if r[4] is not None]
    assert max(lags) > pace.tol  # it saw the sheet lag ...
    assert abs(lags[-1]) < 2 * pace.tol  # ... and catch up
    assert np.all(np.diff(sched_s) >= -1e-12) and sched_s[-1] == pytest.approx(duration)
    diag = plan.pattern.diagonal
    assert hausdorff_rel(plan.motion.vertices[-1], snap["vertices"], diag) < 0.05


@pytest.mark.slow
def test_a_sheet_that_never_follows_stops_the_run_safely(small_plan):
    faults = FaultSchedule.from_dict({"events": [{"type": "snag", "servo": 1, "at_s": 0.0}]})
    plan, run_log, pace, snap, torque = _rig_run(small_plan, faults, max_hold_s=1.5)
    assert not run_log.completed and "has not followed the schedule" in run_log.stop_reason
    assert not any(torque)  # the safe stop ran
    # held early: the winches reeled in only a fraction of the plan
    reel = small_plan[1].schedule.lengths[0] - small_plan[1].schedule.lengths[-1]
    assert (np.nanmax(run_log.commanded_mm, axis=0) < 0.5 * reel).all()
