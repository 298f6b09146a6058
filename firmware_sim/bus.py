"""A bus of emulated servos served on a pseudo-terminal, with wire timing.

:class:`SimBus` opens a pty pair (``os.openpty``). Clients open :attr:`SimBus.device_path`
(``/dev/pts/N``, or the optional symlink ``link``) as they would open a U2D2 adapter; the
bus reads their instruction packets on the master side and answers as the servos would.

What the servos answer and when is the transport-independent
:class:`~firmware_sim.bus_core.BusCore` (shared with the in-process
:class:`~firmware_sim.lockstep.LockstepBus`); this module is the pty transport around it:

- Timing: a request's first byte is taken to be the moment its bytes were read; the
  reply bytes the core schedules are released no earlier than they would have arrived
  at 10 bits per byte (:func:`firmware_sim.pty_line.write_paced`, in slices of a few ms
  of wire time).
- Line speed: the client's speed is read from the pty
  (:func:`firmware_sim.pty_line.line_speed`); the core silences servos set to another.
- The slave side is kept open by the bus (:func:`firmware_sim.pty_line.open_pty`), so
  the client may close and reopen the device without the master seeing a hang-up.
- Communication faults of a :class:`~firmware_sim.faults.FaultSchedule` drop, corrupt or
  delay replies as the core puts them on the wire.

Threads: one serves the pty; one runs the plant (:mod:`firmware_sim.plant`) on its own
clock every ``plant.period_s``. One lock (:attr:`SimBus.lock`) guards every servo: each bus
transaction and each exchange with the plant holds it; plant computations and the pacing
of reply bytes run without it, so a slow plant never delays an answer.

Plant process: a plant thread in the same interpreter still competes for the interpreter
lock, and a CPU-heavy plant (the winch plant's numpy/scipy sheet) delayed replies past
the SDK's window on a busy host (issue 11). With ``plant_process=True`` the plant runs in
a child process (:class:`~firmware_sim.plant_process.ProcessPlant`, forked on
:meth:`SimBus.start` before the pty and the threads): the plant thread only sends the shaft
states and takes back the latest torques without waiting, and :attr:`SimBus.plant` is the
proxy (ask it for ``snapshot()``; the plant object passed in is the child's template and
does not advance). ``stringfold sim-bus --plan`` does so; the default stays in process,
for callers that read their plant object while the bus runs (cheap plants: no gain).

Reply priority: a busy host can still keep the serving process off a core for tens of
milliseconds. With ``reply_priority=True`` (``stringfold sim-bus`` does) :meth:`SimBus.start`
asks the OS to run the bus's threads ahead of ordinary work (:func:`raise_reply_priority`:
round-robin real-time priority where allowed, else a lower nice value, else nothing but a
log line saying so); the plant's process, forked first, keeps ordinary priority.

Running the bus in the client's own Python process works (the tests do) but is not
timing-faithful: dynamixel_sdk busy-polls the port, and a thread that keeps dropping and
retaking the interpreter lock can starve the bus thread past the SDK's 34 ms window (a
few round trips in a thousand at 57600 baud). For timing, run ``stringfold sim-bus`` in
its own process; for results that do not depend on the host at all, use
:class:`~firmware_sim.lockstep.LockstepBus` (virtual time, no pty, no threads).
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

from .bus_core import INTER_BYTE_TIMEOUT_S, BusCore, BusViews, make_servos, plant_period
from .control_table import Model
from .faults import FaultSchedule
from .plant import Plant
from .plant_process import ProcessPlant
from .protocol import BITS_PER_BYTE, Instruction, InstructionPacket
from .pty_line import (
    SPIN_OWN_PROCESS_S,
    SPIN_S,
    line_speed,
    make_link,
    open_pty,
    remove_link,
    write_paced,
)
from .servo import Servo

log = logging.getLogger(__name__)

__all__ = ["DEFER_S", "INTER_BYTE_TIMEOUT_S", "NO_REPLY", "REPLY_NICE", "SimBus",
           "raise_reply_priority"]

#: Nice value asked for when real-time priority is not allowed (lower runs first).
REPLY_NICE = -10
#: Instructions no servo answers (their ID is the broadcast one): run after the next
#: request arrived (:meth:`SimBus._transaction`).
NO_REPLY = frozenset({Instruction.SYNC_WRITE, Instruction.BULK_WRITE})
#: How long a put-off transaction waits for the next request before it is run anyway (s).
DEFER_S = 0.001


def raise_reply_priority() -> str:
    """Run the calling thread, and the threads it starts after, ahead of ordinary work.

    Tries ``SCHED_RR`` at the lowest real-time priority, then nice :data:`REPLY_NICE`
    (both need root or ``CAP_SYS_NICE``, or an ``rtprio`` / ``nice`` limit in
    ``/etc/security/limits.conf``); the lowest real-time priority still yields to the
    kernel's own real-time work, and the bus's threads block between packets.

    Returns
    -------
    str
        What was granted, for the log.
    """
    try:
        lowest = os.sched_get_priority_min(os.SCHED_RR)
        os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(lowest))
        return "real-time round-robin priority"
    except (AttributeError, OSError):
        pass
    try:
        os.setpriority(os.PRIO_PROCESS, 0, REPLY_NICE)
        return f"nice {REPLY_NICE}"
    except (AttributeError, OSError):
        return ("ordinary priority (not allowed to raise it: a loaded host may delay "
                "replies; see CAP_SYS_NICE)")


class SimBus(BusViews):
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
    plant_process : bool
        Run ``plant`` in a child process (:class:`~firmware_sim.plant_process.ProcessPlant`)
        so its computation never holds the interpreter the replies need (default False).
    reply_priority : bool
        On :meth:`start`, raise the priority of the thread that starts the bus and so of
        the bus's threads (:func:`raise_reply_priority`; default False: a bus inside a
        test or another program leaves that program's priority alone). Such a bus is taken
        to serve from its own process: between reply slices it sleeps, spinning only the
        last :data:`~firmware_sim.pty_line.SPIN_OWN_PROCESS_S` (in a client's interpreter
        it spins up to :data:`~firmware_sim.pty_line.SPIN_S`, see there).

    Attributes
    ----------
    core : BusCore
        Servos, plant, faults and the wire's rules.
    lock : threading.RLock
        Held around everything that touches the servos.

    Examples
    --------
    >>> with SimBus.from_ids([1, 2], baud=1_000_000) as bus:   # doctest: +SKIP
    ...     port = PortHandler(bus.device_path)
    """

    def __init__(self, servos: Sequence[Servo], *, plant: Plant | None = None,
                 faults: FaultSchedule | None = None, link: str | os.PathLike | None = None,
                 plant_process: bool = False, reply_priority: bool = False) -> None:
        if plant_process and plant is not None and not isinstance(plant, ProcessPlant):
            plant = ProcessPlant(plant)
        self.core = BusCore(servos, plant, faults)
        self.servos = self.core.servos
        self.link = Path(link) if link is not None else None
        self.lock = threading.RLock()
        self.reply_priority = reply_priority
        self.spin_s = SPIN_OWN_PROCESS_S if reply_priority else SPIN_S
        self.device_path: str | None = None
        self.replies_out = 0
        self._master = self._slave = -1
        self._wake_r = self._wake_w = -1
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        #: no-reply transactions timed but not yet run: (packet, end of request s, speed)
        self._deferred: list[tuple[InstructionPacket, float, int]] = []
        self._t0 = time.monotonic()

    @classmethod
    def from_ids(cls, ids: Iterable[int], model: Model = Model.XM430_W350, *,
                 baud: int = 57600, return_delay: int | None = None, **kwargs) -> SimBus:
        """A bus of one model with the given IDs, all at ``baud`` bits/s."""
        servos = make_servos(ids, model, baud, return_delay)
        return cls(servos, **kwargs)

    # ------------------------------------------------------------------ life cycle

    def clock(self) -> float:
        """Seconds since the bus was started (the servos' and the plant's time)."""
        return time.monotonic() - self._t0

    def servo(self, servo_id: int) -> Servo:
        """The servo that currently has ``servo_id`` (writes still put off are done first)."""
        with self.lock:
            self._run_deferred()
            return self.core.servo(servo_id)

    def start(self) -> SimBus:
        """Fork the plant's process (``plant_process``), open the pty, make the link and
        start the threads."""
        if self._threads:
            return self
        plant = self.core.plant
        if isinstance(plant, ProcessPlant):  # forked first: the child holds no pty
            plant.faults = self.core.faults
            plant.start()
        try:
            self._master, self._slave, self.device_path = open_pty()
            self._wake_r, self._wake_w = os.pipe()
            if self.link is not None:
                make_link(self.link, self.device_path)
        except BaseException:
            self._close_fds()
            if isinstance(plant, ProcessPlant):
                plant.close()
            raise
        if self.reply_priority:  # after the plant's fork: its process keeps ordinary priority
            log.info("bus threads: %s", raise_reply_priority())
        self._stop.clear()
        self._t0 = time.monotonic()
        with self.lock:
            self.core.start(0.0)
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
        with self.lock:
            self._run_deferred()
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
        core = self.core
        period = plant_period(core.plant)
        while not self._stop.wait(period):
            t = self.clock()
            with self.lock:
                self._run_deferred()
                states = core.shaft_states(t)
            torques = core.plant_torques(states, t)  # may be slow: the bus keeps answering
            with self.lock:
                core.apply_torques(states, torques)

    # ------------------------------------------------------------------ serving

    def _serve(self) -> None:
        master = self._master
        while not self._stop.is_set():
            timeout = DEFER_S if self._deferred else INTER_BYTE_TIMEOUT_S
            try:
                ready, _, _ = select.select([master, self._wake_r], [], [], timeout)
            except (OSError, ValueError):
                return
            if self._stop.is_set():
                return
            now = self.clock()
            if master not in ready:
                with self.lock:
                    self._run_deferred()
                    self.core.expire_partial(now)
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
            with self.lock:
                packets = self.core.receive(data, now)
            for packet in packets:
                try:
                    self._transaction(packet, now)
                except Exception:  # one bad transaction must not stop the bus
                    log.exception("error handling packet %r", packet)

    def _transaction(self, packet: InstructionPacket, t_read: float) -> None:
        """Run one instruction through the servos and put their replies on the wire.

        One that no servo answers (:data:`NO_REPLY`) is timed on the line now and run
        through the servos, at that time, just before whatever next touches them (the next
        transaction, the plant, :meth:`servo`, or :data:`DEFER_S` without traffic): a Sync
        Write of goals is then computed while the request that follows it is on the wire,
        and that request's time is taken when it arrives, not after the write's work.
        """
        speed = line_speed(self._master)
        if not speed:
            return
        byte_s = BITS_PER_BYTE / speed
        with self.lock:
            end = self.core.request_end(packet, t_read, byte_s)
            if packet.instruction in NO_REPLY:
                self._deferred.append((packet, end, speed))
                return
            self._run_deferred()
            schedule = self.core.transaction(packet, end, speed)
        if schedule:
            t0 = self._t0
            self.replies_out += write_paced(self._master, [(t0 + t, data) for t, data in schedule],
                                            byte_s, self.spin_s)

    def _run_deferred(self) -> None:
        """Run the transactions put off by :meth:`_transaction`, in order (lock held)."""
        while self._deferred:
            packet, end, speed = self._deferred.pop(0)
            try:
                self.core.transaction(packet, end, speed)
            except Exception:  # one bad transaction must not stop the bus
                log.exception("error handling packet %r", packet)
