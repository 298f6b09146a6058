"""Slack take-up: before the schedule's time 0, reel each thread in until it is taut.

Threads rigged by hand hang slack: the first millimetres a schedule reels would take up
slack, not fold the sheet. :func:`take_up_slack`, between
:meth:`~rig.fold_runner.FoldRunner.home` and :meth:`~rig.fold_runner.FoldRunner.run`,
reels every winch in slowly (``speed_mm_s``, within the envelope's speed) at a low Goal
Current (``current_ma``: about twice the current of ``taut_tension_n``, within the
envelope's current limit), one Sync Write of goals and one Sync Read of the monitor block
per cycle on the bus's time source, until the winch shows its thread is taut:

- its tension (:meth:`~rig.winch.Winch.tension_n_for` of Present Current) reaches
  ``taut_tension_n``, or
- its shaft lags the command by ``lag_mm`` (it stalled against the thread at the low
  current),

for ``confirm_cycles`` cycles in a row. Found by its tension, the winch pays back out to
``back_off_mm`` before where it first read taut and comes in again at an eighth of the
speed, stopping at the first reading of ``taut_tension_n``: the edge of taut, without the
fast pass's overshoot (a plant's or a sensor's delay, the confirmation). Found by its lag,
it goes back to where it first lagged. That winch then holds there (goal := present) while
the others go on. When all are taut, Goal Current goes back to the Current Limit the
servos were prepared with and each winch's ``home_ticks`` is its taut position: the
schedule's reel counts from after the take-up.

Bounded: a winch that reels ``max_mm`` (at most the envelope's ``max_reel_mm``) without
tension stops the take-up with :class:`SlackError` naming it. Any error (that one, a
hardware error, torque found off, a lost servo, Ctrl-C) makes every servo safe
(:func:`~rig.servo_setup.safe_stop_servos`) before it is raised.
"""
from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

from .envelope import SafetyEnvelope
from .errors import RigInputError, RunStopped
from .monitor import read_monitors
from .motors_bus import MotorsBus
from .registers import CURRENT_UNIT_MA, MODEL_NAMES, Reg, has_register
from .servo_setup import safe_stop_servos
from .time_source import WALL_CLOCK, TimeSource, check_time_source
from .winch import Winch

log = logging.getLogger(__name__)

__all__ = ["DEFAULT_SLACK_SPEED_MM_S", "SlackError", "SlackResult", "SlackSettings",
           "take_up_slack"]

#: Take-up speed unless told (mm/s; the envelope's speed if that is lower).
DEFAULT_SLACK_SPEED_MM_S = 2.0


class SlackError(RunStopped):
    """The take-up stopped: a thread without tension after ``max_mm``, or a fault (the
    servos have been made safe; exit code 4)."""


@dataclass(frozen=True)
class SlackSettings:
    """How slack is taken up (``rig.json`` ``"slack"``).

    Attributes
    ----------
    max_mm : float
        Thread a winch may reel looking for tension (mm).
    speed_mm_s : float or None
        Reeling speed (mm/s); None: :data:`DEFAULT_SLACK_SPEED_MM_S` or the envelope's
        ``max_speed_mm_s`` if lower.
    taut_tension_n : float
        Tension (N) that says the thread is taut.
    current_ma : float or None
        Goal Current during the take-up (mA); None: the current of twice
        ``taut_tension_n`` (at least two units above that of ``taut_tension_n``), within
        the envelope's current limit.
    lag_mm : float
        A shaft this far (mm) behind the command stalled against a taut thread.
    back_off_mm : float
        After the fast pass, how far (mm) before where it first read taut a winch pays back
        out, to come in again slowly.
    let_go_s : float
        How long (s) a winch backed off waits for its thread to let go. With several
        threads on one sheet the others may keep it taut (the sheet follows the winch that
        pays out); after this it comes in slowly from where it is all the same.
    confirm_cycles : int
        Cycles in a row that must show it.
    control_hz : float
        Cycles per second.
    """

    max_mm: float = 30.0
    speed_mm_s: float | None = None
    taut_tension_n: float = 0.3
    current_ma: float | None = None
    lag_mm: float = 1.0
    back_off_mm: float = 0.5
    let_go_s: float = 2.0
    confirm_cycles: int = 2
    control_hz: float = 50.0

    def __post_init__(self) -> None:
        for name in ("max_mm", "speed_mm_s", "taut_tension_n", "current_ma", "lag_mm",
                     "back_off_mm", "let_go_s", "control_hz"):
            v = getattr(self, name)
            if v is None and name in ("speed_mm_s", "current_ma"):
                continue
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise RigInputError(f"slack take-up: {name} must be a positive number, got {v!r}")
        if not (isinstance(self.confirm_cycles, int) and self.confirm_cycles >= 1):
            raise RigInputError(f"slack take-up: confirm_cycles must be >= 1, got "
                                f"{self.confirm_cycles!r}")


