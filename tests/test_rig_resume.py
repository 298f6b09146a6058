"""Resuming a run the journal says did not finish, on the lockstep bus (virtual clock, the
real dynamixel_sdk): the fold ends on the schedule's final lengths with no jump of the
command; a servo that rebooted mid-run (its multi-turn count lost) has its turn recovered
from the journal; a difference nothing explains is refused before anything moves."""
from __future__ import annotations

import numpy as np
import pytest

from stringfold.firmware_sim.control_table import baud_value_of
from stringfold.firmware_sim.lockstep import LockstepBus
from stringfold.firmware_sim.servo import Servo
from stringfold.rig import FoldRunner, MotorsBus, Reg, SafetyEnvelope, Winch
from stringfold.rig.errors import ResumeRefused
from stringfold.rig.journal import Journal
from stringfold.rig.resume import plan_resume, reconcile, resume_on
from stringfold.rig.rig_config import RigConfig
from stringfold.rig.run_session import rig_doc

BAUD = 1_000_000
#: the plan run twice as fast (half the cycles to compute), within the envelope's speed
SPEED = 2.0
ENVELOPE = SafetyEnvelope(max_reel_mm=30, max_speed_mm_s=12)


def _killed_run(journal, folder, record, bus, ids, stop_at_s):
    """A run of the plan (at :data:`SPEED`) that dies at the plan's ``stop_at_s`` with no end
    in the journal (its cycles committed until then); its run ID and reel per row."""
    sched = record.schedule
    runner = FoldRunner(bus, [Winch(i, k) for k, i in enumerate(ids)], ENVELOPE)
    reel = ENVELOPE.check(sched, runner.winches, speed_scale=SPEED)
    writer = journal.start_run(kind="run", port="lockstep", servo_ids=ids, plan_dir=folder,
                               baud=BAUD, winches=runner.winches,
                               rig_config=rig_doc(RigConfig(envelope=ENVELOPE), reel),
                               speed_scale=SPEED, control_hz=runner.control_hz)
    runner.prepare()
    runner.home()
    writer.update(winches=[{"servo_id": w.servo_id, "loop_index": w.loop_index,
                            "spool_radius_mm": w.spool_radius_mm,
                            "reel_in_positive": w.reel_in_positive,
                            "home_ticks": w.home_ticks} for w in runner.winches])

    def die(schedule_s, duration_s):  # the run's clock: the plan's time / SPEED
        if schedule_s * SPEED >= stop_at_s:
            raise SystemExit(9)

    with pytest.raises(SystemExit):
        runner.run(sched, sinks=[writer], progress=die, speed_scale=SPEED)
    return writer.run_id, reel


def _resume(journal, run_id, bus):
    plan = plan_resume(journal, run_id, port="lockstep")
    present = bus.sync_read(Reg.PRESENT_POSITION, num_retry=2)
    found = reconcile(plan.winches, plan.last_ticks, present, plan.tolerance_mm)
    writer, log = resume_on(journal, plan, bus, found, hold=True)
    return plan, found, writer, log


def _servos(ids, initial_position=None):
    """The bus's servos; ``initial_position``: servo ID -> ticks at power-up (else 2048)."""
    at = initial_position or {}
    return [Servo(i, baud_rate=baud_value_of(BAUD), return_delay=0,
                  initial_position=at.get(i, 2048)) for i in ids]


