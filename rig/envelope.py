"""The safety envelope: how far, how fast and how hard a winch may pull.

A :class:`SafetyEnvelope` bounds each winch's travel from home (``max_reel_mm`` reeled in,
``max_payout_mm`` paid out), its thread speed, its motor current and the thread tension
that current can make. :meth:`~SafetyEnvelope.check_geometry` refuses winches whose spools
make no sense (a radius outside ``min_spool_radius_mm .. max_spool_radius_mm``, more turns
than ``max_spool_turns`` for the travel, a current limit that can pull harder than
``max_tension_n`` at the smallest radius of the travel) and returns the envelope to run
with, its current limit derived from the tension limit when none was given;
:meth:`~SafetyEnvelope.check` refuses a whole schedule before anything moves;
:meth:`~SafetyEnvelope.check_command` refuses one live command. The rig never clamps a
command into the envelope: a command outside it is an error that stops the run. The
current limit is written to the servos (Current Limit and Goal Current of current-based
position mode) so the servo itself bounds the thread tension.

Tension: ``T = kt (I - i0) / r`` (:meth:`~rig.winch.Winch.tension_n_for`: the XM430's
1.78 N m/A and ``i0 = 0`` unless calibrated). The default tension limit,
:data:`DEFAULT_MAX_TENSION_N` (15 N), is for a paper sheet; the default current limit is the
one that makes that tension on the default 10 mm spool (83.4 mA), and
:meth:`~SafetyEnvelope.check_geometry` derives it for the winches actually given, so a run
with the defaults is never refused for tension.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from .errors import EnvelopeError, RigInputError
from .registers import CURRENT_UNIT_MA, MODEL_NAMES, Model, Reg, has_register
from .winch import Winch, winch_reels

__all__ = ["DEFAULT_MAX_TENSION_N", "STALL_TORQUE_NM", "EnvelopeError", "GeometryError",
           "SafetyEnvelope"]

#: Slack for floating-point round-off in comparisons (mm, mm/s).
_EPS = 1e-9
#: Thread tension (N) the current limit may make unless told: above the up to 9.3 N per
#: thread the small plan's 160 gsm paper sheet needs in simulation (``plan.json``
#: ``peak_tension_n``), well below the 178 N of the XM430's 1 A on a 10 mm spool. A
#: configured figure, not a measured tear strength: set ``max_tension_n`` from your sheet.
DEFAULT_MAX_TENSION_N = 15.0
#: Stall torque at 12 V (N m, ROBOTIS e-manual) of the models without a current limit.
STALL_TORQUE_NM = {Model.XL430_W250: 1.5}


class GeometryError(RigInputError):
    """A winch whose spool, turns or current limit the envelope refuses (exit code 2).

    Attributes
    ----------
    servo_id : int
    limit : str
        Which limit and its value.
    """

    def __init__(self, servo_id: int, limit: str, detail: str, hint: str = "") -> None:
        self.servo_id = servo_id
        self.limit = limit
        super().__init__(f"servo {servo_id}: {detail} is beyond {limit}"
                         f"{'; ' + hint if hint else ''}; nothing moved")


def _who(winch: Winch) -> str:
    """How a refusal names a winch (worded only when a command is refused: the check runs
    for every winch in every control cycle)."""
    return f"winch {winch.loop_index + 1} (servo {winch.servo_id})"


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
    current_limit_ma : float or None
        Motor current bound (mA), written as Current Limit / Goal Current (XM430). None:
        derived from ``max_tension_n`` (for the default 10 mm spool here; for the winches
        given by :meth:`check_geometry`).
    max_tension_n : float
        Thread tension (N) the current limit may make at the smallest radius of the travel.
    min_spool_radius_mm, max_spool_radius_mm : float
        The sane range of spool radii (mm), over the whole travel.
    max_spool_turns : float
        Turns of thread a spool holds: the travel (``max_reel_mm``) must fit.

    Attributes
    ----------
    current_derived : bool
        Whether ``current_limit_ma`` was derived from ``max_tension_n`` (none was given).
    """

    max_reel_mm: float = 200.0
    max_payout_mm: float = 5.0
    max_speed_mm_s: float = 10.0
    current_limit_ma: float | None = None
    max_tension_n: float = DEFAULT_MAX_TENSION_N
    min_spool_radius_mm: float = 3.0
    max_spool_radius_mm: float = 60.0
    max_spool_turns: float = 20.0
    current_derived: bool = field(default=False, init=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("max_reel_mm", "max_payout_mm", "max_speed_mm_s", "current_limit_ma",
                     "max_tension_n", "min_spool_radius_mm", "max_spool_radius_mm",
                     "max_spool_turns"):
            v = getattr(self, name)
            if v is None and name == "current_limit_ma":
                continue
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) \
                    or v < 0 or (v == 0 and name != "max_payout_mm"):
                raise RigInputError(f"envelope: {name} must be a positive number, got {v!r}")
        if self.min_spool_radius_mm > self.max_spool_radius_mm:
            raise RigInputError(f"envelope: min_spool_radius_mm {self.min_spool_radius_mm:g} "
                                f"is above max_spool_radius_mm {self.max_spool_radius_mm:g}")
        if self.current_limit_ma is None:
            object.__setattr__(self, "current_derived", True)
            object.__setattr__(self, "current_limit_ma", self.derived_current_ma(Winch(0, 0)))

    # ------------------------------------------------------------------ geometry

    def smallest_radius_mm(self, winch: Winch) -> float:
        """The winch's smallest spool radius over the travel (mm): at full payout."""
        return winch.radius_mm_at(-self.max_payout_mm)

    def tension_n_at(self, winch: Winch, current_ma: float | None = None) -> float:
        """The most tension (N) ``current_ma`` (default: the current limit) makes on the
        winch's thread: at the smallest radius of the travel."""
        current = self.current_limit_ma if current_ma is None else current_ma
        return winch.kt_nm_per_a * (current - winch.holding_current_ma) / \
            self.smallest_radius_mm(winch)

    def derived_current_ma(self, winch: Winch) -> float:
        """The current limit (mA) that makes ``max_tension_n`` at the winch's smallest
        radius, rounded down to the servo's current unit (2.69 mA), at least one unit."""
        ma = winch.current_ma_for(self.max_tension_n, -self.max_payout_mm)
        return max(1, math.floor(ma / CURRENT_UNIT_MA + 1e-9)) * CURRENT_UNIT_MA

    def check_geometry(self, winches: Sequence[Winch]) -> SafetyEnvelope:
        """Refuse winches the rig cannot run safely, before anything moves.

        Each winch: its spool radius over the travel (home, full payout, full reel) within
        ``min_spool_radius_mm .. max_spool_radius_mm``; the turns of ``max_reel_mm`` at most
        ``max_spool_turns``; the tension its current limit makes at the smallest radius at
        most ``max_tension_n``.

        Parameters
        ----------
        winches : sequence of Winch
            (w,) with their spools (and calibration).

        Returns
        -------
        SafetyEnvelope
            The envelope to run with: this one, or with the current limit derived for these
            winches (the lowest over them) when none was given.

        Raises
        ------
        GeometryError
            Naming the servo and the limit (an InputError: exit code 2).
        """
        env = self
        if self.current_derived and winches:
            ma = min(self.derived_current_ma(w) for w in winches)
            env = replace(self, current_limit_ma=ma)
            object.__setattr__(env, "current_derived", True)
        for w in winches:
            lo, hi = env.min_spool_radius_mm, env.max_spool_radius_mm
            for what, reel in (("at home", 0.0), ("paid out", -env.max_payout_mm),
                               ("reeled in", env.max_reel_mm)):
                try:
                    r = w.radius_mm_at(reel)
                except RigInputError as exc:
                    raise GeometryError(w.servo_id, f"the spool (max_payout_mm = "
                                        f"{env.max_payout_mm:g} mm)", str(exc)) from None
                if not lo - _EPS <= r <= hi + _EPS:
                    raise GeometryError(w.servo_id, f"the sane spool radii {lo:g}..{hi:g} mm "
                                        "(min_spool_radius_mm, max_spool_radius_mm)",
                                        f"a spool radius of {r:g} mm ({what})")
            turns = w.turns_for(env.max_reel_mm)
            if turns > env.max_spool_turns + _EPS:
                raise GeometryError(w.servo_id, f"max_spool_turns = {env.max_spool_turns:g}",
                                    f"reeling max_reel_mm = {env.max_reel_mm:g} mm takes "
                                    f"{turns:.1f} turns of a {w.spool_radius_mm:g} mm spool")
            tension = env.tension_n_at(w)
            if tension > env.max_tension_n * (1 + 1e-9) + _EPS:
                raise GeometryError(w.servo_id, f"max_tension_n = {env.max_tension_n:g} N",
                                    f"current limit {env.current_limit_ma:g} mA pulls "
                                    f"{tension:.2f} N on a {env.smallest_radius_mm(w):g} mm "
                                    f"radius (kt {w.kt_nm_per_a:.3g} N m/A)",
                                    "lower current_limit_ma, or leave it out to derive it")
        return env

    def check_models(self, models: Mapping[int, int], winches: Sequence[Winch]) -> None:
        """Refuse a winch whose servo has no current limit (XL430) when its stall torque
        can pull harder than ``max_tension_n`` (after :meth:`FoldRunner.prepare`, which reads
        the models; before anything moves).

        Parameters
        ----------
        models : mapping
            Servo ID -> model number.
        winches : sequence of Winch

        Raises
        ------
        GeometryError
        """
        for w in winches:
            model = models.get(w.servo_id)
            if model is None or has_register(model, Reg.CURRENT_LIMIT):
                continue
            stall = STALL_TORQUE_NM.get(model, math.inf)
            pull = 1000.0 * stall / self.smallest_radius_mm(w)
            if pull > self.max_tension_n:
                raise GeometryError(w.servo_id, f"max_tension_n = {self.max_tension_n:g} N",
                                    f"its {MODEL_NAMES.get(model, f'model {model}')} has no "
                                    f"current limit and stalls at {pull:.0f} N on a "
                                    f"{self.smallest_radius_mm(w):g} mm radius",
                                    "use an XM430 (current-limited) winch")

    def check_tension(self, peak_tension_n, schedule_winch, winches: Sequence[Winch],
                      loop_names: Sequence[str] | None = None) -> np.ndarray:
        """Refuse a plan whose threads must pull harder than the envelope lets them.

        A winch pulls its loops' peak tensions together (an upper bound when they peak
        apart); that must be at most ``max_tension_n`` and at most what the current limit
        makes at the largest radius of the travel (else the fold stalls there).

        Parameters
        ----------
        peak_tension_n : (q,) float or None
            Per loop, its highest tension in the plan's simulation (N; ``plan.json``
            ``schedule.peak_tension_n``). None: nothing to check.
        schedule_winch : (q,) int
            The schedule's winch index per loop.
        winches : sequence of Winch
        loop_names : sequence of str, optional

        Returns
        -------
        (w,) float
            The tension each winch must pull (N; empty without ``peak_tension_n``).

        Raises
        ------
        GeometryError
            Naming the servo, its loops and the limit (exit code 2).
        """
        if peak_tension_n is None:
            return np.zeros(0)
        peak = np.asarray(peak_tension_n, dtype=float)
        idx = np.asarray(schedule_winch, dtype=int)
        names = list(loop_names) if loop_names is not None else \
            [f"L{q + 1}" for q in range(len(idx))]
        if peak.shape != idx.shape or not np.isfinite(peak).all():
            raise RigInputError(f"the plan's peak tensions {peak.shape} do not match its "
                                f"{len(idx)} loop(s)")
        out = np.zeros(len(winches))
        for j, w in enumerate(winches):
            members = np.flatnonzero(idx == w.loop_index)
            need = float(peak[members].sum())
            out[j] = need
            loops = "/".join(names[q] for q in members)
            largest = w.radius_mm_at(self.max_reel_mm)
            can = w.kt_nm_per_a * (self.current_limit_ma - w.holding_current_ma) / largest
            if need > self.max_tension_n * (1 + 1e-9):
                raise GeometryError(w.servo_id, f"max_tension_n = {self.max_tension_n:g} N",
                                    f"the plan's peak tension on {loops}, {need:.2f} N "
                                    "(plan.json peak_tension_n),",
                                    "raise max_tension_n if the sheet takes it")
            if need > can:
                raise GeometryError(w.servo_id, f"what current_limit_ma = "
                                    f"{self.current_limit_ma:g} mA pulls on a {largest:.3g} mm "
                                    f"radius, {can:.2f} N",
                                    f"the plan's peak tension on {loops}, {need:.2f} N,",
                                    "the fold would stall: raise current_limit_ma")
        return out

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
        if previous_mm is not None and dt_s is not None and dt_s > 0:
            speed = abs(reel_mm - previous_mm) / dt_s
            if speed > self.max_speed_mm_s * 1.01 + _EPS:
                raise EnvelopeError(_who(winch), None, time_s,
                                    f"max_speed_mm_s = {self.max_speed_mm_s:g} mm/s",
                                    f"a command step at {speed:.3f} mm/s")
        if not math.isfinite(reel_mm):
            raise EnvelopeError(_who(winch), None, time_s, "a finite command", f"reel {reel_mm}")
        if reel_mm > self.max_reel_mm + _EPS:
            raise EnvelopeError(_who(winch), None, time_s, f"max_reel_mm = {self.max_reel_mm:g} mm",
                                f"a command to reel in {reel_mm:.3f} mm")
        if -reel_mm > self.max_payout_mm + _EPS:
            raise EnvelopeError(_who(winch), None, time_s, f"max_payout_mm = {self.max_payout_mm:g} mm",
                                f"a command to pay out {-reel_mm:.3f} mm")
