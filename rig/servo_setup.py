"""Servo setup for a run, and the safe stop: every transaction of a run but its cycles.

- :func:`prepare_servo` (torque off, Bus Watchdog cleared: an expired one, left by a run
  that was killed, refuses every goal write) refuses a servo that is not fit (a hardware error, an
  input voltage outside its limits, a temperature within :data:`TEMPERATURE_MARGIN_C` of
  its limit), then sets the operating mode (current-based position, 5, on XM430, so
  Current Limit bounds the thread tension; extended position, 4, on XL430, which has no
  mode 5 and no current limit), Current Limit and Goal Current from the envelope, Profile
  Velocity from its maximum speed, and maps the monitor block (:mod:`rig.monitor`);
- :func:`zero_return_delay` sets Return Delay Time (9, EEPROM) to 0 (torque off first),
  so a reply follows its request at once instead of 500 us later (the factory 250 units);
- :func:`set_watchdog` sets the Bus Watchdog (98) for a run;
- :func:`home_servos` takes the present positions as home, goal := present, torque on;
- :func:`safe_stop_servos`: goal := present, then torque off, servo by servo, best effort.

Each function takes the bus and ``num_retry`` (keyword-only), so a caller decides how
hard to try; none keeps state.
"""
from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Sequence

from .envelope import SafetyEnvelope
from .errors import RigError, RigInputError, RunStopped
from .monitor import indirect_mapping, read_monitors
from .motors_bus import MotorsBus
from .registers import (
    CURRENT_UNIT_MA,
    MODEL_NAMES,
    RETURN_DELAY_UNIT_US,
    VELOCITY_UNIT_RPM,
    VOLTAGE_UNIT_V,
    OperatingMode,
    Reg,
    hardware_error_names,
    has_register,
)
from .winch import Winch

log = logging.getLogger(__name__)

__all__ = ["TEMPERATURE_MARGIN_C", "WATCHDOG_MAX_S", "WATCHDOG_UNIT_S",
           "check_watchdog_s", "clear_watchdog", "home_servos", "prepare_servo", "safe_stop_servos",
           "set_watchdog", "zero_return_delay"]

#: A servo this close to its Temperature Limit (C) is not started.
TEMPERATURE_MARGIN_C = 10
#: Bus Watchdog (98) unit (s), and the longest it can be set to (127 units, s).
WATCHDOG_UNIT_S = 0.020
WATCHDOG_MAX_S = 127 * WATCHDOG_UNIT_S


def check_watchdog_s(seconds: float) -> float:
    """``seconds`` if it is a Bus Watchdog time (0: off, or 0.02 .. 2.54 s).

    Raises
    ------
    RigInputError
    """
    if not (seconds == 0 or WATCHDOG_UNIT_S <= seconds <= WATCHDOG_MAX_S):
        raise RigInputError(f"watchdog must be 0 (off) or 0.02..2.54 s, got {seconds!r}")
    return float(seconds)


def prepare_servo(bus: MotorsBus, winch: Winch, envelope: SafetyEnvelope, *,
                  num_retry: int = 0) -> int:
    """Configure one winch's servo for a run (torque off first); refuse it if it is not fit.

    Returns
    -------
    int
        Its model number.

    Raises
    ------
    RunStopped
        A hardware error, or input voltage / temperature out of bounds (naming the servo).
    RigInputError
        The envelope's current or speed is below one unit of the servo.
    RigError
        The servo does not answer or refuses a setting.
    """
    sid = winch.servo_id
    model = bus.ping(sid, num_retry=num_retry)
    name = MODEL_NAMES.get(model, f"model {model}")
    bus.write(Reg.TORQUE_ENABLE, sid, 0, num_retry=num_retry, allow_alert=True)
    clear_watchdog(bus, sid, num_retry=num_retry)
    _refuse_unfit(bus, sid, name, num_retry)
    has_current = has_register(model, Reg.CURRENT_LIMIT)
    mode = OperatingMode.CURRENT_BASED_POSITION if has_current else OperatingMode.EXTENDED_POSITION
    bus.write(Reg.OPERATING_MODE, sid, int(mode), num_retry=num_retry)  # resets profile, goal current
    if has_current:
        _set_current_limit(bus, sid, envelope.current_limit_ma, num_retry)
    else:
        log.warning("servo %d (%s) has no current limit: thread tension is bounded only by "
                    "its overload shutdown", sid, name)
    pv = _set_profile_velocity(bus, winch, envelope.max_speed_mm_s, num_retry,
                               radius_mm=winch.radius_mm_at(envelope.max_reel_mm))
    for indirect, address in indirect_mapping():
        bus.write(indirect, sid, address, num_retry=num_retry)
    log.info("servo %d (%s): mode %s, profile velocity %d (%.1f mm/s), current limit %s",
             sid, name, mode.name, pv, envelope.max_speed_mm_s,
             f"{envelope.current_limit_ma:g} mA" if has_current else "none")
    return model


