"""The emulated bus on a pty with the real dynamixel_sdk as the client.

Every test here is about the pty transport (a device path the unmodified SDK opens, the
line speed it sets, a bus thread answering on the wall clock), so the module is marked
``realtime``. What the servos do in time (profile durations, fault delays) is asserted
on the virtual clock in tests/test_lockstep.py, where no host load can move it; here
only outcomes that do not depend on how fast the host is are asserted, and round trips
that must succeed are retried (see :data:`RETRIES`).
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import dynamixel_sdk as sdk
import pytest

from stringfold.firmware_sim.bus import SimBus
from stringfold.firmware_sim.control_table import HardwareError, Model
from stringfold.firmware_sim.faults import FaultSchedule
from stringfold.firmware_sim.plant import ConstantLoadPlant
from stringfold.firmware_sim.protocol import Instruction, build_instruction
from stringfold.firmware_sim.servo import Servo

pytestmark = pytest.mark.realtime

BAUD = 1_000_000
IDS = (1, 2, 3, 4)
ADDR_TORQUE, ADDR_LED, ADDR_MODE, ADDR_GOAL, ADDR_PRESENT = 64, 65, 11, 116, 132
ADDR_MOVING, ADDR_HW_ERROR, ADDR_VEL_LIMIT, ADDR_SRL = 122, 70, 44, 68
ADDR_PROFILE_ACC, ADDR_PROFILE_VEL = 108, 112


def make_bus(servos=None, **kw):
    if servos is None:
        servos = [Servo(i, Model.XL430_W250 if i == 4 else Model.XM430_W350, baud_rate=3,
                        return_delay=0) for i in IDS]
    return SimBus(servos, **kw)


@pytest.fixture
def bus():
    with make_bus() as b:
        yield b


def open_port(path, baud=BAUD):
    port = sdk.PortHandler(path)
    assert port.openPort()
    assert port.setBaudRate(baud)
    return port


@pytest.fixture
def client(bus):
    port = open_port(bus.device_path)
    yield port, sdk.PacketHandler(2.0)
    port.closePort()


# A round trip that should succeed is retried (twice at most) when no status came back:
# the SDK busy-polls within a 34 ms window, and on a loaded 2-core machine the bus thread
# (which shares the interpreter lock with the polling client here) occasionally misses it.
# Replies that must *not* come are asserted with single calls.
RETRIES = 2
_LOST = (sdk.COMM_RX_TIMEOUT, sdk.COMM_RX_CORRUPT)


def ok(fn, *args):
    """Call an SDK TxRx function; assert success and no error; return the value read."""
    for _ in range(RETRIES + 1):
        out = fn(*args)
        out = out if isinstance(out, tuple) else (out,)
        *_, result, error = out if len(out) >= 2 else (None, out[0], 0)
        if result not in _LOST:
            break
        time.sleep(0.05)
    assert result == sdk.COMM_SUCCESS, sdk.PacketHandler(2.0).getTxRxResult(result)
    assert error == 0, sdk.PacketHandler(2.0).getRxPacketError(error)
    return out[0] if len(out) == 3 else None


def group_ok(fn):
    """Call a group transaction (returns a COMM result) with the same retry policy."""
    for _ in range(RETRIES + 1):
        result = fn()
        if result not in _LOST:
            break
        time.sleep(0.05)
    return result


def test_ping_and_broadcast_ping_model_numbers(client):
    port, ph = client
    assert ok(ph.ping, port, 1) == 1020
    assert ok(ph.ping, port, 4) == 1060
    _, result, _ = ph.ping(port, 9)
    assert result == sdk.COMM_RX_TIMEOUT
    found, result = ph.broadcastPing(port)
    assert result == sdk.COMM_SUCCESS
    assert {i: m for i, (m, _) in found.items()} == {1: 1020, 2: 1020, 3: 1020, 4: 1060}


def test_read_write_round_trips_and_eeprom_access_error(client):
    port, ph = client
    ok(ph.write1ByteTxRx, port, 2, ADDR_LED, 1)
    assert ok(ph.read1ByteTxRx, port, 2, ADDR_LED) == 1
    ok(ph.write2ByteTxRx, port, 2, 84, 1234)  # Position P Gain
    assert ok(ph.read2ByteTxRx, port, 2, 84) == 1234
    ok(ph.write4ByteTxRx, port, 2, ADDR_GOAL, 3071)
    assert ok(ph.read4ByteTxRx, port, 2, ADDR_GOAL) == 3071
    ok(ph.write1ByteTxRx, port, 2, ADDR_TORQUE, 1)
    result, error = ph.write1ByteTxRx(port, 2, ADDR_MODE, 4)
    assert result == sdk.COMM_SUCCESS and error == 7  # access error: EEPROM with torque on
    assert ok(ph.read1ByteTxRx, port, 2, ADDR_MODE) == 3


def test_group_sync_and_bulk_with_four_servos(client):
    port, ph = client
    for i in IDS:
        ok(ph.write4ByteTxRx, port, i, ADDR_PROFILE_VEL, 0)
    sw = sdk.GroupSyncWrite(port, ph, ADDR_TORQUE, 1)
    for i in IDS:
        sw.addParam(i, [1])
    assert group_ok(sw.txPacket) == sdk.COMM_SUCCESS
    goals = {1: 1000, 2: 1500, 3: 2500, 4: 3000}
    sw = sdk.GroupSyncWrite(port, ph, ADDR_GOAL, 4)
    for i, g in goals.items():
        sw.addParam(i, list(g.to_bytes(4, "little")))
    assert group_ok(sw.txPacket) == sdk.COMM_SUCCESS
    time.sleep(1.0)  # 1048 counts at the velocity limit (<= 265 * 0.229 rpm) < 0.8 s
    sr = sdk.GroupSyncRead(port, ph, ADDR_PRESENT, 4)
    for i in IDS:
        assert sr.addParam(i)
    assert group_ok(sr.txRxPacket) == sdk.COMM_SUCCESS
    assert {i: sr.getData(i, ADDR_PRESENT, 4) for i in IDS} == goals
    assert group_ok(sr.fastSyncRead) == sdk.COMM_SUCCESS
    assert {i: sr.getData(i, ADDR_PRESENT, 4) for i in IDS} == goals
    # bulk write different items, bulk read them back (normal and fast)
    bw = sdk.GroupBulkWrite(port, ph)
    bw.addParam(1, ADDR_LED, 1, [1])
    bw.addParam(2, 84, 2, list((900).to_bytes(2, "little")))
    bw.addParam(3, ADDR_GOAL, 4, list((2600).to_bytes(4, "little")))
    assert group_ok(bw.txPacket) == sdk.COMM_SUCCESS
    br = sdk.GroupBulkRead(port, ph)
    br.addParam(1, ADDR_LED, 1)
    br.addParam(2, 84, 2)
    br.addParam(3, ADDR_GOAL, 4)
    br.addParam(4, ADDR_PRESENT, 4)
    for method in (br.txRxPacket, br.fastBulkRead):
        assert group_ok(method) == sdk.COMM_SUCCESS
        assert (br.getData(1, ADDR_LED, 1), br.getData(2, 84, 2), br.getData(3, ADDR_GOAL, 4),
                br.getData(4, ADDR_PRESENT, 4)) == (1, 900, 2600, 3000)


def test_fast_sync_read_with_a_silent_servo_fails_cleanly(bus, client):
    port, ph = client
    sr = sdk.GroupSyncRead(port, ph, ADDR_PRESENT, 4)
    for i in (1, 2, 9):  # 9 is not on the bus
        sr.addParam(i)
    assert sr.fastSyncRead() != sdk.COMM_SUCCESS
    assert sr.txRxPacket() != sdk.COMM_SUCCESS


def test_reboot_clears_errors_and_loses_multi_turn_count(bus, client):
    port, ph = client
    ok(ph.write4ByteTxRx, port, 1, ADDR_VEL_LIMIT, 1023)
    ok(ph.write1ByteTxRx, port, 1, ADDR_MODE, 4)
    ok(ph.write1ByteTxRx, port, 1, ADDR_TORQUE, 1)
    start = ok(ph.read4ByteTxRx, port, 1, ADDR_PRESENT)
    goal = start + 4096 + 1000
    ok(ph.write4ByteTxRx, port, 1, ADDR_GOAL, goal)
    deadline = time.monotonic() + 5
    while ok(ph.read1ByteTxRx, port, 1, ADDR_MOVING) and time.monotonic() < deadline:
        time.sleep(0.02)
    assert ok(ph.read4ByteTxRx, port, 1, ADDR_PRESENT) == goal
    with bus.lock:
        bus.servo(1).inject_hardware_error(HardwareError.OVERLOAD, bus.clock())
    _, result, error = ph.ping(port, 1)
    assert result == sdk.COMM_SUCCESS and error & sdk.ERRBIT_ALERT
    assert ph.read1ByteTxRx(port, 1, ADDR_HW_ERROR)[0] == HardwareError.OVERLOAD
    assert ph.read1ByteTxRx(port, 1, ADDR_TORQUE)[0] == 0  # torque cut
    result, error = ph.reboot(port, 1)
    assert result == sdk.COMM_SUCCESS and error & sdk.ERRBIT_ALERT  # replied before the reset
    assert ok(ph.read1ByteTxRx, port, 1, ADDR_HW_ERROR) == 0
    after = ok(ph.read4ByteTxRx, port, 1, ADDR_PRESENT)
    assert 0 <= after < 4096 and after == goal % 4096
    ok(ph.write1ByteTxRx, port, 1, ADDR_TORQUE, 1)


def test_value_needing_stuffing_survives(client):
    port, ph = client
    ok(ph.write1ByteTxRx, port, 3, ADDR_MODE, 4)  # extended position: negative goals
    value = int.from_bytes(b"\xff\xff\xfd\xff", "little", signed=True)  # -131073
    ok(ph.write4ByteTxRx, port, 3, ADDR_GOAL, value & 0xFFFFFFFF)
    raw = ok(ph.read4ByteTxRx, port, 3, ADDR_GOAL)
    assert raw.to_bytes(4, "little") == b"\xff\xff\xfd\xff"


def test_corrupted_packet_gets_crc_error_status(client):
    port, ph = client
    packet = bytearray(build_instruction(2, Instruction.WRITE, bytes([ADDR_LED, 0, 1])))
    packet[-2] ^= 0x5A
    port.clearPort()
    port.writePort(bytes(packet))
    port.setPacketTimeout(11)
    rx, result = ph.rxPacket(port, False)
    assert result == sdk.COMM_SUCCESS and rx[4] == 2 and rx[8] == 3  # ERR = CRC error
    assert ok(ph.read1ByteTxRx, port, 2, ADDR_LED) == 0  # not executed
    # a corrupted broadcast is not answered
    packet = bytearray(build_instruction(0xFE, Instruction.PING))
    packet[-1] ^= 1
    port.clearPort()
    port.writePort(bytes(packet))
    port.setPacketTimeout(11)
    assert ph.rxPacket(port, False)[1] == sdk.COMM_RX_TIMEOUT


def test_servo_at_another_baud_does_not_answer():
    servos = [Servo(1, baud_rate=3, return_delay=0), Servo(5, baud_rate=1, return_delay=0)]
    with make_bus(servos) as b:
        port = open_port(b.device_path, BAUD)
        ph = sdk.PacketHandler(2.0)
        assert ok(ph.ping, port, 1) == 1020
        assert ph.ping(port, 5)[1] == sdk.COMM_RX_TIMEOUT
        assert ph.write1ByteTxRx(port, 5, ADDR_LED, 1)[0] == sdk.COMM_RX_TIMEOUT
        assert port.setBaudRate(57600)  # the SDK closes and reopens the port
        assert ok(ph.ping, port, 5) == 1020
        assert ok(ph.read1ByteTxRx, port, 5, ADDR_LED) == 0  # the write at 1M never reached it
        assert ph.ping(port, 1)[1] == sdk.COMM_RX_TIMEOUT
        port.closePort()


def test_status_return_level_silence(client):
    port, ph = client
    ok(ph.write1ByteTxRx, port, 2, ADDR_SRL, 1)  # answered: the level applies from the next
    assert ph.write1ByteTxRx(port, 2, ADDR_LED, 1)[0] == sdk.COMM_RX_TIMEOUT  # no status...
    assert ok(ph.read1ByteTxRx, port, 2, ADDR_LED) == 1  # ...but executed; reads answer
    assert ph.write1ByteTxRx(port, 2, ADDR_SRL, 0)[0] == sdk.COMM_RX_TIMEOUT  # level 1: silent
    assert ph.read1ByteTxRx(port, 2, ADDR_LED)[1] == sdk.COMM_RX_TIMEOUT
    assert ok(ph.ping, port, 2) == 1020  # ping always answers
    ph.write1ByteTxOnly(port, 2, ADDR_SRL, 2)
    time.sleep(0.01)
    assert ok(ph.read1ByteTxRx, port, 2, ADDR_SRL) == 2


def test_faults_drop_and_unplug_and_plant_load():
    faults = FaultSchedule.from_dict({
        "seed": 1,
        "comms": [{"servos": [3], "drop_rate": 1.0},
                  {"servos": [4], "corrupt_rate": 1.0},
                  {"servos": [1], "delay_rate": 1.0, "delay_ms": 8.0}],
        "events": [{"type": "unplug", "servo": 2, "at_s": 0.0, "duration_s": 0.5}]})
    plant = ConstantLoadPlant({1: -1.78})  # about 1 A on servo 1
    with make_bus(faults=faults, plant=plant) as b:
        port = open_port(b.device_path)
        ph = sdk.PacketHandler(2.0)
        assert ph.ping(port, 3)[1] == sdk.COMM_RX_TIMEOUT  # dropped
        assert ph.ping(port, 4)[1] != sdk.COMM_SUCCESS  # corrupted
        assert ok(ph.ping, port, 1) == 1020  # delayed 8 ms (timed in test_lockstep.py)
        assert ph.ping(port, 2)[1] == sdk.COMM_RX_TIMEOUT  # unplugged
        deadline = time.monotonic() + 5
        while ph.ping(port, 2)[1] != sdk.COMM_SUCCESS and time.monotonic() < deadline:
            time.sleep(0.05)
        assert b.clock() >= 0.5 and ok(ph.ping, port, 2) == 1020
        ok(ph.write1ByteTxRx, port, 1, ADDR_TORQUE, 1)
        time.sleep(0.1)
        current = ok(ph.read2ByteTxRx, port, 1, 126)
        assert current == pytest.approx(1.0 / 0.00269, rel=0.02)  # load sets present current
        port.closePort()


class SlowPlant(ConstantLoadPlant):
    """A plant whose step takes 300 ms (a heavy simulation)."""

    period_s = 0.001

    def step(self, t):
        time.sleep(0.3)


def test_slow_plant_does_not_delay_the_bus():
    """Real time on purpose: the pty bus's design point is that a plant step (300 ms
    here) never holds the replies back. The bound (median ping 0.1 s, a third of a step)
    leaves a loaded host room; a bus that waited on the plant would sit near 0.15 s."""
    with make_bus(plant=SlowPlant({})) as b:
        port = open_port(b.device_path)
        ph = sdk.PacketHandler(2.0)
        times = []
        for _ in range(20):
            t = time.perf_counter()
            assert ok(ph.ping, port, 1) == 1020
            times.append(time.perf_counter() - t)
        times.sort()
        assert times[len(times) // 2] < 0.1  # wire time 0.24 ms at 1M baud
        port.closePort()


def _sim_bus_cmd():
    exe = shutil.which("stringfold", path=str(Path(sys.executable).parent))
    return [exe, "sim-bus"] if exe else [sys.executable, "-m", "stringfold.firmware_sim"]


def test_sim_bus_cli_prints_device_and_answers_via_link(tmp_path):
    link = tmp_path / "ttyDXL"
    proc = subprocess.Popen(_sim_bus_cmd() + ["--servos", "1,2", "--baud", str(BAUD),
                                              "--return-delay", "0", "--link", str(link)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = proc.stdout.readline().strip()
        assert first.startswith("/dev/pts/"), proc.stderr.read()
        assert os.path.realpath(link) == os.path.realpath(first)
        port = open_port(str(link))
        ph = sdk.PacketHandler(2.0)
        assert ok(ph.ping, port, 2) == 1020
        port.closePort()
    finally:
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
    assert not link.exists() and not link.is_symlink()


def test_sim_bus_cli_refuses_bad_input(tmp_path):
    regular = tmp_path / "file"
    regular.write_text("keep me")
    cmd = _sim_bus_cmd()
    r = subprocess.run(cmd + ["--servos", "1", "--link", str(regular)], capture_output=True,
                       text=True, timeout=30, check=False)
    assert r.returncode == 2 and "not a symlink" in r.stderr and regular.read_text() == "keep me"
    bad = tmp_path / "faults.json"
    bad.write_text('{"events": [{"type": "snag", "servo": 1}]}')
    r = subprocess.run(cmd + ["--servos", "1", "--faults", str(bad)], capture_output=True,
                       text=True, timeout=30, check=False)
    assert r.returncode == 2 and "faults.json: events[0].at_s" in r.stderr
    r = subprocess.run(cmd + ["--servos", "1", "--plan", str(tmp_path / "no-plan")],
                       capture_output=True, text=True, timeout=60, check=False)
    assert r.returncode == 2
    assert "--plan" in r.stderr and "no plan.json" in r.stderr  # not a plan directory
