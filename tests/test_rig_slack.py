"""Slack take-up on the lockstep bus (virtual clock): threads rigged slack are reeled in at
a low current until taut, that is the schedule's home, a thread that never tightens stops
the take-up naming it, and every stop leaves the servos safe.

The plant is this file's: each thread hangs ``slack_mm`` slack, then acts as a stiff spring
(no sheet), so where it tightens is known exactly."""
from __future__ import annotations

import math

import numpy as np
import pytest

from stringfold.firmware_sim.control_table import Item
from stringfold.firmware_sim.lockstep import LockstepBus
from stringfold.firmware_sim.plant import Plant
from stringfold.planner.plan.schedules import Schedule
from stringfold.rig import FoldRunner, MotorsBus, RigInputError, SafetyEnvelope, Winch
from stringfold.rig.slack import SlackError, SlackSettings, take_up_slack

BAUD = 1_000_000
RADIUS_MM = 10.0


class SlackThreads(Plant):
    """Servo ``sid``'s thread: slack for its first ``slack_mm[sid]`` mm reeled in (no load),
    then a spring of ``k_n_mm`` N/mm pulling against reeling in (None: never tightens)."""

    period_s = 0.005

    def __init__(self, slack_mm: dict, k_n_mm: float = 1.0, radius_mm: float = RADIUS_MM):
        super().__init__()
        self.slack_mm, self.k, self.r = dict(slack_mm), k_n_mm, radius_mm
        self.angle0: dict[int, float] = {}

    def reeled_mm(self, sid: int, angle: float) -> float:
        return (angle - self.angle0.setdefault(sid, angle)) * self.r

    def tension_n(self, sid: int, angle: float) -> float:
        slack = self.slack_mm.get(sid)
        x = self.reeled_mm(sid, angle) - (math.inf if slack is None else slack)
        return self.k * x if x > 0 else 0.0

    def load_torque(self, sid, angle, velocity, t):
        return -self.tension_n(sid, angle) * self.r / 1000  # N m, against reeling in


def _sched(reel_mm, duration: float = 2.0) -> Schedule:
    t = np.linspace(0, 1, 5)
    reel = np.asarray(reel_mm, dtype=float)
    return Schedule("per-loop", t, t * duration, 100 - t[:, None] * reel[None, :],
                    np.arange(len(reel)))


def _rig(ids, plant):
    sim = LockstepBus.from_ids(ids, baud=BAUD, return_delay=0, plant=plant)
    bus = MotorsBus(sim.port_handler(), ids, baud=BAUD, time_source=sim.clock)
    return sim, bus


def test_take_up_reels_each_thread_until_taut_and_the_schedule_counts_from_there():
    ids = [1, 2]
    plant = SlackThreads({1: 4.0, 2: 9.0})
    sim, bus = _rig(ids, plant)
    with sim, bus:
        winches = [Winch(i, k, RADIUS_MM) for k, i in enumerate(ids)]
        runner = FoldRunner(bus, winches, SafetyEnvelope(max_reel_mm=40, max_speed_mm_s=5))
        runner.prepare()
        homes = runner.home()
        t0 = sim.clock.now()
        result = take_up_slack(bus, runner.winches, runner.envelope, time_source=sim.clock,
                               settings=SlackSettings(speed_mm_s=3.0))
        took_s = sim.clock.now() - t0
        # each thread's slack taken up: it stops at the edge of taut (the spring's 1 N/mm
        # reads the taut tension, 0.3 N, a few tenths of a mm past it)
        for i, slack in zip(ids, (4.0, 9.0)):
            assert slack < result[i].taken_up_mm < slack + 0.4
        assert all(r.tension_n > 0 for r in result.values())
        # the new home is the taut position, so the schedule reels from there
        for w in runner.winches:
            assert w.home_ticks == result[w.servo_id].taut_ticks != homes[w.servo_id]
        # in bus time: the longer slack at 3 mm/s, then back 1 mm and in again at 3/8 mm/s
        assert took_s < 9.0 / 3.0 + 5.0
        # tension when taut stays low: below the take-up's current (about 2 x 0.3 N)
        for i in ids:
            angle = sim.servo(i).shaft_state()[0]
            assert plant.tension_n(i, angle) < 2.0
        # goal current is back at the envelope's limit for the run
        for i in ids:
            assert sim.servo(i).get(Item.GOAL_CURRENT) == sim.servo(i).get(Item.CURRENT_LIMIT)
        log = runner.run(_sched([2.0, 3.0]))
        assert log.completed
        # the run's reel counts from the taut point: the log ends at the schedule's reel,
        # and each thread was reeled the take-up plus the schedule in all
        np.testing.assert_allclose(log.present_mm[-1], [2.0, 3.0], atol=0.05)
        for i, reel in zip(ids, (2.0, 3.0)):
            total = plant.reeled_mm(i, sim.servo(i).shaft_state()[0])
            assert total == pytest.approx(result[i].taken_up_mm + reel, abs=0.05)


