"""The control loop near the wire's limit (issue 11, items 5 and 6), on the lockstep bus:
Fast Sync Read where the firmware has it (plain Sync Read for the whole bus otherwise),
absolute deadlines (N cycles take N / rate of virtual time; an overrun is counted and the
grid kept), the rate warning, Return Delay Time set to 0, the USB latency-timer warning."""
from __future__ import annotations

import logging

import numpy as np
import pytest
from types import SimpleNamespace

from stringfold.firmware_sim.control_table import Item
from stringfold.firmware_sim.faults import CommFault, FaultSchedule
from stringfold.firmware_sim.lockstep import LockstepBus
from stringfold.rig import CommError, FoldRunner, MotorsBus, SafetyEnvelope, Winch
from stringfold.rig.bus_groups import ReadKind
from stringfold.rig.link_budget import LinkBudget
from stringfold.rig.monitor import MONITOR_SIZE, read_monitors
from stringfold.rig.usb_latency import check_latency_timer

IDS = [1, 2, 3]
FAST, SYNC = 0x8A, 0x82


def _sched(reel_mm, duration=1.0, rows=11, rigged=200.0):
    t = np.linspace(0.0, duration, rows)
    reel = np.outer(t / duration, reel_mm)
    return SimpleNamespace(time_s=t, lengths=rigged - reel, winch=np.arange(len(reel_mm)))


def _sniff(port):
    """Record the instruction byte of every packet the host writes."""
    seen = []
    write = port.writePort

    def writePort(packet):  # noqa: N802 (the SDK's name)
        if len(packet) > 7:
            seen.append(packet[7])
        return write(packet)

    port.writePort = writePort
    return seen


def _runner(sim, baud, control_hz=100.0, ids=IDS):
    port = sim.port_handler()
    seen = _sniff(port)
    bus = MotorsBus(port, ids, baud=baud, time_source=sim.clock).connect()
    runner = FoldRunner(bus, [Winch(i, k) for k, i in enumerate(ids)],
                        SafetyEnvelope(max_reel_mm=100, max_speed_mm_s=40), control_hz=control_hz)
    return bus, runner, seen


def test_the_loop_uses_fast_sync_read_and_n_cycles_take_n_over_rate(caplog):
    caplog.set_level(logging.INFO, logger="stringfold.rig")
    with LockstepBus.from_ids(IDS, baud=1_000_000) as sim:
        bus, runner, seen = _runner(sim, 1_000_000)
        runner.prepare()
        runner.home()
        seen.clear()
        t0 = sim.clock.now()
        log = runner.run(_sched([5.0, 8.0, -1.0]))
    assert runner.read_kind is ReadKind.FAST_SYNC
    assert "Fast Sync Read (0x8A)" in caplog.text
    assert FAST in seen and SYNC not in seen[:len(log.time_s)]
    assert log.completed and log.overruns == 0 and log.control_hz == 100
    n = len(log.time_s)
    np.testing.assert_allclose(log.time_s, np.arange(n) / 100.0, atol=1e-9)
    # the run's virtual time is its cycles on the grid (plus the safe stop afterwards)
    assert sim.clock.now() - t0 >= (n - 1) / 100.0
    np.testing.assert_allclose(log.present_mm[-1], [5.0, 8.0, -1.0], atol=0.1)
    csv = log.to_csv().splitlines()
    assert csv[0].startswith("time_s,s1_commanded_mm") and csv[-1] == "# stop_reason: completed"
    assert f"# control: 100 Hz, {n} cycles, overruns: 0" in csv
    assert any(line.startswith("# link: fast sync read of 3 servo(s)") for line in csv)