@dataclass(frozen=True)
class SlackResult:
    """One winch's take-up.

    Attributes
    ----------
    servo_id : int
    taken_up_mm : float
        Thread reeled in from the first home to taut (mm).
    taut_ticks : int
        Its position when found taut (ticks): its new ``home_ticks``.
    tension_n : float
        The tension read then (N).
    by : str
        What showed it: ``"tension"`` or ``"lag"``.
    """

    servo_id: int
    taken_up_mm: float
    taut_ticks: int
    tension_n: float
    by: str


def _who(w: Winch) -> str:
    return f"servo {w.servo_id} (winch {w.loop_index + 1}, thread L{w.loop_index + 1})"


def _resolve(settings: SlackSettings, envelope: SafetyEnvelope) -> tuple[float, float]:
    """The take-up's speed (mm/s) and reach (mm), refused outside the envelope."""
    speed = settings.speed_mm_s
    if speed is None:
        speed = min(DEFAULT_SLACK_SPEED_MM_S, envelope.max_speed_mm_s)
    if speed > envelope.max_speed_mm_s:
        raise RigInputError(f"slack take-up: speed_mm_s = {speed:g} mm/s is beyond the "
                            f"envelope's max_speed_mm_s = {envelope.max_speed_mm_s:g} mm/s")
    if settings.max_mm > envelope.max_reel_mm:
        raise RigInputError(f"slack take-up: max_mm = {settings.max_mm:g} mm is beyond the "
                            f"envelope's max_reel_mm = {envelope.max_reel_mm:g} mm")
    if settings.current_ma is not None and settings.current_ma > envelope.current_limit_ma:
        raise RigInputError(f"slack take-up: current_ma = {settings.current_ma:g} mA is beyond "
                            f"the envelope's current_limit_ma = {envelope.current_limit_ma:g} mA")
    return float(speed), float(settings.max_mm)


def _goal_current_units(w: Winch, settings: SlackSettings, envelope: SafetyEnvelope) -> int:
    """Goal Current (units) of the take-up: above the taut tension's, within the limit."""
    limit = max(1, math.floor(envelope.current_limit_ma / CURRENT_UNIT_MA + 1e-9))
    if settings.current_ma is not None:
        units = math.floor(settings.current_ma / CURRENT_UNIT_MA + 1e-9)
    else:
        taut = w.current_ma_for(settings.taut_tension_n) / CURRENT_UNIT_MA
        units = max(math.ceil(w.current_ma_for(2 * settings.taut_tension_n) / CURRENT_UNIT_MA),
                    math.ceil(taut) + 2)
    return max(1, min(units, limit))


