"""The emulated servo at unit level (no pty): instructions, errors, motion, faults."""
from __future__ import annotations

import json
import math

import pytest

import jsonschema

from stringfold.firmware_sim.control_table import (
    ACCELERATION_UNIT_CPS2,
    CONTROL_TABLES,
    MOTORS,
    VELOCITY_UNIT_CPS,
    HardwareError,
    Item,
    Model,
    indirect_address_of,
    indirect_data_of,
)
from stringfold.firmware_sim.faults import FAULTS_SCHEMA, FaultFileError, FaultSchedule, PlantFault
from stringfold.firmware_sim.protocol import (
    ALERT_BIT,
    BROADCAST_ID,
    CLEAR_MULTI_TURN_KEY,
    ErrorCode,
    Instruction,
    PacketParser,
    build_instruction,
    le_bytes,
)
from stringfold.firmware_sim.motion_profile import Trajectory
from stringfold.firmware_sim.motor_model import OVERLOAD_TRIP_S
from stringfold.firmware_sim.servo import Servo


def send(servo, inst, params=b"", t=0.0, sid=None, corrupt=False):
    raw = bytearray(build_instruction(servo.servo_id if sid is None else sid, inst, bytes(params)))
    if corrupt:
        raw[-1] ^= 0xFF
    (pk,) = PacketParser().feed(bytes(raw))
    return servo.respond(pk, t)


def write(servo, item, value, t=0.0):
    e = servo.table[item]
    return send(servo, Instruction.WRITE, le_bytes(e.address, 2) + le_bytes(value, e.size), t)


def read(servo, item, t=0.0):
    e = servo.table[item]
    r = send(servo, Instruction.READ, le_bytes(e.address, 2) + le_bytes(e.size, 2), t)
    return int.from_bytes(r.params, "little", signed=e.signed), r.error


@pytest.mark.parametrize("model,number", [(Model.XM430_W350, 1020), (Model.XL430_W250, 1060)])
def test_ping_reports_model_number(model, number):
    r = send(Servo(5, model), Instruction.PING)
    assert r.servo_id == 5 and r.error == 0
    assert r.params[0] | r.params[1] << 8 == number


def test_tables_are_consistent_data():
    for model, table in CONTROL_TABLES.items():
        seen = set()
        for item, e in table.items():
            span = set(range(e.address, e.address + e.size))
            assert not span & seen, f"{model} {item} overlaps"
            seen |= span
            assert e.min <= e.default <= e.max or item is Item.PRESENT_INPUT_VOLTAGE
    assert Item.CURRENT_LIMIT not in CONTROL_TABLES[Model.XL430_W250]
    assert Item.GOAL_CURRENT not in CONTROL_TABLES[Model.XL430_W250]
    assert MOTORS[Model.XM430_W350].torque_constant_nm_per_a == pytest.approx(1.78, abs=0.01)


def test_read_write_round_trip_signed_and_errors():
    s = Servo(1)
    assert write(s, Item.HOMING_OFFSET, -1234).error == 0
    assert read(s, Item.HOMING_OFFSET) == (-1234, 0)
    e = s.table[Item.GOAL_POSITION]
    # partial write of a 4-byte item
    assert send(s, Instruction.WRITE, le_bytes(e.address, 2) + b"\x01\x02").error == ErrorCode.DATA_LENGTH
    assert write(s, Item.PRESENT_POSITION, 5).error == ErrorCode.ACCESS  # read-only
    assert send(s, Instruction.WRITE, le_bytes(14, 2) + b"\x00").error == ErrorCode.ACCESS  # reserved
    assert write(s, Item.RETURN_DELAY_TIME, 255).error == ErrorCode.DATA_RANGE
    assert write(s, Item.OPERATING_MODE, 2).error == ErrorCode.DATA_RANGE
    assert write(s, Item.GOAL_POSITION, 5000).error == ErrorCode.DATA_LIMIT  # mode 3 limits
    assert write(s, Item.GOAL_VELOCITY, 300).error == ErrorCode.DATA_LIMIT  # > velocity limit 200
    assert read(s, Item.GOAL_POSITION)[0] == 2048  # failed writes change nothing
    # read past the table end
    r = send(s, Instruction.READ, le_bytes(660, 2) + le_bytes(10, 2))
    assert r.error == ErrorCode.ACCESS and r.params == b""
    # a multi-item read spans reserved bytes (they read 0)
    r = send(s, Instruction.READ, le_bytes(0, 2) + le_bytes(20, 2))
    assert len(r.params) == 20 and r.params[14] == 0 and r.params[7] == 1


