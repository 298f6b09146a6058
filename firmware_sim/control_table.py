"""Control tables of the emulated servos (XM430-W350, XL430-W250) as plain data.

Each model is a mapping ``{Item: Entry(address, size, access, default, min, max)}``.
``min``/``max`` are the static range of the register (a write outside it is a Data Range
error); limits that depend on other registers (position, velocity, current, PWM limits)
are applied by :mod:`firmware_sim.register_file` (Data Limit error). A negative ``min`` marks a
signed (two's complement) register. Addresses 0-63 are EEPROM (writable only with Torque
Enable = 0), 64 and up RAM.

The figures come from the ROBOTIS e-manual (X-series, Protocol 2.0 control tables) and are
kept independent of the ``rig`` package on purpose: the emulator is a second, independent
witness of the hardware, so a mistake in one table is not silently shared by the other.
"""
from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from enum import Enum, IntEnum, auto
from typing import NamedTuple

from stringfold.planner import InputError

log = logging.getLogger(__name__)

EEPROM_END = 64  # addresses below are EEPROM
INDIRECT_COUNT_PER_BLOCK = 28
INDIRECT_ADDRESS_1 = 168
INDIRECT_DATA_1 = 224
INDIRECT_ADDRESS_29 = 578
INDIRECT_DATA_29 = 634
TABLE_SIZE = INDIRECT_DATA_29 + INDIRECT_COUNT_PER_BLOCK  # 662
#: Addresses an Indirect Address may name (the e-manual's 64..661).
INDIRECT_TARGET_RANGE = (64, TABLE_SIZE - 1)


class Access(Enum):
    """Register access."""

    R = "R"
    RW = "RW"


class Item(IntEnum):
    """Control-table items of the X series (not every model has every item)."""

    MODEL_NUMBER = auto()
    MODEL_INFORMATION = auto()
    FIRMWARE_VERSION = auto()
    ID = auto()
    BAUD_RATE = auto()
    RETURN_DELAY_TIME = auto()
    DRIVE_MODE = auto()
    OPERATING_MODE = auto()
    SECONDARY_ID = auto()
    PROTOCOL_TYPE = auto()
    HOMING_OFFSET = auto()
    MOVING_THRESHOLD = auto()
    TEMPERATURE_LIMIT = auto()
    MAX_VOLTAGE_LIMIT = auto()
    MIN_VOLTAGE_LIMIT = auto()
    PWM_LIMIT = auto()
    CURRENT_LIMIT = auto()
    VELOCITY_LIMIT = auto()
    MAX_POSITION_LIMIT = auto()
    MIN_POSITION_LIMIT = auto()
    SHUTDOWN = auto()
    TORQUE_ENABLE = auto()
    LED = auto()
    STATUS_RETURN_LEVEL = auto()
    REGISTERED_INSTRUCTION = auto()
    HARDWARE_ERROR_STATUS = auto()
    VELOCITY_I_GAIN = auto()
    VELOCITY_P_GAIN = auto()
    POSITION_D_GAIN = auto()
    POSITION_I_GAIN = auto()
    POSITION_P_GAIN = auto()
    FEEDFORWARD_2ND_GAIN = auto()
    FEEDFORWARD_1ST_GAIN = auto()
    BUS_WATCHDOG = auto()
    GOAL_PWM = auto()
    GOAL_CURRENT = auto()
    GOAL_VELOCITY = auto()
    PROFILE_ACCELERATION = auto()
    PROFILE_VELOCITY = auto()
    GOAL_POSITION = auto()
    REALTIME_TICK = auto()
    MOVING = auto()
    MOVING_STATUS = auto()
    PRESENT_PWM = auto()
    PRESENT_CURRENT = auto()  # Present Load (0.1 %) on the XL430-W250
    PRESENT_VELOCITY = auto()
    PRESENT_POSITION = auto()
    VELOCITY_TRAJECTORY = auto()
    POSITION_TRAJECTORY = auto()
    PRESENT_INPUT_VOLTAGE = auto()
    PRESENT_TEMPERATURE = auto()


class Entry(NamedTuple):
    """One register: where it is, how wide, who may write it, and its static range."""

    address: int
    size: int
    access: Access
    default: int
    min: int
    max: int

    @property
    def signed(self) -> bool:
        return self.min < 0

    @property
    def eeprom(self) -> bool:
        return self.address < EEPROM_END


class OperatingMode(IntEnum):
    """Values of Operating Mode (11)."""

    CURRENT = 0
    VELOCITY = 1
    POSITION = 3
    EXTENDED_POSITION = 4
    CURRENT_BASED_POSITION = 5
    PWM = 16