def take_up_slack(bus: MotorsBus, winches: Sequence[Winch], envelope: SafetyEnvelope, *,
                  time_source: TimeSource | None = None, settings: SlackSettings | None = None,
                  max_mm: float | None = None, current_ma: float | None = None,
                  speed_mm_s: float | None = None, num_retry: int = 2) -> dict[int, SlackResult]:
    """Reel every winch in until its thread is taut; that is its new home.

    Parameters
    ----------
    bus : MotorsBus
        Connected, the servos prepared (:meth:`FoldRunner.prepare`: current-based position
        mode, limits) and homed (:meth:`FoldRunner.home`: torque on, ``home_ticks`` set).
    winches : sequence of Winch
        (w,) the runner's winches (their ``home_ticks`` are moved to the taut positions).
    envelope : SafetyEnvelope
        Speed, travel and current bound the take-up.
    time_source : TimeSource, optional
        The bus's (default: ``bus.time_source``, else the wall clock).
    settings : SlackSettings, optional
        Defaults of :class:`SlackSettings`; ``max_mm``, ``current_ma``, ``speed_mm_s``
        given here override them.
    num_retry : int
        Retries of each transaction.

    Returns
    -------
    dict
        Servo ID -> :class:`SlackResult`, in winch order.

    Raises
    ------
    RigInputError
        Settings outside the envelope, a winch not homed, or a servo without a current
        limit (XL430: take its slack up by hand). Nothing moved.
    SlackError
        A thread without tension after ``max_mm``, torque found off or a hardware error
        (the servos have been made safe).
    RigError
        A servo that does not answer (the servos have been made safe).
    """
    s = settings or SlackSettings()
    over = {k: v for k, v in (("max_mm", max_mm), ("current_ma", current_ma),
                               ("speed_mm_s", speed_mm_s)) if v is not None}
    if over:
        s = replace(s, **over)
    speed, reach = _resolve(s, envelope)
    source = time_source if time_source is not None else \
        (getattr(bus, "time_source", None) or WALL_CLOCK)
    source = check_time_source(source)
    winches = list(winches)
    ids = [w.servo_id for w in winches]
    for w in winches:
        if w.home_ticks is None:
            raise RigInputError(f"{_who(w)}: home the winches before taking up slack")
    try:
        for w in winches:
            model = bus.ping(w.servo_id, num_retry=num_retry)
            if not has_register(model, Reg.CURRENT_LIMIT):
                raise RigInputError(
                    f"{_who(w)} is an {MODEL_NAMES.get(model, f'model {model}')} without a "
                    "current limit: its slack cannot be taken up safely; take it up by hand")
        results = _reel_until_taut(bus, winches, envelope, s, speed, reach, source, num_retry)
        for w in winches:  # back to the limit the servos were prepared with
            limit = bus.read(Reg.CURRENT_LIMIT, w.servo_id, num_retry=num_retry)
            bus.write(Reg.GOAL_CURRENT, w.servo_id, limit, num_retry=num_retry)
    except BaseException:
        log.error("slack take-up stopped: stopping the winches")
        safe_stop_servos(bus, ids, num_retry=num_retry)
        raise
    for w in winches:
        w.home_ticks = results[w.servo_id].taut_ticks
    log.info("slack taken up: %s", ", ".join(
        f"servo {r.servo_id} {r.taken_up_mm:.2f} mm ({r.by}, {r.tension_n:.2f} N)"
        for r in results.values()))
    return {w.servo_id: results[w.servo_id] for w in winches}


