"""The run record: what a run commanded and measured, cycle by cycle, and its CSV.

:class:`RunRecorder` collects one row per control cycle while a run goes;
:meth:`RunRecorder.finish` turns the rows into a :class:`RunLog` with the stop reason
and the servos the safe stop could not reach. :meth:`RunLog.to_csv` is the ``--log`` file
of ``stringfold rig run`` and the demo's ``rig_log.csv``; :class:`CsvLogWriter` writes the
same file as the run goes (a row per cycle, flushed), and ``stringfold runs export`` the same
from the journal (:mod:`rig.journal`), all through :func:`csv_header`, :func:`csv_row` and
:func:`csv_trailer`.

:class:`CycleRow` is everything one control cycle commanded and read (what the journal
keeps); a run hands each one to its sinks (:class:`RunSink`: the journal, the live CSV).
"""
from __future__ import annotations

import io
import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

log = logging.getLogger(__name__)

__all__ = ["CsvLogWriter", "CycleRow", "RunLog", "RunRecorder", "RunSink", "csv_header",
           "csv_row", "csv_trailer"]


def csv_header(servo_ids: Sequence[int]) -> str:
    """The log CSV's header line (with its newline): ``time_s`` then per servo N
    ``sN_commanded_mm``, ``sN_present_mm``, ``sN_current_ma``."""
    head = ["time_s"]
    for sid in servo_ids:
        head += [f"s{sid}_commanded_mm", f"s{sid}_present_mm", f"s{sid}_current_ma"]
    return ",".join(head) + "\n"


def csv_row(time_s: float, commanded_mm, present_mm, current_ma) -> str:
    """One cycle's line of the log CSV (NaN: an empty field)."""
    row = [f"{time_s:.4f}"]
    for c, p, i in zip(commanded_mm, present_mm, current_ma):
        row += [f"{c:.4f}", f"{p:.4f}", f"{i:.1f}"]
    return ",".join(row).replace("nan", "") + "\n"


def csv_trailer(timing_line: str, notes: Sequence[str], stop_reason: str) -> str:
    """The ``#`` lines that end the log CSV: timing, notes, and last the stop reason."""
    return "".join(f"# {line}\n" for line in [timing_line, *notes]) + \
        f"# stop_reason: {stop_reason}\n"


@dataclass(frozen=True, eq=False)
class CycleRow:
    """Everything one control cycle commanded and read, for the journal.

    Attributes
    ----------
    cycle : int
        0, 1, 2 ... within the run.
    time_s : float
        The cycle's slot on the run's clock (s since the run started).
    schedule_s : float
        Where the cycle commanded on the plan's time axis (s, the plan's ``time_s``).
    commanded_mm : (w,) float
        Commanded reel per winch (mm from home).
    commanded_ticks : (w,) int
        The goal positions sent (ticks).
    present_mm, present_ticks, current_ma : (w,) float
        As read (NaN: not read).
    hardware_error, watchdog, torque : (w,) float
        Hardware Error Status bits, Bus Watchdog (-1: expired), Torque Enable (NaN: not
        read).
    event : str or None
        What happened this cycle (``"pause"``, ``"ramp"``, ``"fault: ..."``, ``"stop"``).
    """

    cycle: int
    time_s: float
    schedule_s: float
    commanded_mm: np.ndarray
    commanded_ticks: np.ndarray
    present_mm: np.ndarray
    present_ticks: np.ndarray
    current_ma: np.ndarray
    hardware_error: np.ndarray
    watchdog: np.ndarray
    torque: np.ndarray
    event: str | None = None

    @classmethod
    def of(cls, cycle: int, time_s: float, schedule_s: float, servo_ids: Sequence[int],
           commanded_mm, goals, monitors, present_mm=None, current_ma=None,
           event: str | None = None) -> CycleRow:
        """A row from a cycle's command (mm, and ``goals``: servo ID -> ticks) and what was
        read (``monitors``: servo ID -> :class:`~rig.monitor.Monitor`, those that answered;
        ``present_mm``, ``current_ma`` as the cycle's check measured them, NaN: not
        taken)."""
        w = len(servo_ids)

        def field_of(name):
            return np.array([float(getattr(monitors[s], name)) if s in monitors else np.nan
                             for s in servo_ids])

        nan = np.full(w, np.nan)
        return cls(int(cycle), float(time_s), float(schedule_s),
                   np.asarray(commanded_mm, dtype=float),
                   np.array([goals.get(s, np.nan) for s in servo_ids], dtype=float),
                   nan if present_mm is None else np.asarray(present_mm, dtype=float),
                   field_of("position"), nan if current_ma is None else
                   np.asarray(current_ma, dtype=float), field_of("hardware_error"),
                   field_of("watchdog"), field_of("torque"), event)


