"""Dynamixel Protocol 2.0 on the wire: CRC, byte stuffing, packet parsing and building.

Everything here is pure byte work with no servo state, so it serves the device side
(:mod:`firmware_sim.instructions`, :mod:`firmware_sim.bus`) and, for tests and benchmarks, the
client side (:func:`build_instruction`, :func:`parse_status`).

Packet layouts (little endian)::

    instruction  FF FF FD 00 | ID | LEN_L LEN_H | INST | params...      | CRC_L CRC_H
    status       FF FF FD 00 | ID | LEN_L LEN_H | 55   | ERR | params... | CRC_L CRC_H

``LEN`` counts everything after itself (instruction, stuffed parameters, CRC). The CRC-16
(polynomial 0x8005, initial value 0, not reflected) runs over every byte from the first
``FF`` to the last parameter, after stuffing. Stuffing: from the instruction byte on, every
``FF FF FD`` is followed by one extra ``FD``. Fast Sync Read / Fast Bulk Read replies are
not stuffed (their per-device CRCs would not survive it).
"""
from __future__ import annotations

import logging
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from enum import IntEnum

log = logging.getLogger(__name__)

HEADER = b"\xff\xff\xfd\x00"
BROADCAST_ID = 0xFE
MAX_ID = 0xFC
#: Longest packet the parser accepts (the SDK's own buffer size).
MAX_PACKET_LENGTH = 1024
#: Bytes of an instruction packet around its parameters (header 4, ID, LEN 2, INST, CRC 2).
INSTRUCTION_OVERHEAD = 10
#: Bytes of a status packet around its parameters (as above plus ERR).
STATUS_OVERHEAD = 11
#: Bits per byte on the wire (start, 8 data, stop).
BITS_PER_BYTE = 10
#: Magic parameters of the Clear instruction that resets the multi-turn count.
CLEAR_MULTI_TURN_KEY = b"\x01\x44\x58\x4c\x22"


class FactoryResetOption(IntEnum):
    """The parameter of Factory Reset: what it keeps."""

    RESET_ALL = 0xFF
    KEEP_ID = 0x01
    KEEP_ID_AND_BAUD = 0x02


class Instruction(IntEnum):
    """Protocol 2.0 instruction codes."""

    PING = 0x01
    READ = 0x02
    WRITE = 0x03
    REG_WRITE = 0x04
    ACTION = 0x05
    FACTORY_RESET = 0x06
    REBOOT = 0x08
    CLEAR = 0x10
    CONTROL_TABLE_BACKUP = 0x20
    STATUS = 0x55
    SYNC_READ = 0x82
    SYNC_WRITE = 0x83
    FAST_SYNC_READ = 0x8A
    BULK_READ = 0x92
    BULK_WRITE = 0x93
    FAST_BULK_READ = 0x9A


#: Instructions answered by one combined, unstuffed packet from ID 0xFE.
FAST_READS = frozenset({Instruction.FAST_SYNC_READ, Instruction.FAST_BULK_READ})
#: Read-class instructions (answered at Status Return Level 1 and 2).
READS = frozenset({Instruction.READ, Instruction.SYNC_READ, Instruction.BULK_READ,
                   Instruction.FAST_SYNC_READ, Instruction.FAST_BULK_READ})


class ErrorCode(IntEnum):
    """Error numbers of bits 0-6 of a status packet's ERR byte."""

    NONE = 0
    RESULT_FAIL = 1
    INSTRUCTION = 2
    CRC = 3
    DATA_RANGE = 4
    DATA_LENGTH = 5
    DATA_LIMIT = 6
    ACCESS = 7


#: Bit 7 of ERR: a hardware error is present (read Hardware Error Status, address 70).
ALERT_BIT = 0x80


class ServoError(Exception):
    """An instruction failed with a Protocol 2.0 error number (answered in ERR).

    A condition of the protocol that a servo answers on the wire, not an error of the
    emulator's user: it never leaves :meth:`firmware_sim.servo.Servo.respond`.

    Parameters
    ----------
    code : ErrorCode
        The error number the servo answers.
    why : str
        What failed, for the debug log.
    """

    def __init__(self, code: ErrorCode, why: str = "") -> None:
        super().__init__(f"{code.name}: {why}" if why else code.name)
        self.code = code


def _crc_table() -> tuple[int, ...]:
    table = []
    for i in range(256):
        crc = i << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc16(data: bytes | bytearray | Sequence[int], crc: int = 0) -> int:
    """CRC-16 of Protocol 2.0 (polynomial 0x8005, MSB first, no reflection).

    Parameters
    ----------
    data : bytes-like
        Bytes to add to the running CRC.
    crc : int
        Running value to continue from (0 starts a new packet).

    Returns
    -------
    int
        The updated CRC, 0..0xFFFF.
    """
    table = _CRC_TABLE
    for b in data:
        crc = ((crc << 8) ^ table[((crc >> 8) ^ b) & 0xFF]) & 0xFFFF
    return crc


