"""The lockstep bus: the real dynamixel_sdk on a virtual wire and clock, no threads, no
sleeping, the same bytes at the same virtual times on any machine."""
from __future__ import annotations

import math
import select
import threading
import time

import dynamixel_sdk as sdk
import numpy as np
import pytest

from stringfold.firmware_sim.control_table import (
    ACCELERATION_UNIT_CPS2,
    VELOCITY_UNIT_CPS,
    Item,
    Model,
)
from stringfold.firmware_sim.faults import FaultSchedule
from stringfold.firmware_sim.lockstep import LockstepBus
from stringfold.firmware_sim.plant import ConstantLoadPlant
from stringfold.firmware_sim.servo import Servo
from stringfold.firmware_sim.virtual_clock import VirtualClock
from stringfold.planner import InputError

BAUD = 57600
BYTE_S = 10 / BAUD
IDS = (1, 2, 3, 4)
ADDR_TORQUE, ADDR_LED, ADDR_MODE, ADDR_GOAL, ADDR_PRESENT = 64, 65, 11, 116, 132
ADDR_MOVING, ADDR_PROFILE_ACC, ADDR_PROFILE_VEL, ADDR_CURRENT = 122, 108, 112, 126
RETURN_DELAY_S = 250 * 2e-6  # the factory Return Delay Time


#: The SDK's reply timeout for a status packet of n bytes (s): its own formula.
def sdk_timeout_s(n, baud=BAUD):
    return (10_000.0 / baud * n + 2 * 16 + 2) / 1000


def open_port(bus, baud=BAUD):
    port = bus.port_handler()
    assert isinstance(port, sdk.PortHandler)
    assert port.openPort() and port.setBaudRate(baud)
    return port, sdk.PacketHandler(2.0)


def ok(out):
    """The value of a TxRx call that must succeed without a servo error."""
    *value, result, error = out
    assert result == sdk.COMM_SUCCESS, sdk.PacketHandler(2.0).getTxRxResult(result)
    assert error == 0, sdk.PacketHandler(2.0).getRxPacketError(error)
    return value[0] if value else None


@pytest.fixture
def bus():
    servos = [Servo(i, Model.XL430_W250 if i == 4 else Model.XM430_W350, baud_rate=1)
              for i in IDS]
    with LockstepBus(servos) as b:
        yield b


def test_virtual_clock_moves_only_forward_and_only_when_told():
    seen = []
    clock = VirtualClock(driver=seen.append)
    clock.sleep(0.25)
    clock.sleep(0)
    clock.sleep(-1.0)  # as a time source: 0 or less returns at once
    clock.advance_to(0.1)  # never back
    assert clock.now() == 0.25 and seen == [0.25]


def test_ping_and_broadcast_ping_take_their_wire_time(bus):
    port, ph = open_port(bus)
    t = bus.clock.now()
    assert ok(ph.ping(port, 1)) == 1020
    # 10 bytes out, the return delay, 14 bytes back, at 10 bits a byte: nothing else
    assert bus.clock.now() - t == pytest.approx(24 * BYTE_S + RETURN_DELAY_S, rel=1e-9)
    assert ok(ph.ping(port, 4)) == 1060
    t = bus.clock.now()
    # nobody: the SDK's own timeout, from its write (which returns at once, as on a port)
    assert ph.ping(port, 9)[1] == sdk.COMM_RX_TIMEOUT
    assert bus.clock.now() - t == pytest.approx(sdk_timeout_s(11), abs=1e-5)
    found, result = ph.broadcastPing(port)
    assert result == sdk.COMM_SUCCESS
    assert {i: m for i, (m, _) in found.items()} == {1: 1020, 2: 1020, 3: 1020, 4: 1060}


def test_read_write_and_an_eeprom_write_with_torque_on(bus):
    port, ph = open_port(bus)
    ok(ph.write1ByteTxRx(port, 2, ADDR_LED, 1))
    assert ok(ph.read1ByteTxRx(port, 2, ADDR_LED)) == 1
    ok(ph.write2ByteTxRx(port, 2, 84, 1234))
    assert ok(ph.read2ByteTxRx(port, 2, 84)) == 1234
    ok(ph.write1ByteTxRx(port, 2, ADDR_TORQUE, 1))
    assert ph.write1ByteTxRx(port, 2, ADDR_MODE, 4) == (sdk.COMM_SUCCESS, 7)  # access error
    assert ok(ph.read1ByteTxRx(port, 2, ADDR_MODE)) == 3
    assert bus.servo(2).get(Item.LED) == 1 and bus.servo(1).get(Item.LED) == 0


