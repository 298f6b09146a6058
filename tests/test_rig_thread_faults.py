"""Thread faults while running, on the lockstep bus (virtual clock): a thread that breaks
stops the run within 0.5 s naming it (on this file's plant and on the emulated rig's
winch plant), a thread that goes slack where the plan pulls stops it naming it, a thread
that never pulls or pulls about the current resolution never does, and the servos end
safe.

The plant is this file's: each thread pulls ``base_n + k * reeled`` (a sheet resisting the
fold) until the test breaks it (tension 0 at once), so the moment of the fault is known in
bus time. The slack cases feed the pure per-cycle check."""
from __future__ import annotations

import numpy as np
import pytest

from stringfold.firmware_sim.control_table import Item
from stringfold.firmware_sim.lockstep import LockstepBus
from stringfold.firmware_sim.plant import Plant
from stringfold.planner.plan.schedules import Schedule
from stringfold.rig import FoldRunner, MotorsBus, RunStopped, SafetyEnvelope, Winch
from stringfold.rig.cycle_check import Command, CycleCheck, CycleRead, Fault
from stringfold.rig.monitor import Monitor

BAUD = 1_000_000
IDS = [1, 2]
R_MM = 10.0


class PullingThreads(Plant):
    """Threads pulling ``base_n + k_n_mm * reeled`` N; :meth:`break_at` (bus time, s) makes
    one break."""

    period_s = 0.005

    def __init__(self, base_n: float = 1.5, k_n_mm: float = 0.15):
        super().__init__()
        self.base_n, self.k = base_n, k_n_mm
        self.angle0: dict[int, float] = {}
        self.breaks: dict[int, float] = {}

    def break_at(self, sid: int, t: float) -> None:
        self.breaks[sid] = t

    def tension_n(self, sid: int, angle: float, t: float) -> float:
        reeled = (angle - self.angle0.setdefault(sid, angle)) * R_MM
        tension = max(0.0, self.base_n + self.k * reeled)
        if sid in self.breaks and t >= self.breaks[sid]:
            return 0.0
        return tension

    def load_torque(self, sid, angle, velocity, t):
        return -self.tension_n(sid, angle, t) * R_MM / 1000


def _sched(reel_mm=(10.0, 10.0), duration=4.0) -> Schedule:
    t = np.linspace(0, 1, 9)
    reel = np.asarray(reel_mm, dtype=float)
    return Schedule("per-loop", t, t * duration, 100 - t[:, None] * reel[None, :], np.arange(2))


def _run(plant, fault=None, **kw):
    """Prepare, home, run; ``fault(plant, run_start_bus_s)`` before the run. Returns (log or
    the RunStopped, run start in bus time, torque per servo after)."""
    sim = LockstepBus.from_ids(IDS, baud=BAUD, return_delay=0, plant=plant)
    bus = MotorsBus(sim.port_handler(), IDS, baud=BAUD, time_source=sim.clock)
    with sim, bus:
        runner = FoldRunner(bus, [Winch(i, k, R_MM) for k, i in enumerate(IDS)],
                            SafetyEnvelope(max_reel_mm=40, max_speed_mm_s=5), **kw)
        runner.prepare()
        runner.home()
        start = sim.clock.now()
        if fault is not None:
            fault(plant, start)
        try:
            out = runner.run(_sched())
        except RunStopped as exc:
            out = exc
        safe = [not sim.servo(i).torque_on and abs(sim.servo(i).get(Item.GOAL_POSITION) -
                                                    sim.servo(i).get(Item.PRESENT_POSITION)) <= 1
                for i in IDS]
        return out, start, safe


def test_a_broken_thread_stops_the_run_within_half_a_second_naming_it():
    out, start, safe = _run(PullingThreads(), lambda p, t0: p.break_at(2, t0 + 1.5))
    assert isinstance(out, RunStopped), "the run went on with a broken thread"
    assert out.servo_ids == [2] and all(safe)
    assert "thread L2 (servo 2, winch 2)" in out.reason and "broken thread" in out.reason
    stopped_s = out.run_log.time_s[-1]  # s since the run's start, bus time
    assert 1.5 < stopped_s < 1.5 + 0.5
    # until the break both threads read their tension from current (about 1.5-2 N)
    assert np.nanmax(out.run_log.current_ma[:, 1]) > 5


def _judge(check, tension_n, reel_mm_s=2.5, planned_n=None, seconds=3.0):
    """Feed ``check`` cycles at 100 Hz of a winch reeling ``reel_mm_s`` whose thread reads
    ``tension_n(t)`` (N); the first faulty verdict and its time, or the last and None."""
    w = check.winches
    watch, verdict = check.start(), None
    for k in range(1, int(seconds * 100)):
        t = 0.01 * k
        reel = np.full(len(w), reel_mm_s * t)
        mons = {x.servo_id: Monitor(1, 0, 10, round(x.current_ma_for(tension_n(t)) / 2.69),
                                    x.ticks_for(reel[j])) for j, x in enumerate(w)}
        planned = None if planned_n is None else np.full(len(w), planned_n)
        verdict = check.check(CycleRead(mons), watch, Command(reel, t, planned))
        if not verdict.ok:
            return verdict, t
        watch = verdict.watch
    return verdict, None


