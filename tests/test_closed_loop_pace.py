"""TrackingPace's rate and every way it stops a run, with a fake camera and clock."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from stringfold.calibration.closed_loop import Frame, TrackingPace
from stringfold.rig.errors import RunStopped


class FakeWatch:
    period_s = 0.1

    def __init__(self):
        self.now = 0.0
        self.frame = None

    def clock(self):
        return self.now

    def latest(self):
        return self.frame


SCHED = SimpleNamespace(time_s=np.array([0.0, 10.0]), t=np.array([0.0, 1.0]))


def result(t_est, deviation=False):
    return SimpleNamespace(t_est=t_est, deviation=deviation, max_rel=0.01, normal_deg_max=2.0,
                           reasons=lambda: "by tilt (markers tilted up to 12.0 deg > 10 deg: "
                                           "marker 3)" if deviation else "")


def step(pace, watch, dt, schedule_s, frame_result=None, duration=10.0):
    watch.now += dt
    if frame_result is not None:
        watch.frame = Frame(watch.now, frame_result)
    return pace(schedule_s, duration)


def test_full_speed_in_step_slower_behind_held_far_behind():
    watch = FakeWatch()
    pace = TrackingPace(watch, SCHED, lag_tolerance=0.1)
    assert step(pace, watch, 0.1, 5.0, result(0.48)) == 1.0  # plan 0.5, within tol
    assert step(pace, watch, 0.1, 5.0, result(0.35)) == pytest.approx(0.5)  # 0.15 behind
    assert step(pace, watch, 0.1, 5.0, result(0.25)) == 0.0  # 0.25 behind: hold
    # a run at twice the speed (duration 5 s) maps schedule seconds to progress twice as fast
    assert step(pace, watch, 0.1, 2.5, result(0.48), duration=5.0) == 1.0


def test_a_deviating_sheet_stops_the_run_after_three_frames():
    watch = FakeWatch()
    pace = TrackingPace(watch, SCHED, deviation_frames=3)
    for _ in range(2):
        step(pace, watch, 0.1, 1.0, result(0.1, deviation=True))
    with pytest.raises(RunStopped, match=r"off the plan in 3 frames.*by tilt .*marker 3"):
        step(pace, watch, 0.1, 1.0, result(0.1, deviation=True))


def test_holding_too_long_stops_the_run():
    watch = FakeWatch()
    pace = TrackingPace(watch, SCHED, max_hold_s=1.0)
    step(pace, watch, 0.1, 5.0, result(0.0))  # far behind: held
    with pytest.raises(RunStopped, match="has not followed the schedule"):
        for _ in range(20):
            step(pace, watch, 0.1, 5.0, result(0.0))


def test_no_frame_an_old_frame_or_a_lost_sheet_stop_the_run():
    watch = FakeWatch()
    pace = TrackingPace(watch, SCHED, stale_s=1.0)
    with pytest.raises(RunStopped, match="no frame"):
        for _ in range(20):
            step(pace, watch, 0.1, 0.0)
    watch = FakeWatch()
    pace = TrackingPace(watch, SCHED, stale_s=1.0)
    step(pace, watch, 0.1, 0.1, result(0.01))
    with pytest.raises(RunStopped, match="old"):
        for _ in range(20):
            step(pace, watch, 0.1, 0.1)
    watch = FakeWatch()
    pace = TrackingPace(watch, SCHED, stale_s=1.0)
    with pytest.raises(RunStopped, match="has not seen the sheet"):
        for _ in range(20):
            watch.now += 0.1
            watch.frame = Frame(watch.now - 1.05, None, "only 2 markers seen")
            pace(0.1, 10.0)
    # a new frame every cycle, none of which shows the sheet: stale after stale_s all the same
    watch = FakeWatch()
    pace = TrackingPace(watch, SCHED, stale_s=1.0)
    step(pace, watch, 0.1, 0.1, result(0.01))
    calls = 0
    with pytest.raises(RunStopped, match="has not seen the sheet for 1 s"):
        for calls in range(1, 40):
            watch.now += 0.1
            watch.frame = Frame(watch.now, None, "only 2 markers seen")
            pace(0.1, 10.0)
    assert 10 <= calls <= 11  # a cycle after 1.0 s without the sheet, not never


def test_a_creep_slower_than_min_rate_is_a_hold_and_times_out():
    """A sheet 0.197 behind (rate 0.03) is held, not crept along forever: max_hold_s
    then stops the run."""
    watch = FakeWatch()
    pace = TrackingPace(watch, SCHED, lag_tolerance=0.1, max_hold_s=1.0, min_rate=0.05)
    assert step(pace, watch, 0.1, 5.0, result(0.303)) == 0.0
    loose = TrackingPace(FakeWatch(), SCHED, lag_tolerance=0.1, min_rate=0.0)
    assert step(loose, loose.watch, 0.1, 5.0, result(0.303)) == pytest.approx(0.03)
    with pytest.raises(RunStopped, match="has not followed the schedule for 1 s"):
        for _ in range(20):
            step(pace, watch, 0.1, 5.0, result(0.303))
