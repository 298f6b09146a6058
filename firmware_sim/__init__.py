"""Dynamixel Protocol 2.0 servo emulator on a pseudo-terminal (issue 6).

The far side of the wire: a bus of emulated XM430-W350 / XL430-W250 servos that programs
written for real Dynamixel servos (e.g. ``dynamixel_sdk.PortHandler('/dev/pts/N')``) talk
to unmodified. It may use ``planner`` as its plant, never ``rig``; its control tables are
its own data, kept independent of the rig's.

Modules
-------
protocol
    CRC-16, byte stuffing, the incremental packet parser, status and fast-read replies.
control_table
    The models' control tables as data (:class:`Item` -> :class:`Entry`).
servo
    One servo: memory, instructions, errors, motion on a clock.
motion_profile
    Its velocity-based trapezoids and velocity ramps (:class:`Trajectory`).
plant
    The plant contract (:class:`Plant`), :class:`NoLoadPlant`, :class:`ConstantLoadPlant`.
winch_plant
    Winches reeling a plan's threads against the planner's simulated sheet.
bus
    :class:`SimBus`: servos on a pty with wire timing, a plant thread beside it.
faults
    Seeded fault scenarios (:class:`FaultSchedule`).
commands
    The ``stringfold sim-bus`` command (also ``python -m stringfold.firmware_sim``).

Examples
--------
>>> from firmware_sim import SimBus                                 # doctest: +SKIP
>>> with SimBus.from_ids([1, 2, 3], baud=1_000_000) as bus:         # doctest: +SKIP
...     print(bus.device_path)
"""
from .bus import SimBus
from .control_table import (
    CONTROL_TABLES,
    Entry,
    HardwareError,
    Item,
    Model,
    OperatingMode,
)
from .faults import FaultFileError, FaultSchedule, PlantFault
from .plant import ConstantLoadPlant, NoLoadPlant, Plant
from .protocol import ErrorCode, Instruction, PacketParser, crc16
from .servo import Reply, Servo, ServoError

__all__ = [
    "CONTROL_TABLES", "ConstantLoadPlant", "Entry", "ErrorCode", "FaultFileError",
    "FaultSchedule", "HardwareError", "Instruction", "Item", "Model", "NoLoadPlant",
    "OperatingMode", "PacketParser", "Plant", "PlantFault", "Reply", "Servo", "ServoError",
    "SimBus", "crc16",
]
