"""One winch: a servo with a spool reeling one thread (or several loops on one winch).

Reeling in ``d`` mm shortens the thread by ``d``. On a spool of radius ``r`` (at home)
whose thread builds up by ``g`` mm of radius per turn wound (``growth_mm_per_turn``, 0
for a bare spool; from ``stringfold calibrate spool``), turning the shaft by ``theta``
radians from home reels in

    d(theta) = r theta + g theta^2 / (4 pi)

(the radius there is ``r + g theta / (2 pi)``), i.e. ``theta * 4096 / (2 pi)`` encoder
ticks counted from the *home* tick count read when the winches are homed (the rigged
state: the schedule's time 0). :meth:`Winch.ticks_for` and :meth:`Winch.reel_for` are
inverse to each other (to the rounding of a tick).

Tension from current: a winch holding a thread at tension ``T`` on radius ``r`` carries
``T r = kt (I - i0)`` (``kt`` the torque constant at the output shaft, ``i0`` the current
it draws with no load), i.e. ``T [N] = kt [N m/A] * (I - i0) [mA] / r [mm]``. Without a
tension calibration ``kt`` is the XM430-W350's datasheet figure and ``i0`` is 0.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .errors import RigInputError
from .registers import TICKS_PER_RAD, TICKS_PER_REV

__all__ = ["XM430_KT_NM_PER_A", "Winch", "winch_reels", "winch_tensions"]

#: The XM430-W350's torque constant at the output shaft (N m/A): stall torque 4.1 N m at
#: 2.3 A (12 V), from the ROBOTIS e-manual.
XM430_KT_NM_PER_A = 4.1 / 2.3


def _positive(value, what: str, sid: int) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise RigInputError(f"servo {sid}: {what} must be a positive number, got {value!r}")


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
        Radius of the spool where the thread winds at home (mm).
    reel_in_positive : bool
        Whether increasing tick counts reel in.
    home_ticks : int or None
        Present position at homing (ticks); None until homed.
    growth_mm_per_turn : float
        Radius the wound thread adds per turn reeled in (mm/turn; 0: a bare spool; a fit
        may give a small negative value).
    kt_nm_per_a : float
        Torque constant seen at the output shaft (N m/A).
    holding_current_ma : float
        Current the servo draws holding with no load (mA, ``i0`` of the tension fit).
    """

    servo_id: int
    loop_index: int
    spool_radius_mm: float = 10.0
    reel_in_positive: bool = True
    home_ticks: int | None = None
    growth_mm_per_turn: float = 0.0
    kt_nm_per_a: float = XM430_KT_NM_PER_A
    holding_current_ma: float = 0.0

    def __post_init__(self) -> None:
        if not (isinstance(self.spool_radius_mm, (int, float)) and math.isfinite(self.spool_radius_mm)
                and self.spool_radius_mm > 0):
            raise RigInputError(f"servo {self.servo_id}: spool radius must be a positive number "
                                f"of mm, got {self.spool_radius_mm!r}")
        if self.loop_index < 0:
            raise RigInputError(f"servo {self.servo_id}: loop index {self.loop_index} < 0")
        g = self.growth_mm_per_turn
        if not (isinstance(g, (int, float)) and math.isfinite(g)):
            raise RigInputError(f"servo {self.servo_id}: thread build-up must be a number of "
                                f"mm/turn, got {g!r}")
        _positive(self.kt_nm_per_a, "torque constant kt (N m/A)", self.servo_id)
        if not (isinstance(self.holding_current_ma, (int, float))
                and math.isfinite(self.holding_current_ma)):
            raise RigInputError(f"servo {self.servo_id}: holding current must be a number of "
                                f"mA, got {self.holding_current_ma!r}")

    @property
    def ticks_per_mm(self) -> float:
        """Encoder ticks per mm of thread at home (on the home radius)."""
        return TICKS_PER_REV / (2 * math.pi * self.spool_radius_mm)

    @property
    def sense(self) -> int:
        return 1 if self.reel_in_positive else -1

    def _home(self) -> int:
        if self.home_ticks is None:
            raise RigInputError(f"servo {self.servo_id}: winch not homed")
        return self.home_ticks

    # ------------------------------------------------------------------ geometry

    def angle_for(self, reel_mm: float) -> float:
        """Shaft angle from home (rad, positive reeling in) that reels in ``reel_mm`` (mm).

        Raises
        ------
        RigInputError
            Thread beyond where the build-up takes the radius to 0.
        """
        r, g = self.spool_radius_mm, self.growth_mm_per_turn
        if g == 0:
            return reel_mm / r
        disc = r * r + g * reel_mm / math.pi  # r^2 + 4 a L, a = g / (4 pi)
        if disc < 0:
            raise RigInputError(f"servo {self.servo_id}: {abs(reel_mm):.1f} mm of thread "
                                f"{'paid out' if reel_mm < 0 else 'reeled in'} takes the "
                                "spool's radius (with build-up) to 0")
        return 2 * reel_mm / (r + math.sqrt(disc))  # the stable root of a theta^2 + r theta = L

    def reel_for_angle(self, angle_rad: float) -> float:
        """Thread reeled in (mm) after turning the shaft ``angle_rad`` from home."""
        return self.spool_radius_mm * angle_rad + \
            self.growth_mm_per_turn * angle_rad * angle_rad / (4 * math.pi)

    def radius_mm_at(self, reel_mm: float) -> float:
        """Spool radius where the thread winds after reeling in ``reel_mm`` (mm)."""
        if self.growth_mm_per_turn == 0:
            return self.spool_radius_mm
        return self.spool_radius_mm + self.growth_mm_per_turn * self.angle_for(reel_mm) / (2 * math.pi)

    def ticks_per_mm_at(self, reel_mm: float) -> float:
        """Encoder ticks per mm of thread after reeling in ``reel_mm`` (mm)."""
        return TICKS_PER_REV / (2 * math.pi * self.radius_mm_at(reel_mm))

    def ticks_for(self, reel_mm: float) -> int:
        """Goal position (ticks) that has reeled in ``reel_mm`` (mm) since homing."""
        if self.growth_mm_per_turn == 0:
            return self._home() + self.sense * round(reel_mm * self.ticks_per_mm)
        return self._home() + self.sense * round(self.angle_for(reel_mm) * TICKS_PER_RAD)

    def reel_for(self, ticks: float) -> float:
        """Thread reeled in (mm) since homing at position ``ticks``."""
        if self.growth_mm_per_turn == 0:
            return self.sense * (ticks - self._home()) / self.ticks_per_mm
        return self.reel_for_angle(self.sense * (ticks - self._home()) / TICKS_PER_RAD)

    def turns_for(self, reel_mm: float) -> float:
        """Spool turns for ``reel_mm`` of thread from home."""
        if self.growth_mm_per_turn == 0:
            return reel_mm / (2 * math.pi * self.spool_radius_mm)
        return self.angle_for(reel_mm) / (2 * math.pi)

    # ------------------------------------------------------------------ tension

    def tension_n_for(self, current_ma: float, reel_mm: float = 0.0) -> float:
        """Thread tension (N) at Present Current ``current_ma`` (mA, signed as the servo
        reports it), after reeling in ``reel_mm``: ``kt (sense I - i0) / r``; negative when
        the motor pushes the thread out (no tension)."""
        return self.kt_nm_per_a * (self.sense * current_ma - self.holding_current_ma) / \
            self.radius_mm_at(reel_mm)

    def current_ma_for(self, tension_n: float, reel_mm: float = 0.0) -> float:
        """Current (mA, in the reeling-in sense) that holds ``tension_n`` (N) after reeling
        in ``reel_mm``: ``i0 + T r / kt``."""
        return self.holding_current_ma + tension_n * self.radius_mm_at(reel_mm) / self.kt_nm_per_a


