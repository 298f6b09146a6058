"""A bus of emulated servos served on a pseudo-terminal, with wire timing.

:class:`SimBus` opens a pty pair (``os.openpty``). Clients open :attr:`SimBus.device_path`
(``/dev/pts/N``, or the optional symlink ``link``) as they would open a U2D2 adapter; the
bus reads their instruction packets on the master side and answers as the servos would.

Wire facts it keeps:

- Timing: a request of ``n`` bytes is taken to end ``n * 10 / baud`` seconds after its
  first byte was read; each servo answers after its Return Delay Time (2 us units) and
  its reply bytes are released no earlier than they would have arrived at 10 bits per
  byte (:func:`firmware_sim.pty_line.write_paced`, in slices of a few ms of wire time).
  Multi-device replies (Sync/Bulk Read, broadcast Ping in ID order) follow one another
  on the wire; a Fast Sync/Bulk Read is one packet that stops at the first silent device.
- Line speed: the client's speed is read from the pty
  (:func:`firmware_sim.pty_line.line_speed`); a servo whose Baud Rate register names
  another speed neither answers nor executes (it would only see garbage).
- The slave side is kept open by the bus (:func:`firmware_sim.pty_line.open_pty`), so
  the client may close and reopen the device without the master seeing a hang-up.
- Communication faults of a :class:`~firmware_sim.faults.FaultSchedule` drop, corrupt or
  delay replies as they are put on the wire.

Threads: one serves the pty; one runs the plant (:mod:`firmware_sim.plant`) on its own
clock every ``plant.period_s``. One lock (:attr:`SimBus.lock`) guards every servo: each bus
transaction and each exchange with the plant holds it; plant computations and the pacing
of reply bytes run without it, so a slow plant never delays an answer.

Running the bus in the client's own Python process works (the tests do) but is not
timing-faithful: dynamixel_sdk busy-polls the port, and a thread that keeps dropping and
retaking the interpreter lock can starve the bus thread past the SDK's 34 ms window (a
few round trips in a thousand at 57600 baud). For timing, run ``stringfold sim-bus`` in
its own process.
"""
from __future__ import annotations

import errno
import logging
import os
import select
import threading
import time
from collections.abc import Iterable, Sequence
from pathlib import Path