def test_eeprom_write_with_torque_on_is_access_error():
    s = Servo(1)
    assert write(s, Item.TORQUE_ENABLE, 1).error == 0
    assert write(s, Item.OPERATING_MODE, 4).error == ErrorCode.ACCESS
    assert write(s, Item.VELOCITY_LIMIT, 100).error == ErrorCode.ACCESS
    assert write(s, Item.TORQUE_ENABLE, 0).error == 0
    assert write(s, Item.OPERATING_MODE, 4).error == 0


def test_xl430_has_no_current_based_position_or_goal_current():
    s = Servo(1, Model.XL430_W250)
    assert write(s, Item.OPERATING_MODE, 5).error == ErrorCode.DATA_RANGE
    r = send(s, Instruction.WRITE, le_bytes(102, 2) + le_bytes(100, 2))
    assert r.error == ErrorCode.ACCESS


def test_status_return_level_and_broadcast_silence():
    s = Servo(1)
    assert send(s, Instruction.WRITE, le_bytes(65, 2) + b"\x01", sid=BROADCAST_ID) is None
    assert s.get(Item.LED) == 1  # executed, silently
    assert send(s, Instruction.PING, sid=BROADCAST_ID).servo_id == 1
    write(s, Item.STATUS_RETURN_LEVEL, 1)
    assert write(s, Item.LED, 0) is None
    assert read(s, Item.LED) == (0, 0)
    write(s, Item.STATUS_RETURN_LEVEL, 0)
    assert send(s, Instruction.READ, le_bytes(65, 2) + le_bytes(1, 2)) is None
    assert send(s, Instruction.PING).error == 0  # ping always answers
    assert send(s, Instruction.PING, sid=2) is None  # other IDs: silent


def test_crc_error_answered_only_by_the_addressed_servo():
    s = Servo(1)
    r = send(s, Instruction.WRITE, le_bytes(65, 2) + b"\x01", corrupt=True)
    assert r.error == ErrorCode.CRC and s.get(Item.LED) == 0  # not executed
    assert send(s, Instruction.PING, sid=BROADCAST_ID, corrupt=True) is None
    assert send(s, Instruction.PING, sid=2, corrupt=True) is None
    assert send(s, 0x77).error == ErrorCode.INSTRUCTION


def test_reg_write_and_action():
    s = Servo(1)
    e = s.table[Item.LED]
    assert send(s, Instruction.ACTION).error == ErrorCode.INSTRUCTION
    assert send(s, Instruction.REG_WRITE, le_bytes(e.address, 2) + b"\x01").error == 0
    assert s.get(Item.LED) == 0 and read(s, Item.REGISTERED_INSTRUCTION)[0] == 1
    assert send(s, Instruction.ACTION, sid=BROADCAST_ID) is None
    assert s.get(Item.LED) == 1 and read(s, Item.REGISTERED_INSTRUCTION)[0] == 0