def test_sync_write_then_sync_and_fast_sync_read_of_four_servos(bus):
    port, ph = open_port(bus)
    sw = sdk.GroupSyncWrite(port, ph, ADDR_TORQUE, 1)
    for i in IDS:
        sw.addParam(i, [1])
    assert sw.txPacket() == sdk.COMM_SUCCESS
    goals = {1: 1000, 2: 1500, 3: 2500, 4: 3000}
    sw = sdk.GroupSyncWrite(port, ph, ADDR_GOAL, 4)
    for i, g in goals.items():
        sw.addParam(i, list(g.to_bytes(4, "little")))
    assert sw.txPacket() == sdk.COMM_SUCCESS
    sr = sdk.GroupSyncRead(port, ph, ADDR_PRESENT, 4)
    for i in IDS:
        assert sr.addParam(i)
    assert sr.txRxPacket() == sdk.COMM_SUCCESS
    moving = {i: sr.getData(i, ADDR_PRESENT, 4) for i in IDS}
    assert moving != goals  # not there yet, a few ms after the goals
    bus.clock.sleep(1.0)  # 1048 counts at the velocity limit take < 0.8 s
    assert sr.txRxPacket() == sdk.COMM_SUCCESS
    assert {i: sr.getData(i, ADDR_PRESENT, 4) for i in IDS} == goals
    t = bus.clock.now()
    assert sr.fastSyncRead() == sdk.COMM_SUCCESS
    assert {i: sr.getData(i, ADDR_PRESENT, 4) for i in IDS} == goals
    # one request (14 + 4 IDs), the first servo's delay, one packet of 8 + 4 * 8 bytes
    assert bus.clock.now() - t == pytest.approx((18 + 40) * BYTE_S + RETURN_DELAY_S, rel=1e-9)
    br = sdk.GroupBulkRead(port, ph)
    br.addParam(1, ADDR_LED, 1)
    br.addParam(2, ADDR_GOAL, 4)
    br.addParam(4, ADDR_PRESENT, 4)
    for method in (br.txRxPacket, br.fastBulkRead):
        assert method() == sdk.COMM_SUCCESS
        assert (br.getData(1, ADDR_LED, 1), br.getData(2, ADDR_GOAL, 4),
                br.getData(4, ADDR_PRESENT, 4)) == (0, 1500, 3000)


def test_a_profile_move_takes_its_trapezoid_in_virtual_time(bus):
    port, ph = open_port(bus)
    vp, ap, start, goal = 100, 50, 2048, 2048 + 2200
    ok(ph.write1ByteTxRx(port, 2, ADDR_MODE, 4))
    ok(ph.write4ByteTxRx(port, 2, ADDR_PROFILE_VEL, vp))
    ok(ph.write4ByteTxRx(port, 2, ADDR_PROFILE_ACC, ap))
    ok(ph.write1ByteTxRx(port, 2, ADDR_TORQUE, 1))
    v, a = vp * VELOCITY_UNIT_CPS, ap * ACCELERATION_UNIT_CPS2
    expected = (goal - start) / v + v / a
    ok(ph.write4ByteTxRx(port, 2, ADDR_GOAL, goal))
    t0 = bus.clock.now()
    positions = []
    while ok(ph.read1ByteTxRx(port, 2, ADDR_MOVING)) and bus.clock.now() - t0 < 3 * expected:
        positions.append((bus.clock.now() - t0, ok(ph.read4ByteTxRx(port, 2, ADDR_PRESENT))))
        bus.clock.sleep(0.01)
    assert bus.clock.now() - t0 == pytest.approx(expected, rel=0.02)
    assert ok(ph.read4ByteTxRx(port, 2, ADDR_PRESENT)) == goal
    mid = min(positions, key=lambda tp: abs(tp[0] - expected / 2))
    assert abs(mid[1] - (start + goal) / 2) < v * 0.02 + 5  # symmetric profile


