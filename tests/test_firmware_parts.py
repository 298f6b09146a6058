"""The emulated servo's parts on their own (no bus, no pty): the register file's write
checks, the motor model's heat and shutdown, a fast-read part, the sim-bus command's errors."""
from __future__ import annotations

import argparse
import json
import math

import pytest

from stringfold.firmware_sim.commands import register_sim_bus, run_sim_bus
from stringfold.firmware_sim.control_table import (
    MOTORS,
    HardwareError,
    Item,
    Model,
    indirect_address_of,
    indirect_data_of,
)
from stringfold.firmware_sim.motor_model import (
    AMBIENT_TEMPERATURE_C,
    TEMPERATURE_RISE_AT_STALL_C,
    THERMAL_TIME_CONSTANT_S,
    MotorModel,
)
from stringfold.firmware_sim.protocol import (
    ErrorCode,
    Instruction,
    PacketParser,
    ServoError,
    build_instruction,
    le_bytes,
)
from stringfold.firmware_sim.register_file import RegisterFile
from stringfold.firmware_sim.servo import Servo
from stringfold.planner import EXIT_BAD_INPUT, run_command


def write_error(regs, address, data):
    """The error number ``check_write`` raises, or None; the write is stored if it passes."""
    try:
        writes = regs.check_write(address, data)
    except ServoError as exc:
        return exc.code
    for w in writes:
        regs.store(w)
    return None


def map_indirect(regs, first, addresses):
    """Point Indirect Address first, first + 1, ... at ``addresses``."""
    for k, a in enumerate(addresses, start=first):
        assert write_error(regs, indirect_address_of(k), le_bytes(a, 2)) is None


def test_register_file_refuses_eeprom_with_torque_on_and_read_only_registers():
    regs = RegisterFile(Model.XM430_W350)
    mode = regs.table[Item.OPERATING_MODE].address
    assert write_error(regs, regs.table[Item.TORQUE_ENABLE].address, b"\x01") is None
    assert write_error(regs, mode, b"\x04") == ErrorCode.ACCESS
    assert regs.get(Item.OPERATING_MODE) == 3
    regs.set(Item.TORQUE_ENABLE, 0)
    assert write_error(regs, mode, b"\x04") is None and regs.get(Item.OPERATING_MODE) == 4
    assert write_error(regs, regs.table[Item.PRESENT_POSITION].address, b"\x00" * 4) \
        == ErrorCode.ACCESS


def test_register_file_write_is_all_or_nothing_across_indirect_data():
    """One write through indirect data sets LED and Goal Velocity; a goal beyond the
    Velocity Limit fails the whole write, LED included."""
    regs = RegisterFile(Model.XM430_W350)
    led, goal = regs.table[Item.LED].address, regs.table[Item.GOAL_VELOCITY].address
    map_indirect(regs, 1, [led, *range(goal, goal + 4)])
    data1 = indirect_data_of(1)
    assert write_error(regs, data1, b"\x01" + le_bytes(250, 4)) == ErrorCode.DATA_LIMIT  # > 200
    assert (regs.get(Item.LED), regs.get(Item.GOAL_VELOCITY)) == (0, 0)
    assert write_error(regs, data1, b"\x01" + le_bytes(-150, 4)) is None
    assert (regs.get(Item.LED), regs.get(Item.GOAL_VELOCITY)) == (1, -150)
    assert regs.read(data1, 5) == b"\x01" + le_bytes(-150, 4)


def test_register_file_indirect_addresses_must_be_whole_and_in_range():
    regs = RegisterFile(Model.XM430_W350)
    a1 = indirect_address_of(1)
    assert write_error(regs, a1, b"\x10") == ErrorCode.DATA_LENGTH  # half of one
    assert write_error(regs, a1, le_bytes(10, 2)) == ErrorCode.DATA_RANGE  # EEPROM: not 64..661
    assert write_error(regs, a1, le_bytes(65, 2)) is None
    assert write_error(regs, indirect_data_of(1), b"\x01") is None and regs.get(Item.LED) == 1
    regs.load_factory_defaults()
    assert regs.read(indirect_data_of(1), 1) == b"\x00" and regs.get(Item.LED) == 0