def winch_reels(schedule, winches: Sequence[Winch], loop_names: Sequence[str] | None = None,
                *, tol_mm: float = 1e-3) -> np.ndarray:
    """Thread each winch has reeled in at each schedule row.

    Parameters
    ----------
    schedule : planner.schedules.Schedule
        ``lengths`` (k, q) mm, ``winch`` (q,) winch index per loop.
    winches : sequence of Winch
        One per winch index of the schedule.
    loop_names : sequence of str, optional
        Loop names for messages (default ``L1``, ``L2``, ...).
    tol_mm : float
        How far the reels of one winch's loops may differ (mm): plan.json keeps lengths to
        1e-4 mm, each loop rounded on its own, so a shared winch's reels differ by up to
        2e-4 mm there.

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


def winch_tensions(tension_n, schedule_winch, winches: Sequence[Winch]) -> np.ndarray:
    """The tension each winch pulls at each row: the sum of its loops' (an upper bound for
    loops on one spool).

    Parameters
    ----------
    tension_n : (k, q) float
        Each loop's tension per schedule row (N; ``plan.json`` ``schedule.tension_n``).
    schedule_winch : (q,) int
        The schedule's winch index per loop.
    winches : sequence of Winch
        (w,)

    Returns
    -------
    (k, w) float

    Raises
    ------
    RigInputError
        Tensions that do not match the loops, or are not finite.
    """
    T = np.asarray(tension_n, dtype=float)
    idx = np.asarray(schedule_winch, dtype=int)
    if T.ndim != 2 or T.shape[1] != idx.shape[0] or not np.isfinite(T).all():
        raise RigInputError(f"the plan's tensions {T.shape} do not match its {len(idx)} loop(s)")
    return np.stack([T[:, idx == w.loop_index].sum(axis=1) for w in winches], axis=1)
