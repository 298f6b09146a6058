"""The monitor block: what one Sync Read per control cycle sees of each servo.

Five registers (Torque Enable, Hardware Error Status, Bus Watchdog, Present Current,
Present Position: 9 bytes) are mapped through Indirect Addresses 1..9 to Indirect Data 1
(224), so a single Sync Read of 9 bytes per cycle watches every servo. This module owns
the layout (:data:`MONITOR_BLOCK`, plain data), the indirect-address mapping that
:func:`~rig.servo_setup.prepare_servo` writes, and the unpacking of the bytes read into
:class:`Monitor` values; :func:`read_monitors` is the one read of it.
"""
from __future__ import annotations

import struct
from collections.abc import Iterable
from typing import NamedTuple

from .bus_groups import ReadKind
from .errors import CommError, HardwareAlert
from .motors_bus import MotorsBus
from .registers import SIGNED, Reg

__all__ = ["MONITOR_BLOCK", "MONITOR_SIZE", "Monitor", "indirect_mapping", "read_monitors",
           "unpack_monitor"]

#: The monitor block: (register, byte offset in the block), mapped through Indirect
#: Addresses 1..MONITOR_SIZE, in the order of :class:`Monitor`'s fields.
MONITOR_BLOCK: tuple[tuple[Reg, int], ...] = (
    (Reg.TORQUE_ENABLE, 0),
    (Reg.HARDWARE_ERROR_STATUS, 1),
    (Reg.BUS_WATCHDOG, 2),
    (Reg.PRESENT_CURRENT, 3),
    (Reg.PRESENT_POSITION, 5),
)
#: Bytes of the block (9).
MONITOR_SIZE = max(offset + reg.size for reg, offset in MONITOR_BLOCK)

_CODES = {(1, False): "B", (1, True): "b", (2, False): "H", (2, True): "h",
          (4, False): "I", (4, True): "i"}
#: The block as one little-endian struct (the registers lie back to back, in order).
_BLOCK = struct.Struct("<" + "".join(_CODES[reg.size, reg in SIGNED] for reg, _ in MONITOR_BLOCK))
assert _BLOCK.size == MONITOR_SIZE and all(
    offset == sum(r.size for r, _ in MONITOR_BLOCK[:k])
    for k, (_, offset) in enumerate(MONITOR_BLOCK))


class Monitor(NamedTuple):
    """One servo's monitor block as read in a cycle (register values, decoded)."""

    torque: int          # Torque Enable (0 / 1)
    hardware_error: int  # Hardware Error Status bits
    watchdog: int        # Bus Watchdog (20 ms units): -1 once it expired
    current: int         # Present Current (2.69 mA units; XL430: load, 0.1 %)
    position: int        # Present Position (ticks)


def indirect_mapping() -> list[tuple[tuple[int, int], int]]:
    """What to write to map the block: ``((address, 2), control-table address)`` per byte.

    Returns
    -------
    list of ((int, int), int)
        (MONITOR_SIZE,) pairs: Indirect Address k's ``(address, size)`` and the address of
        the register byte it points at.
    """
    pairs = []
    for reg, offset in MONITOR_BLOCK:
        for i in range(reg.size):
            k = offset + i
            pairs.append(((Reg.INDIRECT_ADDRESS_1.address + 2 * k, 2), reg.address + i))
    return pairs


def unpack_monitor(raw: bytes) -> Monitor:
    """A :class:`Monitor` from the block's ``MONITOR_SIZE`` bytes (little-endian)."""
    return Monitor._make(_BLOCK.unpack_from(raw))


def read_monitors(bus: MotorsBus, ids: Iterable[int], *, num_retry: int = 0,
                  kind: ReadKind = ReadKind.SYNC) -> dict[int, Monitor]:
    """One Sync Read (or Fast Sync Read: ``kind``) of the monitor block of ``ids``.

    Returns
    -------
    dict
        Servo ID -> :class:`Monitor`.

    Raises
    ------
    CommError
        With ``partial`` holding the :class:`Monitor` of the servos that answered.
    HardwareAlert
        With ``values`` holding every servo's :class:`Monitor` (the read succeeded).
    """
    try:
        raw = bus.sync_read_bytes(Reg.INDIRECT_DATA_1.address, MONITOR_SIZE, ids,
                                  num_retry=num_retry, kind=kind)
    except CommError as exc:
        exc.partial = {sid: unpack_monitor(b) for sid, b in exc.partial.items()}
        raise
    except HardwareAlert as exc:
        exc.values = {sid: unpack_monitor(b) for sid, b in exc.values.items()}
        raise
    return {sid: unpack_monitor(b) for sid, b in raw.items()}