def test_torque_enable_sets_goal_to_present_and_profile_move_timing():
    s = Servo(1, initial_position=1000)
    write(s, Item.GOAL_POSITION, 3000)
    write(s, Item.TORQUE_ENABLE, 1, t=0.0)
    assert read(s, Item.GOAL_POSITION)[0] == 1000  # no jump on torque on
    write(s, Item.PROFILE_VELOCITY, 100)
    write(s, Item.PROFILE_ACCELERATION, 50)
    write(s, Item.GOAL_POSITION, 3000, t=1.0)
    v = 100 * VELOCITY_UNIT_CPS
    a = 50 * ACCELERATION_UNIT_CPS2
    d = 2000
    assert d > v * v / a  # a trapezoid with a cruise
    duration = d / v + v / a
    s.advance(1.0 + duration / 2)
    assert s.get(Item.PRESENT_POSITION) == pytest.approx(2000, abs=2)  # symmetric profile
    assert s.get(Item.MOVING) == 1 and s.get(Item.MOVING_STATUS) & 0x02
    assert s.get(Item.PRESENT_VELOCITY) == pytest.approx(100, abs=1)
    s.advance(1.0 + duration - 0.01)
    assert s.get(Item.MOVING) == 1
    s.advance(1.0 + duration + 0.001)
    assert s.get(Item.PRESENT_POSITION) == 3000 and s.get(Item.MOVING) == 0
    assert s.get(Item.MOVING_STATUS) & 0x01  # in position
    assert (s.get(Item.MOVING_STATUS) >> 4) & 3 == 3  # trapezoidal


def test_profile_velocity_zero_moves_at_velocity_limit():
    tr = Trajectory.to_position(0.0, 0.0, 0.0, 4096.0, 200 * VELOCITY_UNIT_CPS, math.inf)
    assert tr.t_end == pytest.approx(4096 / (200 * VELOCITY_UNIT_CPS))
    # re-planning mid-move from a moving state reaches the new goal at rest
    tr = Trajectory.to_position(0.0, 0.0, 0.0, 4000.0, 1000.0, 2000.0)
    p, v = tr.at(1.0)
    tr2 = Trajectory.to_position(1.0, p, v, 0.0, 1000.0, 2000.0)
    assert tr2.at(tr2.t_end + 1) == (0.0, 0.0)
    assert max(abs(tr2.at(1 + k * 0.01)[1]) for k in range(400)) <= 1000.0 + 1e-6


def test_velocity_mode_ramps_to_goal_velocity():
    s = Servo(1)
    write(s, Item.OPERATING_MODE, 1)
    write(s, Item.PROFILE_ACCELERATION, 10)
    write(s, Item.TORQUE_ENABLE, 1)
    write(s, Item.GOAL_VELOCITY, -100, t=0.0)
    ramp = 100 * VELOCITY_UNIT_CPS / (10 * ACCELERATION_UNIT_CPS2)
    s.advance(ramp + 0.5)
    assert s.get(Item.PRESENT_VELOCITY) == -100 and s.get(Item.MOVING) == 1


def test_drive_mode_reverse_and_homing_offset():
    s = Servo(1, initial_position=0)
    write(s, Item.DRIVE_MODE, 1)
    write(s, Item.HOMING_OFFSET, 500)
    assert read(s, Item.PRESENT_POSITION)[0] == 500
    write(s, Item.TORQUE_ENABLE, 1)
    write(s, Item.GOAL_POSITION, 1500, t=0.0)
    s.advance(5.0)
    assert read(s, Item.PRESENT_POSITION, t=5.0)[0] == 1500
    angle, _ = s.shaft_state()
    assert angle == pytest.approx(-1000 * 2 * math.pi / 4096)  # the shaft turned backwards


def test_reboot_loses_multi_turn_count_and_clears_errors():
    s = Servo(1, initial_position=100)
    write(s, Item.OPERATING_MODE, 4)
    write(s, Item.TORQUE_ENABLE, 1)
    write(s, Item.GOAL_POSITION, 3 * 4096 + 700, t=0.0)
    s.advance(20.0)
    assert s.get(Item.PRESENT_POSITION) == 3 * 4096 + 700
    shaft = s.shaft_state()[0]
    s.inject_hardware_error(HardwareError.OVERLOAD, 20.0)
    assert not s.torque_on and send(s, Instruction.PING, t=20.0).error & ALERT_BIT
    r = send(s, Instruction.REBOOT, t=20.1)
    assert r.error & ALERT_BIT  # the reply goes out before the reset
    assert read(s, Item.HARDWARE_ERROR_STATUS, t=20.2) == (0, 0)
    assert read(s, Item.PRESENT_POSITION, t=20.2)[0] == 700  # same angle mod 4096
    assert s.get(Item.OPERATING_MODE) == 4  # EEPROM kept
    assert s.shaft_state()[0] == pytest.approx(shaft)  # the shaft did not move
    assert write(s, Item.TORQUE_ENABLE, 1, t=20.3).error == 0 and s.torque_on


