"""The rig's one source of time: what it reads the time from and how it waits.

Everything in the rig that reads the time or waits (the control loop's clocks,
:class:`~rig.fold_runner.FoldRunner`, the drain after a failed try in
:class:`~rig.motors_bus.MotorsBus`, the demo's settle wait) takes a :class:`TimeSource`
(keyword ``time_source``, default :data:`WALL_CLOCK`) instead of calling :mod:`time`
itself. On a rig that is the wall clock; on an emulated bus with a virtual clock (the
lockstep bus of ``firmware_sim``, whose ``clock`` satisfies the protocol structurally) a
run takes no wall time at all and gives the same result however busy the machine is.

:class:`RunClock` is a run's two clocks (the time source's and the schedule's), read and
advanced once per control cycle.
"""
from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Protocol, runtime_checkable

import numpy as np

log = logging.getLogger(__name__)

__all__ = ["RunClock", "TimeSource", "WALL_CLOCK", "WallClock", "check_time_source"]


@runtime_checkable
class TimeSource(Protocol):
    """Monotonic seconds and a way to wait (structural: anything with these two methods)."""

    def now(self) -> float:
        """Seconds (monotonic; the origin is arbitrary)."""
        ...

    def sleep(self, seconds: float) -> None:
        """Wait ``seconds`` (s; 0 or less returns at once)."""
        ...


class WallClock:
    """The wall clock: :func:`time.monotonic` and :func:`time.sleep`."""

    def now(self) -> float:
        """:func:`time.monotonic` (s)."""
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        """:func:`time.sleep` for ``seconds`` (s) when positive."""
        if seconds > 0:
            time.sleep(seconds)

    def __repr__(self) -> str:
        return "WALL_CLOCK"


#: The default time source of the rig.
WALL_CLOCK = WallClock()


def check_time_source(source) -> TimeSource:
    """``source`` if it has ``now()`` and ``sleep(seconds)``.

    Raises
    ------
    TypeError
        It has not (a programming error, not a user's).
    """
    if not isinstance(source, TimeSource):
        raise TypeError(f"a time source needs now() and sleep(seconds), got {source!r}")
    return source


class RunClock:
    """A run's two clocks: the time source's (s since the start) and the schedule's.

    The schedule's clock runs at the time source's rate times the pace's (clipped to
    [0, 1]); it stops at ``duration_s``.

    Parameters
    ----------
    duration_s : float
        The schedule's duration (s, at the run's speed scale).
    period_s : float
        The control period (s).
    time_source : TimeSource
        Where the time is read and the waits between cycles happen.
    pace : callable, optional
        ``pace(schedule_s, duration_s) -> rate`` (see :meth:`FoldRunner.run`).
    """

    def __init__(self, duration_s: float, period_s: float, time_source: TimeSource,
                 pace: Callable[[float, float], float] | None = None) -> None:
        self.duration_s = float(duration_s)
        self.period_s = float(period_s)
        self.time_source = check_time_source(time_source)
        self._pace = pace
        self._t0 = time_source.now()
        self.cycle = 0
        self.elapsed_s = 0.0   # the time source's time of this cycle (s since the start)
        self.dt_s = 0.0        # since the previous cycle
        self.schedule_s = 0.0  # the schedule's clock
        self.ended_s: float | None = None  # elapsed time the schedule reached its end

    @property
    def command_s(self) -> float:
        """Where on the schedule this cycle commands (s)."""
        return min(self.schedule_s, self.duration_s)

    def tick(self) -> None:
        """Wait for the next cycle's time, then advance both clocks."""
        source = self.time_source
        wait = self._t0 + self.cycle * self.period_s - source.now()
        if wait > 0:
            source.sleep(wait)
        self.cycle += 1
        now = source.now() - self._t0
        rate = 1.0 if self._pace is None else \
            float(np.clip(self._pace(self.command_s, self.duration_s), 0.0, 1.0))
        self.dt_s = now - self.elapsed_s
        self.schedule_s += rate * self.dt_s
        self.elapsed_s = now
        if self.schedule_s >= self.duration_s and self.ended_s is None:
            self.ended_s = now