class RunSink(Protocol):
    """Where a run's cycles go as it runs (the journal, the live CSV)."""

    def cycle(self, row: CycleRow) -> None:
        """One cycle (called once per control cycle, in order)."""
        ...

    def event(self, kind: str, detail: str = "", cycle: int | None = None) -> None:
        """Something that happened (homing, a fault, the stop, the hold)."""
        ...


@dataclass
class RunLog:
    """What a run commanded and measured, one row per control cycle.

    Attributes
    ----------
    servo_ids : list of int
        (w,) servo of each column.
    time_s : (c,) float
        Seconds since the run started.
    commanded_mm : (c, w) float
        Thread reeled in that was commanded (mm from home).
    present_mm : (c, w) float
        Thread reeled in as measured (mm; NaN when the read failed).
    current_ma : (c, w) float
        Present current (mA, signed; NaN when not read or on XL430, which reports load).
    stop_reason : str
        ``"completed"``, ``"interrupted by the operator"`` or the fault.
    completed : bool
    unreachable : list of int
        Servos the safe stop could not reach.
    schedule_s : (c,) float
        Where the schedule's clock was at each cycle (s): ``time_s`` unless a pace slowed
        the run.
    control_hz : float
        The control rate (Hz): cycle k's slot is at k / control_hz s.
    overruns : int
        Cycles that ended after their deadline (the next slot's start).
    skipped_slots : int
        Control slots no cycle ran in because a cycle overran into them.
    max_late_s : float
        The latest an overrun ended after its deadline (s).
    notes : list of str
        How the run talked to the servos (the monitor read and the wire time of a cycle,
        the Return Delay Time set, the USB latency timer, a rate warning): ``#`` lines of
        the CSV.
    """

    servo_ids: list[int]
    time_s: np.ndarray
    commanded_mm: np.ndarray
    present_mm: np.ndarray
    current_ma: np.ndarray
    stop_reason: str
    completed: bool = False
    unreachable: list[int] = field(default_factory=list)
    schedule_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    control_hz: float = 0.0
    overruns: int = 0
    skipped_slots: int = 0
    max_late_s: float = 0.0
    notes: list[str] = field(default_factory=list)
    #: True when the run ended holding the threads (torque on at the final reel).
    holding: bool = False

    def timing_line(self) -> str:
        """The control rate and its overruns, in one line."""
        cycles = len(self.time_s)
        return (f"control: {self.control_hz:g} Hz, {cycles} cycles, overruns: {self.overruns}"
                + (f" (late by up to {self.max_late_s * 1e3:.2f} ms, {self.skipped_slots} "
                   "slot(s) skipped)" if self.overruns else ""))

    @property
    def max_tracking_error_mm(self) -> np.ndarray:
        """(w,) largest |commanded - present| per winch over the run (mm), each position
        against the previous cycle's command (the one the servo has had a cycle to reach), as
        the run's tracking check measures."""
        if len(self.time_s) < 2:
            return np.zeros(len(self.servo_ids))
        err = np.abs(self.commanded_mm[:-1] - self.present_mm[1:])
        return np.where(np.isnan(err), 0.0, err).max(axis=0)  # unread cycles count as 0

    def to_csv(self) -> str:
        """CSV with units in the header: ``time_s`` then per servo N ``sN_commanded_mm``,
        ``sN_present_mm``, ``sN_current_ma``; ``#`` comment lines at the end: the control
        rate and its overruns, the :attr:`notes`, and last the stop reason."""
        buf = io.StringIO()
        buf.write(csv_header(self.servo_ids))
        for c in range(len(self.time_s)):
            buf.write(csv_row(self.time_s[c], self.commanded_mm[c], self.present_mm[c],
                              self.current_ma[c]))
        buf.write(csv_trailer(self.timing_line(), self.notes, self.stop_reason))
        return buf.getvalue()