def test_clear_multi_turn_fails_while_moving():
    s = Servo(1, initial_position=0)
    write(s, Item.OPERATING_MODE, 4)
    write(s, Item.TORQUE_ENABLE, 1)
    write(s, Item.GOAL_POSITION, 2 * 4096 + 10, t=0.0)
    assert send(s, Instruction.CLEAR, CLEAR_MULTI_TURN_KEY, t=0.1).error == ErrorCode.RESULT_FAIL
    s.advance(10.0)
    assert send(s, Instruction.CLEAR, CLEAR_MULTI_TURN_KEY, t=10.0).error == 0
    assert s.get(Item.PRESENT_POSITION) == 10 and s.get(Item.GOAL_POSITION) == 10
    s.advance(12.0)
    assert s.get(Item.PRESENT_POSITION) == 10  # does not drive back to the old goal


@pytest.mark.parametrize("option,id_after,baud_after", [(0xFF, 1, 1), (0x01, 9, 1), (0x02, 9, 3)])
def test_factory_reset_options(option, id_after, baud_after):
    s = Servo(9, baud_rate=3)
    write(s, Item.RETURN_DELAY_TIME, 0)
    r = send(s, Instruction.FACTORY_RESET, bytes([option]))
    assert r.servo_id == 9 and r.error == 0  # answered from the old ID
    assert s.servo_id == id_after and s.baud_value == baud_after
    assert s.get(Item.RETURN_DELAY_TIME) == 250
    assert send(s, Instruction.FACTORY_RESET, b"\x07").error == ErrorCode.DATA_RANGE


def test_broadcast_factory_reset_all_is_ignored():
    s = Servo(9)
    assert send(s, Instruction.FACTORY_RESET, b"\xff", sid=BROADCAST_ID) is None
    assert s.servo_id == 9


def test_load_sets_present_current_and_overload_trips():
    s = Servo(1)
    write(s, Item.TORQUE_ENABLE, 1)
    kt = MOTORS[Model.XM430_W350].torque_constant_nm_per_a
    s.set_load_torque(-kt * 1.0)  # 1 A worth of load
    s.advance(0.1)
    assert s.get(Item.PRESENT_CURRENT) == pytest.approx(1.0 / 0.00269, rel=0.01)
    # a load above what the current limit allows stalls a move against it
    s.set_load_torque(-5.0)
    write(s, Item.GOAL_POSITION, 3000, t=0.2)
    s.advance(0.5)
    assert s.get(Item.PRESENT_POSITION) == 2048 and s.get(Item.MOVING_STATUS) & 0x08
    s.advance(0.2 + OVERLOAD_TRIP_S + 0.05)
    assert s.get(Item.HARDWARE_ERROR_STATUS) & HardwareError.OVERLOAD and not s.torque_on


def test_a_load_beyond_goal_current_but_within_the_motor_stalls_without_overload():
    """Current-based position mode with a low Goal Current (a slack take-up, a tension
    limit): a taut thread stalls the winch at that current; Overload is for loads beyond
    the motor's own output, so the servo keeps torque and answers without an error."""
    s = Servo(1)
    write(s, Item.OPERATING_MODE, 5)  # current-based position
    write(s, Item.TORQUE_ENABLE, 1)
    write(s, Item.GOAL_CURRENT, 30, t=0.0)  # 30 x 2.69 mA
    kt = MOTORS[Model.XM430_W350].torque_constant_nm_per_a
    s.set_load_torque(-kt * 1.0)  # 1 A of load, over ten times the goal current
    write(s, Item.GOAL_POSITION, 3000, t=0.1)
    s.advance(0.1 + 3 * OVERLOAD_TRIP_S)
    assert s.get(Item.PRESENT_POSITION) == 2048  # stalled against the thread
    assert s.get(Item.PRESENT_CURRENT) == pytest.approx(30, abs=1)  # at its Goal Current
    assert s.get(Item.HARDWARE_ERROR_STATUS) == 0 and s.torque_on


