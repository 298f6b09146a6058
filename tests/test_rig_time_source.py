"""The rig's one time source: the run's clocks, the bus's drain and the camera's grabs read
it, and a runner refuses to run on another clock than its bus's (no emulator needed)."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from stringfold.calibration.closed_loop import CameraWatch, TrackingPace
from stringfold.rig import WALL_CLOCK, FoldRunner, MotorsBus, RigInputError, SafetyEnvelope, Winch
from stringfold.rig.fold_runner import RunClock
from stringfold.rig.motors_bus import DRAIN_S


class FakeTime:
    """A time source that only moves when slept on, recording every wait (s)."""

    def __init__(self, start: float = 100.0):
        self.t = start
        self.sleeps: list[float] = []

    def now(self) -> float:
        return self.t

    def sleep(self, seconds: float) -> None:
        self.sleeps.append(seconds)
        self.t += max(0.0, seconds)


def test_the_run_clock_waits_for_each_cycle_on_its_time_source():
    src = FakeTime()
    clock = RunClock(duration_s=0.25, period_s=0.1, time_source=src)
    seen = []
    for _ in range(5):
        clock.tick()
        src.t += 0.01  # a cycle's bus traffic takes 10 ms
        seen.append((round(clock.elapsed_s, 9), round(clock.command_s, 9)))
    # cycle k starts at k periods from the start; the traffic is not waited for again
    assert seen == [(0.0, 0.0), (0.1, 0.1), (0.2, 0.2), (0.3, 0.25), (0.4, 0.25)]
    assert src.sleeps == pytest.approx([0.09] * 4)
    assert clock.ended_s == pytest.approx(0.3)


def test_a_late_cycle_is_an_overrun_the_grid_is_kept_and_a_pace_slows_the_schedule():
    # (behaviour change of issue 11: a late cycle used to start at once, off the grid)
    src = FakeTime()
    clock = RunClock(duration_s=10.0, period_s=0.1, time_source=src, pace=lambda s, d: 0.5)
    clock.tick()
    src.t += 0.35  # a slow cycle: it ends 0.25 s after its deadline (0.1 s)
    clock.tick()
    # the slots it ran into (0.1, 0.2, 0.3) are skipped; the next cycle is on the grid
    assert clock.overruns == 1 and clock.skipped_slots == 3
    assert clock.max_late_s == pytest.approx(0.25)
    assert src.sleeps == pytest.approx([0.05]) and clock.elapsed_s == pytest.approx(0.4)
    assert src.t == pytest.approx(100.4)
    assert clock.schedule_s == pytest.approx(0.2)  # 0.4 s passed, at pace 0.5
    src.t += 0.01
    clock.tick()  # on time again: no more overruns
    assert clock.overruns == 1 and clock.elapsed_s == pytest.approx(0.5)


def test_the_bus_drains_on_its_time_source_after_a_failed_try(monkeypatch):
    """A failed try is followed by a drain of DRAIN_S on the bus's time source, not on the
    wall (here the 'port' never answers)."""
    import dynamixel_sdk as sdk

    class Silent(sdk.PortHandler):
        """Open, never answers; its timeouts expire at once."""

        def __init__(self):
            super().__init__("silent")

        def openPort(self):
            self.is_open = True
            return True

        def setBaudRate(self, baudrate):
            self.baudrate = baudrate
            self.tx_time_per_byte = 10_000.0 / baudrate
            return True

        def closePort(self):
            self.is_open = False

        def clearPort(self):
            pass

        def readPort(self, length):
            return b""

        def writePort(self, packet):
            return len(packet)

        def getBytesAvailable(self):
            return 0

        def isPacketTimeout(self):
            return True

    src = FakeTime()
    monkeypatch.setattr("time.sleep", lambda s: pytest.fail("slept on the wall clock"))
    port = Silent()
    with MotorsBus(port, [1], baud=57600, time_source=src) as bus:
        assert bus.port == "silent" and port.is_open
        with pytest.raises(Exception, match=r"servo 1: ping failed after 3 tries"):
            bus.ping(1, num_retry=2)
    assert src.sleeps == [DRAIN_S] * 3
    assert not port.is_open  # opened by the bus, so closed by it


def test_a_port_handler_open_already_is_left_open():
    import dynamixel_sdk as sdk

    class Open(sdk.PortHandler):
        def __init__(self):
            super().__init__("open")
            self.is_open = True

        def setBaudRate(self, baudrate):
            self.baudrate = baudrate
            return True

        def closePort(self):
            pytest.fail("the bus closed a port it did not open")

    port = Open()
    with MotorsBus(port_handler=port, ids=[1, 2], baud=1_000_000) as bus:
        assert bus.is_connected and port.baudrate == 1_000_000
    assert port.is_open


def test_a_bus_needs_one_port_and_a_runner_its_bus_clock():
    with pytest.raises(RigInputError, match="nor a dynamixel_sdk PortHandler"):
        MotorsBus(object(), [1])
    with pytest.raises(RigInputError, match="one of the two"):
        MotorsBus(None, [1])
    with pytest.raises(RigInputError, match="one of the two"):
        MotorsBus("/dev/ttyUSB0", [1], port_handler="/dev/ttyUSB1")
    src = FakeTime()
    bus = MotorsBus("/dev/ttyUSB0", [1], time_source=src)
    assert FoldRunner(bus, [Winch(1, 0)], SafetyEnvelope()).time_source is src
    assert FoldRunner(MotorsBus("/dev/ttyUSB0", [1]), [Winch(1, 0)],
                      SafetyEnvelope()).time_source is WALL_CLOCK
    with pytest.raises(RigInputError, match="not its bus's"):
        FoldRunner(bus, [Winch(1, 0)], SafetyEnvelope(), time_source=WALL_CLOCK)


def test_on_a_virtual_clock_the_camera_grabs_inline_once_a_period():
    """No thread: the pace's call for the latest frame grabs one when a period has gone
    by on the shared clock, and stamps it with that clock's time."""
    src = FakeTime(start=0.0)
    grabs = []

    def grab():
        grabs.append(src.now())
        return np.zeros((4, 4), np.uint8)

    tracker = SimpleNamespace(track=lambda image: SimpleNamespace(
        t_est=0.0, deviation=False, max_rel=0.0, normal_deg_max=0.0))
    sched = SimpleNamespace(time_s=np.array([0.0, 10.0]), t=np.array([0.0, 1.0]))
    with CameraWatch(grab, tracker, period_s=0.1, time_source=src) as watch:
        assert not watch.in_thread
        pace = TrackingPace(watch, sched, lag_tolerance=0.1)
        rates = []
        for _ in range(8):
            rates.append(pace(src.now(), 10.0))
            src.sleep(0.05)
    assert grabs == pytest.approx([0.0, 0.1, 0.2, 0.3])
    assert watch.frames == 4 and watch.latest().wall_s == pytest.approx(0.3)
    assert rates[0] == 1.0  # at progress 0 the sheet is where the plan is
    assert [h[0] for h in pace.history] == pytest.approx([0.05 * k for k in range(8)])