class CsvLogWriter:
    """The log CSV written as the run goes: the header at once, one flushed line per cycle,
    the ``#`` lines at the end (:meth:`finish`). A :class:`RunSink`.

    A write that fails (a full disk) is logged once and the file given up; the run goes on
    (the journal still has every cycle).

    Parameters
    ----------
    path : path
    servo_ids : sequence of int
    """

    def __init__(self, path, servo_ids: Sequence[int]) -> None:
        self.path = Path(path)
        self._file = open(self.path, "w", encoding="utf-8", newline="")  # noqa: SIM115
        self._write(csv_header(servo_ids))

    def _write(self, text: str) -> None:
        if self._file is None:
            return
        try:
            self._file.write(text)
            self._file.flush()
        except OSError as exc:
            log.error("log %s: %s: no more rows written", self.path, exc)
            self._close()

    def _close(self) -> None:
        f, self._file = self._file, None
        if f is not None:
            try:
                f.close()
            except OSError:
                pass

    def cycle(self, row: CycleRow) -> None:
        self._write(csv_row(row.time_s, row.commanded_mm, row.present_mm, row.current_ma))

    def event(self, kind: str, detail: str = "", cycle: int | None = None) -> None:
        """Events are not in the CSV (they are in the journal)."""

    def finish(self, run_log: RunLog) -> None:
        """The ``#`` lines, then close."""
        self._write(csv_trailer(run_log.timing_line(), run_log.notes, run_log.stop_reason))
        self._close()


class RunRecorder:
    """Rows of a run as it goes, for its :class:`RunLog`.

    Parameters
    ----------
    servo_ids : sequence of int
        (w,) servo of each column.
    """

    def __init__(self, servo_ids: Sequence[int]) -> None:
        self.servo_ids = list(servo_ids)
        self._time_s: list[float] = []
        self._schedule_s: list[float] = []
        self._commanded: list[np.ndarray] = []
        self._present: list[np.ndarray] = []
        self._current: list[np.ndarray] = []

    def __len__(self) -> int:
        return len(self._time_s)

    def add(self, time_s: float, schedule_s: float, commanded_mm: np.ndarray,
            present_mm: np.ndarray | None = None, current_ma: np.ndarray | None = None) -> None:
        """Record one cycle.

        Parameters
        ----------
        time_s : float
            Seconds since the run started.
        schedule_s : float
            The schedule's clock at this cycle (s).
        commanded_mm : (w,) float
            The command sent (mm reeled in from home).
        present_mm, current_ma : (w,) float, optional
            As measured (mm, mA; NaN where not read); None: nothing was read.
        """
        if present_mm is None or current_ma is None:
            unread = np.full(len(self.servo_ids), np.nan)
        self._time_s.append(float(time_s))
        self._schedule_s.append(float(schedule_s))
        self._commanded.append(np.asarray(commanded_mm, dtype=float))
        self._present.append(unread if present_mm is None else np.asarray(present_mm, float))
        self._current.append(unread if current_ma is None else np.asarray(current_ma, float))

    def finish(self, stop_reason: str, completed: bool = False,
               unreachable: Sequence[int] = (), holding: bool = False, **timing) -> RunLog:
        """The :class:`RunLog` of the rows so far, ending for ``stop_reason``; ``timing``:
        its ``control_hz``, ``overruns``, ``skipped_slots``, ``max_late_s``, ``notes``."""
        shape = (len(self._time_s), len(self.servo_ids))
        return RunLog(self.servo_ids, np.array(self._time_s, dtype=float),
                      np.array(self._commanded, dtype=float).reshape(shape),
                      np.array(self._present, dtype=float).reshape(shape),
                      np.array(self._current, dtype=float).reshape(shape),
                      stop_reason, completed, list(unreachable),
                      np.array(self._schedule_s, dtype=float), holding=holding, **timing)