def test_unmasked_input_voltage_error_shows_without_shutdown():
    s = Servo(1)
    write(s, Item.TORQUE_ENABLE, 1)
    s.force_input_voltage(9.0)
    s.advance(0.1)
    assert read(s, Item.HARDWARE_ERROR_STATUS, 0.1) == (1, ALERT_BIT)
    assert read(s, Item.PRESENT_INPUT_VOLTAGE, 0.1)[0] == 90 and s.torque_on
    s.force_input_voltage(None)
    assert read(s, Item.HARDWARE_ERROR_STATUS, 0.2) == (0, 0)
    s.force_temperature(90.0)
    s.advance(0.3)
    assert s.get(Item.HARDWARE_ERROR_STATUS) == HardwareError.OVERHEATING and not s.torque_on


def test_bus_watchdog():
    s = Servo(1)
    write(s, Item.TORQUE_ENABLE, 1, t=0.0)
    write(s, Item.BUS_WATCHDOG, 5, t=0.0)  # 100 ms
    write(s, Item.GOAL_POSITION, 4000, t=0.05)
    s.advance(0.2)
    assert s.get(Item.BUS_WATCHDOG) == -1
    pos = s.get(Item.PRESENT_POSITION)
    assert 2048 < pos < 4000 and s.get(Item.GOAL_POSITION) == pos
    assert write(s, Item.GOAL_POSITION, 100, t=0.3).error == ErrorCode.DATA_RANGE
    assert write(s, Item.BUS_WATCHDOG, 0, t=0.3).error == 0
    assert write(s, Item.GOAL_POSITION, 100, t=0.3).error == 0


def test_indirect_address_maps_present_position():
    s = Servo(1, initial_position=0x123)
    for k in range(4):
        e = indirect_address_of(k + 1)
        send(s, Instruction.WRITE, le_bytes(e, 2) + le_bytes(132 + k, 2))
    r = send(s, Instruction.READ, le_bytes(indirect_data_of(1), 2) + le_bytes(4, 2))
    assert int.from_bytes(r.params, "little") == 0x123
    # indirect writes go to the named address, with its checks
    send(s, Instruction.WRITE, le_bytes(indirect_address_of(5), 2) + le_bytes(65, 2))
    assert send(s, Instruction.WRITE, le_bytes(indirect_data_of(5), 2) + b"\x01").error == 0
    assert s.get(Item.LED) == 1
    assert send(s, Instruction.WRITE, le_bytes(indirect_data_of(1), 2) + b"\x01").error \
        == ErrorCode.ACCESS  # present position is read-only


def test_xl430_reports_present_load():
    s = Servo(1, Model.XL430_W250)
    write(s, Item.TORQUE_ENABLE, 1)
    s.set_load_torque(-0.75)  # half the 1.5 N·m stall torque
    s.advance(0.1)
    assert s.get(Item.PRESENT_CURRENT) == 500  # 0.1 % units


def test_fault_file_errors_name_file_and_field(tmp_path):
    path = tmp_path / "f.json"
    path.write_text(json.dumps({"events": [{"type": "unplug", "servo": 1, "at_s": -1}]}))
    with pytest.raises(FaultFileError, match=r"f\.json: events\[0\]\.at_s"):
        FaultSchedule.from_file(path)
    path.write_text(json.dumps({"comms": [{"drop_rate": 2}]}))
    with pytest.raises(FaultFileError, match=r"comms\[0\]\.drop_rate"):
        FaultSchedule.from_file(path)
    path.write_text(json.dumps({"events": [{"type": "melt", "servo": 1, "at_s": 1}]}))
    with pytest.raises(FaultFileError, match=r"events\[0\]\.type"):
        FaultSchedule.from_file(path)
    path.write_text("{")
    with pytest.raises(FaultFileError, match="f.json: not JSON"):
        FaultSchedule.from_file(path)


