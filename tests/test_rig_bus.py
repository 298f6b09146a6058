"""MotorsBus over the real dynamixel_sdk against the emulated servos (firmware_sim).

The servos are the lockstep bus (``MotorsBus`` on its ``PortHandler`` and virtual clock:
a lost reply is a timeout at the same virtual time on any machine); one test keeps the
pty bus and a device path, the way a real adapter is opened (marked ``realtime``).
"""
from __future__ import annotations

import threading

import dynamixel_sdk  # noqa: F401 (a required dependency: fail loudly without it)
import pytest

from stringfold.firmware_sim.bus import SimBus
from stringfold.firmware_sim.lockstep import LockstepBus
from stringfold.firmware_sim.control_table import Model as SimModel
from stringfold.rig import CommError, HardwareAlert, MotorsBus, PortError, Reg, ServoStatusError

BAUD = 1_000_000


@pytest.fixture
def sim():
    with LockstepBus.from_ids([1, 2, 3], baud=BAUD, return_delay=0) as bus:
        yield bus


@pytest.fixture
def bus(sim):
    with MotorsBus(sim.port_handler(), [1, 2, 3], baud=BAUD, time_source=sim.clock) as b:
        yield b


def test_ping_read_write_and_signed_sync_read(sim, bus):
    assert bus.ping(2, num_retry=3) == 1020
    assert bus.read(Reg.FIRMWARE_VERSION, 1, num_retry=3) == sim.servo(1).get(
        __import__("stringfold.firmware_sim.control_table", fromlist=["Item"]).Item.FIRMWARE_VERSION)
    bus.write(Reg.OPERATING_MODE, 1, 4, num_retry=3)
    bus.write(Reg.HOMING_OFFSET, 1, -10000, num_retry=3)  # EEPROM, torque off: accepted
    assert bus.read(Reg.HOMING_OFFSET, 1, num_retry=3) == -10000
    pos = bus.sync_read(Reg.PRESENT_POSITION, num_retry=3)
    assert pos == {1: 2048 - 10000, 2: 2048, 3: 2048}  # negative decoded as signed
    bus.sync_write(Reg.LED, {1: 1, 3: 1})
    assert bus.sync_read(Reg.LED, [1, 2, 3], num_retry=3) == {1: 1, 2: 0, 3: 1}
    raw = bus.sync_read_bytes(Reg.PRESENT_POSITION.address, 4, [2], num_retry=3)
    assert raw == {2: (2048).to_bytes(4, "little")}


def test_comm_error_names_the_servo_the_instruction_and_the_tries(bus):
    with pytest.raises(CommError) as ei:
        bus.ping(9, num_retry=2)
    e = ei.value
    assert e.ids == [9] and e.tries == 3 and "ping" in e.instruction
    assert str(e).startswith("servo 9: ping failed after 3 tries: ")
    assert "no status packet" in str(e).lower() or "rx" in str(e).lower()
    with pytest.raises(CommError, match=r"servos 9, 3: sync read of PRESENT_POSITION "
                                        r"\(132, 4 B\) failed after 1 try"):
        bus.sync_read(Reg.PRESENT_POSITION, [1, 9, 3])


def test_a_refused_write_names_the_error_bits(bus):
    bus.write(Reg.TORQUE_ENABLE, 2, 1, num_retry=3)
    with pytest.raises(ServoStatusError, match=r"servo 2: write of OPERATING_MODE .* refused: "
                                               r"status error 0x07 \(access\)") as ei:
        bus.write(Reg.OPERATING_MODE, 2, 4, num_retry=3)  # EEPROM with torque on
    assert ei.value.servo_id == 2 and ei.value.names == ["access"]


def test_alert_bit_raises_hardware_alert_with_the_values(sim, bus):
    sim.servo(3).inject_hardware_error(0x20, sim.clock.now())
    with pytest.raises(HardwareAlert) as ei:
        bus.sync_read(Reg.PRESENT_POSITION, num_retry=3)
    assert ei.value.ids == [3] and ei.value.values[1] == 2048 and "servo 3" in str(ei.value)
    # allow_alert: the value comes back and the alert is recorded
    assert bus.read(Reg.HARDWARE_ERROR_STATUS, 3, num_retry=3, allow_alert=True) == 0x20
    assert bus.alerts == {3: 0x80}
    bus.reboot(3, num_retry=3)
    assert bus.read(Reg.HARDWARE_ERROR_STATUS, 3, num_retry=3) == 0


