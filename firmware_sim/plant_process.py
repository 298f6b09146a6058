"""A plant in its own process, so that the bus's replies never wait on its computation.

:class:`ProcessPlant` keeps the plant contract (:mod:`firmware_sim.plant`) towards the bus
and runs the real plant in a child process (``multiprocessing``, start method ``fork``:
the child inherits the plant already built, e.g. a
:class:`~firmware_sim.winch_plant.WinchPlant` with its sheet, which is costly to rebuild
and not meant to be pickled). The bus's plant thread then does almost nothing under the
interpreter lock: the numpy/scipy work of ``step`` runs on another core, and the thread
serving the pty keeps the interpreter to itself.

The exchange (one pipe, :func:`multiprocessing.Pipe`):

- each period the bus hands the proxy every servo's shaft state (``load_torque``: plant
  ID, angle rad, velocity rad/s, bus time s) and calls ``step(t)``, which sends them to
  the child unless the child has not yet answered the previous ones (it is late: the
  state is dropped and counted in :attr:`ProcessPlant.late_steps`);
- the child calls the real plant's ``load_torque`` for each servo, sends the torques back
  at once, then runs ``step(t)``;
- ``load_torque`` returns the latest torque the child gave for that servo (N·m; 0 before
  the first), read from the pipe without blocking. The proxy never waits for the child
  on the bus's behalf; only :meth:`ProcessPlant.call` (snapshots, summaries) waits.

Life: :meth:`ProcessPlant.start` forks (before the bus opens its pty and starts its
threads); :meth:`ProcessPlant.close` fetches a last :meth:`~ProcessPlant.snapshot` (kept
for :meth:`~ProcessPlant.snapshot` after the child ends) and ends the child. The child
must not outlive the bus: it asks Linux for SIGKILL when the thread that started it dies
(``prctl(PR_SET_PDEATHSIG)``, only when started from the main thread, since the signal
follows the starting *thread*), and it also ends on the pipe's end of file or when its
parent changes (``os.getppid``, polled while idle). It ignores SIGINT (in a session of
its own it no longer gets the terminal's Ctrl-C anyway): the bus process ends the child
itself once it has the last snapshot.

The child runs at nice +:data:`PLANT_NICE` in a session of its own (:func:`_lower_priority`).
A plant that models its loads between steps (``answers_after_step`` true, e.g. the
real-time winch plant, :mod:`firmware_sim.winch_keyframes`) answers each step only once it
is done, with its ``torque_model()``: a small picklable object whose ``load_torque(servo_id,
angle, velocity, t, faults)`` the proxy then evaluates for every servo each period, in the
bus's process, until the next answer replaces it. The bus thus gets loads that follow the
shafts at the bus's rate, however long the plant's steps take.

A plant's ``load_torque`` and ``step`` run in the child, so what they change (the sheet,
tensions, steps) is not seen on the bus side's copy :attr:`ProcessPlant.plant`; ask
through :meth:`~ProcessPlant.snapshot` or :meth:`~ProcessPlant.call`.
"""
from __future__ import annotations

import ctypes
import logging
import multiprocessing
import operator
import os
import signal
import threading
from collections.abc import Callable
from typing import Any

from stringfold.planner import EXIT_FAULT, StringfoldError

from .plant import Plant

log = logging.getLogger(__name__)

__all__ = ["PlantProcessError", "ProcessPlant"]

#: Linux prctl option: the signal a process gets when its parent (thread) dies.
PR_SET_PDEATHSIG = 1
#: How often an idle child checks that its parent is still there (s).
PARENT_POLL_S = 0.2
#: Nice increment of the plant's process (and the threads its numerics start): the
#: simulated sheet yields to the host's own work, the rig's control loop beside it above
#: all (with the plant at the rig's priority, a 10-thread dry run at 100 Hz overran 307
#: of 587 cycles on two busy cores).
PLANT_NICE = 5


class PlantProcessError(StringfoldError, RuntimeError):
    """The plant process is gone or did not answer: a fault of the emulated rig (exit code
    :data:`~stringfold.planner.EXIT_FAULT`), not of the user's input."""

    exit_code = EXIT_FAULT


