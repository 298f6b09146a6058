"""The safety envelope: how far, how fast and how hard a winch may pull.

A :class:`SafetyEnvelope` bounds each winch's travel from home (``max_reel_mm`` reeled in,
``max_payout_mm`` paid out), its thread speed and its motor current. :meth:`check` refuses a
whole schedule before anything moves; :meth:`check_command` refuses one live command. The
rig never clamps a command into the envelope: a command outside it is an error that stops
the run. The current limit is written to the servos (Current Limit and Goal Current of
current-based position mode) so the servo itself bounds the thread tension.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .errors import EnvelopeError, RigInputError
from .winch import Winch, winch_reels

__all__ = ["EnvelopeError", "SafetyEnvelope"]

#: Slack for floating-point round-off in comparisons (mm, mm/s).
_EPS = 1e-9


@dataclass(frozen=True)
class SafetyEnvelope:
    """Limits every winch must stay within.

    Parameters
    ----------
    max_reel_mm : float
        Thread a winch may reel in from home (mm).
    max_payout_mm : float
        Thread a winch may pay out beyond home (mm, >= 0).
    max_speed_mm_s : float
        Thread speed (mm/s); also the servos' Profile Velocity.
    current_limit_ma : float
        Motor current bound (mA), written as Current Limit / Goal Current (XM430).
    """

    max_reel_mm: float = 200.0
    max_payout_mm: float = 5.0
    max_speed_mm_s: float = 10.0
    current_limit_ma: float = 1000.0

    def __post_init__(self) -> None:
        for name in ("max_reel_mm", "max_payout_mm", "max_speed_mm_s", "current_limit_ma"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0 or (
                    v == 0 and name != "max_payout_mm"):
                raise RigInputError(f"envelope: {name} must be a positive number, got {v!r}")

    def check(self, schedule, winches: Sequence[Winch], *, loop_names: Sequence[str] | None = None,
              speed_scale: float = 1.0) -> np.ndarray:
        """Refuse a schedule that leaves the envelope anywhere, before any motion.

        Parameters
        ----------
        schedule : planner.schedules.Schedule
            ``time_s`` (k,) s, ``lengths`` (k, q) mm, ``winch`` (q,).
        winches : sequence of Winch
        loop_names : sequence of str, optional
            Names of the schedule's loops (``L1``...), for messages.
        speed_scale : float
            The run's time scale: 2 runs the schedule twice as fast.

        Returns
        -------
        (k, w) float
            Reel per winch per row (mm).

        Raises
        ------
        EnvelopeError
            Naming the loop(s), the row and its time, and the limit.
        """
        if not (math.isfinite(speed_scale) and speed_scale > 0):
            raise RigInputError(f"speed scale must be positive, got {speed_scale!r}")
        reel = winch_reels(schedule, winches, loop_names)
        t = np.asarray(schedule.time_s, dtype=float) / speed_scale
        names = list(loop_names) if loop_names is not None else \
            [f"L{q + 1}" for q in range(len(schedule.winch))]
        idx = np.asarray(schedule.winch)

        def loops_of(j: int) -> str:
            w = winches[j]
            return "/".join(names[q] for q in np.flatnonzero(idx == w.loop_index)) + \
                f" (servo {w.servo_id})"

        if t.size > 1 and (np.diff(t) < 0).any():
            raise RigInputError("schedule: time_s must not decrease")
        for j in range(len(winches)):
            over = np.flatnonzero(reel[:, j] > self.max_reel_mm + _EPS)
            if over.size:
                i = int(over[0])
                raise EnvelopeError(loops_of(j), i, float(t[i]),
                                    f"max_reel_mm = {self.max_reel_mm:g} mm",
                                    f"reeling in {reel[i, j]:.3f} mm")
            under = np.flatnonzero(-reel[:, j] > self.max_payout_mm + _EPS)
            if under.size:
                i = int(under[0])
                raise EnvelopeError(loops_of(j), i, float(t[i]),
                                    f"max_payout_mm = {self.max_payout_mm:g} mm",
                                    f"paying out {-reel[i, j]:.3f} mm")
        if t.size > 1:
            dt = np.diff(t)
            dr = np.abs(np.diff(reel, axis=0))
            with np.errstate(divide="ignore", invalid="ignore"):
                speed = np.where(dt[:, None] > 0, dr / dt[:, None], np.where(dr > _EPS, np.inf, 0.0))
            for j in range(len(winches)):
                fast = np.flatnonzero(speed[:, j] > self.max_speed_mm_s * (1 + 1e-9) + _EPS)
                if fast.size:
                    i = int(fast[0]) + 1
                    raise EnvelopeError(loops_of(j), i, float(t[i]),
                                        f"max_speed_mm_s = {self.max_speed_mm_s:g} mm/s",
                                        f"a thread speed of {speed[i - 1, j]:.3f} mm/s "
                                        f"(rows {i - 1}-{i}, speed scale {speed_scale:g})")
        return reel

    def check_command(self, winch: Winch, reel_mm: float, time_s: float, *,
                      previous_mm: float | None = None, dt_s: float | None = None) -> None:
        """Refuse one live command of ``reel_mm`` (mm from home) for ``winch``.

        With ``previous_mm`` and ``dt_s`` (the last command and the seconds since it) the
        step's mean speed is checked too (1 % slack for timing round-off).

        Raises
        ------
        EnvelopeError
        """
        who = f"winch {winch.loop_index + 1} (servo {winch.servo_id})"
        if previous_mm is not None and dt_s is not None and dt_s > 0:
            speed = abs(reel_mm - previous_mm) / dt_s
            if speed > self.max_speed_mm_s * 1.01 + _EPS:
                raise EnvelopeError(who, None, time_s,
                                    f"max_speed_mm_s = {self.max_speed_mm_s:g} mm/s",
                                    f"a command step at {speed:.3f} mm/s")
        if not math.isfinite(reel_mm):
            raise EnvelopeError(who, None, time_s, "a finite command", f"reel {reel_mm}")
        if reel_mm > self.max_reel_mm + _EPS:
            raise EnvelopeError(who, None, time_s, f"max_reel_mm = {self.max_reel_mm:g} mm",
                                f"a command to reel in {reel_mm:.3f} mm")
        if -reel_mm > self.max_payout_mm + _EPS:
            raise EnvelopeError(who, None, time_s, f"max_payout_mm = {self.max_payout_mm:g} mm",
                                f"a command to pay out {-reel_mm:.3f} mm")
