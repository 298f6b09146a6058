"""The Protocol 2.0 instructions of an emulated servo: who answers, with what.

:func:`handle_packet` takes one parsed instruction packet heard on the bus and returns the
:class:`Reply` one servo puts on the wire (or None for silence). The handlers here decode
the parameters (Read, Write, Reg Write, Action, Factory Reset, Reboot, Clear, Sync and
Bulk Read/Write, their Fast variants, Ping), find the servo's part of a multi-device
instruction, call the servo's operation (:class:`firmware_sim.servo.Servo`) and form the
status; the operations themselves (what a write does, a reboot, the multi-turn clear) are
the servo's.

Rules:

- A packet with a bad CRC is answered with a CRC error by the servo it addresses (and
  not executed); broadcast and other IDs stay silent. An unknown instruction is an
  Instruction error, unicast only.
- Status Return Level (68): Ping is always answered, read-class instructions at level 1
  and 2, the rest at level 2 only; whether an instruction gets a status is decided when it
  arrives, so the write that changes (68) is answered per the old level. Broadcast
  instructions other than Ping and the reads that name the servo get no status.
- An instruction that fails answers its error number
  (:class:`~firmware_sim.protocol.ServoError`) and changes nothing; a broadcast one (a
  Sync/Bulk Write part, say) fails silently.
- Every status carries the Alert bit while Hardware Error Status (70) is non-zero.
- Reboot and Factory Reset answer before they reset (from the old ID, with the Alert
  bit); a broadcast Factory Reset 0xFF (reset all) is not executed (the e-manual).
- A Fast Sync/Bulk Read part that fails keeps its length, so the combined packet stays
  parseable.
"""
from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

from .control_table import Item
from .protocol import (
    ALERT_BIT,
    BROADCAST_ID,
    CLEAR_MULTI_TURN_KEY,
    FAST_READS,
    READS,
    ErrorCode,
    FactoryResetOption,
    FastSegment,
    Instruction,
    InstructionPacket,
    ServoError,
)

if TYPE_CHECKING:  # pragma: no cover
    from .servo import Servo

log = logging.getLogger(__name__)

__all__ = ["HANDLERS", "Reply", "Request", "handle_packet", "may_answer", "status_reply"]


@dataclass(frozen=True)
class Reply:
    """What one servo puts on the wire for one instruction.

    Attributes
    ----------
    servo_id : int
        ID the reply comes from (the ID before any reset the instruction caused).
    error : int
        ERR byte (error number | Alert bit).
    params : bytes
        Parameters of a status packet, or the data of a fast-read segment.
    fast : bool
        True for a segment of a Fast Sync/Bulk Read reply.
    return_delay_s : float
        The servo's Return Delay Time when it answered (s).
    """

    servo_id: int
    error: int
    params: bytes
    fast: bool = False
    return_delay_s: float = 0.0

    def segment(self) -> FastSegment:
        return FastSegment(self.servo_id, self.error, self.params)


@dataclass(frozen=True)
class Request:
    """One instruction as a servo received it.

    Attributes
    ----------
    packet : InstructionPacket
    t : float
        When it arrived (s on the bus clock).
    answer : bool
        Whether its Status Return Level allowed a status when it arrived.
    """

    packet: InstructionPacket
    t: float
    answer: bool


def may_answer(servo: Servo, instruction: int) -> bool:
    """Whether ``servo``'s Status Return Level lets ``instruction`` have a status."""
    level = servo.registers.get(Item.STATUS_RETURN_LEVEL)
    if instruction == Instruction.PING:
        return True
    if instruction in READS:
        return level >= 1
    return level >= 2


def status_reply(servo: Servo, error: int, params: bytes = b"", *, fast: bool = False,
                 servo_id: int | None = None) -> Reply:
    """A status of ``servo`` (its ID unless ``servo_id``), with the Alert bit if due."""
    err = int(error) | (ALERT_BIT if servo.hardware_error_status else 0)
    return Reply(servo.servo_id if servo_id is None else servo_id, err, bytes(params), fast,
                 servo.return_delay_s)


