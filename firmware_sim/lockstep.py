"""The emulated bus in lockstep with a virtual clock: in process, no threads, no sleeping.

:class:`LockstepBus` has the servos, plant, faults and wire rules of
:class:`~firmware_sim.bus.SimBus` (both are transports around one
:class:`~firmware_sim.bus_core.BusCore`), but its time is a
:class:`~firmware_sim.virtual_clock.VirtualClock` and its wire a queue of timed bytes. The
client is the real ``dynamixel_sdk`` on :meth:`LockstepBus.port_handler`, a
``PortHandler`` whose byte I/O is that wire and whose time is that clock; a client that
waits calls :meth:`VirtualClock.sleep` (``bus.clock.sleep``). The same calls give the same
bytes at the same virtual times on any machine, however loaded.

How time moves (all of it in :meth:`LockstepBus.clock`'s driver, in time order; at equal
times a plant step comes before a transaction):

- the plant steps at ``k * period_s`` (k = 1, 2, ...), exchanging shaft states and load
  torques with the servos as SimBus's plant thread does, the fault schedule applied
  first;
- a request written by the client ends on the line ``n * 10 / baud`` s after the line is
  free, and is run through the servos then; their replies are queued byte by byte with
  the time each byte has arrived (Return Delay Time, 10 bits per byte, fault delays);
- the servos are integrated up to a transaction's time when it runs, to a plant step's,
  to just after a bus watchdog's deadline (so it trips when a real one would) and to the
  begin and end of every fault event; :meth:`LockstepBus.servo` brings them to the
  clock's now first. Between these moments nothing could see them (a client's poll of an
  empty line reads no register), so they are not integrated at every poll.

A client's read returns the bytes arrived by the virtual now; when none has yet, the
port moves the clock forward to the next arrival (never past the SDK's packet timeout), or
to the timeout when nothing is coming, so the SDK's busy-poll ends exactly when it would
on real hardware: a dropped reply is a ``COMM_RX_TIMEOUT`` after the SDK's own timeout
in virtual time. A write while an earlier request is still on the line first lets the
clock reach that request's end (as a write waits for the line).

Examples
--------
>>> import dynamixel_sdk as sdk                                               # doctest: +SKIP
>>> with LockstepBus.from_ids([1, 2], baud=1_000_000) as bus:
...     port = bus.port_handler()
...     port.openPort(); port.setBaudRate(1_000_000)
...     sdk.PacketHandler(2.0).ping(port, 1)
...     bus.clock.sleep(0.5)   # half a second of simulated time, at once
"""
from __future__ import annotations

import logging
import math
from bisect import bisect_right
from collections import deque
from collections.abc import Iterable, Sequence

from .bus_core import BusCore, BusViews, WireSchedule, make_servos, plant_period
from .control_table import Model
from .faults import FaultSchedule
from .plant import Plant
from .protocol import BITS_PER_BYTE, InstructionPacket
from .servo import Servo
from .virtual_clock import VirtualClock
from .virtual_port import VirtualPortHandler

log = logging.getLogger(__name__)

__all__ = ["IDLE_STEP_S", "LockstepBus"]

#: A bus watchdog is brought this long after its deadline (s), when it has tripped.
_TRIP_AFTER_S = 1e-9

#: How far the clock moves when a client polls an empty line with no timeout set (s).
IDLE_STEP_S = 0.001


