"""X-series control-table facts the rig uses, as plain data.

The rig keeps its own copy of these facts (from the ROBOTIS e-manual, Protocol 2.0,
XM430-W350 and XL430-W250): the emulator in ``firmware_sim`` is an independent witness
of the hardware and is never imported here.

Every register is a :class:`Reg` member whose value is ``(address, size)`` in bytes;
:data:`SIGNED` lists the registers read as two's-complement numbers.
"""
from __future__ import annotations

import math
from enum import Enum, IntEnum, IntFlag

__all__ = [
    "ACCELERATION_UNIT_RPM2",
    "ALERT_BIT",
    "BAUD_VALUES",
    "CURRENT_UNIT_MA",
    "EEPROM_END",
    "FACTORY_BAUD",
    "MODEL_NAMES",
    "RETURN_DELAY_UNIT_US",
    "SIGNED",
    "TICKS_PER_REV",
    "VELOCITY_UNIT_RPM",
    "VOLTAGE_UNIT_V",
    "HardwareError",
    "Model",
    "OperatingMode",
    "Reg",
    "StatusError",
    "decode",
    "encode",
    "hardware_error_names",
    "has_register",
    "status_error_names",
]


class Reg(Enum):
    """X-series registers: value ``(address, size in bytes)``."""

    MODEL_NUMBER = (0, 2)
    FIRMWARE_VERSION = (6, 1)
    ID = (7, 1)
    BAUD_RATE = (8, 1)
    RETURN_DELAY_TIME = (9, 1)
    DRIVE_MODE = (10, 1)
    OPERATING_MODE = (11, 1)
    HOMING_OFFSET = (20, 4)
    TEMPERATURE_LIMIT = (31, 1)
    MAX_VOLTAGE_LIMIT = (32, 2)
    MIN_VOLTAGE_LIMIT = (34, 2)
    CURRENT_LIMIT = (38, 2)          # XM430 only
    VELOCITY_LIMIT = (44, 4)
    SHUTDOWN = (63, 1)
    TORQUE_ENABLE = (64, 1)
    LED = (65, 1)
    STATUS_RETURN_LEVEL = (68, 1)
    HARDWARE_ERROR_STATUS = (70, 1)
    BUS_WATCHDOG = (98, 1)
    GOAL_CURRENT = (102, 2)          # XM430 only
    GOAL_VELOCITY = (104, 4)
    PROFILE_ACCELERATION = (108, 4)
    PROFILE_VELOCITY = (112, 4)
    GOAL_POSITION = (116, 4)
    MOVING = (122, 1)
    MOVING_STATUS = (123, 1)
    PRESENT_CURRENT = (126, 2)       # XL430: Present Load (0.1 %)
    PRESENT_VELOCITY = (128, 4)
    PRESENT_POSITION = (132, 4)
    PRESENT_INPUT_VOLTAGE = (144, 2)
    PRESENT_TEMPERATURE = (146, 1)
    INDIRECT_ADDRESS_1 = (168, 2)    # Indirect Address k at 168 + 2 (k - 1)
    INDIRECT_DATA_1 = (224, 1)       # Indirect Data k at 224 + (k - 1)

    @property
    def address(self) -> int:
        return self.value[0]

    @property
    def size(self) -> int:
        return self.value[1]


#: Registers holding signed numbers.
SIGNED = frozenset({Reg.HOMING_OFFSET, Reg.GOAL_CURRENT, Reg.GOAL_VELOCITY, Reg.GOAL_POSITION,
                    Reg.PRESENT_CURRENT, Reg.PRESENT_VELOCITY, Reg.PRESENT_POSITION,
                    Reg.BUS_WATCHDOG})
#: Addresses below this are EEPROM (writable only with torque off).
EEPROM_END = 64


class Model(IntEnum):
    """Model numbers (ping reply)."""

    XM430_W350 = 1020
    XL430_W250 = 1060


MODEL_NAMES = {Model.XM430_W350: "XM430-W350", Model.XL430_W250: "XL430-W250"}

#: Registers a model lacks.
_MISSING = {Model.XL430_W250: frozenset({Reg.CURRENT_LIMIT, Reg.GOAL_CURRENT})}


def has_register(model: int, reg: Reg) -> bool:
    """Whether servo ``model`` (number) has ``reg`` (unknown models: assumed yes)."""
    return reg not in _MISSING.get(model, frozenset())


class OperatingMode(IntEnum):
    """Operating Mode (11) values."""

    CURRENT = 0
    VELOCITY = 1
    POSITION = 3
    EXTENDED_POSITION = 4          # multi-turn, +-256 rev
    CURRENT_BASED_POSITION = 5     # multi-turn with a current bound (XM430 only)
    PWM = 16


class HardwareError(IntFlag):
    """Hardware Error Status (70) bits."""

    INPUT_VOLTAGE = 0x01
    OVERHEATING = 0x04
    ENCODER = 0x08
    ELECTRICAL_SHOCK = 0x10
    OVERLOAD = 0x20


class StatusError(IntEnum):
    """Error numbers in bits 0-6 of a status packet's error byte."""

    RESULT_FAIL = 1
    INSTRUCTION = 2
    CRC = 3
    DATA_RANGE = 4
    DATA_LENGTH = 5
    DATA_LIMIT = 6
    ACCESS = 7


#: Bit 7 of a status packet's error byte: a hardware error is present (read 70).
ALERT_BIT = 0x80

TICKS_PER_REV = 4096
CURRENT_UNIT_MA = 2.69
VELOCITY_UNIT_RPM = 0.229
ACCELERATION_UNIT_RPM2 = 214.577
VOLTAGE_UNIT_V = 0.1
#: Return Delay Time (9) unit (us).
RETURN_DELAY_UNIT_US = 2
TICKS_PER_RAD = TICKS_PER_REV / (2 * math.pi)

#: Baud Rate (8) register value -> bit/s.
BAUD_VALUES = {0: 9600, 1: 57600, 2: 115200, 3: 1_000_000, 4: 2_000_000, 5: 3_000_000,
               6: 4_000_000, 7: 4_500_000}
#: The servos' factory Baud Rate (bit/s): register value 1.
FACTORY_BAUD = BAUD_VALUES[1]


def decode(reg: Reg, raw: int) -> int:
    """Register value from the unsigned number on the wire (two's complement if signed)."""
    if reg in SIGNED:
        bits = 8 * reg.size
        if raw >= 1 << (bits - 1):
            raw -= 1 << bits
    return int(raw)


def encode(reg: Reg, value: int) -> int:
    """Unsigned number to put on the wire for ``value`` (ValueError if it does not fit)."""
    value = int(value)
    bits = 8 * reg.size
    lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if reg in SIGNED else (0, (1 << bits) - 1)
    if not lo <= value <= hi:
        raise ValueError(f"{reg.name} = {value} does not fit in {reg.size} byte(s) ({lo}..{hi})")
    return value & ((1 << bits) - 1)


def hardware_error_names(bits: int) -> list[str]:
    """Names of the Hardware Error Status bits set in ``bits`` (unknown bits as hex)."""
    names = [e.name.lower() for e in HardwareError if bits & e.value]
    rest = bits & ~sum(e.value for e in HardwareError)
    if rest:
        names.append(f"0x{rest:02x}")
    return names


def status_error_names(error: int) -> list[str]:
    """Names in a status packet's error byte: the error number and the Alert bit."""
    names = []
    num = error & 0x7F
    if num:
        try:
            names.append(StatusError(num).name.lower())
        except ValueError:
            names.append(f"error {num}")
    if error & ALERT_BIT:
        names.append("alert")
    return names