def stuff(body: bytes, before: bytes = b"") -> bytes:
    """Insert an ``FD`` after every ``FF FF FD`` of ``body``.

    Parameters
    ----------
    body : bytes
        Unstuffed bytes from the instruction byte on (without CRC).
    before : bytes
        The two bytes preceding ``body`` in the packet (``LEN_L LEN_H``), which take part
        in the pattern as they do in the SDK.

    Returns
    -------
    bytes
        The stuffed body.
    """
    if b"\xff\xff\xfd" not in (before[-2:] + body):
        return bytes(body)
    out = bytearray()
    prev = bytearray(before[-2:])
    for b in body:
        out.append(b)
        if b == 0xFD and len(prev) == 2 and prev[0] == 0xFF and prev[1] == 0xFF:
            out.append(0xFD)
        prev = bytearray((prev[-1], b)) if prev else bytearray((b,))
    return bytes(out)


def unstuff(body: bytes) -> bytes:
    """Remove the ``FD`` that follows every ``FF FF FD`` (inverse of :func:`stuff`)."""
    if b"\xff\xff\xfd\xfd" not in body:
        return bytes(body)
    return body.replace(b"\xff\xff\xfd\xfd", b"\xff\xff\xfd")


def _frame(servo_id: int, body: bytes) -> bytes:
    """Header, ID, LEN and CRC around an unstuffed ``body`` (instruction on)."""
    stuffed = stuff(body)
    length = len(stuffed) + 2
    head = HEADER + bytes((servo_id, length & 0xFF, length >> 8))
    packet = head + stuffed
    crc = crc16(packet)
    return packet + bytes((crc & 0xFF, crc >> 8))


def build_instruction(servo_id: int, instruction: int, params: bytes = b"") -> bytes:
    """An instruction packet as a client sends it (stuffed, with CRC)."""
    return _frame(servo_id, bytes((instruction,)) + bytes(params))


def build_status(servo_id: int, error: int, params: bytes = b"") -> bytes:
    """A status packet (stuffed, with CRC).

    Parameters
    ----------
    servo_id : int
        ID of the answering servo.
    error : int
        The ERR byte (error number | :data:`ALERT_BIT`).
    params : bytes
        Reply parameters (read data, ping model/firmware).
    """
    return _frame(servo_id, bytes((Instruction.STATUS, error & 0xFF)) + bytes(params))


@dataclass(frozen=True)
class FastSegment:
    """One device's part of a Fast Sync/Bulk Read reply."""

    servo_id: int
    error: int
    data: bytes


def build_fast_reply(segments: Sequence[FastSegment], announced_length: int | None = None) -> bytes:
    """The single reply packet of a Fast Sync Read or Fast Bulk Read (not stuffed).

    Layout: ``FF FF FD 00 FE LEN_L LEN_H 55`` then per device ``ERR ID DATA CRC_L CRC_H``,
    where each CRC is the running CRC of the packet from its first byte through that
    segment's data (earlier segments' CRC bytes included); the last one is the packet CRC.

    Parameters
    ----------
    segments : sequence of FastSegment
        The devices' parts in request order.
    announced_length : int, optional
        LEN field to announce (default: the length of ``segments``). When a requested
        device is missing, the first servo still announces the full length (see
        :func:`fast_reply_length`), so the packet arrives truncated as on a real bus.
    """
    if announced_length is None:
        announced_length = fast_reply_length(len(s.data) for s in segments)
    return _fast_packet(segments, announced_length)


def fast_reply_length(data_lengths: Iterable[int]) -> int:
    """LEN field of a fast reply for devices with these data lengths: ``1 + sum(4 + n)``."""
    return 1 + sum(4 + n for n in data_lengths)


def _fast_packet(segments: Sequence[FastSegment], length: int) -> bytes:
    out = bytearray(HEADER)
    out += bytes((BROADCAST_ID, length & 0xFF, (length >> 8) & 0xFF, Instruction.STATUS))
    crc = crc16(out)
    for seg in segments:
        part = bytes((seg.error & 0xFF, seg.servo_id)) + bytes(seg.data)
        crc = crc16(part, crc)
        out += part
        out += bytes((crc & 0xFF, crc >> 8))
        crc = crc16(out[-2:], crc)
    return bytes(out)