def _prepared(ids, plant, envelope):
    sim, bus = _rig(ids, plant)
    runner = FoldRunner(bus, [Winch(i, k, RADIUS_MM) for k, i in enumerate(ids)], envelope)
    return sim, bus, runner


def test_a_thread_that_never_tightens_stops_the_take_up_naming_it_and_the_servos_are_safe():
    ids = [1, 2]
    plant = SlackThreads({1: 2.0, 2: None})  # servo 2's thread is tied to nothing
    sim, bus, runner = _prepared(ids, plant, SafetyEnvelope(max_reel_mm=40, max_speed_mm_s=5))
    with sim, bus:
        runner.prepare()
        runner.home()
        with pytest.raises(SlackError, match=r"servo 2 \(winch 2, thread L2\): no tension after "
                                             r"reeling 12 mm") as exc:
            take_up_slack(bus, runner.winches, runner.envelope, max_mm=12.0, speed_mm_s=4.0)
        assert exc.value.servo_ids == [2] and exc.value.exit_code == 4
        for i in ids:
            s = sim.servo(i)
            assert not s.torque_on
            assert abs(s.get(Item.GOAL_POSITION) - s.get(Item.PRESENT_POSITION)) <= 1
        # bounded: it reeled no more than max_mm
        assert plant.reeled_mm(2, sim.servo(2).shaft_state()[0]) <= 12.0 + 0.05


def test_take_up_outside_the_envelope_is_refused_before_anything_moves():
    ids = [1]
    plant = SlackThreads({1: 2.0})
    sim, bus, runner = _prepared(ids, plant, SafetyEnvelope(max_reel_mm=10, max_speed_mm_s=5))
    with sim, bus:
        runner.prepare()
        runner.home()
        before = sim.servo(1).get(Item.PRESENT_POSITION)
        with pytest.raises(RigInputError, match="speed_mm_s = 8 mm/s is beyond the envelope's "
                                                "max_speed_mm_s = 5 mm/s"):
            take_up_slack(bus, runner.winches, runner.envelope, speed_mm_s=8.0)
        with pytest.raises(RigInputError, match="max_mm = 30 mm is beyond the envelope's "
                                                "max_reel_mm = 10 mm"):
            take_up_slack(bus, runner.winches, runner.envelope)  # the default reach, 30 mm
        with pytest.raises(RigInputError, match="current_ma = 500 mA is beyond"):
            take_up_slack(bus, runner.winches, runner.envelope, max_mm=5, current_ma=500)
        assert sim.servo(1).get(Item.PRESENT_POSITION) == before
        assert sim.servo(1).get(Item.GOAL_POSITION) == before


def test_an_xl430_winch_is_refused_before_anything_moves():
    from stringfold.firmware_sim.control_table import Model as SimModel

    sim = LockstepBus.from_ids([1], SimModel.XL430_W250, baud=BAUD, return_delay=0)
    bus = MotorsBus(sim.port_handler(), [1], baud=BAUD, time_source=sim.clock)
    with sim, bus:
        # allowed its stall tension at prepare: the take-up itself refuses it
        envelope = SafetyEnvelope(max_reel_mm=40, max_tension_n=200)
        runner = FoldRunner(bus, [Winch(1, 0)], envelope)
        runner.prepare()
        runner.home()
        before = sim.servo(1).get(Item.PRESENT_POSITION)
        with pytest.raises(RigInputError, match=r"servo 1 \(winch 1, thread L1\) is an "
                                                r"XL430-W250 without a current limit"):
            take_up_slack(bus, runner.winches, runner.envelope)
        assert sim.servo(1).get(Item.PRESENT_POSITION) == before and not sim.servo(1).torque_on