def _refuse_unfit(bus: MotorsBus, sid: int, name: str, n: int) -> None:
    hw = bus.read(Reg.HARDWARE_ERROR_STATUS, sid, num_retry=n, allow_alert=True)
    if hw:
        raise RunStopped(f"servo {sid} ({name}) reports hardware error "
                         f"{', '.join(hardware_error_names(hw))} (status 0x{hw:02x}): "
                         "find the cause, then reboot the servo (stringfold rig check)", [sid])
    volts = bus.read(Reg.PRESENT_INPUT_VOLTAGE, sid, num_retry=n) * VOLTAGE_UNIT_V
    lo = bus.read(Reg.MIN_VOLTAGE_LIMIT, sid, num_retry=n) * VOLTAGE_UNIT_V
    hi = bus.read(Reg.MAX_VOLTAGE_LIMIT, sid, num_retry=n) * VOLTAGE_UNIT_V
    if not lo <= volts <= hi:
        raise RunStopped(f"servo {sid}: input voltage {volts:.1f} V outside its limits "
                         f"{lo:.1f}..{hi:.1f} V: check the supply", [sid])
    temp = bus.read(Reg.PRESENT_TEMPERATURE, sid, num_retry=n)
    tlim = bus.read(Reg.TEMPERATURE_LIMIT, sid, num_retry=n)
    if temp >= tlim - TEMPERATURE_MARGIN_C:
        raise RunStopped(f"servo {sid}: temperature {temp} C is within "
                         f"{TEMPERATURE_MARGIN_C} C of its limit {tlim} C: let it cool", [sid])


def _set_current_limit(bus: MotorsBus, sid: int, limit_ma: float, n: int) -> None:
    units = math.floor(limit_ma / CURRENT_UNIT_MA)
    if units < 1:
        raise RigInputError(f"envelope current_limit_ma {limit_ma} "
                            f"is below one current unit ({CURRENT_UNIT_MA} mA)")
    bus.write(Reg.CURRENT_LIMIT, sid, units, num_retry=n)
    bus.write(Reg.GOAL_CURRENT, sid, units, num_retry=n)


def _set_profile_velocity(bus: MotorsBus, w: Winch, speed_mm_s: float, n: int, *,
                          radius_mm: float) -> int:
    """Profile Velocity capping the thread at ``speed_mm_s`` where the spool is widest
    (``radius_mm``: with thread build-up, at full reel)."""
    sid = w.servo_id
    rpm = speed_mm_s / (2 * math.pi * radius_mm) * 60.0
    pv = math.floor(rpm / VELOCITY_UNIT_RPM)
    if pv < 1:
        raise RigInputError(f"servo {sid}: max speed {speed_mm_s} mm/s on a "
                            f"{radius_mm:g} mm spool is below one velocity unit "
                            f"({VELOCITY_UNIT_RPM} rpm)")
    vlim = bus.read(Reg.VELOCITY_LIMIT, sid, num_retry=n)
    if pv > vlim:
        log.warning("servo %d: Velocity Limit %d units is below the envelope's max speed "
                    "(%d units): the servo will be slower", sid, vlim, pv)
    bus.write(Reg.PROFILE_VELOCITY, sid, pv, num_retry=n)
    return pv


def zero_return_delay(bus: MotorsBus, sid: int, *, num_retry: int = 0) -> int:
    """Set servo ``sid``'s Return Delay Time (9, EEPROM) to 0, torque off first.

    Returns
    -------
    int
        What it was (us).

    Raises
    ------
    RigError
        The servo does not answer or refuses the write.
    """
    bus.write(Reg.TORQUE_ENABLE, sid, 0, num_retry=num_retry, allow_alert=True)
    before = bus.read(Reg.RETURN_DELAY_TIME, sid, num_retry=num_retry, allow_alert=True)
    if before:
        bus.write(Reg.RETURN_DELAY_TIME, sid, 0, num_retry=num_retry, allow_alert=True)
        log.info("servo %d: Return Delay Time %d us -> 0", sid, before * RETURN_DELAY_UNIT_US)
    return before * RETURN_DELAY_UNIT_US


def clear_watchdog(bus: MotorsBus, sid: int, *, num_retry: int = 0) -> bool:
    """Bus Watchdog (98) := 0 on ``sid``; True when it had expired (read -1: the host that
    ran the servo stopped talking, e.g. a killed ``rig run``), logged."""
    expired = bus.read(Reg.BUS_WATCHDOG, sid, num_retry=num_retry, allow_alert=True) < 0
    bus.write(Reg.BUS_WATCHDOG, sid, 0, num_retry=num_retry, allow_alert=True)
    if expired:
        log.warning("servo %d: its Bus Watchdog had expired (the last host stopped talking "
                    "to it mid-run): cleared", sid)
    return expired