def test_faults_drop_delay_and_unplug_in_virtual_time():
    faults = FaultSchedule.from_dict({
        "comms": [{"servos": [3], "drop_rate": 1.0},
                  {"servos": [4], "corrupt_rate": 1.0},
                  {"servos": [1], "delay_rate": 1.0, "delay_ms": 8.0}],
        "events": [{"type": "unplug", "servo": 2, "at_s": 0.0, "duration_s": 0.5}]})
    with LockstepBus.from_ids(IDS, faults=faults) as bus:
        port, ph = open_port(bus)
        t = bus.clock.now()
        assert ph.ping(port, 3)[1] == sdk.COMM_RX_TIMEOUT  # dropped: the SDK's timeout
        assert bus.clock.now() - t == pytest.approx(sdk_timeout_s(11), abs=1e-5)
        assert ph.ping(port, 4)[1] != sdk.COMM_SUCCESS  # corrupted
        t = bus.clock.now()
        assert ok(ph.ping(port, 1)) == 1020
        assert bus.clock.now() - t == pytest.approx(24 * BYTE_S + RETURN_DELAY_S + 0.008, rel=1e-9)
        assert ph.ping(port, 2)[1] == sdk.COMM_RX_TIMEOUT  # unplugged until 0.5 s
        bus.clock.advance_to(0.49)
        assert ph.ping(port, 2)[1] == sdk.COMM_RX_TIMEOUT
        bus.clock.advance_to(0.5)
        assert ok(ph.ping(port, 2)) == 1020


def test_a_servo_at_another_baud_is_silent_until_the_line_matches():
    servos = [Servo(1, baud_rate=3, return_delay=0), Servo(5, baud_rate=1, return_delay=0)]
    with LockstepBus(servos) as bus:
        port, ph = open_port(bus, 1_000_000)
        assert ok(ph.ping(port, 1)) == 1020
        assert ph.ping(port, 5)[1] == sdk.COMM_RX_TIMEOUT
        assert ph.write1ByteTxRx(port, 5, ADDR_LED, 1)[0] == sdk.COMM_RX_TIMEOUT
        assert port.setBaudRate(57600)
        assert ok(ph.ping(port, 5)) == 1020
        assert ok(ph.read1ByteTxRx(port, 5, ADDR_LED)) == 0  # the write at 1M never reached it
        assert ph.ping(port, 1)[1] == sdk.COMM_RX_TIMEOUT


def test_the_plant_steps_on_the_virtual_grid_and_loads_the_servo():
    plant = ConstantLoadPlant({1: -1.78})  # about 1 A on servo 1
    with LockstepBus.from_ids([1], plant=plant, baud=1_000_000) as bus:
        port, ph = open_port(bus, 1_000_000)
        ok(ph.write1ByteTxRx(port, 1, ADDR_TORQUE, 1))
        bus.clock.advance_to(0.1)
        assert bus.plant_steps == round(0.1 / plant.period_s)  # steps k * 5 ms, k = 1..20
        current = ok(ph.read2ByteTxRx(port, 1, ADDR_CURRENT))
        assert current == pytest.approx(1.0 / 0.00269, rel=0.02)


def test_a_bad_baud_rate_is_an_input_error():
    with pytest.raises(InputError):
        LockstepBus.from_ids([1], baud=12345)


# ---------------------------------------------------------------------- determinism

class BusyPlant(ConstantLoadPlant):
    """A plant whose step burns wall time (a slow host, a heavy simulation)."""

    def __init__(self, torques_nm, busy_s):
        super().__init__(torques_nm)
        self.busy_s = busy_s

    def step(self, t):
        end = time.perf_counter() + self.busy_s
        while time.perf_counter() < end:
            pass


def _record_replies(port):
    """Log every readPort call's bytes with the virtual time they were read at."""
    log, read = [], port.readPort

    def reading(n):
        data = read(n)
        if data:
            log.append((port.getCurrentTime(), bytes(data)))
        return data

    port.readPort = reading
    return log


def _scripted_session(busy_s=0.0):
    """Torque on, a ramp of sync-written goals with sync reads between, through lossy
    comms: (reply log, result codes, final positions, virtual end time)."""
    faults = FaultSchedule.from_dict({"seed": 3, "comms": [
        {"drop_rate": 0.1, "corrupt_rate": 0.1, "delay_rate": 0.2, "delay_ms": 3.0}]})
    plant = BusyPlant({1: -0.5, 2: 0.3}, busy_s)
    with LockstepBus.from_ids(IDS, faults=faults, plant=plant) as bus:
        port, ph = open_port(bus)
        log = _record_replies(port)
        results = [ph.write1ByteTxRx(port, i, ADDR_TORQUE, 1)[0] for i in IDS]
        sw = sdk.GroupSyncWrite(port, ph, ADDR_GOAL, 4)
        sr = sdk.GroupSyncRead(port, ph, ADDR_PRESENT, 4)
        for i in IDS:
            sr.addParam(i)
        for k in range(40):
            sw.clearParam()
            for i in IDS:
                sw.addParam(i, list((2048 + 5 * k * i).to_bytes(4, "little")))
            results.append(sw.txPacket())
            results.append(sr.txRxPacket() if k % 2 else sr.fastSyncRead())
            bus.clock.sleep(0.02)
        bus.clock.sleep(1.0)
        final = [round(bus.servo(i).present_position_counts(), 9) for i in IDS]
        return log, results, final, bus.clock.now()