class HardwareError(IntEnum):
    """Bits of Hardware Error Status (70) and of the Shutdown mask (63)."""

    INPUT_VOLTAGE = 0x01
    OVERHEATING = 0x04
    MOTOR_ENCODER = 0x08
    ELECTRICAL_SHOCK = 0x10
    OVERLOAD = 0x20


class DriveMode(IntEnum):
    """Bits of Drive Mode (10)."""

    REVERSE = 0x01
    TIME_BASED_PROFILE = 0x04
    TORQUE_ON_BY_GOAL_UPDATE = 0x08  # accepted and stored; the emulator does not act on it


#: The operating modes that follow Goal Position.
POSITION_MODES = frozenset({OperatingMode.POSITION, OperatingMode.EXTENDED_POSITION,
                            OperatingMode.CURRENT_BASED_POSITION})


class Model(Enum):
    """The emulated models (value: the command-line name)."""

    XM430_W350 = "xm430-w350"
    XL430_W250 = "xl430-w250"


#: Baud Rate (8) value -> bits per second.
BAUD_RATES: Mapping[int, int] = {0: 9600, 1: 57600, 2: 115200, 3: 1_000_000, 4: 2_000_000,
                                 5: 3_000_000, 6: 4_000_000, 7: 4_500_000}

#: Register units.
POSITION_COUNTS_PER_REV = 4096
VELOCITY_UNIT_RPM = 0.229
ACCELERATION_UNIT_RPM2 = 214.577
CURRENT_UNIT_A = 0.00269
VOLTAGE_UNIT_V = 0.1
EXTENDED_POSITION_RANGE = 1_048_575  # +-256 revolutions
#: Return Delay Time (9) unit, seconds.
RETURN_DELAY_UNIT_S = 2e-6
#: Bus Watchdog (98) unit, seconds.
WATCHDOG_UNIT_S = 0.020
#: Position counts per radian of the output shaft.
COUNTS_PER_RAD = POSITION_COUNTS_PER_REV / (2 * math.pi)
#: One Velocity unit (0.229 rpm) in counts per second.
VELOCITY_UNIT_CPS = VELOCITY_UNIT_RPM / 60.0 * POSITION_COUNTS_PER_REV
#: One Profile Acceleration unit (214.577 rev/min^2) in counts per second squared.
ACCELERATION_UNIT_CPS2 = ACCELERATION_UNIT_RPM2 / 3600.0 * POSITION_COUNTS_PER_REV