def handle_packet(servo: Servo, packet: InstructionPacket, t: float) -> Reply | None:
    """Handle one instruction packet heard on the bus at time ``t`` (s).

    Returns
    -------
    Reply or None
        What ``servo`` sends (None: it stays silent).
    """
    if not servo.online:
        return None
    my_id = servo.servo_id
    unicast = packet.servo_id == my_id
    if not packet.crc_ok:
        if unicast and may_answer(servo, packet.instruction):
            return status_reply(servo, ErrorCode.CRC)
        return None
    if not unicast and packet.servo_id != BROADCAST_ID:
        return None
    servo.advance(t)
    handler = HANDLERS.get(packet.instruction)
    if handler is None:
        if unicast and may_answer(servo, packet.instruction):
            return status_reply(servo, ErrorCode.INSTRUCTION)
        return None
    request = Request(packet, t, may_answer(servo, packet.instruction))
    try:
        return handler(servo, request)
    except ServoError as exc:
        log.debug("servo %d: %s", my_id, exc)
        if not unicast or not request.answer:
            return None
        return status_reply(servo, exc.code, servo_id=my_id)


# ----------------------------------------------------------------------------- helpers

def _word(p: bytes, i: int) -> int:
    """The little-endian 16-bit parameter at ``p[i:i + 2]``."""
    return p[i] | p[i + 1] << 8


def _status(servo: Servo, request: Request, params: bytes = b"",
            servo_id: int | None = None) -> Reply | None:
    """The status of a unicast instruction, per Status Return Level."""
    if request.packet.is_broadcast or not request.answer:
        return None
    return status_reply(servo, ErrorCode.NONE, params, servo_id=servo_id)


def _read_part(servo: Servo, request: Request, address: int, length: int) -> Reply | None:
    """``servo``'s part of a Sync/Bulk Read (or its Fast variant)."""
    if not request.answer:
        return None
    fast = request.packet.instruction in FAST_READS
    try:
        return status_reply(servo, ErrorCode.NONE, servo.read_bytes(address, length), fast=fast)
    except ServoError as exc:
        # a fast segment keeps its length so the combined packet stays parseable
        return status_reply(servo, exc.code, bytes(max(0, length)) if fast else b"", fast=fast)


# ----------------------------------------------------------------------------- handlers

def ping(servo: Servo, request: Request) -> Reply:
    servo.touch(request.t)
    model = servo.registers.get(Item.MODEL_NUMBER)
    return status_reply(servo, ErrorCode.NONE, bytes(
        (model & 0xFF, model >> 8, servo.registers.get(Item.FIRMWARE_VERSION))))


def read(servo: Servo, request: Request) -> Reply | None:
    if request.packet.is_broadcast:
        return None
    servo.touch(request.t)
    p = request.packet.params
    if len(p) != 4:
        raise ServoError(ErrorCode.DATA_LENGTH, "read needs address and length")
    return _status(servo, request, servo.read_bytes(_word(p, 0), _word(p, 2)))


def _address_and_data(request: Request, name: str) -> tuple[int, bytes]:
    """(address, data) of a Write or Reg Write."""
    p = request.packet.params
    if len(p) < 3:
        raise ServoError(ErrorCode.DATA_LENGTH, f"{name} needs address and data")
    return _word(p, 0), p[2:]


def write(servo: Servo, request: Request) -> Reply | None:
    servo.touch(request.t)
    servo.write(*_address_and_data(request, "write"), request.t)
    return _status(servo, request)


def reg_write(servo: Servo, request: Request) -> Reply | None:
    servo.touch(request.t)
    servo.register_write(*_address_and_data(request, "reg write"), request.t)
    return _status(servo, request)


def action(servo: Servo, request: Request) -> Reply | None:
    servo.touch(request.t)
    servo.action(request.t)
    return _status(servo, request)