@dataclass(frozen=True)
class InstructionPacket:
    """A parsed instruction packet.

    Attributes
    ----------
    servo_id : int
        Addressed ID (0xFE for broadcast).
    instruction : int
        Instruction code (may be a value outside :class:`Instruction`).
    params : bytes
        Parameters after unstuffing.
    crc_ok : bool
        False when the packet's CRC did not match: the addressed servo answers with
        :attr:`ErrorCode.CRC` and does not execute it.
    wire_length : int
        Bytes the packet took on the wire (stuffed, with header and CRC).
    """

    servo_id: int
    instruction: int
    params: bytes
    crc_ok: bool = True
    wire_length: int = 0

    @property
    def is_broadcast(self) -> bool:
        return self.servo_id == BROADCAST_ID


class PacketParser:
    """Incremental parser: a stream of bytes in, instruction packets out.

    Garbage before a header is skipped; a header with an impossible ID or length is
    dropped one byte at a time (resynchronisation). Packets whose CRC does not match are
    still returned (``crc_ok=False``) so the addressed servo can report a CRC error.
    Status packets (instruction 0x55: other servos' replies heard on the bus, or an echo)
    are consumed silently.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.garbage_bytes = 0
        self.crc_errors = 0

    @property
    def pending(self) -> int:
        """Bytes waiting for the rest of a packet."""
        return len(self._buf)

    def reset(self) -> None:
        """Drop a partial packet (after an inter-byte timeout on the wire)."""
        if self._buf:
            log.debug("dropping %d bytes of a partial packet", len(self._buf))
            self.garbage_bytes += len(self._buf)
        self._buf.clear()

    def feed(self, data: bytes) -> list[InstructionPacket]:
        """Add received bytes; return the packets they complete, in order."""
        buf = self._buf
        buf += data
        packets: list[InstructionPacket] = []
        while True:
            start = buf.find(HEADER)
            if start < 0:
                # keep a tail that may be the start of a header
                keep = 0
                for k in (3, 2, 1):
                    if len(buf) >= k and buf[-k:] == HEADER[:k]:
                        keep = k
                        break
                self.garbage_bytes += len(buf) - keep
                del buf[:len(buf) - keep]
                return packets
            if start:
                self.garbage_bytes += start
                del buf[:start]
            if len(buf) < 7:
                return packets
            servo_id = buf[4]
            length = buf[5] | (buf[6] << 8)
            if servo_id == 0xFF or servo_id == 0xFD or length < 3 or length + 7 > MAX_PACKET_LENGTH:
                self.garbage_bytes += 1
                del buf[:1]
                continue
            total = 7 + length
            if len(buf) < total:
                return packets
            raw = bytes(buf[:total])
            del buf[:total]
            crc_rx = raw[-2] | (raw[-1] << 8)
            crc_ok = crc16(raw[:-2]) == crc_rx
            body = unstuff(raw[7:-2])
            instruction = body[0]
            if instruction == Instruction.STATUS:
                continue
            if not crc_ok:
                self.crc_errors += 1
                log.debug("CRC error in packet to ID %d", servo_id)
            packets.append(InstructionPacket(servo_id, instruction, body[1:], crc_ok, total))


@dataclass(frozen=True)
class StatusPacket:
    """A parsed status packet (client side: tests and benchmarks)."""

    servo_id: int
    error: int
    params: bytes
    crc_ok: bool


def parse_status(data: bytes) -> tuple[StatusPacket | None, bytes]:
    """Parse the first status packet in ``data``.

    Returns
    -------
    (StatusPacket or None, bytes)
        The packet (None if incomplete) and the bytes after it.
    """
    start = data.find(HEADER)
    if start < 0 or len(data) < start + 7:
        return None, data
    length = data[start + 5] | (data[start + 6] << 8)
    end = start + 7 + length
    if len(data) < end:
        return None, data
    raw = data[start:end]
    crc_ok = crc16(raw[:-2]) == (raw[-2] | (raw[-1] << 8))
    body = unstuff(raw[7:-2])
    return StatusPacket(raw[4], body[1] if len(body) > 1 else 0, body[2:], crc_ok), data[end:]


def reply_order(packet: InstructionPacket) -> list[int] | None:
    """IDs a multi-device read addresses, in the order they must answer.

    Returns None for instructions that are not Sync/Bulk reads.
    """
    p = packet.params
    if packet.instruction in (Instruction.SYNC_READ, Instruction.FAST_SYNC_READ):
        return list(p[4:])
    if packet.instruction in (Instruction.BULK_READ, Instruction.FAST_BULK_READ):
        return [p[i] for i in range(0, len(p) - 4, 5)]
    return None


def le_bytes(value: int, size: int) -> bytes:
    """``value`` as ``size`` little-endian bytes (two's complement for negatives)."""
    return (value & ((1 << (8 * size)) - 1)).to_bytes(size, "little")