def test_fault_schedule_is_seeded_and_drives_servos():
    doc = {"seed": 3,
           "comms": [{"servos": [1], "drop_rate": 0.3, "corrupt_rate": 0.2}],
           "events": [{"type": "unplug", "servo": 1, "at_s": 1.0, "duration_s": 1.0},
                      {"type": "snag", "servo": 2, "at_s": 0.5, "duration_s": 1.0},
                      {"type": "broken_thread", "servo": 1, "at_s": 3.0}]}
    jsonschema.validate(doc, FAULTS_SCHEMA)
    fates = [FaultSchedule.from_dict(doc).reply_fate(1, 0.0) for _ in range(1)]
    a = FaultSchedule.from_dict(doc)
    b = FaultSchedule.from_dict(doc)
    assert [a.reply_fate(1, 0.0) for _ in range(50)] == [b.reply_fate(1, 0.0) for _ in range(50)]
    assert fates and not a.reply_fate(2, 0.0).drop
    assert a.plant_faults(2, 1.0) == {PlantFault.SNAG} and a.plant_faults(2, 2.0) == frozenset()
    assert a.plant_faults(1, 99.0) == {PlantFault.BROKEN_THREAD}
    s = Servo(1)
    write(s, Item.TORQUE_ENABLE, 1)
    a.apply([s], 1.5)
    assert send(s, Instruction.PING, t=1.5) is None
    a.apply([s], 2.5)
    assert send(s, Instruction.PING, t=2.5).error == 0 and not s.torque_on  # powered up again


def test_time_based_profile_finishes_on_time():
    s = Servo(1, initial_position=0)
    write(s, Item.DRIVE_MODE, 4)  # time-based profile
    write(s, Item.TORQUE_ENABLE, 1)
    write(s, Item.PROFILE_VELOCITY, 2000)  # total time, ms
    write(s, Item.PROFILE_ACCELERATION, 500)  # acceleration time, ms
    write(s, Item.GOAL_POSITION, 1000, t=0.0)
    s.advance(1.0)
    assert s.get(Item.PRESENT_POSITION) == 500  # symmetric: halfway at half time
    s.advance(1.9)
    assert s.get(Item.MOVING) == 1 and s.get(Item.PRESENT_POSITION) < 1000
    s.advance(2.001)
    assert s.get(Item.MOVING) == 0 and s.get(Item.PRESENT_POSITION) == 1000


def test_fault_events_raise_hardware_errors_at_their_times():
    faults = FaultSchedule.from_dict({"events": [
        {"type": "input_voltage", "servo": 1, "at_s": 1.0, "voltage_v": 17.0, "duration_s": 1.0},
        {"type": "overheat", "servo": 2, "at_s": 1.0, "temperature_c": 95.0},
        {"type": "overload", "servo": 3, "at_s": 2.0}]})
    servos = [Servo(i) for i in (1, 2, 3)]
    for s in servos:
        write(s, Item.TORQUE_ENABLE, 1)
    for t in (0.5, 1.5):
        faults.apply(servos, t)
        for s in servos:
            s.advance(t)
    a, b, c = servos
    assert a.get(Item.HARDWARE_ERROR_STATUS) == HardwareError.INPUT_VOLTAGE and a.torque_on
    assert b.get(Item.HARDWARE_ERROR_STATUS) == HardwareError.OVERHEATING and not b.torque_on
    assert b.get(Item.PRESENT_TEMPERATURE) == 95
    assert c.get(Item.HARDWARE_ERROR_STATUS) == 0 and c.torque_on
    faults.apply(servos, 2.5)
    for s in servos:
        s.advance(2.5)
    assert a.get(Item.HARDWARE_ERROR_STATUS) == 0  # the voltage is back, not latched
    assert c.get(Item.HARDWARE_ERROR_STATUS) == HardwareError.OVERLOAD and not c.torque_on