def _die_with_parent() -> None:
    """Ask Linux to SIGKILL this process when the thread that forked it dies."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) != 0:
            log.warning("prctl(PR_SET_PDEATHSIG) failed: errno %d", ctypes.get_errno())
    except (OSError, AttributeError):  # not Linux: the pipe and getppid still end it
        log.debug("prctl not available; the plant process polls its parent")


def _lower_priority() -> None:
    """Nice +:data:`PLANT_NICE`, in a session (and so, on Linux, a CPU autogroup) of its
    own: with autogroups (``/proc/sys/kernel/sched_autogroup_enabled``, the default of most
    distributions) the kernel shares the CPU between sessions first and a nice value
    counts only within its session, so a plant in the session of the bus and of a ``rig
    run`` started beside it spent that session's share: the rig's cycles waited behind the
    sheet's solver (10 threads at 100 Hz: 106 to 271 of about 1,000 cycles over their slot
    on a host whose other sessions kept both cores busy). Its own session's weight is
    lowered the same way (``/proc/self/autogroup``); each step is best effort."""
    try:
        os.setsid()  # the child of a fork is no group leader: allowed
    except OSError:
        pass
    try:
        os.nice(PLANT_NICE)
    except OSError:
        pass
    try:
        with open("/proc/self/autogroup", "w") as fh:
            fh.write(str(PLANT_NICE))
    except OSError:  # not Linux, or no autogroups
        pass


def serve_plant(plant: Plant, conn, parent_end, parent_pid: int, pdeathsig: bool) -> None:
    """The child's loop: shaft states in, torques out, then the step; calls answered.

    Parameters
    ----------
    plant : Plant
        The real plant (inherited through the fork).
    conn, parent_end : multiprocessing.connection.Connection
        The child's end of the pipe, and the parent's (closed here at once).
    parent_pid : int
        The bus process; the child ends when its parent is no longer it.
    pdeathsig : bool
        Ask for SIGKILL when the forking thread dies.
    """
    if pdeathsig:
        _die_with_parent()
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(0)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _lower_priority()
    parent_end.close()
    failed = False
    while True:
        try:
            if not conn.poll(PARENT_POLL_S):
                if os.getppid() != parent_pid:
                    break
                continue
            msg = conn.recv()
        except (EOFError, OSError):
            break
        kind, seq = msg[0], msg[1]
        if kind == "step":
            _, _, t, states = msg
            try:
                torques = [float(plant.load_torque(pid, a, v, t)) for pid, a, v in states]
                if getattr(plant, "answers_after_step", False):
                    plant.step(t)
                    conn.send(("torques", seq, torques, plant.torque_model()))
                else:
                    conn.send(("torques", seq, torques))
                    plant.step(t)
            except (BrokenPipeError, EOFError):
                break
            except Exception:
                if not failed:
                    log.exception("plant failed in its process; its load is zero from now on")
                failed = True
                conn.send(("torques", seq, [0.0] * len(states)))
        elif kind == "call":
            try:
                reply = ("result", seq, True, msg[2](plant))
            except Exception as exc:  # the caller raises it
                reply = ("result", seq, False, f"{type(exc).__name__}: {exc}")
            conn.send(reply)
        elif kind == "close":
            try:
                plant.close()
            finally:
                conn.send(("closed", seq))
            break
    conn.close()


class ProcessPlant(Plant):
    """The plant contract towards the bus, the plant itself in a child process.

    Parameters
    ----------
    plant : Plant
        The plant to run in the child (built in this process, inherited by the fork).
    timeout_s : float
        Longest wait (s) for the child to answer a :meth:`call` or to end on :meth:`close`.

    Attributes
    ----------
    plant : Plant
        This process's copy of the plant as it was at the fork (its configuration: the
        plan, the servo map; not its state).
    period_s : float
        The plant's period (s).
    steps_sent : int
        Shaft states handed to the child.
    late_steps : int
        Periods whose states were dropped because the child was still busy.
    pid : int or None
        The child's process ID while it runs.
    """

    def __init__(self, plant: Plant, *, timeout_s: float = 10.0) -> None:
        super().__init__()
        self.plant = plant
        self.period_s = float(getattr(plant, "period_s", Plant.period_s))
        self.timeout_s = float(timeout_s)
        self.steps_sent = 0
        self.late_steps = 0
        self.pid: int | None = None
        self._torques: dict[int, float] = {}
        self._model = None  # the child's latest torque model (answers_after_step plants)
        self._batch: list[tuple[int, float, float]] = []
        self._sent: list[int] = []
        self._in_flight = False
        self._seq = 0
        self._io = threading.Lock()
        self._conn = None
        self._proc = None
        self._closed = False
        self._last_snapshot: dict | None = None

    # ------------------------------------------------------------------ life cycle

    def start(self) -> ProcessPlant:
        """Fork the plant's process (call before starting threads); hands it ``faults``."""
        if self._proc is not None:
            return self
        self.plant.faults = self.faults
        ctx = multiprocessing.get_context("fork")
        parent_end, child_end = ctx.Pipe(duplex=True)
        main = threading.current_thread() is threading.main_thread()
        proc = ctx.Process(target=serve_plant, name="sim-bus-plant", daemon=True,
                           args=(self.plant, child_end, parent_end, os.getpid(), main))
        proc.start()
        child_end.close()
        self._conn, self._proc, self.pid = parent_end, proc, proc.pid
        self._closed = False
        log.info("plant %s in process %d", type(self.plant).__name__, proc.pid)
        return self

    def alive(self) -> bool:
        """The child runs."""
        return self._proc is not None and self._proc.is_alive()

    def close(self) -> None:
        """Fetch the last snapshot (if the plant has one), end the child and the plant."""
        if self._proc is None or self._closed:
            return
        self._closed = True
        try:
            if hasattr(self.plant, "snapshot") and self.alive():
                self._last_snapshot = self.call(operator.methodcaller("snapshot"))
            with self._io:
                self._send(("close", self._next_seq()))
                self._wait_for("closed", None)
        except PlantProcessError as exc:
            log.error("plant process: %s", exc)
        finally:
            self._proc.join(timeout=self.timeout_s)
            if self._proc.is_alive():
                log.error("plant process %d did not end; killed", self._proc.pid)
                self._proc.kill()
                self._proc.join(timeout=self.timeout_s)
            self._conn.close()
            self.pid = None

    # ------------------------------------------------------------------ the contract

    def load_torque(self, servo_id: int, shaft_angle_rad: float,
                    shaft_velocity_rad_s: float, t: float) -> float:
        """The latest torque the child gave for ``servo_id`` (N·m); queues the state."""
        if not self._batch:
            self._drain(blocking=False)
        self._batch.append((int(servo_id), float(shaft_angle_rad), float(shaft_velocity_rad_s)))
        model = self._model
        if model is not None:
            return float(model.load_torque(int(servo_id), float(shaft_angle_rad),
                                           float(shaft_velocity_rad_s), t, self.faults))
        return self._torques.get(int(servo_id), 0.0)

    def step(self, t: float) -> None:
        """Send the queued states at bus time ``t`` (s) unless the child is still busy.

        Raises
        ------
        PlantProcessError
            The child is gone (the bus then loads nothing).
        """
        batch, self._batch = self._batch, []
        if not self._io.acquire(blocking=False):  # a call() is waiting on the child
            self.late_steps += 1
            return
        try:
            if self._proc is None or self._closed or not self._proc.is_alive():
                raise PlantProcessError("the plant process is not running")
            self._drain_locked()
            if self._in_flight:
                self.late_steps += 1
                return
            self._send(("step", self._next_seq(), float(t), batch))
            self._sent = [pid for pid, _, _ in batch]
            self._in_flight = True
            self.steps_sent += 1
        finally:
            self._io.release()

    # ------------------------------------------------------------------ queries

    def call(self, func: Callable[[Plant], Any]) -> Any:
        """``func(plant)`` run in the child on the live plant; its (picklable) result.

        ``func`` must be picklable by reference (a module-level function,
        :func:`operator.methodcaller`).

        Raises
        ------
        PlantProcessError
            The child is gone, did not answer within ``timeout_s``, or ``func`` raised.
        """
        with self._io:
            if self._proc is None or not self._proc.is_alive():
                raise PlantProcessError("the plant process is not running")
            seq = self._next_seq()
            self._send(("call", seq, func))
            ok, value = self._wait_for("result", seq)
        if not ok:
            raise PlantProcessError(f"plant call failed in its process: {value}")
        return value

    def snapshot(self) -> dict:
        """The plant's ``snapshot()`` from the child; after :meth:`close`, the last one."""
        if self._closed or self._proc is None:
            if self._last_snapshot is None:
                raise PlantProcessError("the plant process ended without a snapshot")
            return dict(self._last_snapshot)
        return self.call(operator.methodcaller("snapshot"))

    # ------------------------------------------------------------------ the pipe

    def _next_seq(self) -> int:
        self._seq += 1
        return self._seq

    def _send(self, msg) -> None:
        try:
            self._conn.send(msg)
        except (OSError, ValueError) as exc:
            raise PlantProcessError(f"the plant process is gone ({exc})") from exc

    def _drain(self, blocking: bool) -> None:
        if self._io.acquire(blocking=blocking):
            try:
                self._drain_locked()
            finally:
                self._io.release()

    def _drain_locked(self) -> None:
        """Take every torque reply waiting in the pipe (io lock held; never waits)."""
        try:
            while self._conn.poll(0):
                self._handle(self._conn.recv())
        except (EOFError, OSError):
            pass  # the child is gone: step() says so

    def _handle(self, msg) -> None:
        if msg[0] == "torques":
            self._torques.update(zip(self._sent, msg[2]))
            if len(msg) > 3 and msg[3] is not None:
                self._model = msg[3]
            self._in_flight = False

    def _wait_for(self, kind: str, seq: int | None):
        """Read replies (torques taken on the way) until ``kind`` [``seq``] (io lock held)."""
        while True:
            try:
                if not self._conn.poll(self.timeout_s):
                    raise PlantProcessError(f"no {kind!r} from the plant process in "
                                            f"{self.timeout_s:g} s")
                msg = self._conn.recv()
            except (EOFError, OSError) as exc:
                raise PlantProcessError(f"the plant process is gone ({exc!r})") from exc
            if msg[0] == kind and (seq is None or msg[1] == seq):
                return msg[2:]
            self._handle(msg)
