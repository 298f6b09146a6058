"""FoldRunner on emulated servos: every stop path leaves the servos torque-off.

The emulator (firmware_sim) is the hardware: the lockstep bus, on its virtual clock, so a
run and where a fault lands in it are the same on an idle or a loaded machine. Faults are
injected through its servo objects from the run's progress callback, so they happen at a
known point of the run. One run on the pty bus and the wall clock (the path of a real rig)
is kept, marked ``realtime``.
"""
from __future__ import annotations

import dynamixel_sdk  # noqa: F401 (a required dependency: fail loudly without it)
import numpy as np
import pytest

from stringfold.firmware_sim.bus import SimBus
from stringfold.firmware_sim.lockstep import LockstepBus
from stringfold.firmware_sim.control_table import Item
from stringfold.firmware_sim.control_table import Model as SimModel
from stringfold.planner.plan.schedules import Schedule
from stringfold.rig import (
    EnvelopeError,
    FoldRunner,
    GeometryError,
    MotorsBus,
    RunStopped,
    SafetyEnvelope,
    Winch,
)

BAUD = 1_000_000
IDS = [1, 2, 3]


def _sched(reel_mm, duration=3.0, rows=13, rigged=200.0):
    t = np.linspace(0, 1, rows)
    L = rigged - t[:, None] * np.asarray(reel_mm, dtype=float)[None, :]
    return Schedule("per-loop", t, t * duration, L, np.arange(len(reel_mm)))


def lockstep(ids, model=SimModel.XM430_W350, **kw):
    """(sim, bus): a lockstep bus of ``ids`` and a MotorsBus on its wire and clock."""
    sim = LockstepBus.from_ids(ids, model, baud=BAUD, return_delay=0, **kw)
    return sim, MotorsBus(sim.port_handler(), ids, baud=BAUD, time_source=sim.clock)


@pytest.fixture
def rig():
    """(sim, bus, runner) with three XM430 winches, prepared and homed (lockstep bus)."""
    sim, bus = lockstep(IDS)
    with sim, bus:
        runner = FoldRunner(bus, [Winch(i, k) for k, i in enumerate(IDS)],
                            SafetyEnvelope(max_reel_mm=100, max_speed_mm_s=40), control_hz=20)
        runner.prepare()
        runner.home()
        yield sim, bus, runner


def _state(sim):
    return {i: (sim.servo(i).torque_on, sim.servo(i).get(Item.GOAL_POSITION),
                sim.servo(i).get(Item.PRESENT_POSITION)) for i in IDS}


def _all_safe(sim, ids=IDS, ticks=1):
    """Torque off and goal = present."""
    st = _state(sim)
    for i in ids:
        torque, goal, present = st[i]
        assert not torque, f"servo {i} torque on"
        assert abs(goal - present) <= ticks, f"servo {i}: goal {goal} present {present}"


def _at(t_s, action):
    """A progress callback that runs ``action`` once, at ``t_s`` into the run."""
    done = []

    def progress(elapsed, duration):
        if elapsed >= t_s and not done:
            done.append(elapsed)
            action()

    return progress


def test_prepare_sets_mode_limits_and_the_monitor_block(rig):
    sim, bus, runner = rig
    s = sim.servo(2)
    assert s.get(Item.OPERATING_MODE) == 5 and s.torque_on
    # the default current limit is derived from the 15 N tension limit on a 10 mm spool:
    # 15 N x 10 mm / 1.78 N m/A = 84 mA, 31 units of 2.69 mA (it was 1000 mA: 178 N)
    assert s.get(Item.CURRENT_LIMIT) == s.get(Item.GOAL_CURRENT) == 31
    assert s.get(Item.PROFILE_VELOCITY) == int(40 / (2 * np.pi * 10) * 60 / 0.229)
    assert [w.home_ticks for w in runner.winches] == [2048] * 3
    raw = bus.sync_read_bytes(224, 9, [2], num_retry=3)[2]
    assert raw[0] == 1 and raw[1] == 0 and int.from_bytes(raw[5:9], "little") == 2048
    assert s.get(Item.BUS_WATCHDOG) == 0  # set for runs only


def test_a_run_tracks_the_schedule_and_ends_torque_off(rig):
    sim, _bus, runner = rig
    log = runner.run(_sched([20.0, 30.0, -2.0]))
    assert log.completed and log.stop_reason == "completed"
    assert log.max_tracking_error_mm.max() < 2.0
    np.testing.assert_allclose(log.present_mm[-1], [20.0, 30.0, -2.0], atol=0.1)
    assert log.time_s[-1] >= 3.0 and log.commanded_mm.shape == (len(log.time_s), 3)
    _all_safe(sim)
    ticks = sim.servo(2).get(Item.PRESENT_POSITION) - 2048
    assert ticks == pytest.approx(30.0 * 4096 / (2 * np.pi * 10), abs=3)