def test_old_firmware_on_one_servo_falls_back_to_sync_read_for_the_whole_bus(caplog):
    with LockstepBus.from_ids(IDS, baud=1_000_000) as sim:
        sim.servo(2).registers.set(Item.FIRMWARE_VERSION, 44)
        bus, runner, seen = _runner(sim, 1_000_000)
        runner.prepare()
        runner.home()
        seen.clear()
        log = runner.run(_sched([5.0, 8.0, -1.0]))
    assert runner.read_kind is ReadKind.SYNC and log.completed
    assert FAST not in seen and SYNC in seen
    assert "plain Sync Read (0x82) for the whole bus" in caplog.text
    assert "servo 2 (XM430-W350 firmware v44 < v45)" in caplog.text


def test_a_fast_sync_read_error_names_the_silent_servos_and_the_tries():
    with LockstepBus.from_ids(IDS, baud=1_000_000) as sim, \
            MotorsBus(sim.port_handler(), IDS, baud=1_000_000, time_source=sim.clock) as bus:
        assert set(read_monitors(bus, IDS, kind=ReadKind.FAST_SYNC)) == set(IDS)
        sim.servo(2).set_online(False, sim.clock.now())  # the chain stops at servo 2
        with pytest.raises(CommError, match=r"servos 2, 3: fast sync read of address 224 "
                                            r"\(9 B\) failed after 3 tries") as ei:
            read_monitors(bus, IDS, num_retry=2, kind=ReadKind.FAST_SYNC)
    assert ei.value.ids == [2, 3] and ei.value.tries == 3
    assert set(ei.value.partial) == {1} and ei.value.partial[1].position == 0


def test_a_slow_cycle_is_an_overrun_and_the_grid_is_kept(caplog):
    # every reply of servo 1 between 0.45 and 0.47 s of virtual time comes 25 ms late
    faults = FaultSchedule([CommFault(servos=(1,), from_s=0.45, until_s=0.47, delay_rate=1.0,
                                      delay_ms=25.0)])
    with LockstepBus.from_ids(IDS, baud=1_000_000, faults=faults) as sim:
        bus, runner, _ = _runner(sim, 1_000_000)
        runner.prepare()
        runner.home()
        log = runner.run(_sched([5.0, 8.0, -1.0]))
    assert log.completed and log.overruns >= 1 and log.skipped_slots >= log.overruns
    # every cycle is on the 10 ms grid; the skipped slots are gaps, never bunching
    steps = np.round(np.diff(log.time_s) * 100.0, 6)
    assert set(steps) <= set(range(1, 10)) and (steps > 1).sum() == log.overruns
    assert (steps == 1).sum() == len(steps) - log.overruns
    assert "overran its deadline" in caplog.text
    assert any(line.startswith(f"# control: 100 Hz, {len(log.time_s)} cycles, overruns: "
                               f"{log.overruns} (late by up to") for line in
               log.to_csv().splitlines())


def test_a_rate_beyond_the_wire_is_warned_at_prepare(caplog):
    with LockstepBus.from_ids(IDS, baud=57600) as sim:
        bus, runner, _ = _runner(sim, 57600, control_hz=200.0)
        runner.prepare()
    budget = runner.link.budget
    # Sync Write 29 B + request 17 B + fast reply 8 + 3 x 13 B = 93 B at 57600 baud
    assert budget.bytes_per_cycle == 93
    assert budget.wire_time_s == pytest.approx(93 * 10 / 57600)
    assert runner.link.rate_warning is not None
    assert "control rate 200 Hz exceeds what the wire allows" in caplog.text
    assert "at most 62 Hz" in caplog.text
    with LockstepBus.from_ids(IDS, baud=1_000_000) as sim:
        _, quick, _ = _runner(sim, 1_000_000, control_hz=200.0)
        quick.prepare()
    assert quick.link.rate_warning is None


def test_the_wire_time_of_a_plain_sync_read_counts_each_reply_and_its_delay():
    fast = LinkBudget.of(ReadKind.FAST_SYNC, 8, 1_000_000, MONITOR_SIZE, 4)
    plain = LinkBudget.of(ReadKind.SYNC, 8, 1_000_000, MONITOR_SIZE, 4, return_delay_us=500)
    assert fast.bytes_per_cycle == 54 + 22 + 8 + 8 * 13
    assert plain.bytes_per_cycle == 54 + 22 + 8 * 20
    assert plain.wire_time_s == pytest.approx(236e-5 + 8 * 500e-6)


