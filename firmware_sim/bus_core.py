"""What an emulated bus does whatever carries its bytes: the transport-independent core.

:class:`BusCore` holds the servos, the plant and the fault schedule, and knows the wire's
rules; a transport feeds it the client's bytes with their times and puts the replies it
returns on its line at the times it says. Two transports use it:
:class:`~firmware_sim.bus.SimBus` (a pty, threads, the wall clock) and
:class:`~firmware_sim.lockstep.LockstepBus` (in process, on a virtual clock).

Times are seconds of the bus clock (0 when the bus started). The core is not thread-safe:
a threaded transport holds its own lock around every call that touches the servos
(:meth:`BusCore.transaction`, :meth:`BusCore.shaft_states`, :meth:`BusCore.apply_torques`,
:meth:`BusCore.bring_to`) and calls :meth:`BusCore.plant_torques` without it.

Wire facts it keeps:

- Timing: a request of ``n`` bytes ends ``n * 10 / baud`` s after its first byte, or
  after the line is free if it was busy (:meth:`BusCore.request_end`); each servo
  answers after its Return Delay Time (2 us units). Multi-device replies (Sync/Bulk Read,
  broadcast Ping in ID order) follow one another on the wire; a Fast Sync/Bulk Read is
  one packet that stops at the first silent device.
- A servo whose Baud Rate register names another speed than the line's neither answers
  nor executes (it would only see garbage).
- A partial packet older than :data:`INTER_BYTE_TIMEOUT_S` is dropped.
- Communication faults of a :class:`~firmware_sim.faults.FaultSchedule` drop, corrupt or
  delay replies; its timed events are applied before every transaction and plant step.
"""
from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Sequence

from .control_table import BAUD_RATES, Model, baud_value_of
from .faults import FaultSchedule
from .instructions import Reply
from .plant import NoLoadPlant, Plant
from .protocol import (
    BITS_PER_BYTE,
    BROADCAST_ID,
    FAST_READS,
    Instruction,
    InstructionPacket,
    PacketParser,
    build_fast_reply,
    build_status,
    fast_reply_length,
    reply_order,
)
from .servo import Servo

log = logging.getLogger(__name__)

__all__ = ["BusCore", "BusViews", "INTER_BYTE_TIMEOUT_S", "ShaftState", "WireSchedule",
           "fast_lengths", "make_servos", "plant_period"]

#: A partial packet older than this is dropped (the servos' inter-byte timeout, s).
INTER_BYTE_TIMEOUT_S = 0.02
#: Shortest plant period a bus honours (s).
MIN_PLANT_PERIOD_S = 0.0005

#: Replies to put on the wire: (time of the first byte in s, the bytes), in wire order.
WireSchedule = list[tuple[float, bytes]]
#: One servo's shaft as the plant sees it: (servo, plant ID, angle rad, velocity rad/s).
ShaftState = tuple[Servo, int, float, float]


def plant_period(plant: Plant) -> float:
    """The interval between a plant's steps (s): its ``period_s``, at least 0.5 ms."""
    return max(MIN_PLANT_PERIOD_S, float(getattr(plant, "period_s", 0.005)))


def make_servos(ids: Iterable[int], model: Model, baud: int,
                return_delay: int | None = None) -> list[Servo]:
    """Servos of one model with the given IDs, at ``baud`` bits/s (a bus's ``from_ids``).

    Raises
    ------
    stringfold.planner.InputError
        ``baud`` is not a Dynamixel baud rate.
    """
    value = baud_value_of(baud)
    return [Servo(i, model, baud_rate=value, return_delay=return_delay) for i in ids]