def test_a_schedule_outside_the_envelope_is_refused_before_any_goal(rig):
    sim, _bus, runner = rig
    before = _state(sim)
    with pytest.raises(EnvelopeError, match=r"L2 \(servo 2\), row \d+ .*max_reel_mm = 100"):
        runner.run(_sched([20.0, 150.0, 0.0]))
    after = _state(sim)
    assert {i: after[i][1] for i in IDS} == {i: before[i][1] for i in IDS} == {i: 2048 for i in IDS}
    _all_safe(sim)
    assert runner.last_log.stop_reason.startswith("refused") and len(runner.last_log.time_s) == 0


def test_ctrl_c_mid_run_leaves_every_servo_held_and_torque_off(rig):
    sim, _bus, runner = rig

    def interrupt():
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        runner.run(_sched([20.0, 30.0, 10.0]), progress=_at(1.0, interrupt))
    _all_safe(sim)
    moved = _state(sim)[2][2] - 2048
    assert 0 < moved < 30.0 * 65.2  # stopped part way
    assert runner.last_log.stop_reason == "interrupted by the operator"


def test_an_overload_mid_run_stops_naming_the_servo_and_the_bits(rig):
    sim, _bus, runner = rig

    def overload():
        sim.servo(2).inject_hardware_error(0x20, sim.clock.now())

    with pytest.raises(RunStopped, match="servo 2: hardware error overload") as ei:
        runner.run(_sched([20.0, 30.0, 10.0]), progress=_at(1.0, overload))
    assert ei.value.servo_ids == [2]
    assert ei.value.run_log.time_s[-1] < 2.0 and not ei.value.run_log.completed
    _all_safe(sim, [1, 3])
    assert not sim.servo(2).torque_on


def test_an_unplugged_servo_stops_the_run_after_n_failed_cycles(rig):
    sim, _bus, runner = rig
    runner.max_comm_failures = 3

    def unplug():
        sim.servo(3).set_online(False, sim.clock.now())

    with pytest.raises(RunStopped, match=r"servo\(s\) 3 did not answer in 4 consecutive cycles"):
        runner.run(_sched([20.0, 30.0, 10.0]), progress=_at(0.5, unplug))
    log = runner.last_log
    assert np.isnan(log.present_mm[-4:, 2]).all() and not np.isnan(log.present_mm[:-4]).any()
    assert not np.isnan(log.present_mm[:, :2]).any()  # the others were still watched
    assert log.unreachable == [3]
    _all_safe(sim, [1, 2])


def test_a_reboot_mid_run_is_detected_and_asks_for_re_homing(rig):
    sim, bus, runner = rig
    # 80 mm on a 10 mm spool is 1.3 turns: the reboot loses a whole turn of count
    sched = _sched([80.0, 10.0, 10.0], duration=2.5)
    with pytest.raises(RunStopped, match=r"servo 1: present position jumped by -40[0-9][0-9] ticks .*"
                                         r"re-home") as ei:
        runner.run(sched, progress=_at(2.0, lambda: bus.reboot(1, num_retry=3)))
    assert ei.value.servo_ids == [1]
    _all_safe(sim)


def test_a_reboot_within_one_turn_is_found_as_torque_off(rig):
    sim, bus, runner = rig
    with pytest.raises(RunStopped, match=r"servo 2: torque found off .* re-home"):
        runner.run(_sched([20.0, 30.0, 10.0]), progress=_at(1.0, lambda: bus.reboot(2, num_retry=3)))
    _all_safe(sim)


def test_a_stalled_winch_stops_on_its_tracking_error():
    """A load beyond the current limit stalls the shaft: tracking error, then a stop."""
    from stringfold.firmware_sim.plant import ConstantLoadPlant

    sim, bus = lockstep([1, 2], plant=ConstantLoadPlant({2: -0.5}))
    with sim, bus:
        runner = FoldRunner(bus, [Winch(1, 0), Winch(2, 1)],
                            SafetyEnvelope(max_speed_mm_s=20, current_limit_ma=100),
                            tracking_tolerance_mm=2.0, tracking_grace_s=0.3)
        runner.prepare()
        runner.home()
        with pytest.raises(RunStopped, match=r"servo 2 \(winch 2\): .* mm off its command") as ei:
            runner.run(_sched([10.0, 20.0], duration=2.0))
        assert ei.value.servo_ids == [2]
        # stalled at the current limit (100 mA -> 37 units of 2.69 mA), the free one at ~0
        cur = np.abs(ei.value.run_log.current_ma)
        assert np.nanmax(cur[:, 1]) == pytest.approx(37 * 2.69, abs=3)
        assert np.nanmax(cur[:, 0]) < 5
        assert not sim.servo(1).torque_on and not sim.servo(2).torque_on