def _reel_until_taut(bus: MotorsBus, winches: list[Winch], envelope: SafetyEnvelope,
                     s: SlackSettings, speed: float, reach: float, source: TimeSource,
                     num_retry: int) -> dict[int, SlackResult]:
    """The take-up's cycles; returns when every winch is taut (goal := its position).

    Each winch reels in at ``speed`` until taut (confirmed). Taut by tension: it pays back
    out to ``back_off_mm`` before where it first read taut (and waits for the thread to let
    go), then reels in again at an eighth of the
    speed and stops at the first cycle its tension reads ``taut_tension_n``: the edge of
    taut, within an eighth of the overshoot of the fast pass (the reading's delay and
    the confirmation). Taut by lag: back to where it first lagged.
    """
    for w in winches:
        units = _goal_current_units(w, s, envelope)
        bus.write(Reg.GOAL_CURRENT, w.servo_id, units, num_retry=num_retry)
        log.info("%s: taking up slack at %.1f mm/s, Goal Current %.1f mA, taut at %.2f N",
                 _who(w), speed, units * CURRENT_UNIT_MA, s.taut_tension_n)
    period = 1.0 / s.control_hz
    t0 = source.now()
    command = {w.servo_id: 0.0 for w in winches}
    seen = {w.servo_id: 0 for w in winches}
    first: dict[int, float] = {}  # servo -> reel (mm) where it first read taut
    phase = {w.servo_id: "reel" for w in winches}  # reel -> back -> approach
    backed: dict[int, float] = {}  # servo -> when it had paid back out (s)
    found: dict[int, SlackResult] = {}
    results: dict[int, SlackResult] = {}
    deadline_s = reach / speed + 8 * (2 * s.back_off_mm + s.lag_mm + 1.0) / speed + s.let_go_s + 4.0
    k = 0
    while len(results) < len(winches):
        k += 1
        wait = t0 + k * period - source.now()
        if wait > 0:
            source.sleep(wait)
        t = k * period
        active = [w for w in winches if w.servo_id not in results]
        previous = dict(command)
        goals = {}
        for w in active:
            sid, p = w.servo_id, phase[w.servo_id]
            if p == "back":
                command[sid] = max(first[sid] - s.back_off_mm, previous[sid] - speed * period)
            elif p == "approach":
                command[sid] = min(reach, previous[sid] + speed / 8 * period)
            else:
                command[sid] = min(reach, previous[sid] + speed * period)
            envelope.check_command(w, command[sid], t, previous_mm=previous[sid], dt_s=period)
            goals[sid] = w.ticks_for(command[sid])
        bus.sync_write(Reg.GOAL_POSITION, goals)
        monitors = read_monitors(bus, [w.servo_id for w in active], num_retry=num_retry)
        for w in active:
            sid = w.servo_id
            m = monitors[sid]
            if m.hardware_error or not m.torque:
                raise SlackError(f"{_who(w)}: {'hardware error' if m.hardware_error else 'torque off'}"
                                 " during the slack take-up: find the cause, re-home", [sid])
            present = w.reel_for(m.position)
            tension = w.tension_n_for(m.current * CURRENT_UNIT_MA, present)
            if phase[sid] == "back":
                if command[sid] <= first[sid] - s.back_off_mm:
                    backed.setdefault(sid, t)
                    if tension < s.taut_tension_n or t - backed[sid] >= s.let_go_s:
                        phase[sid] = "approach"  # back, and the thread let go (or is held)
                continue
            if phase[sid] == "approach":
                if tension >= s.taut_tension_n or present >= first[sid] + s.back_off_mm:
                    results[sid] = _taut(bus, w, int(m.position), present, tension, "tension",
                                         num_retry)
                continue
            lag = previous[sid] - present
            by = "tension" if tension >= s.taut_tension_n else "lag" if lag >= s.lag_mm else None
            seen[sid] = seen[sid] + 1 if by else 0
            if by and seen[sid] == 1:
                first[sid] = present
            if seen[sid] >= s.confirm_cycles:
                log.info("%s: taut after %.2f mm (%s: %.2f N, %.2f mm behind)", _who(w),
                         present, by, tension, lag)
                if by == "tension":
                    phase[sid] = "back"
                    command[sid] = present
                else:  # back to where it stalled first
                    results[sid] = _taut(bus, w, w.ticks_for(first[sid]), first[sid], tension,
                                         by, num_retry)
            elif by is None and command[sid] >= reach and \
                    present >= reach - max(0.05, 2 / w.ticks_per_mm_at(present)):
                raise SlackError(f"{_who(w)}: no tension after reeling {reach:g} mm "
                                 f"(max_mm; taut is {s.taut_tension_n:g} N, it read "
                                 f"{max(tension, 0.0):.2f} N): is the thread tied to the sheet "
                                 "and to the spool?", [sid])
        if t > deadline_s:
            late = [w for w in winches if w.servo_id not in results]
            raise SlackError("slack take-up did not end in time: "
                             f"{', '.join(_who(w) for w in late)}", [w.servo_id for w in late])
    return results


def _taut(bus: MotorsBus, w: Winch, ticks: int, reel_mm: float, tension_n: float, by: str,
          num_retry: int) -> SlackResult:
    """Hold ``w`` at ``ticks``, its taut position; the result there."""
    bus.write(Reg.GOAL_POSITION, w.servo_id, int(ticks), num_retry=num_retry)
    log.debug("%s: taut position %d ticks, %.2f mm taken up", _who(w), ticks, reel_mm)
    return SlackResult(w.servo_id, reel_mm, int(ticks), float(tension_n), by)