def test_a_thread_that_goes_slack_where_the_plan_pulls_stops_the_run_naming_it():
    check = CycleCheck([Winch(1, 0, R_MM, home_ticks=0)], [True], thread_names=["L7"])

    def slipping(t):  # pulls 2 N, then from 0.5 s lets go over half a second
        return 2.0 * float(np.clip(1 - (t - 0.5) / 0.5, 0, 1))

    verdict, at = _judge(check, slipping, planned_n=3.0)
    assert verdict.fault is Fault.SLACK_THREAD and verdict.servo_ids == (1,)
    assert verdict.message.startswith("thread L7 (servo 1, winch 1)") and "slack thread" in \
        verdict.message and "where the plan pulls 3.00 N" in verdict.message
    # stopped once the winch reeled slack_after_mm (3 mm at 2.5 mm/s) at no tension
    assert 0.95 + 1.2 - 0.05 < at < 1.0 + 1.2 + 0.05
    # without the plan's tension a light thread reading nothing is not judged slack
    assert _judge(check, slipping)[0].ok
    # nor where the plan lets the thread go slack
    assert _judge(check, slipping, planned_n=0.1)[0].ok


def test_threads_that_pull_throughout_or_never_pull_complete_the_run():
    for plant in (PullingThreads(), PullingThreads(base_n=0.0, k_n_mm=0.0)):
        out, _, safe = _run(plant)
        assert not isinstance(out, RunStopped), out
        assert out.completed and all(safe)


def test_a_servo_without_current_sensing_or_a_light_thread_is_not_judged():
    w = [Winch(1, 0, R_MM, home_ticks=0), Winch(2, 1, R_MM, home_ticks=0)]
    # after the slack take-up (taut at the start) a thread the plan pulls but reads nothing
    taut = CycleCheck(w, [True, True], taut_at_start=True, thread_names=["A", "B"])
    verdict, _ = _judge(taut, lambda t: 0.0, planned_n=3.0)
    assert verdict.fault is Fault.SLACK_THREAD and verdict.message.startswith(
        "thread A (servo 1, winch 1): its tension (taut (taken up) before")
    # an XL430 (no current sensing) is not judged
    assert _judge(CycleCheck(w, [False, False], taut_at_start=True), lambda t: 0.0,
                  planned_n=3.0)[0].ok
    # a thread flickering about the current resolution (0-2 units: 0-0.96 N) never arms
    flicker = CycleCheck(w, [True, True])
    assert _judge(flicker, lambda t: 0.96 if int(t * 20) % 2 else 0.0)[0].ok


def test_with_the_plan_s_tension_a_thread_is_judged_where_the_plan_pulls():
    w = [Winch(1, 0, R_MM, home_ticks=0)]
    units = round(2.0 * R_MM / w[0].kt_nm_per_a / 2.69)  # about 2 N of tension
    check = CycleCheck(w, [True])

    def run(planned_n, reel_step_mm):
        watch, verdict = check.start(), None
        for k in range(1, 100):
            reel = np.array([reel_step_mm * k])
            current = units if k < 20 else 0  # the thread breaks at 0.2 s
            mon = Monitor(1, 0, 10, current, round(reel[0] * w[0].ticks_per_mm))
            verdict = check.check(CycleRead({1: mon}), watch,
                                  Command(reel, 0.01 * k, np.array([planned_n])))
            if not verdict.ok:
                return verdict, 0.01 * k
            watch = verdict.watch
        return verdict, None

    # the schedule holds (a pause) but the plan says the thread pulls 3 N: a break
    verdict, at = run(3.0, 0.0)
    assert verdict.fault is Fault.BROKEN_THREAD and 0.2 < at <= 0.2 + 0.25
    assert verdict.tension_n[0] == 0.0
    # the plan lets this thread go slack there: reeling in without tension is no fault
    assert run(0.0, 0.025)[0].ok


@pytest.mark.slow
def test_a_thread_broken_on_the_emulated_rig_stops_the_fold_within_half_a_second(small_plan):
    from stringfold.firmware_sim.faults import FaultSchedule
    from stringfold.firmware_sim.winch_plant import WinchSettings, plant_from_plan

    _, record, folder = small_plan
    sched = record.schedule
    ids = list(range(1, sched.lengths.shape[1] + 1))
    plant = plant_from_plan(folder, ids, WinchSettings(period_s=0.1))
    broke = []
    with LockstepBus.from_ids(ids, baud=BAUD, plant=plant) as sim, \
            MotorsBus(sim.port_handler(), ids, baud=BAUD, time_source=sim.clock) as bus:

        def progress(elapsed_s, duration_s):  # thread L4 breaks 40% into the fold
            if not broke and elapsed_s >= 0.4 * duration_s:
                broke.append(elapsed_s)
                plant.faults = FaultSchedule.from_dict({"events": [
                    {"type": "broken_thread", "servo": 4, "at_s": sim.clock.now()}]})

        runner = FoldRunner(bus, [Winch(i, k) for k, i in enumerate(ids)],
                            SafetyEnvelope(max_reel_mm=30, max_speed_mm_s=6))
        runner.prepare()
        runner.home()
        with pytest.raises(RunStopped) as exc:
            runner.run(sched, progress=progress)
        assert all(not sim.servo(i).torque_on for i in ids)
    assert exc.value.servo_ids == [4] and "thread L4 (servo 4, winch 4)" in exc.value.reason
    assert "broken thread" in exc.value.reason
    stopped_s = exc.value.run_log.time_s[-1]
    assert broke[0] < stopped_s < broke[0] + 0.5  # bus time