def test_prepare_sets_return_delay_to_zero_and_reports_it(caplog):
    caplog.set_level(logging.INFO, logger="stringfold.rig")
    with LockstepBus.from_ids(IDS, baud=1_000_000) as sim:  # factory 250 units: 500 us
        bus, runner, _ = _runner(sim, 1_000_000)
        assert sim.servo(1).get(Item.RETURN_DELAY_TIME) == 250
        runner.prepare()
        assert [sim.servo(i).get(Item.RETURN_DELAY_TIME) for i in IDS] == [0, 0, 0]
        runner.home()
        log = runner.run(_sched([1.0, 1.0, 1.0], duration=0.2, rows=3))
    assert runner.link.return_delay_before_us == {1: 500, 2: 500, 3: 500}
    assert "servo 1: Return Delay Time 500 us -> 0" in caplog.text
    assert "# return_delay: 0 us on servos [1, 2, 3] (was 1: 500 us, 2: 500 us, 3: 500 us)" \
        in log.to_csv().splitlines()


def test_the_usb_latency_timer_above_1_ms_is_warned_with_the_fix(tmp_path, caplog):
    sysfs = tmp_path / "usb-serial"
    (sysfs / "ttyUSB0").mkdir(parents=True)
    (sysfs / "ttyUSB0" / "latency_timer").write_text("16\n")
    dev = tmp_path / "ttyUSB0"  # a device path resolving to ttyUSB0
    dev.write_text("")
    assert check_latency_timer(str(dev), sysfs) == 16
    assert "USB latency timer is 16 ms" in caplog.text
    assert "echo 1 | sudo tee /sys/bus/usb-serial/devices/ttyUSB0/latency_timer" in caplog.text
    assert 'ATTR{latency_timer}="1"' in caplog.text
    caplog.clear()
    (sysfs / "ttyUSB0" / "latency_timer").write_text("1\n")
    assert check_latency_timer(str(dev), sysfs) == 1 and "WARNING" not in caplog.text
    # a pty (no usb-serial entry) or a PortHandler object: silently nothing
    assert check_latency_timer("/dev/pts/3", sysfs) is None
    with LockstepBus.from_ids([1], baud=1_000_000) as sim, \
            MotorsBus(sim.port_handler(), [1], baud=1_000_000, time_source=sim.clock,
                      usb_serial_sysfs=sysfs) as bus:
        assert bus.latency_timer_ms is None
    assert "latency" not in caplog.text


class _SteppedTime:
    """A time source that moves only when slept on (s)."""

    def __init__(self):
        self.t = 50.0

    def now(self):
        return self.t

    def sleep(self, seconds):
        self.t += max(0.0, seconds)


def test_a_cycle_slightly_late_costs_no_slot_and_a_much_later_one_skips():
    from stringfold.rig.time_source import LATE_START_FRACTION, RunClock

    src = _SteppedTime()
    clock = RunClock(duration_s=10.0, period_s=0.01, time_source=src)
    clock.tick()
    src.t += 0.0105  # ends 0.5 ms after its deadline
    clock.tick()
    # the next cycle runs at once, late, in its own slot: an overrun, no slot skipped
    assert (clock.overruns, clock.skipped_slots, clock.slot) == (1, 0, 1)
    assert clock.elapsed_s == pytest.approx(0.01) and src.t == pytest.approx(50.0105)
    src.t += 0.01 * (1 + LATE_START_FRACTION) + 0.001  # well into the slot after its deadline
    clock.tick()
    # that slot is skipped: the cycle after waits for the next one, on the grid
    assert (clock.overruns, clock.skipped_slots, clock.slot) == (2, 1, 3)
    assert src.t == pytest.approx(50.03) and clock.elapsed_s == pytest.approx(0.03)
