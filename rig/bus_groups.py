"""Register operands and the group transactions of :class:`~rig.motors_bus.MotorsBus`.

- :func:`addr_size`, :func:`reg_name`, :func:`decode_value`, :func:`encode_value`: a
  register given as a :class:`~rig.registers.Reg` member or a raw ``(address, size)``;
- :func:`group_sync_read`: one Sync Read (0x82: one status packet per servo, in list
  order) or one Fast Sync Read (0x8A: ONE status packet from the broadcast ID holding
  every servo's ``ERR ID DATA CRC`` segment, each CRC the running CRC of the packet so
  far), raw bytes per servo, through the bus's one error policy
  (:meth:`MotorsBus.transact`): a failed read names the servos that did not answer and the
  tries, with the values of those that did;
- :func:`group_sync_write`: one Sync Write (0x83, no replies).

The Fast Sync Read needs XM430 / XL430 firmware v45 or later
(:mod:`rig.link_budget` decides which read a bus uses).
"""
from __future__ import annotations

import logging
from collections.abc import Mapping
from enum import Enum

from .packet_speed import crc16, table_update_crc
from .registers import SIGNED, Reg, decode, encode

log = logging.getLogger(__name__)

__all__ = ["FAST_HEADER_BYTES", "FAST_SEGMENT_OVERHEAD", "ReadKind", "addr_size", "crc16",
           "decode_value", "encode_value", "fast_segments", "group_sync_read",
           "group_sync_write", "reg_name", "table_update_crc", "value_encoder"]

#: A Fast Sync Read reply: header, reserved, ID 0xFE, length (2), instruction 0x55 (bytes).
FAST_HEADER_BYTES = 8
#: Per servo in a Fast Sync Read reply, besides its data: error, ID, CRC (2) (bytes).
FAST_SEGMENT_OVERHEAD = 4


class ReadKind(Enum):
    """How a group read asks the servos."""

    SYNC = "sync read"            # instruction 0x82
    FAST_SYNC = "fast sync read"  # instruction 0x8A


def addr_size(reg) -> tuple[int, int]:
    """``(address, size in bytes)`` of a :class:`Reg` or a raw pair."""
    if isinstance(reg, Reg):
        return reg.value
    address, size = reg
    return int(address), int(size)


def reg_name(reg) -> str:
    """A register for messages: ``"GOAL_POSITION (116, 4 B)"`` or ``"address 224 (9 B)"``."""
    if isinstance(reg, Reg):
        return f"{reg.name} ({reg.address}, {reg.size} B)"
    a, s = addr_size(reg)
    return f"address {a} ({s} B)"


def decode_value(reg, raw: int) -> int:
    """The value of ``reg`` from its unsigned wire number (signed registers decoded)."""
    return decode(reg, raw) if isinstance(reg, Reg) else int(raw)


def encode_value(reg, value: int) -> bytes:
    """``value`` as ``reg``'s little-endian bytes (ValueError if it does not fit)."""
    size = addr_size(reg)[1]
    if isinstance(reg, Reg):
        raw = encode(reg, value)
    else:
        raw = int(value)
        if not 0 <= raw < 1 << (8 * size):
            raise ValueError(f"{reg_name(reg)}: {value} does not fit")
    return raw.to_bytes(size, "little")


def value_encoder(reg):
    """``encode_value`` for one register, its facts looked up once: ``value -> bytes``
    (the same bytes, the same ValueError; for the hundreds of values a second a control
    loop writes)."""
    size = addr_size(reg)[1]
    signed = isinstance(reg, Reg) and reg in SIGNED

    def encode_one(value: int) -> bytes:
        try:
            return int(value).to_bytes(size, "little", signed=signed)
        except OverflowError:
            return encode_value(reg, value)  # raises the ValueError that names it

    return encode_one