def test_a_missing_device_names_the_port():
    with pytest.raises(PortError, match="serial port /dev/no-such-adapter: cannot open"):
        MotorsBus("/dev/no-such-adapter", [1]).connect()
    with pytest.raises(PortError, match="not connected"):
        MotorsBus("/dev/null", [1]).ping(1)


def test_one_lock_lets_threads_share_the_bus(bus):
    errors = []

    def worker(sid):
        try:
            for _ in range(30):
                assert bus.read(Reg.ID, sid, num_retry=3) == sid
        except Exception as exc:  # noqa: BLE001 (collected for the assertion below)
            errors.append(exc)

    threads = [threading.Thread(target=worker, args=(i,)) for i in (1, 2, 3)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert errors == []


def test_xl430_reports_its_model():
    with LockstepBus.from_ids([5], SimModel.XL430_W250, baud=BAUD, return_delay=0) as sim, \
            MotorsBus(port_handler=sim.port_handler(), ids=[5], baud=BAUD,
                      time_source=sim.clock) as bus:
        assert bus.ping(5, num_retry=3) == 1060


def test_the_tries_of_a_silent_servo_take_bus_time_not_wall_time(sim, bus):
    """The bus waits on its clock: three tries of a silent servo take the SDK's timeouts
    and the drains on the virtual clock, the same on any machine."""
    t0 = sim.clock.now()
    with pytest.raises(CommError, match="after 3 tries"):
        bus.ping(7, num_retry=2)
    waited = sim.clock.now() - t0
    assert 3 * 0.03 < waited < 3 * (0.03 + 0.05)  # drains of 30 ms, timeouts of a few ms


@pytest.mark.realtime
def test_over_a_pty_device_path():
    """Real time, kept on purpose: a device path opened by the SDK through pyserial, as a
    U2D2 adapter is (the pty bus answers on the wall clock; under heavy load a reply can
    miss the SDK's window, hence the retries)."""
    with SimBus.from_ids([1, 2], baud=BAUD, return_delay=0) as sim, \
            MotorsBus(sim.device_path, [1, 2], baud=BAUD) as bus:
        assert bus.port == sim.device_path
        assert bus.ping(2, num_retry=3) == 1020
        bus.write(Reg.LED, 1, 1, num_retry=3)
        assert bus.sync_read(Reg.LED, num_retry=3) == {1: 1, 2: 0}


def test_the_bus_crc_is_the_sdks_from_a_table_built_once():
    """MotorsBus puts rig.bus_groups.table_update_crc on its PacketHandler in place of
    the SDK's updateCRC (which builds its table per call): the same value for any bytes,
    start value and length, and the SDK's own test vector (ping to ID 1)."""
    import random

    import dynamixel_sdk as sdk

    from stringfold.rig.bus_groups import table_update_crc

    ph = sdk.PacketHandler(2.0)
    rng = random.Random(11)
    for _ in range(200):
        n = rng.randint(0, 70)
        data = [rng.randrange(256) for _ in range(n + rng.randint(0, 5))]
        crc = rng.randrange(1 << 16)
        assert table_update_crc(crc, data, n) == ph.updateCRC(crc, data, n)
    ping = [0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x01]
    assert table_update_crc(0, ping, len(ping)) == 0x4E19


def test_the_waiting_port_reads_what_arrived_and_does_not_wait_past_the_packet_timeout():
    """MotorsBus's PortHandler on a device path waits in select for a byte, at most until
    the SDK's packet timeout: bytes already there come back at once, and with the timeout
    spent it returns nothing rather than block (no wall clock asserted)."""
    import os
    import tty

    import dynamixel_sdk as sdk

    from stringfold.rig.motors_bus import waiting_port_handler

    master, slave = os.openpty()
    tty.setraw(slave)
    try:
        port = waiting_port_handler(sdk, os.ttyname(slave))
        assert isinstance(port, sdk.PortHandler)
        assert port.openPort()
        try:
            os.write(master, b"\xff\xff\xfd")
            port.setPacketTimeoutMillis(1000)
            got = b""
            while len(got) < 3:
                got += bytes(port.readPort(3 - len(got)))
            assert got == b"\xff\xff\xfd"
            port.setPacketTimeoutMillis(0)  # nothing coming and no time left: no wait
            assert bytes(port.readPort(4)) == b""
        finally:
            port.closePort()
    finally:
        os.close(master)
        os.close(slave)