def factory_reset(servo: Servo, request: Request) -> Reply | None:
    servo.touch(request.t)
    packet = request.packet
    if len(packet.params) != 1:
        raise ServoError(ErrorCode.DATA_LENGTH, "factory reset takes one option")
    try:
        option = FactoryResetOption(packet.params[0])
    except ValueError:
        raise ServoError(ErrorCode.DATA_RANGE,
                         f"factory reset option 0x{packet.params[0]:02x}") from None
    if packet.is_broadcast and option is FactoryResetOption.RESET_ALL:
        return None  # the e-manual: a broadcast reset-all is not executed
    reply = _status(servo, request)  # from the old ID
    servo.factory_reset(option, request.t)
    return reply


def reboot(servo: Servo, request: Request) -> Reply | None:
    reply = _status(servo, request)  # the reply goes out first (it keeps the Alert)
    servo.reboot(request.t)
    return reply


def clear(servo: Servo, request: Request) -> Reply | None:
    servo.touch(request.t)
    p = request.packet.params
    if len(p) != len(CLEAR_MULTI_TURN_KEY):
        raise ServoError(ErrorCode.DATA_LENGTH, "clear takes 5 parameters")
    if p != CLEAR_MULTI_TURN_KEY:
        raise ServoError(ErrorCode.DATA_RANGE, "unknown clear option")
    servo.clear_multi_turn(request.t)
    return _status(servo, request)


def sync_read(servo: Servo, request: Request) -> Reply | None:
    """Sync Read and Fast Sync Read: address, length, then the IDs asked."""
    p = request.packet.params
    if len(p) < 5 or servo.servo_id not in p[4:]:
        return None
    servo.touch(request.t)
    return _read_part(servo, request, _word(p, 0), _word(p, 2))


def sync_write(servo: Servo, request: Request) -> None:
    """Sync Write: address, length, then (ID, data) per servo; no status."""
    p = request.packet.params
    if len(p) < 4:
        return
    address, length = _word(p, 0), _word(p, 2)
    block = 1 + length
    body = p[4:]
    if length == 0 or len(body) % block:
        return
    for i in range(0, len(body), block):
        if body[i] == servo.servo_id:
            servo.touch(request.t)
            servo.write(address, body[i + 1:i + block], request.t)
            break


def bulk_read(servo: Servo, request: Request) -> Reply | None:
    """Bulk Read and Fast Bulk Read: (ID, address, length) per servo."""
    p = request.packet.params
    for i in range(0, len(p) - 4, 5):
        if p[i] == servo.servo_id:
            servo.touch(request.t)
            return _read_part(servo, request, _word(p, i + 1), _word(p, i + 3))
    return None


def bulk_write(servo: Servo, request: Request) -> None:
    """Bulk Write: (ID, address, length, data) per servo; no status."""
    p = request.packet.params
    i = 0
    while i + 5 <= len(p):
        sid, address, length = p[i], _word(p, i + 1), _word(p, i + 3)
        data = p[i + 5:i + 5 + length]
        if sid == servo.servo_id and len(data) == length:
            servo.touch(request.t)
            servo.write(address, data, request.t)
            break
        i += 5 + length


#: Instruction -> its handler; instructions not here are answered with an Instruction error.
HANDLERS: Mapping[int, Callable[[Servo, Request], Reply | None]] = {
    Instruction.PING: ping,
    Instruction.READ: read,
    Instruction.WRITE: write,
    Instruction.REG_WRITE: reg_write,
    Instruction.ACTION: action,
    Instruction.FACTORY_RESET: factory_reset,
    Instruction.REBOOT: reboot,
    Instruction.CLEAR: clear,
    Instruction.SYNC_READ: sync_read,
    Instruction.FAST_SYNC_READ: sync_read,
    Instruction.SYNC_WRITE: sync_write,
    Instruction.BULK_READ: bulk_read,
    Instruction.FAST_BULK_READ: bulk_read,
    Instruction.BULK_WRITE: bulk_write,
}