def _common(model_number: int, firmware: int, *, velocity_limit: int, max_voltage: int,
            min_voltage: int, voltage_range: tuple[int, int], temperature_limit: int,
            position_p: int, velocity_i: int, velocity_p: int) -> dict[Item, Entry]:
    R, RW = Access.R, Access.RW
    ext = EXTENDED_POSITION_RANGE
    vmin, vmax = voltage_range
    return {
        Item.MODEL_NUMBER: Entry(0, 2, R, model_number, 0, 65535),
        Item.MODEL_INFORMATION: Entry(2, 4, R, 0, 0, 2**32 - 1),
        Item.FIRMWARE_VERSION: Entry(6, 1, R, firmware, 0, 255),
        Item.ID: Entry(7, 1, RW, 1, 0, 252),
        Item.BAUD_RATE: Entry(8, 1, RW, 1, 0, 7),
        Item.RETURN_DELAY_TIME: Entry(9, 1, RW, 250, 0, 254),
        Item.DRIVE_MODE: Entry(10, 1, RW, 0, 0, 13),
        Item.OPERATING_MODE: Entry(11, 1, RW, 3, 0, 16),
        Item.SECONDARY_ID: Entry(12, 1, RW, 255, 0, 255),
        Item.PROTOCOL_TYPE: Entry(13, 1, RW, 2, 1, 2),
        Item.HOMING_OFFSET: Entry(20, 4, RW, 0, -ext, ext),
        Item.MOVING_THRESHOLD: Entry(24, 4, RW, 10, 0, 1023),
        Item.TEMPERATURE_LIMIT: Entry(31, 1, RW, temperature_limit, 0, 100),
        Item.MAX_VOLTAGE_LIMIT: Entry(32, 2, RW, max_voltage, vmin, vmax),
        Item.MIN_VOLTAGE_LIMIT: Entry(34, 2, RW, min_voltage, vmin, vmax),
        Item.PWM_LIMIT: Entry(36, 2, RW, 885, 0, 885),
        Item.VELOCITY_LIMIT: Entry(44, 4, RW, velocity_limit, 0, 1023),
        Item.MAX_POSITION_LIMIT: Entry(48, 4, RW, 4095, 0, 4095),
        Item.MIN_POSITION_LIMIT: Entry(52, 4, RW, 0, 0, 4095),
        Item.SHUTDOWN: Entry(63, 1, RW, 0x34, 0, 0x3F),
        Item.TORQUE_ENABLE: Entry(64, 1, RW, 0, 0, 1),
        Item.LED: Entry(65, 1, RW, 0, 0, 1),
        Item.STATUS_RETURN_LEVEL: Entry(68, 1, RW, 2, 0, 2),
        Item.REGISTERED_INSTRUCTION: Entry(69, 1, R, 0, 0, 1),
        Item.HARDWARE_ERROR_STATUS: Entry(70, 1, R, 0, 0, 255),
        Item.VELOCITY_I_GAIN: Entry(76, 2, RW, velocity_i, 0, 16383),
        Item.VELOCITY_P_GAIN: Entry(78, 2, RW, velocity_p, 0, 16383),
        Item.POSITION_D_GAIN: Entry(80, 2, RW, 0, 0, 16383),
        Item.POSITION_I_GAIN: Entry(82, 2, RW, 0, 0, 16383),
        Item.POSITION_P_GAIN: Entry(84, 2, RW, position_p, 0, 16383),
        Item.FEEDFORWARD_2ND_GAIN: Entry(88, 2, RW, 0, 0, 16383),
        Item.FEEDFORWARD_1ST_GAIN: Entry(90, 2, RW, 0, 0, 16383),
        # -1 is the watchdog-error state the servo enters itself; writes take 0..127
        Item.BUS_WATCHDOG: Entry(98, 1, RW, 0, -1, 127),
        Item.GOAL_PWM: Entry(100, 2, RW, 0, -885, 885),
        Item.GOAL_VELOCITY: Entry(104, 4, RW, 0, -1023, 1023),
        Item.PROFILE_ACCELERATION: Entry(108, 4, RW, 0, 0, 32767),
        Item.PROFILE_VELOCITY: Entry(112, 4, RW, 0, 0, 32767),
        Item.GOAL_POSITION: Entry(116, 4, RW, 0, -ext, ext),
        Item.REALTIME_TICK: Entry(120, 2, R, 0, 0, 32767),
        Item.MOVING: Entry(122, 1, R, 0, 0, 1),
        Item.MOVING_STATUS: Entry(123, 1, R, 0, 0, 255),
        Item.PRESENT_PWM: Entry(124, 2, R, 0, -885, 885),
        Item.PRESENT_VELOCITY: Entry(128, 4, R, 0, -2**31, 2**31 - 1),
        Item.PRESENT_POSITION: Entry(132, 4, R, 0, -2**31, 2**31 - 1),
        Item.VELOCITY_TRAJECTORY: Entry(136, 4, R, 0, -2**31, 2**31 - 1),
        Item.POSITION_TRAJECTORY: Entry(140, 4, R, 0, -2**31, 2**31 - 1),
        Item.PRESENT_INPUT_VOLTAGE: Entry(144, 2, R, 120, 0, 65535),
        Item.PRESENT_TEMPERATURE: Entry(146, 1, R, 25, 0, 255),
    }


def _xm430_w350() -> dict[Item, Entry]:
    t = _common(1020, 48, velocity_limit=200, max_voltage=160, min_voltage=95,
                voltage_range=(95, 160), temperature_limit=80, position_p=800,
                velocity_i=1920, velocity_p=100)
    t[Item.CURRENT_LIMIT] = Entry(38, 2, Access.RW, 1193, 0, 1193)
    t[Item.GOAL_CURRENT] = Entry(102, 2, Access.RW, 0, -1193, 1193)
    t[Item.PRESENT_CURRENT] = Entry(126, 2, Access.R, 0, -32768, 32767)
    return dict(sorted(t.items(), key=lambda kv: kv[1].address))


def _xl430_w250() -> dict[Item, Entry]:
    t = _common(1060, 46, velocity_limit=265, max_voltage=140, min_voltage=60,
                voltage_range=(60, 140), temperature_limit=72, position_p=640,
                velocity_i=1000, velocity_p=100)
    # Present Load, 0.1 % of the maximum torque
    t[Item.PRESENT_CURRENT] = Entry(126, 2, Access.R, 0, -1000, 1000)
    return dict(sorted(t.items(), key=lambda kv: kv[1].address))


