"""The run record: what a run commanded and measured, cycle by cycle, and its CSV.

:class:`RunRecorder` collects one row per control cycle while a run goes;
:meth:`RunRecorder.finish` turns the rows into a :class:`RunLog` with the stop reason
and the servos the safe stop could not reach. :meth:`RunLog.to_csv` is the ``--log`` file
of ``stringfold rig run`` and the demo's ``rig_log.csv``.
"""
from __future__ import annotations

import io
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = ["RunLog", "RunRecorder"]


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
        head = ["time_s"]
        for sid in self.servo_ids:
            head += [f"s{sid}_commanded_mm", f"s{sid}_present_mm", f"s{sid}_current_ma"]
        buf.write(",".join(head) + "\n")
        for c in range(len(self.time_s)):
            row = [f"{self.time_s[c]:.4f}"]
            for j in range(len(self.servo_ids)):
                row += [f"{self.commanded_mm[c, j]:.4f}", f"{self.present_mm[c, j]:.4f}",
                        f"{self.current_ma[c, j]:.1f}"]
            buf.write(",".join(row).replace("nan", "") + "\n")
        for line in [self.timing_line(), *self.notes]:
            buf.write(f"# {line}\n")
        buf.write(f"# stop_reason: {self.stop_reason}\n")
        return buf.getvalue()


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
        w = len(self.servo_ids)
        unread = np.full(w, np.nan)
        self._time_s.append(float(time_s))
        self._schedule_s.append(float(schedule_s))
        self._commanded.append(np.asarray(commanded_mm, dtype=float))
        self._present.append(unread if present_mm is None else np.asarray(present_mm, float))
        self._current.append(unread if current_ma is None else np.asarray(current_ma, float))

    def finish(self, stop_reason: str, completed: bool = False,
               unreachable: Sequence[int] = (), **timing) -> RunLog:
        """The :class:`RunLog` of the rows so far, ending for ``stop_reason``; ``timing``:
        its ``control_hz``, ``overruns``, ``skipped_slots``, ``max_late_s``, ``notes``."""
        shape = (len(self._time_s), len(self.servo_ids))
        return RunLog(self.servo_ids, np.array(self._time_s, dtype=float),
                      np.array(self._commanded, dtype=float).reshape(shape),
                      np.array(self._present, dtype=float).reshape(shape),
                      np.array(self._current, dtype=float).reshape(shape),
                      stop_reason, completed, list(unreachable),
                      np.array(self._schedule_s, dtype=float), **timing)
