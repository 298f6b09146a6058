"""Faster stand-ins for two pieces of the SDK's ``PacketHandler`` (Protocol 2.0), with the
same results: :class:`~rig.motors_bus.MotorsBus` puts them on its packet handler; the
SDK's framing, parsing and checks are otherwise unchanged.

- :func:`crc16` / :func:`table_update_crc`: the CRC-16 (polynomial 0x8005, not
  reflected) from tables built once, two bytes per step (the SDK's ``updateCRC``
  rebuilds its 256-entry table on every call: about a third of the SDK's time per
  control cycle; a byte per step was still the host's largest single cost per cycle);
- :func:`skip_stuffing`: ``addStuffing`` that returns a packet with nothing to stuff
  (no ``FF FF FD`` in it after the header: every packet of a control cycle but rare
  goal values) as it is, where the SDK's copies it byte by byte into a new list and back.
"""
from __future__ import annotations

import logging
import sys
from array import array
from collections.abc import Callable

log = logging.getLogger(__name__)

__all__ = ["crc16", "skip_stuffing", "table_update_crc"]


def _crc_table() -> tuple[int, ...]:
    table = []
    for i in range(256):
        crc = i << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


#: One entry per byte value.
_CRC_TABLE = _crc_table()
#: One entry per big-endian pair of bytes (built on first use: 65,536 entries).
_CRC_PAIRS: list[int] = []


def _pair_table() -> list[int]:
    if not _CRC_PAIRS:
        t = _CRC_TABLE
        table = [0] * 65536
        for hi in range(256):
            c = t[hi]
            base = c << 8 & 0xFFFF
            top = c >> 8
            for lo in range(256):
                table[hi << 8 | lo] = base ^ t[top ^ lo]
        _CRC_PAIRS[:] = table
    return _CRC_PAIRS


def crc16(data, crc: int = 0) -> int:
    """Protocol 2.0's CRC-16 of ``data`` (bytes or ints 0..255), continuing from ``crc``."""
    data = bytes(data)
    n = len(data) & ~1
    if n:
        pairs = _pair_table()
        words = array("H", data[:n])
        if sys.byteorder == "little":
            words.byteswap()
        for w in words:
            crc = pairs[crc ^ w]
    if n != len(data):
        crc = ((crc << 8) ^ _CRC_TABLE[((crc >> 8) ^ data[-1]) & 0xFF]) & 0xFFFF
    return crc


def table_update_crc(crc_accum: int, data_blk_ptr, data_blk_size: int) -> int:
    """``PacketHandler.updateCRC`` with the same arguments and result (:func:`crc16`)."""
    return crc16(data_blk_ptr[:data_blk_size], crc_accum)


#: Byte stuffing's pattern: after it the SDK inserts another 0xFD.
_STUFFED = b"\xff\xff\xfd"


def skip_stuffing(add_stuffing: Callable[[list], list]) -> Callable[[list], list]:
    """The SDK's ``addStuffing`` (``add_stuffing``, its bound method) for a packet that
    needs it; a packet without ``FF FF FD`` from its length field to its CRC (what the
    SDK's loop looks at) comes back untouched, as the SDK's would leave it."""

    def add_stuffing_if_needed(packet):
        length = packet[5] | (packet[6] << 8)
        if bytes(packet[5:5 + length]).find(_STUFFED) < 0:
            return packet
        return add_stuffing(packet)

    return add_stuffing_if_needed
