"""Dynamixel Protocol 2.0 servo emulator, on a pseudo-terminal or in process on a virtual clock.

The far side of the wire: a bus of emulated XM430-W350 / XL430-W250 servos that programs
written for real Dynamixel servos (e.g. ``dynamixel_sdk.PortHandler('/dev/pts/N')``) talk
to unmodified. It may use ``planner`` as its plant, never ``rig``; its control tables are
its own data, kept independent of the rig's.

Modules
-------
protocol
    CRC-16, byte stuffing, the incremental packet parser, status and fast-read replies;
    the error numbers and :class:`ServoError` that carries one.
control_table
    The models' control tables as data (:class:`Item` -> :class:`Entry`), register units,
    motors, baud rates.
register_file
    One servo's control-table memory: indirect address/data, the write checks (EEPROM with
    torque off only, read-only registers, ranges, limits).
motor_model
    One servo's physics: shaft, trajectory, load, heat, overload, hardware errors,
    shutdown, and the live registers.
motion_profile
    Velocity-based trapezoids and velocity ramps (:class:`Trajectory`).
instructions
    The Protocol 2.0 instruction handlers: who answers what (:class:`Reply`).
servo
    :class:`Servo`: composes the three above on a clock, with the firmware logic between
    them (torque, goals, bus watchdog, reboot, factory reset, fault hooks).
plant
    The plant contract (:class:`Plant`), :class:`NoLoadPlant`, :class:`ConstantLoadPlant`.
winch_plant
    Winches reeling a plan's threads against the planner's simulated sheet.
winch_keyframes
    The winch plant in real time (``sim-bus --plan``): the sheet solved to rest each step,
    the tensions between two solves from a keyframe the bus side evaluates.
bus_core
    :class:`BusCore`: what a bus does whatever carries its bytes (servos, plant exchange,
    faults, the wire schedule of the replies); both transports below use it.
pty_line
    The pseudo-terminal: pty pair, the client's line speed, the device link, paced writes.
bus
    :class:`SimBus`: servos on a pty with wire timing, a plant thread beside it (wall clock).
plant_process
    :class:`ProcessPlant`: a plant run in its own process, so the pty's replies never wait
    on it (``stringfold sim-bus --plan``).
virtual_clock
    :class:`VirtualClock`: simulated time that advances only when told.
lockstep
    :class:`LockstepBus`: the same servos in process on a virtual wire and clock, no
    threads, no sleeping: the same client calls give the same bytes at the same times on
    any machine.
virtual_port
    :class:`VirtualPortHandler`: a ``dynamixel_sdk.PortHandler`` on a LockstepBus.
faults
    Seeded fault scenarios (:class:`FaultSchedule`).
commands
    The ``stringfold sim-bus`` command (also ``python -m stringfold.firmware_sim``).

Errors a user can cause (:class:`FaultFileError`, :class:`DeviceLinkError`, an unknown
model or baud rate) are :class:`stringfold.planner.InputError`; :class:`ServoError` is a
protocol condition a servo answers on the wire, not a user error.

Examples
--------
>>> from stringfold.firmware_sim import SimBus                                 # doctest: +SKIP
>>> with SimBus.from_ids([1, 2, 3], baud=1_000_000) as bus:         # doctest: +SKIP
...     print(bus.device_path)
>>> from stringfold.firmware_sim import LockstepBus                             # doctest: +SKIP
>>> with LockstepBus.from_ids([1, 2, 3]) as bus:                    # doctest: +SKIP
...     port = bus.port_handler(); port.openPort(); port.setBaudRate(57600)
...     bus.clock.sleep(1.0)
"""
from .bus import SimBus
from .bus_core import BusCore
from .control_table import (
    CONTROL_TABLES,
    Entry,
    HardwareError,
    Item,
    Model,
    OperatingMode,
)
from .faults import FaultFileError, FaultSchedule, PlantFault
from .instructions import Reply
from .lockstep import LockstepBus
from .plant import ConstantLoadPlant, NoLoadPlant, Plant
from .protocol import ErrorCode, Instruction, PacketParser, ServoError, crc16
from .pty_line import DeviceLinkError
from .register_file import RegisterFile
from .servo import Servo
from .virtual_clock import VirtualClock
from .virtual_port import VirtualPortHandler

__all__ = [
    "BusCore", "CONTROL_TABLES", "ConstantLoadPlant", "DeviceLinkError", "Entry", "ErrorCode",
    "FaultFileError", "FaultSchedule", "HardwareError", "Instruction", "Item", "LockstepBus",
    "Model", "NoLoadPlant", "OperatingMode", "PacketParser", "Plant", "PlantFault",
    "RegisterFile", "Reply", "Servo", "ServoError", "SimBus", "VirtualClock",
    "VirtualPortHandler", "crc16",
]