def loaded_motor(load_fraction):
    regs = RegisterFile(Model.XM430_W350)
    spec = MOTORS[Model.XM430_W350]
    motor = MotorModel(regs, spec, initial_position=2048)
    regs.set(Item.TORQUE_ENABLE, 1)
    motor.hold(0.0)  # the load pulls against reeling in: the motor holds it
    motor.set_load_torque(-load_fraction * spec.stall_torque_nm)
    return regs, motor


def test_motor_model_warms_with_its_time_constant_and_shuts_down_when_too_hot():
    regs, motor = loaded_motor(0.5)  # half the stall current
    t = 0.0
    while t < THERMAL_TIME_CONSTANT_S:
        motor.step(t + 1.0, 1.0)
        t += 1.0
    motor.refresh(t)
    rise = TEMPERATURE_RISE_AT_STALL_C * 0.5 ** 2 * (1 - math.exp(-1))
    assert regs.get(Item.PRESENT_TEMPERATURE) == round(AMBIENT_TEMPERATURE_C + rise)
    assert regs.get(Item.PRESENT_CURRENT) == pytest.approx(0.5 * 2.3 / 0.00269, abs=1)
    assert motor.torque_on and motor.hardware_error_status == 0
    regs.set(Item.TEMPERATURE_LIMIT, 30)  # Overheating is in the factory Shutdown mask
    motor.step(t + 1.0, 1.0)
    motor.refresh(t + 1.0)
    assert not motor.torque_on and motor.shutdown_latched
    assert regs.get(Item.HARDWARE_ERROR_STATUS) == HardwareError.OVERHEATING
    motor.power_up()
    assert motor.hardware_error_status == 0 and not motor.shutdown_latched


def test_motor_model_latch_outside_the_shutdown_mask_keeps_torque():
    regs, motor = loaded_motor(0.0)
    motor.latch(HardwareError.INPUT_VOLTAGE)  # not in the factory mask 0x34
    assert motor.torque_on and motor.hardware_error_status == HardwareError.INPUT_VOLTAGE
    motor.latch(HardwareError.OVERLOAD)
    assert not motor.torque_on and motor.trajectory is None


def test_a_failing_fast_sync_read_part_keeps_its_length():
    s = Servo(1)
    raw = build_instruction(0xFE, Instruction.FAST_SYNC_READ,
                            le_bytes(660, 2) + le_bytes(4, 2) + b"\x01")  # past the table
    (packet,) = PacketParser().feed(raw)
    r = s.respond(packet, 0.0)
    assert r.fast and r.error == ErrorCode.ACCESS and r.params == bytes(4)


def sim_bus_args(*argv):
    parser = argparse.ArgumentParser(prog="stringfold")
    register_sim_bus(parser.add_subparsers())
    return parser.parse_args(["sim-bus", *argv])


@pytest.mark.parametrize("argv,message", [
    (["--return-delay", "300"], "--return-delay 300 outside 0..254"),
    (["--record", "dry.json"], "--record needs --plan"),
    (["--plan", ".", "--spool-radius", "0"], "--spool-radius must be positive"),
])
def test_sim_bus_bad_options_are_one_line_and_exit_2(capsys, argv, message):
    rc = run_command("stringfold sim-bus", run_sim_bus, sim_bus_args("--servos", "1", *argv))
    err = capsys.readouterr().err
    assert rc == EXIT_BAD_INPUT and err.count("\n") == 1
    assert err.startswith("stringfold sim-bus: error: ") and message in err


def test_sim_bus_bad_fault_file_names_the_field(tmp_path, capsys):
    bad = tmp_path / "faults.json"
    bad.write_text(json.dumps({"comms": [{"delay_ms": -1}]}))
    rc = run_command("sim-bus", run_sim_bus, sim_bus_args("--servos", "1", "--faults", str(bad)))
    assert rc == EXIT_BAD_INPUT and "faults.json: comms[0].delay_ms" in capsys.readouterr().err