class MotorSpec(NamedTuple):
    """Datasheet figures of a model's motor at its nominal voltage (SI units).

    ``torque_constant_nm_per_a`` is stall torque over stall current (the e-manual gives
    stall torque 4.1 N·m at 2.3 A for the XM430-W350 at 12 V: 1.78 N·m/A; 1.5 N·m at 1.4 A
    for the XL430-W250 at 12 V).
    """

    stall_torque_nm: float
    stall_current_a: float
    no_load_speed_rpm: float
    nominal_voltage_v: float

    @property
    def torque_constant_nm_per_a(self) -> float:
        return self.stall_torque_nm / self.stall_current_a


CONTROL_TABLES: Mapping[Model, Mapping[Item, Entry]] = {
    Model.XM430_W350: _xm430_w350(),
    Model.XL430_W250: _xl430_w250(),
}

MODEL_NUMBERS: Mapping[Model, int] = {m: t[Item.MODEL_NUMBER].default
                                      for m, t in CONTROL_TABLES.items()}

OPERATING_MODES: Mapping[Model, frozenset[int]] = {
    Model.XM430_W350: frozenset({0, 1, 3, 4, 5, 16}),
    Model.XL430_W250: frozenset({1, 3, 4, 16}),
}

MOTORS: Mapping[Model, MotorSpec] = {
    Model.XM430_W350: MotorSpec(4.1, 2.3, 46.0, 12.0),
    Model.XL430_W250: MotorSpec(1.5, 1.4, 57.0, 12.0),
}


def indirect_address_of(k: int) -> int:
    """Address of Indirect Address ``k`` (1..56)."""
    if not 1 <= k <= 2 * INDIRECT_COUNT_PER_BLOCK:
        raise ValueError(f"indirect index {k} outside 1..56")
    if k <= INDIRECT_COUNT_PER_BLOCK:
        return INDIRECT_ADDRESS_1 + 2 * (k - 1)
    return INDIRECT_ADDRESS_29 + 2 * (k - 1 - INDIRECT_COUNT_PER_BLOCK)


def indirect_data_of(k: int) -> int:
    """Address of Indirect Data ``k`` (1..56)."""
    if not 1 <= k <= 2 * INDIRECT_COUNT_PER_BLOCK:
        raise ValueError(f"indirect index {k} outside 1..56")
    if k <= INDIRECT_COUNT_PER_BLOCK:
        return INDIRECT_DATA_1 + k - 1
    return INDIRECT_DATA_29 + k - 1 - INDIRECT_COUNT_PER_BLOCK


def indirect_index_of_data(address: int) -> int | None:
    """Which Indirect Data (1..56) lives at ``address``, or None."""
    if INDIRECT_DATA_1 <= address < INDIRECT_DATA_1 + INDIRECT_COUNT_PER_BLOCK:
        return address - INDIRECT_DATA_1 + 1
    if INDIRECT_DATA_29 <= address < INDIRECT_DATA_29 + INDIRECT_COUNT_PER_BLOCK:
        return address - INDIRECT_DATA_29 + 1 + INDIRECT_COUNT_PER_BLOCK
    return None


def indirect_index_of_address(address: int) -> int | None:
    """Which Indirect Address (1..56) starts at ``address``, or None."""
    for base, first in ((INDIRECT_ADDRESS_1, 1), (INDIRECT_ADDRESS_29, 29)):
        off = address - base
        if 0 <= off < 2 * INDIRECT_COUNT_PER_BLOCK and off % 2 == 0:
            return first + off // 2
    return None


def baud_value_of(bps: int) -> int:
    """Baud Rate (8) register value for a line speed.

    Parameters
    ----------
    bps : int
        Line speed, bits per second.

    Raises
    ------
    InputError
        No servo speaks ``bps`` (a ValueError).
    """
    for value, rate in BAUD_RATES.items():
        if rate == bps:
            return value
    raise InputError(f"{bps} baud is not a Dynamixel rate: choose one of "
                     + ", ".join(str(r) for r in BAUD_RATES.values()))


def parse_model(name: str) -> Model:
    """Model from a command-line name (``xm430-w350``) or a model number (``1020``).

    Raises
    ------
    InputError
        An unknown model (a ValueError).
    """
    key = name.strip().lower()
    for m in Model:
        if key in (m.value, m.name.lower(), str(MODEL_NUMBERS[m])):
            return m
    raise InputError(f"unknown model {name!r}: choose one of "
                     + ", ".join(m.value for m in Model))