@pytest.mark.slow
def test_take_up_removes_the_emulated_rig_s_slack_and_the_fold_reaches_the_target(small_plan):
    from stringfold.firmware_sim.winch_plant import WinchSettings, plant_from_plan
    from stringfold.planner import hausdorff_rel

    plan, record, folder = small_plan
    sched = record.schedule
    ids = list(range(1, sched.lengths.shape[1] + 1))
    slack = tuple(float(x) for x in np.linspace(1.0, 3.0, len(ids)))  # mm, thread by thread
    plant = plant_from_plan(folder, ids, WinchSettings(period_s=0.1, slack_mm=slack))
    with LockstepBus.from_ids(ids, baud=BAUD, plant=plant) as sim, \
            MotorsBus(sim.port_handler(), ids, baud=BAUD, time_source=sim.clock) as bus:
        runner = FoldRunner(bus, [Winch(i, k) for k, i in enumerate(ids)],
                            SafetyEnvelope(max_reel_mm=30, max_speed_mm_s=6))
        runner.prepare()
        runner.home()
        result = take_up_slack(bus, runner.winches, runner.envelope)
        taken = plant.snapshot()["slack_taken_up_mm"]
        log = runner.run(sched, loop_names=record.doc["schedule"]["loops"])
        sim.clock.sleep(0.5)  # the sheet settles under the held winches
        snap = plant.snapshot()
    # every thread's slack was taken up, and it reeled at most 0.3 mm into the sheet (to read
    # the taut tension, 0.3 N, the sheet gives a little)
    np.testing.assert_allclose(taken, slack, atol=0.05)
    assert [result[i].taken_up_mm for i in ids] == pytest.approx(slack, abs=0.3)
    # the schedule reeled from there: its reel on top of the take-up, the sheet folded
    reel = sched.lengths[0] - sched.lengths[-1]
    assert log.completed
    into_sheet = np.array([result[i].taken_up_mm for i in ids]) - np.array(slack)
    np.testing.assert_allclose(snap["reeled_mm"], reel + into_sheet, atol=0.2)
    assert hausdorff_rel(plan.motion.vertices[-1], snap["vertices"], plan.pattern.diagonal) < 0.05


def test_rig_json_sets_the_take_up_and_names_a_bad_key():
    from stringfold.rig.rig_config import RigConfigError, config_from_dict

    cfg = config_from_dict({"slack": {"max_mm": 12, "speed_mm_s": 1.5, "taut_tension_n": 0.5,
                                      "back_off_mm": 0.8}})
    assert (cfg.slack.max_mm, cfg.slack.speed_mm_s, cfg.slack.taut_tension_n,
            cfg.slack.back_off_mm) == (12, 1.5, 0.5, 0.8)
    with pytest.raises(RigConfigError, match=r"rig\.json: slack\.speed_mm_s"):
        config_from_dict({"slack": {"speed_mm_s": 0}}, "rig.json")
    with pytest.raises(RigConfigError, match="rig.json: slack: Additional properties"):
        config_from_dict({"slack": {"max_tension": 3}}, "rig.json")


class HeldTaut(SlackThreads):
    """Once tight, the thread stays under tension when its winch pays back out: the sheet
    follows it (other threads pull the sheet after), as on a sheet with many threads."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.tight: set[int] = set()

    def tension_n(self, sid, angle):
        spring = super().tension_n(sid, angle)
        if spring > 0:
            self.tight.add(sid)
        return max(spring, 0.5) if sid in self.tight else spring


def test_a_thread_the_sheet_keeps_taut_after_the_back_off_still_ends_its_take_up():
    """Many threads on one sheet: a winch that pays back out may not see its thread let
    go. The take-up waits let_go_s, then comes in slowly from there (it was 31 s of
    waiting and 'did not end in time' on a 10-thread plan)."""
    ids = [1, 2]
    plant = HeldTaut({1: 4.0, 2: 6.0})
    sim, bus = _rig(ids, plant)
    with sim, bus:
        winches = [Winch(i, k, RADIUS_MM) for k, i in enumerate(ids)]
        runner = FoldRunner(bus, winches, SafetyEnvelope(max_reel_mm=40, max_speed_mm_s=5))
        runner.prepare()
        runner.home()
        t0 = sim.clock.now()
        settings = SlackSettings(speed_mm_s=3.0)
        result = take_up_slack(bus, runner.winches, runner.envelope, time_source=sim.clock,
                               settings=settings)
        assert sim.clock.now() - t0 < 8.0  # s of bus time: 6 mm at 3 mm/s, let_go_s, back
        for i, slack in zip(ids, (4.0, 6.0)):  # taut there: at most the back-off short
            assert slack - settings.back_off_mm - 0.05 < result[i].taken_up_mm < slack + 0.4
        assert all(sim.servo(i).torque_on for i in ids)