def set_watchdog(bus: MotorsBus, ids: Iterable[int], seconds: float, *,
                 num_retry: int = 0) -> None:
    """Set the Bus Watchdog of ``ids`` to ``seconds`` (s, a multiple of 20 ms; 0: off).

    A servo that then hears no instruction for that long (the host crashed, the cable came
    off) stops where it is and refuses goals until the watchdog is cleared.
    """
    units = round(check_watchdog_s(seconds) / WATCHDOG_UNIT_S)
    for sid in ids:
        bus.write(Reg.BUS_WATCHDOG, sid, units, num_retry=num_retry)


def home_servos(bus: MotorsBus, winches: Sequence[Winch], *, num_retry: int = 0,
                homes: dict[int, int] | None = None) -> dict[int, int]:
    """Take the present positions as home (the rigged state), goal := present, torque on.

    Sets each winch's ``home_ticks``: the present position, or ``homes[servo_id]`` when
    given (a resumed run: the journal's home, reconciled; the threads are NOT at home).

    Returns
    -------
    dict
        Servo ID -> home position (ticks).

    Raises
    ------
    RunStopped
        A servo that did not take torque on.
    RigError
        A servo that does not answer.
    """
    given, homes = homes, {}
    for w in winches:
        pos = bus.read(Reg.PRESENT_POSITION, w.servo_id, num_retry=num_retry)
        bus.write(Reg.GOAL_POSITION, w.servo_id, pos, num_retry=num_retry)
        bus.write(Reg.TORQUE_ENABLE, w.servo_id, 1, num_retry=num_retry)
        w.home_ticks = pos if given is None else int(given[w.servo_id])
        homes[w.servo_id] = w.home_ticks
    mon = read_monitors(bus, [w.servo_id for w in winches], num_retry=num_retry)
    off = [sid for sid, m in mon.items() if not m.torque]
    if off:
        raise RunStopped(f"servo(s) {off} did not take torque on", off)
    return homes


def safe_stop_servos(bus: MotorsBus, ids: Sequence[int], *, num_retry: int = 0) -> list[int]:
    """Goal := present, then torque off, for every servo of ``ids`` (best effort, one by one).

    The Bus Watchdog is cleared first (an expired one refuses goals). After torque off the
    goal is set to the present position once more, so it matches where the shaft came to
    rest (the next torque on does not jump). A Ctrl-C while stopping one servo does not
    keep the others from being stopped: it is raised again at the end. Nothing else
    escapes: on a lost port (:attr:`MotorsBus.lost`) nothing is tried and every servo is
    returned as unreachable (their Bus Watchdog stops them); any other error is logged.

    Returns
    -------
    list of int
        Servos that could not be reached (logged as errors): their torque may be on.
    """
    unreachable = []
    interrupted = None
    for sid in ids:
        if getattr(bus, "lost", None) is not None:
            log.info("safe stop: servo %d not reached: %s", sid, bus.lost)
            unreachable.append(sid)
            continue
        try:
            if not _stop_one(bus, sid, num_retry):
                unreachable.append(sid)
        except KeyboardInterrupt as exc:  # finish stopping the others first
            interrupted = exc
            unreachable.append(sid)
        except Exception as exc:  # noqa: BLE001 (a stop must reach every servo it can)
            log.error("safe stop: servo %d: %s", sid, exc)
            unreachable.append(sid)
    if interrupted is not None:
        raise interrupted
    log.info("safe stop: torque off on %s", [s for s in ids if s not in unreachable])
    return unreachable


def _stop_one(bus: MotorsBus, sid: int, n: int) -> bool:
    """Stop one servo; False if its torque could not be turned off (quiet on a lost port:
    the caller says it once)."""
    def lost() -> bool:
        return getattr(bus, "lost", None) is not None

    try:  # an expired watchdog would refuse the goal below
        bus.write(Reg.BUS_WATCHDOG, sid, 0, num_retry=n, allow_alert=True)
    except RigError as exc:
        log.debug("safe stop: servo %d: watchdog not cleared: %s", sid, exc)
    try:
        _hold(bus, sid, n)
    except RigError as exc:
        if lost():
            return False
        log.warning("safe stop: servo %d: could not hold its position: %s", sid, exc)
    try:
        bus.write(Reg.TORQUE_ENABLE, sid, 0, num_retry=n, allow_alert=True)
    except RigError as exc:
        if not lost():
            log.error("safe stop: servo %d NOT reached, its torque may still be on: %s",
                      sid, exc)
        return False
    try:  # the shaft may have turned a little before torque went off
        _hold(bus, sid, n)
    except RigError as exc:
        if not lost():
            log.warning("safe stop: servo %d: torque off, goal not updated: %s", sid, exc)
    return True


def _hold(bus: MotorsBus, sid: int, n: int) -> None:
    """Goal Position := Present Position."""
    pos = bus.read(Reg.PRESENT_POSITION, sid, num_retry=n, allow_alert=True)
    bus.write(Reg.GOAL_POSITION, sid, pos, num_retry=n, allow_alert=True)