@pytest.mark.slow  # the plan fixture takes ~8 s (shared with the other plan tests)
def test_a_run_stopped_at_40_percent_resumes_onto_the_schedule_and_ends_on_its_lengths(
        small_plan, tmp_path):
    _, record, folder = small_plan
    ids = list(range(1, record.schedule.lengths.shape[1] + 1))
    stop_s = 0.4 * float(record.schedule.time_s[-1])
    sim = LockstepBus(_servos(ids))
    bus = MotorsBus(sim.port_handler(), ids, baud=BAUD, time_source=sim.clock)
    with Journal(tmp_path / "j.sqlite") as journal, sim, bus:
        first, reel = _killed_run(journal, folder, record, bus, ids, stop_s)
        bus.connect()
        plan, found, writer, log = _resume(journal, first, bus)
        assert [f.turns_lost for f in found] == [0] * len(ids)
        assert plan.schedule_s == pytest.approx(stop_s, abs=0.3)
        # every thread ends within 0.5 mm of the schedule's final reel, and holds it
        assert log.completed and log.holding
        np.testing.assert_allclose(log.present_mm[-1], reel[-1], atol=0.5)
        assert all(sim.servo(i).torque_on for i in ids)
        # no jump: the first command is where the threads stood, no step above the speed
        step = ENVELOPE.max_speed_mm_s / 100 * 1.01  # mm per 10 ms cycle at the envelope's speed
        np.testing.assert_allclose(log.commanded_mm[0], [f.present_mm for f in found], atol=step)
        assert np.abs(np.diff(log.commanded_mm, axis=0)).max() <= step
        # the journal: the resume continues the first run, which is no longer open
        run = journal.run(writer.run_id)
        assert (run["kind"], run["parent_id"], run["outcome"]) == ("resume", first, "completed")
        assert [(r["id"], r["state"]) for r in journal.open_runs("lockstep", ids)] == [
            (writer.run_id, "holding")]
        with pytest.raises(ResumeRefused, match="holding its threads"):
            plan_resume(journal, writer.run_id)
        with pytest.raises(ResumeRefused, match=f"run {first} was continued by run {writer.run_id}"):
            plan_resume(journal, first)


@pytest.mark.slow
def test_a_servo_that_rebooted_mid_run_has_its_turn_recovered_from_the_journal(
        small_plan, tmp_path):
    _, record, folder = small_plan
    sched = record.schedule
    ids = list(range(1, sched.lengths.shape[1] + 1))
    stop_s = 0.6 * float(sched.time_s[-1])
    # the winch that reels most starts half its reel at the stop below the turn's end
    k = int(np.argmax(sched.lengths[0] - sched.lengths[-1]))
    at_stop = float(np.interp(stop_s, sched.time_s, sched.lengths[0, k] - sched.lengths[:, k]))
    start = 4096 - round(0.5 * at_stop * Winch(1, 0).ticks_per_mm)
    sim = LockstepBus(_servos(ids, {ids[k]: start}))
    bus = MotorsBus(sim.port_handler(), ids, baud=BAUD, time_source=sim.clock)
    with Journal(tmp_path / "j.sqlite") as journal, sim, bus:
        first, reel = _killed_run(journal, folder, record, bus, ids, stop_s)
        bus.connect()
        assert bus.read(Reg.PRESENT_POSITION, ids[k]) > 4096
        sim.servo(ids[k]).reboot(sim.clock.now())  # power lost: the multi-turn count with it
        assert bus.read(Reg.PRESENT_POSITION, ids[k]) < 4096
        plan, found, writer, log = _resume(journal, first, bus)
        assert [f.turns_lost for f in found] == [-1 if j == k else 0 for j in range(len(ids))]
        assert "multi-turn count was lost" in found[k].message()
        assert abs(found[k].off_mm) < 0.5  # where the journal left it, once the turn is back
        assert [e["kind"] for e in journal.events(writer.run_id)].count("turn recovered") == 1
        np.testing.assert_allclose(log.present_mm[-1], reel[-1], atol=0.5)


def test_a_difference_no_whole_turn_explains_is_refused():
    w = [Winch(1, 0, home_ticks=2048)]
    quarter = 1024  # a quarter turn: 15.7 mm on a 10 mm spool
    with pytest.raises(ResumeRefused, match=r"servo 1: 15\.71 mm off .* --abandon"):
        reconcile(w, {1: 3000.0}, {1: 3000 + quarter}, tolerance_mm=3.0)
    ok = reconcile(w, {1: 5000.0}, {1: 5000 - 4096 + 20}, tolerance_mm=3.0)[0]
    assert ok.turns_lost == -1 and ok.home_ticks == 2048 - 4096
    assert ok.present_mm == pytest.approx(w[0].reel_for(5020), abs=1e-9)
    # a whole turn off, but not where a reboot leaves a servo (within one turn): refused
    with pytest.raises(ResumeRefused):
        reconcile(w, {1: 9200.0}, {1: 9200 - 4096}, tolerance_mm=3.0)
