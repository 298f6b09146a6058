"""One winch: a servo with a spool reeling one thread (or several loops on one winch).

Reeling in ``d`` mm shortens the thread by ``d``. The shaft turns ``d / r`` radians for a
spool of radius ``r``, i.e. ``d / (2 pi r) * 4096`` encoder ticks, counted from the
*home* tick count read when the winches are homed (the rigged state: the schedule's
time 0).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .errors import RigInputError
from .registers import TICKS_PER_REV

__all__ = ["Winch", "winch_reels"]


@dataclass
class Winch:
    """A winch servo.

    Parameters
    ----------
    servo_id : int
        Its Dynamixel ID.
    loop_index : int
        The schedule's winch index it drives (``Schedule.winch``): for a per-loop
        schedule, the loop (thread ``L{loop_index+1}``); for a shared-winch schedule, every
        loop whose ``winch`` entry equals it.
    spool_radius_mm : float
        Radius of the spool where the thread winds (mm).
    reel_in_positive : bool
        Whether increasing tick counts reel in.
    home_ticks : int or None
        Present position at homing (ticks); None until homed.
    """

    servo_id: int
    loop_index: int
    spool_radius_mm: float = 10.0
    reel_in_positive: bool = True
    home_ticks: int | None = None

    def __post_init__(self) -> None:
        if not (isinstance(self.spool_radius_mm, (int, float)) and math.isfinite(self.spool_radius_mm)
                and self.spool_radius_mm > 0):
            raise RigInputError(f"servo {self.servo_id}: spool radius must be a positive number "
                                f"of mm, got {self.spool_radius_mm!r}")
        if self.loop_index < 0:
            raise RigInputError(f"servo {self.servo_id}: loop index {self.loop_index} < 0")

    @property
    def ticks_per_mm(self) -> float:
        """Encoder ticks per mm of thread."""
        return TICKS_PER_REV / (2 * math.pi * self.spool_radius_mm)

    @property
    def sense(self) -> int:
        return 1 if self.reel_in_positive else -1

    def _home(self) -> int:
        if self.home_ticks is None:
            raise RigInputError(f"servo {self.servo_id}: winch not homed")
        return self.home_ticks

    def ticks_for(self, reel_mm: float) -> int:
        """Goal position (ticks) that has reeled in ``reel_mm`` (mm) since homing."""
        return self._home() + self.sense * round(reel_mm * self.ticks_per_mm)

    def reel_for(self, ticks: float) -> float:
        """Thread reeled in (mm) since homing at position ``ticks``."""
        return self.sense * (ticks - self._home()) / self.ticks_per_mm

    def turns_for(self, reel_mm: float) -> float:
        """Spool turns for ``reel_mm`` of thread."""
        return reel_mm / (2 * math.pi * self.spool_radius_mm)


def winch_reels(schedule, winches: Sequence[Winch], loop_names: Sequence[str] | None = None,
                *, tol_mm: float = 1e-6) -> np.ndarray:
    """Thread each winch has reeled in at each schedule row.

    Parameters
    ----------
    schedule : planner.schedules.Schedule
        ``lengths`` (k, q) mm, ``winch`` (q,) winch index per loop.
    winches : sequence of Winch
        One per winch index of the schedule.
    loop_names : sequence of str, optional
        Loop names for messages (default ``L1``, ``L2``, ...).

    Returns
    -------
    (k, w) float
        ``lengths[0] - lengths[t]`` of the winch's loops (mm, positive = reeled in).

    Raises
    ------
    RigInputError
        A winch index without a winch or with no loop, two winches on one index or one
        servo, non-finite lengths, or loops of one winch that do not share their reel.
    """
    L = np.asarray(schedule.lengths, dtype=float)
    idx = np.asarray(schedule.winch, dtype=int)
    if L.ndim != 2 or L.shape[0] < 1 or idx.shape != (L.shape[1],):
        raise RigInputError(f"schedule: lengths {L.shape} and winch {idx.shape} do not match")
    if not np.isfinite(L).all():
        raise RigInputError("schedule: lengths must be finite")
    names = list(loop_names) if loop_names is not None else [f"L{q + 1}" for q in range(L.shape[1])]
    servo_ids = [w.servo_id for w in winches]
    if len(set(servo_ids)) != len(servo_ids):
        raise RigInputError(f"servo IDs repeat among the winches: {servo_ids}")
    by_index = {}
    for w in winches:
        if w.loop_index in by_index:
            raise RigInputError(f"servos {by_index[w.loop_index].servo_id} and {w.servo_id} "
                                f"both drive winch {w.loop_index + 1}")
        by_index[w.loop_index] = w
    needed = sorted(set(idx.tolist()))
    missing = [i for i in needed if i not in by_index]
    if missing:
        loops = [names[q] for q in range(len(idx)) if idx[q] in missing]
        raise RigInputError(f"the schedule has {len(needed)} winch(es) but no servo drives "
                            f"winch {', '.join(str(i + 1) for i in missing)} (loops "
                            f"{', '.join(loops)}): give one servo per winch")
    reel = L[0] - L  # (k, q)
    out = np.empty((L.shape[0], len(winches)))
    for j, w in enumerate(winches):
        members = np.flatnonzero(idx == w.loop_index)
        if members.size == 0:
            raise RigInputError(f"servo {w.servo_id}: the schedule has no loop on winch "
                                f"{w.loop_index + 1}")
        r = reel[:, members]
        spread = np.abs(r - r[:, :1]).max()
        if spread > tol_mm:
            raise RigInputError(f"loops {', '.join(names[q] for q in members)} share winch "
                                f"{w.loop_index + 1} but their reels differ by up to "
                                f"{spread:.3f} mm: a winch follows one common length")
        out[:, j] = r[:, 0]
    return out