from .control_table import BAUD_RATES, Model, baud_value_of
from .faults import FaultSchedule
from .plant import NoLoadPlant, Plant
from .protocol import (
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
from .instructions import Reply
from .pty_line import BITS_PER_BYTE, line_speed, make_link, open_pty, remove_link, write_paced
from .servo import Servo

log = logging.getLogger(__name__)

#: A partial packet older than this is dropped (the servos' inter-byte timeout).
INTER_BYTE_TIMEOUT_S = 0.02
class SimBus:
    """Emulated servos on a pseudo-terminal.

    Parameters
    ----------
    servos : sequence of Servo
        The servos on the bus (any number; IDs may be rewritten by clients later).
    plant : Plant, optional
        What the shafts act against (default :class:`~firmware_sim.plant.NoLoadPlant`).
    faults : FaultSchedule, optional
        Fault scenario (times count from :meth:`start`).
    link : path, optional
        A symlink created on start pointing at the pty and removed on stop. An existing
        symlink there is replaced; any other existing file is an error.

    Examples
    --------
    >>> with SimBus.from_ids([1, 2], baud=1_000_000) as bus:   # doctest: +SKIP
    ...     port = PortHandler(bus.device_path)
    """

    def __init__(self, servos: Sequence[Servo], *, plant: Plant | None = None,
                 faults: FaultSchedule | None = None, link: str | os.PathLike | None = None
                 ) -> None:
        self.servos = list(servos)
        self.plant = plant if plant is not None else NoLoadPlant()
        self.faults = faults
        self.link = Path(link) if link is not None else None
        self.lock = threading.RLock()
        self.device_path: str | None = None
        self.packets_in = 0
        self.replies_out = 0
        self._master = self._slave = -1
        self._wake_r = self._wake_w = -1
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._t0 = time.monotonic()
        self._wire_free = 0.0
        self._parser = PacketParser()

    @classmethod
    def from_ids(cls, ids: Iterable[int], model: Model = Model.XM430_W350, *,
                 baud: int = 57600, return_delay: int | None = None, **kwargs) -> SimBus:
        """A bus of one model with the given IDs, all at ``baud`` bits/s."""
        value = baud_value_of(baud)
        servos = [Servo(i, model, baud_rate=value, return_delay=return_delay) for i in ids]
        return cls(servos, **kwargs)

    # ------------------------------------------------------------------ life cycle

    def clock(self) -> float:
        """Seconds since the bus was started (the servos' and the plant's time)."""
        return time.monotonic() - self._t0

    def servo(self, servo_id: int) -> Servo:
        """The servo that currently has ``servo_id``."""
        with self.lock:
            for s in self.servos:
                if s.servo_id == servo_id:
                    return s
        raise KeyError(servo_id)

    def start(self) -> SimBus:
        """Open the pty, make the link and start the threads."""
        if self._threads:
            return self
        self._master, self._slave, self.device_path = open_pty()
        self._wake_r, self._wake_w = os.pipe()
        try:
            if self.link is not None:
                make_link(self.link, self.device_path)
        except BaseException:
            self._close_fds()
            raise
        self._stop.clear()
        self._t0 = time.monotonic()
        with self.lock:
            for s in self.servos:
                s.restart_clock(0.0)
        self.plant.faults = self.faults
        self._threads = [threading.Thread(target=self._serve, name="sim-bus-serve", daemon=True),
                         threading.Thread(target=self._run_plant, name="sim-bus-plant",
                                          daemon=True)]
        for th in self._threads:
            th.start()
        log.info("bus of %d servo(s) on %s", len(self.servos), self.device_path)
        return self

    def stop(self) -> None:
        """Stop the threads, close the pty and remove the link."""
        if not self._threads:
            return
        self._stop.set()
        try:
            os.write(self._wake_w, b"x")
        except OSError:
            pass
        for th in self._threads:
            th.join(timeout=5.0)
        self._threads = []
        try:
            self.plant.close()
        finally:
            remove_link(self.link, self.device_path)
            self._close_fds()

    def __enter__(self) -> SimBus:  # noqa: PYI034 (a plain class, not meant for subclassing)
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def _close_fds(self) -> None:
        for name in ("_master", "_slave", "_wake_r", "_wake_w"):
            fd = getattr(self, name)
            if fd >= 0:
                try:
                    os.close(fd)
                except OSError:
                    pass
                setattr(self, name, -1)

    # ------------------------------------------------------------------ plant thread

    def _run_plant(self) -> None:
        plant = self.plant
        period = max(0.0005, float(getattr(plant, "period_s", 0.005)))
        failed = False
        while not self._stop.wait(period):
            t = self.clock()
            with self.lock:
                if self.faults is not None:
                    self.faults.apply(self.servos, t)
                for s in self.servos:
                    s.advance(t)
                states = [(s, s.plant_id) + s.shaft_state() for s in self.servos]
            try:
                torques = [float(plant.load_torque(pid, angle, vel, t))
                           for _, pid, angle, vel in states]
                plant.step(t)
            except Exception:  # a broken plant must not take the bus down
                if not failed:
                    log.exception("plant failed; its load is taken as zero from now on")
                failed = True
                torques = [0.0] * len(states)
            with self.lock:
                for (s, *_), tau in zip(states, torques):
                    s.set_load_torque(tau)

    # ------------------------------------------------------------------ serving

    def _serve(self) -> None:
        master = self._master
        last_rx = time.monotonic()
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([master, self._wake_r], [], [], INTER_BYTE_TIMEOUT_S)
            except (OSError, ValueError):
                return
            if self._stop.is_set():
                return
            now = time.monotonic()
            if master not in ready:
                if self._parser.pending and now - last_rx > INTER_BYTE_TIMEOUT_S:
                    self._parser.reset()
                continue
            try:
                data = os.read(master, 4096)
            except BlockingIOError:
                continue
            except OSError as exc:
                if exc.errno == errno.EIO:  # no slave open (cannot happen: we hold one)
                    time.sleep(0.01)
                    continue
                log.error("pty read failed: %s", exc)
                return
            if self._parser.pending and now - last_rx > INTER_BYTE_TIMEOUT_S:
                self._parser.reset()
            last_rx = now
            for packet in self._parser.feed(data):
                try:
                    self._transaction(packet, now)
                except Exception:  # one bad transaction must not stop the bus
                    log.exception("error handling packet %r", packet)

    def _transaction(self, packet: InstructionPacket, t_read: float) -> None:
        """Run one instruction through the servos and put their replies on the wire."""
        speed = line_speed(self._master)
        if not speed:
            return
        byte_s = BITS_PER_BYTE / speed
        request_end = max(t_read, self._wire_free) + packet.wire_length * byte_s
        self.packets_in += 1
        with self.lock:
            t = request_end - self._t0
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
            schedule = self._wire_schedule(packet, replies, request_end, byte_s, t)
        if schedule:
            self.replies_out += write_paced(self._master, schedule, byte_s)

    def _wire_schedule(self, packet: InstructionPacket, replies: list[tuple[Servo, Reply]],
                       start: float, byte_s: float, t: float) -> list[tuple[float, bytes]]:
        order = reply_order(packet)
        if order is not None:
            replies.sort(key=lambda sr: order.index(sr[1].servo_id)
                         if sr[1].servo_id in order else len(order))
        elif packet.servo_id == BROADCAST_ID and packet.instruction == Instruction.PING:
            replies.sort(key=lambda sr: sr[1].servo_id)
        cursor = start
        out: list[tuple[float, bytes]] = []
        if packet.instruction in FAST_READS and packet.crc_ok:
            if not replies:
                return out
            lengths = _fast_lengths(packet)
            present = {r.servo_id: r for _, r in replies if r.fast}
            segments = []
            for sid, _ in lengths:
                if sid not in present:
                    break  # the chain stops at a silent device: the packet arrives truncated
                segments.append(present[sid].segment())
            if not segments:
                return out
            first_servo, first = replies[0]
            wire = build_fast_reply(segments, fast_reply_length(n for _, n in lengths))
            wire = self._with_faults(first_servo, wire, t)
            if wire is not None:
                data, delay = wire
                begin = cursor + first.return_delay_s + delay
                out.append((begin, data))
                self._wire_free = begin + len(data) * byte_s
            return out
        for servo, r in replies:
            wire = self._with_faults(servo, build_status(r.servo_id, r.error, r.params), t)
            if wire is None:
                continue
            data, delay = wire
            begin = cursor + r.return_delay_s + delay
            out.append((begin, data))
            cursor = begin + len(data) * byte_s
        self._wire_free = max(self._wire_free, cursor)
        return out

    def _with_faults(self, servo: Servo, data: bytes, t: float) -> tuple[bytes, float] | None:
        if self.faults is None:
            return data, 0.0
        fate = self.faults.reply_fate(servo.plant_id, t)
        if fate.drop:
            log.debug("fault: reply of servo %d dropped", servo.plant_id)
            return None
        if fate.corrupt:
            data = self.faults.corrupt(data)
        return data, fate.delay_s

def _fast_lengths(packet: InstructionPacket) -> list[tuple[int, int]]:
    """(ID, data length) of every device a fast read asks, in request order."""
    p = packet.params
    if packet.instruction == Instruction.FAST_SYNC_READ:
        n = p[2] | p[3] << 8 if len(p) >= 4 else 0
        return [(i, n) for i in p[4:]]
    return [(p[i], p[i + 3] | p[i + 4] << 8) for i in range(0, len(p) - 4, 5)]