def test_a_servo_with_a_hardware_error_is_refused_by_prepare():
    sim, bus = lockstep([1, 2])
    with sim, bus:
        sim.servo(2).inject_hardware_error(0x04, sim.clock.now())
        runner = FoldRunner(bus, [Winch(1, 0), Winch(2, 1)], SafetyEnvelope())
        with pytest.raises(RunStopped, match="servo 2 .* hardware error overheating"):
            runner.prepare()
        with pytest.raises(ValueError, match="home"):
            runner.run(_sched([1.0, 1.0]))


def test_xl430_runs_in_extended_position_mode(caplog):
    """An XL430 has no current limit: refused at prepare (torque off) while its stall
    tension is beyond the envelope's, run in extended position mode once allowed."""
    sim, bus = lockstep([4], SimModel.XL430_W250)
    with sim, bus:
        with pytest.raises(GeometryError, match="no current limit"):
            FoldRunner(bus, [Winch(4, 0)], SafetyEnvelope()).prepare()
        assert not sim.servo(4).torque_on
        runner = FoldRunner(bus, [Winch(4, 0)], SafetyEnvelope(max_tension_n=200))
        runner.prepare()
        assert sim.servo(4).get(Item.OPERATING_MODE) == 4
        assert "no current limit" in caplog.text
        runner.home()
        log = runner.run(_sched([5.0], duration=1.0))
        assert log.completed and np.isnan(log.current_ma).all()
        assert abs(log.present_mm[-1, 0] - 5.0) < 0.1 and not sim.servo(4).torque_on


def test_a_shared_winch_schedule_drives_one_servo_per_winch():
    """Loops L1 and L2 share winch 1: its servo follows their common reel."""
    t = np.linspace(0, 1, 9)
    reel = np.column_stack([8 * t, 8 * t, 3 * t ** 2])
    sched = Schedule("shared-winch", t, 2.0 * t, 150 - reel, np.array([0, 0, 1]))
    sim, bus = lockstep([7, 9])
    with sim, bus:
        runner = FoldRunner(bus, [Winch(7, 0), Winch(9, 1, spool_radius_mm=5.0)],
                            SafetyEnvelope())
        runner.prepare()
        runner.home()
        log = runner.run(sched, loop_names=["L1", "L2", "L3"])
        assert log.completed and log.servo_ids == [7, 9]
        np.testing.assert_allclose(log.present_mm[-1], [8.0, 3.0], atol=0.05)
        turns = (sim.servo(9).get(Item.PRESENT_POSITION) - 2048) / 4096
        assert turns == pytest.approx(3.0 / (2 * np.pi * 5.0), abs=2e-3)  # its 5 mm spool


def test_a_stalled_host_trips_the_bus_watchdog_and_the_run_stops(rig):
    """The servos' Bus Watchdog is set during a run: when the host goes quiet for longer
    (here the progress callback blocks for 1.5 s of the bus's time), the servos' watchdogs
    expire (they stop and refuse goals), and the run stops on it when the host comes
    back."""
    sim, _bus, runner = rig
    seen = {}

    def stall():
        seen["watchdog"] = sim.servo(1).get(Item.BUS_WATCHDOG)
        sim.clock.sleep(1.5)

    with pytest.raises(RunStopped, match="servo 1: its bus watchdog expired"):
        runner.run(_sched([20.0, 30.0, 10.0]), progress=_at(0.5, stall))
    assert seen["watchdog"] == 50  # 1 s in 20 ms units
    _all_safe(sim)
    assert all(sim.servo(i).get(Item.BUS_WATCHDOG) == 0 for i in IDS)  # cleared


@pytest.mark.realtime
def test_on_the_wall_clock_over_a_pty_a_run_tracks_and_ends_torque_off():
    """Real time, kept on purpose: the path a real rig takes (a device path opened through
    pyserial, the run's waits on time.sleep, replies against the SDK's wall-clock
    timeouts). On a loaded machine a reply can come late; the rig retries it."""
    with SimBus.from_ids(IDS, baud=BAUD, return_delay=0) as sim, \
            MotorsBus(sim.device_path, IDS, baud=BAUD) as bus:
        runner = FoldRunner(bus, [Winch(i, k) for k, i in enumerate(IDS)],
                            SafetyEnvelope(max_reel_mm=100, max_speed_mm_s=40), control_hz=20)
        runner.prepare()
        runner.home()
        log = runner.run(_sched([20.0, 30.0, -2.0]))
        with sim.lock:
            torque = [sim.servo(i).torque_on for i in IDS]
    assert log.completed and not any(torque)
    np.testing.assert_allclose(log.present_mm[-1], [20.0, 30.0, -2.0], atol=0.1)