class BusCore:
    """Servos, plant and faults of one bus, and the wire's rules.

    Parameters
    ----------
    servos : sequence of Servo
    plant : Plant, optional
        What the shafts act against (default :class:`~firmware_sim.plant.NoLoadPlant`).
    faults : FaultSchedule, optional
        Fault scenario (times on the bus clock).

    Attributes
    ----------
    wire_free : float
        When the line is next free (s): the end of the last request or reply on it.
    packets_in : int
        Instruction packets run through the servos.
    """

    def __init__(self, servos: Sequence[Servo], plant: Plant | None = None,
                 faults: FaultSchedule | None = None) -> None:
        self.servos = list(servos)
        self.plant = plant if plant is not None else NoLoadPlant()
        self.faults = faults
        self.parser = PacketParser()
        self.wire_free = 0.0
        self.packets_in = 0
        self.plant_failed = False
        self._last_rx = -math.inf

    def servo(self, servo_id: int) -> Servo:
        """The servo that currently has ``servo_id``.

        Raises
        ------
        KeyError
            No servo has it.
        """
        for s in self.servos:
            if s.servo_id == servo_id:
                return s
        raise KeyError(servo_id)

    def start(self, t: float = 0.0) -> None:
        """Start the bus clock at ``t`` (s): servo clocks, the line, the parser, the plant."""
        for s in self.servos:
            s.restart_clock(t)
        self.plant.faults = self.faults
        self.wire_free = t
        self._last_rx = -math.inf
        self.parser.reset()

    # ------------------------------------------------------------------ receiving

    def expire_partial(self, t: float) -> None:
        """Drop a partial packet when nothing arrived for :data:`INTER_BYTE_TIMEOUT_S`."""
        if self.parser.pending and t - self._last_rx > INTER_BYTE_TIMEOUT_S:
            self.parser.reset()

    def receive(self, data: bytes, t: float) -> list[InstructionPacket]:
        """The client's bytes read at ``t`` (s) in; the packets they complete out."""
        self.expire_partial(t)
        self._last_rx = t
        return self.parser.feed(data)

    def request_end(self, packet: InstructionPacket, t_first: float, byte_s: float) -> float:
        """When ``packet``, whose first byte came at ``t_first`` (s), has ended on the line.

        It starts no earlier than the line is free and takes ``wire_length * byte_s``; the
        line is taken until then.
        """
        end = max(t_first, self.wire_free) + packet.wire_length * byte_s
        self.wire_free = max(self.wire_free, end)
        return end

    # ------------------------------------------------------------------ transactions

    def transaction(self, packet: InstructionPacket, t: float, speed: int) -> WireSchedule:
        """Run one instruction packet, ended on the line at ``t`` (s), through the servos.

        Parameters
        ----------
        packet : InstructionPacket
        t : float
            When the request ended (s, bus clock): the servos' time of handling it.
        speed : int
            The line's speed (bits/s); servos set to another one stay silent.

        Returns
        -------
        WireSchedule
            The replies, in wire order, with the time their first byte goes out (s).
        """
        self.packets_in += 1
        if self.faults is not None:
            self.faults.apply(self.servos, t)
        replies: list[tuple[Servo, Reply]] = []
        for s in self.servos:
            if BAUD_RATES.get(s.baud_value) != speed:
                s.advance(t)
                continue
            r = s.respond(packet, t)
            if r is not None:
                replies.append((s, r))
        return self.wire_schedule(packet, replies, t, BITS_PER_BYTE / speed)

    def wire_schedule(self, packet: InstructionPacket, replies: list[tuple[Servo, Reply]],
                      start: float, byte_s: float) -> WireSchedule:
        """Put the servos' replies to ``packet`` on the line after ``start`` (s).

        Orders them (the request's order for Sync/Bulk reads, IDs for a broadcast Ping),
        chains a fast read's segments into one packet, applies the communication faults,
        and marks the line busy until the last byte.
        """
        order = reply_order(packet)
        if order is not None:
            replies.sort(key=lambda sr: order.index(sr[1].servo_id)
                         if sr[1].servo_id in order else len(order))
        elif packet.servo_id == BROADCAST_ID and packet.instruction == Instruction.PING:
            replies.sort(key=lambda sr: sr[1].servo_id)
        if packet.instruction in FAST_READS and packet.crc_ok:
            return self._fast_schedule(packet, replies, start, byte_s)
        cursor = start
        out: WireSchedule = []
        for servo, r in replies:
            wire = self.with_faults(servo, build_status(r.servo_id, r.error, r.params), start)
            if wire is None:
                continue
            data, delay = wire
            begin = cursor + r.return_delay_s + delay
            out.append((begin, data))
            cursor = begin + len(data) * byte_s
        self.wire_free = max(self.wire_free, cursor)
        return out

    def _fast_schedule(self, packet: InstructionPacket, replies: list[tuple[Servo, Reply]],
                       start: float, byte_s: float) -> WireSchedule:
        if not replies:
            return []
        lengths = fast_lengths(packet)
        present = {r.servo_id: r for _, r in replies if r.fast}
        segments = []
        for sid, _ in lengths:
            if sid not in present:
                break  # the chain stops at a silent device: the packet arrives truncated
            segments.append(present[sid].segment())
        if not segments:
            return []
        first_servo, first = replies[0]
        wire = build_fast_reply(segments, fast_reply_length(n for _, n in lengths))
        faulted = self.with_faults(first_servo, wire, start)
        if faulted is None:
            return []
        data, delay = faulted
        begin = start + first.return_delay_s + delay
        self.wire_free = max(self.wire_free, begin + len(data) * byte_s)
        return [(begin, data)]

    def with_faults(self, servo: Servo, data: bytes, t: float) -> tuple[bytes, float] | None:
        """A reply's fate at ``t`` (s): None if dropped, else (bytes, extra delay in s)."""
        if self.faults is None:
            return data, 0.0
        fate = self.faults.reply_fate(servo.plant_id, t)
        if fate.drop:
            log.debug("fault: reply of servo %d dropped", servo.plant_id)
            return None
        if fate.corrupt:
            data = self.faults.corrupt(data)
        return data, fate.delay_s

    # ------------------------------------------------------------------ the plant

    def bring_to(self, t: float) -> None:
        """Apply the fault schedule and integrate every servo up to ``t`` (s)."""
        if self.faults is not None:
            self.faults.apply(self.servos, t)
        for s in self.servos:
            s.advance(t)

    def shaft_states(self, t: float) -> list[ShaftState]:
        """Every servo brought to ``t`` (s), and its shaft as the plant sees it."""
        self.bring_to(t)
        return [(s, s.plant_id) + s.shaft_state() for s in self.servos]

    def plant_torques(self, states: Sequence[ShaftState], t: float) -> list[float]:
        """The plant's load on each shaft (N·m), after its step to ``t`` (s).

        A plant that raises is logged once and loads nothing for that step: a broken
        plant must not take the bus down.
        """
        try:
            torques = [float(self.plant.load_torque(pid, angle, vel, t))
                       for _, pid, angle, vel in states]
            self.plant.step(t)
        except Exception:
            if not self.plant_failed:
                log.exception("plant failed; its load is taken as zero from now on")
            self.plant_failed = True
            torques = [0.0] * len(states)
        return torques

    @staticmethod
    def apply_torques(states: Sequence[ShaftState], torques: Sequence[float]) -> None:
        """Hand each servo of ``states`` its load torque (N·m)."""
        for (s, *_), tau in zip(states, torques):
            s.set_load_torque(tau)

    def step_plant(self, t: float) -> None:
        """One plant step at ``t`` (s): shaft states out, load torques back (no lock)."""
        states = self.shaft_states(t)
        self.apply_torques(states, self.plant_torques(states, t))


class BusViews:
    """What a transport shows of its :class:`BusCore` (its attribute ``core``)."""

    core: BusCore

    @property
    def plant(self) -> Plant:
        """What the shafts act against."""
        return self.core.plant

    @property
    def faults(self) -> FaultSchedule | None:
        """The fault scenario (or None)."""
        return self.core.faults

    @property
    def packets_in(self) -> int:
        """Instruction packets run through the servos."""
        return self.core.packets_in


def fast_lengths(packet: InstructionPacket) -> list[tuple[int, int]]:
    """(ID, data length) of every device a fast read asks, in request order."""
    p = packet.params
    if packet.instruction == Instruction.FAST_SYNC_READ:
        n = p[2] | p[3] << 8 if len(p) >= 4 else 0
        return [(i, n) for i in p[4:]]
    return [(p[i], p[i + 3] | p[i + 4] << 8) for i in range(0, len(p) - 4, 5)]