def test_the_same_session_gives_the_same_bytes_at_the_same_times_however_slow_the_host():
    first = _scripted_session()
    again = _scripted_session()
    slow_host = _scripted_session(busy_s=0.002)  # every plant step 2 ms of wall time
    assert first == again == slow_host
    log, results, final, _ = first
    # a session that says something: replies lost and corrupted, and motion to the goals
    assert sdk.COMM_SUCCESS in results and set(results) - {sdk.COMM_SUCCESS}
    assert len(log) > 80
    assert final == pytest.approx([2048 + 5 * 39 * i for i in IDS], abs=1)


def test_the_lockstep_path_never_sleeps_reads_the_wall_clock_or_starts_a_thread(monkeypatch):
    expected = _scripted_session()

    def forbidden(*args, **kwargs):
        raise AssertionError("the lockstep path touched the host's time or threads")

    monkeypatch.setattr(time, "sleep", forbidden)
    monkeypatch.setattr(time, "monotonic", forbidden)
    monkeypatch.setattr(threading.Thread, "start", forbidden)
    monkeypatch.setattr(select, "select", forbidden)
    assert _scripted_session() == expected


def _drive_plan(plan_dir, record, ids):
    """dynamixel_sdk as a rig would, on the lockstep bus: extended position mode, torque
    on, one sync write of goal positions per schedule row at its (virtual) time."""
    from stringfold.firmware_sim.winch_plant import WinchSettings, plant_from_plan

    settings = WinchSettings(period_s=0.1)  # the demo's sheet step: every step costs wall time
    plant = plant_from_plan(plan_dir, ids, settings)
    ticks_per_mm = 4096 / (2 * math.pi * settings.spool_radius_mm)
    sched = record.schedule
    with LockstepBus.from_ids(ids, baud=1_000_000, plant=plant) as bus:
        port, ph = open_port(bus, 1_000_000)
        log = _record_replies(port)
        start = {}
        for sid in ids:
            ok(ph.write1ByteTxRx(port, sid, ADDR_MODE, 4))
            ok(ph.write1ByteTxRx(port, sid, ADDR_TORQUE, 1))
            start[sid] = ok(ph.read4ByteTxRx(port, sid, ADDR_PRESENT))
        goal = sdk.GroupSyncWrite(port, ph, ADDR_GOAL, 4)
        t0 = bus.clock.now()
        for row, ts in zip(sched.lengths, sched.time_s):
            goal.clearParam()
            for sid in ids:
                k = plant.thread_of[sid][0]
                g = start[sid] + round((sched.lengths[0, k] - row[k]) * ticks_per_mm)
                goal.addParam(sid, list((g & 0xFFFFFFFF).to_bytes(4, "little")))
            assert goal.txPacket() == sdk.COMM_SUCCESS
            bus.clock.sleep(t0 + ts - bus.clock.now())
        bus.clock.sleep(1.0)  # the sheet settles (50 plant steps)
        positions = [ok(ph.read4ByteTxRx(port, sid, ADDR_PRESENT)) for sid in ids]
        currents = [ok(ph.read2ByteTxRx(port, sid, ADDR_CURRENT)) for sid in ids]
    return log, positions, currents, plant.snapshot(), ticks_per_mm


@pytest.mark.slow
def test_a_plan_folded_twice_on_the_lockstep_bus_gives_the_same_sheet(small_plan):
    from stringfold.planner import hausdorff_rel

    plan, record, out = small_plan
    ids = list(range(1, len(plan.solution.loops) + 1))
    log, positions, currents, snap, ticks_per_mm = _drive_plan(out, record, ids)
    log2, positions2, currents2, snap2, _ = _drive_plan(out, record, ids)
    assert log == log2 and positions == positions2 and currents == currents2
    assert snap["steps"] == snap2["steps"] and snap["t"] == snap2["t"]
    for key in ("vertices", "reeled_mm", "tension_n"):
        np.testing.assert_array_equal(snap[key], snap2[key])
    # and the fold is the plan's: every winch reeled its thread, the sheet is the target
    sched = record.schedule
    reel = sched.lengths[0] - sched.lengths[-1]
    assert snap["reeled_mm"] == pytest.approx(reel, abs=8 / ticks_per_mm)
    assert hausdorff_rel(plan.motion.vertices[-1], snap["vertices"], plan.pattern.diagonal) < 0.05