def group_sync_read(bus, reg, ids: list[int], *, kind: ReadKind, num_retry: int,
                    allow_alert: bool) -> dict[int, bytes]:
    """One Sync Read or Fast Sync Read of ``reg`` from ``ids``: servo ID -> raw bytes.

    Raises
    ------
    CommError
        Naming the servos that did not answer (with the first silent one, those after it:
        neither kind of reply can say more) and the tries; ``partial`` holds the raw bytes
        of the servos that did.
    HardwareAlert, ServoStatusError
        As :meth:`MotorsBus.transact` decides.
    """
    sdk, port, ph = bus.handlers()
    address, size = addr_size(reg)
    if not ids:
        return {}
    fast = kind is ReadKind.FAST_SYNC

    def plain():
        group = sdk.GroupSyncRead(port, ph, address, size)
        for sid in ids:
            group.addParam(sid)
        result = group.txPacket()
        if result != 0:
            return None, result, {}, ids
        data: dict[int, bytes] = {}
        errors: dict[int, int] = {}
        for k, sid in enumerate(ids):
            # the SDK keeps each servo's error byte only here, so read the replies one by
            # one (GroupSyncRead.rxPacket drops it)
            d, result, error = ph.readRx(port, sid, size)
            if result != 0:
                return data, result, {}, ids[k:]
            data[sid] = bytes(d[:size])
            errors[sid] = error
        return data, 0, errors, []

    def fast_read():
        result = ph.syncReadTx(port, address, size, ids, len(ids), True)
        if result != 0:
            return None, result, {}, ids
        packet, result = ph.rxPacket(port, True)
        data, errors = fast_segments(ph, packet, ids, size, checked=result == 0)
        if result != 0 or len(data) < len(ids):
            return data, result if result != 0 else sdk.COMM_RX_CORRUPT, {}, ids[len(data):]
        return data, 0, errors, []

    return bus.transact(fast_read if fast else plain,
                        lambda: f"{kind.value} of {reg_name(reg)}", ids, num_retry,
                        allow_alert=allow_alert)


def fast_segments(ph, packet, ids: list[int], size: int, checked: bool = False
                  ) -> tuple[dict[int, bytes], dict[int, int]]:
    """The servo segments of a Fast Sync Read reply that arrived whole, in request order.

    Each segment's CRC is the running CRC of the packet up to it, so a truncated or
    corrupted packet still vouches for the segments before the damage. The running CRC is
    carried from one segment to the next (one pass over the packet). ``checked``: the
    whole packet's CRC was found right (``rxPacket``'s ``COMM_SUCCESS``); it covers every
    byte, the segments' CRCs included, so they are not computed again (only each
    segment's ID is checked in place): the control loop's case, hundreds a second.

    Returns
    -------
    (dict, dict)
        Servo ID -> data bytes, servo ID -> error byte, for the leading servos whose
        segment (ID in place, CRC right) was read.
    """
    packet = bytes(packet or b"")
    data: dict[int, bytes] = {}
    errors: dict[int, int] = {}
    if len(packet) < FAST_HEADER_BYTES or packet[4] != 0xFE:
        return data, errors
    step = size + FAST_SEGMENT_OVERHEAD
    crc, done = 0, 0  # the running CRC of packet[:done]
    for k, sid in enumerate(ids):
        start = FAST_HEADER_BYTES + k * step
        end = start + step
        if len(packet) < end or packet[start + 1] != sid:
            break
        if not checked:
            crc = crc16(packet[done:end - 2], crc)
            if crc != packet[end - 2] | (packet[end - 1] << 8):
                break
            crc, done = crc16(packet[end - 2:end], crc), end
        errors[sid] = packet[start]
        data[sid] = packet[start + 2:start + 2 + size]
    return data, errors


def group_sync_write(bus, reg, values: Mapping[int, int], *, num_retry: int) -> None:
    """One Sync Write of ``reg``: servo ID -> value (no replies).

    The packet is the one ``GroupSyncWrite.txPacket`` sends (``syncWriteTxOnly`` with the
    ID and data of each servo in turn), its parameters built in one go.
    """
    sdk, port, ph = bus.handlers()
    if not values:
        return
    address, size = addr_size(reg)
    encode_one = value_encoder(reg)
    param = bytearray()
    for sid, v in values.items():
        param.append(sid)
        param += encode_one(v)

    def fn():
        return None, ph.syncWriteTxOnly(port, address, size, param, len(param)), {}, \
            list(values)

    bus.transact(fn, lambda: f"sync write of {reg_name(reg)}", list(values), num_retry,
                 allow_alert=True)
