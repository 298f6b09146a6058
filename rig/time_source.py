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
import math
import time
from collections.abc import Callable
from typing import Protocol, runtime_checkable

import numpy as np

log = logging.getLogger(__name__)

__all__ = ["DEADLINE_SLACK_S", "LATE_START_FRACTION", "OVERRUNS_LOGGED", "RunClock",
           "TimeSource", "WALL_CLOCK", "WallClock", "check_time_source"]

#: A cycle ending this little after its deadline (s) is on time (rounding of the clocks).
DEADLINE_SLACK_S = 1e-9
#: Overruns logged one by one (warnings); later ones are counted and logged at debug level.
OVERRUNS_LOGGED = 10
#: After an overrun the next cycle may start late in the slot under way while that slot
#: is at most this fraction of a period old; a later one waits for the next slot.
LATE_START_FRACTION = 0.25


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
    """A run's two clocks: the control grid on the time source and the schedule's clock.

    Cycle ``k`` runs in the slot that starts at ``t0 + k * period_s`` on the time source (an
    ABSOLUTE deadline, so ``N`` cycles take ``N * period_s`` however long each one's
    traffic takes); a cycle's deadline is the start of the next slot. A cycle that ends
    after its deadline is an overrun: counted (:attr:`overruns`, :attr:`max_late_s`) and
    logged. The next cycle then runs in the slot under way if that slot is at most
    :data:`LATE_START_FRACTION` of a period old (it starts late, at once), else it waits
    for the next slot; the slots no cycle ran in are skipped (:attr:`skipped_slots`). So
    the grid is kept, at most one cycle runs per slot (cycles never bunch up to catch up),
    and a cycle a few hundred microseconds late does not cost a whole slot.
    :attr:`elapsed_s` is the slot's time on the grid.

    The schedule's clock runs at the grid's rate times the pace's (clipped to [0, 1]); it
    stops at ``duration_s``.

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
        self.cycle = 0         # cycles started
        self.slot = -1         # this cycle's slot on the grid
        self.elapsed_s = 0.0   # this cycle's slot time (s since the start)
        self.dt_s = 0.0        # since the previous cycle's slot
        self.schedule_s = 0.0  # the schedule's clock
        self.ended_s: float | None = None  # elapsed time the schedule reached its end
        self.overruns = 0        # cycles that ended after their deadline
        self.skipped_slots = 0   # slots no cycle ran in, because of overruns
        self.max_late_s = 0.0    # the latest an overrun ended after its deadline (s)
        self._checked = -1       # the last slot whose deadline was checked

    def _check_deadline(self, now: float) -> int:
        """The next slot to run in, given the current cycle ended at ``now`` (s since the
        start); counts and logs an overrun."""
        nxt = self.slot + 1
        if self.slot < 0 or self._checked == self.slot:
            return nxt
        self._checked = self.slot
        late = now - nxt * self.period_s
        if late <= DEADLINE_SLACK_S:
            return nxt
        under_way = max(nxt, math.floor(now / self.period_s))
        late_start = now - under_way * self.period_s <= LATE_START_FRACTION * self.period_s
        first_free = under_way if late_start else under_way + 1
        self.overruns += 1
        self.skipped_slots += first_free - nxt
        self.max_late_s = max(self.max_late_s, late)
        level = logging.WARNING if self.overruns <= OVERRUNS_LOGGED else logging.DEBUG
        log.log(level, "control cycle %d (slot %d) overran its deadline by %.2f ms: %d slot(s) "
                "skipped, the next at %.4f s%s%s", self.cycle, self.slot, late * 1e3,
                first_free - nxt, first_free * self.period_s,
                f" (starting {(now - first_free * self.period_s) * 1e3:.2f} ms late)"
                if late_start else "",
                " (further overruns are counted, not logged)"
                if self.overruns == OVERRUNS_LOGGED else "")
        return first_free

    def tick(self) -> None:
        """Check the previous cycle's deadline, wait for this cycle's slot, then advance both
        clocks."""
        source = self.time_source
        nxt = self._check_deadline(source.now() - self._t0)
        wait = self._t0 + nxt * self.period_s - source.now()
        if wait > 0:
            source.sleep(wait)
        self.cycle += 1
        now = nxt * self.period_s
        self.slot = nxt
        rate = 1.0 if self._pace is None else \
            float(np.clip(self._pace(self.command_s, self.duration_s), 0.0, 1.0))
        self.dt_s = now - self.elapsed_s
        self.schedule_s += rate * self.dt_s
        self.elapsed_s = now
        if self.schedule_s >= self.duration_s and self.ended_s is None:
            self.ended_s = now

    def close(self) -> None:
        """Check the last cycle's deadline (once; :meth:`tick` checks the others)."""
        self._check_deadline(self.time_source.now() - self._t0)

    @property
    def command_s(self) -> float:
        """Where on the schedule this cycle commands (s)."""
        return min(self.schedule_s, self.duration_s)