class LockstepBus(BusViews):
    """Emulated servos on a virtual wire and a virtual clock (no pty, no threads).

    Parameters
    ----------
    servos : sequence of Servo
        The servos on the bus.
    plant : Plant, optional
        What the shafts act against (default :class:`~firmware_sim.plant.NoLoadPlant`);
        stepped every ``plant.period_s`` of virtual time.
    faults : FaultSchedule, optional
        Fault scenario (times on the virtual clock, which starts at 0).

    Attributes
    ----------
    clock : VirtualClock
        The bus's time (s); ``clock.sleep(seconds)`` lets it pass.
    core : BusCore
        Servos, plant, faults and the wire's rules.
    servos : list of Servo
    replies_out : int
        Replies put on the wire.

    Examples
    --------
    >>> with LockstepBus.from_ids([1, 2, 3], baud=57600) as bus:    # doctest: +SKIP
    ...     port = bus.port_handler()
    """

    def __init__(self, servos: Sequence[Servo], *, plant: Plant | None = None,
                 faults: FaultSchedule | None = None) -> None:
        self.core = BusCore(servos, plant, faults)
        self.servos = self.core.servos
        self.clock = VirtualClock(0.0, driver=self._run_until)
        self.replies_out = 0
        self.closed = False
        self._period = plant_period(self.core.plant)
        self._plant_k = 1
        self._pending: deque[tuple[float, InstructionPacket, int]] = deque()
        self._rx: list[tuple[float, int]] = []  # (arrival s, byte), in arrival order
        self._servos_t = 0.0  # the servos are integrated up to here (s)
        events = faults.events if faults is not None else ()
        self._fault_times = sorted({x for e in events for x in (e.at_s, e.at_s + e.duration_s)
                                    if math.isfinite(x)})
        self._fault_k = 0
        self.core.start(0.0)

    @classmethod
    def from_ids(cls, ids: Iterable[int], model: Model = Model.XM430_W350, *,
                 plant: Plant | None = None, faults: FaultSchedule | None = None,
                 baud: int = 57600, return_delay: int | None = None) -> LockstepBus:
        """A bus of one model with the given IDs, all at ``baud`` bits/s.

        Raises
        ------
        stringfold.planner.InputError
            ``baud`` is not a Dynamixel baud rate.
        """
        servos = make_servos(ids, model, baud, return_delay)
        return cls(servos, plant=plant, faults=faults)

    # ------------------------------------------------------------------ life cycle

    @property
    def plant_steps(self) -> int:
        """Plant steps taken so far."""
        return self._plant_k - 1

    def servo(self, servo_id: int) -> Servo:
        """The servo that currently has ``servo_id`` (KeyError if none), integrated up to
        the clock's now."""
        self._bring_servos(self.clock.now())
        return self.core.servo(servo_id)

    def port_handler(self, name: str = "lockstep") -> VirtualPortHandler:
        """A ``dynamixel_sdk.PortHandler`` on this bus's wire and clock (not yet open)."""
        return VirtualPortHandler(self, name)

    def start(self) -> LockstepBus:
        """Nothing to open (the bus runs from construction); for symmetry with SimBus."""
        return self

    def stop(self) -> None:
        """Close the plant; the wire takes no more requests."""
        if self.closed:
            return
        self.closed = True
        self.plant.close()

    def __enter__(self) -> LockstepBus:  # noqa: PYI034 (a plain class)
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ------------------------------------------------------------------ time

    def _run_until(self, t: float) -> None:
        """The clock's driver: plant steps, requests and servo events up to ``t`` (s), in
        time order."""
        core = self.core
        while True:
            t_plant = self._plant_k * self._period
            t_request = self._pending[0][0] if self._pending else math.inf
            t_servo = self._next_servo_event()
            if min(t_plant, t_request, t_servo) > t:
                break
            if t_servo < min(t_plant, t_request):
                self._bring_servos(t_servo)
                continue
            if t_plant <= t_request:
                core.step_plant(t_plant)
                self._servos_t = max(self._servos_t, t_plant)
                self._plant_k += 1
                continue
            end, packet, speed = self._pending.popleft()
            self._servos_t = max(self._servos_t, end)
            try:
                schedule = core.transaction(packet, end, speed)
            except Exception:  # one bad transaction must not stop the bus (as SimBus)
                log.exception("error handling packet %r", packet)
                continue
            self._queue(schedule, BITS_PER_BYTE / speed)

    def _bring_servos(self, t: float) -> None:
        """Faults applied and every servo integrated up to ``t`` (s)."""
        if t > self._servos_t:
            self._servos_t = t
        self.core.bring_to(t)

    def _next_servo_event(self) -> float:
        """The next moment after the servos' time that they must be brought to (s): a bus
        watchdog's trip or a fault event's begin or end; inf if none."""
        after = self._servos_t
        times = self._fault_times
        while self._fault_k < len(times) and times[self._fault_k] <= after:
            self._fault_k += 1
        nxt = times[self._fault_k] if self._fault_k < len(times) else math.inf
        for s in self.core.servos:
            trip = s.watchdog_deadline() + _TRIP_AFTER_S
            if after < trip < nxt:
                nxt = trip
        return nxt

    def _queue(self, schedule: WireSchedule, byte_s: float) -> None:
        """Reply bytes onto the wire, each with the time it has arrived (s)."""
        for begin, data in schedule:
            self.replies_out += 1
            new = [(begin + (i + 1) * byte_s, b) for i, b in enumerate(data)]
            if new and self._rx and self._rx[-1][0] > new[0][0]:  # a delayed reply overlaps
                self._rx = sorted(self._rx + new, key=lambda e: e[0])
            else:
                self._rx += new

    # ------------------------------------------------------------------ the wire

    def send(self, data: bytes, speed: int) -> int:
        """The client writes ``data`` at ``speed`` bits/s now; returns the bytes taken.

        Requests are run when the clock reaches their end on the line. A write while an
        earlier request is still on the line first lets the clock reach its end.
        """
        if self.closed:
            return 0
        if self._pending:
            self.clock.advance_to(self._pending[-1][0])
        now = self.clock.now()
        byte_s = BITS_PER_BYTE / speed
        for packet in self.core.receive(bytes(data), now):
            self._pending.append((self.core.request_end(packet, now, byte_s), packet, speed))
        return len(data)

    def arrived(self) -> int:
        """Reply bytes that have arrived by now and not been taken."""
        return bisect_right(self._rx, self.clock.now(), key=lambda e: e[0])

    def take(self, n: int) -> bytes:
        """Up to ``n`` of the bytes arrived by now, oldest first (removed from the wire)."""
        k = min(max(n, 0), self.arrived())
        out = bytes(b for _, b in self._rx[:k])
        del self._rx[:k]
        return out

    def discard_arrived(self) -> None:
        """Drop the bytes arrived by now (a client's input flush); later ones still come."""
        del self._rx[:self.arrived()]

    def wait_for_bytes(self, n: int, deadline: float | None) -> None:
        """Move the clock towards ``n`` more bytes, never past ``deadline`` (s).

        To the end of a request still on the line, else to the arrival of the ``n``-th
        byte coming, else (nothing coming) to ``deadline`` or :data:`IDLE_STEP_S` on.
        """
        now = self.clock.now()
        if deadline is not None and deadline <= now:
            deadline = None
        if self._pending:
            target = self._pending[0][0]
        elif self._rx:
            target = self._rx[min(max(n, 1), len(self._rx)) - 1][0]
        else:
            target = deadline if deadline is not None else now + IDLE_STEP_S
        if deadline is not None:
            target = min(target, deadline)
        self.clock.advance_to(target)
