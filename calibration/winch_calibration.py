"""Calibration procedures run on a winch through the rig's bus: spool and tension.

Both hold the servo in extended position mode (multi-turn) and leave it torque-off at the
end, whatever happens (the operator's hands are near the thread). What a person measures
comes in through callbacks, so the CLI asks on the terminal and tests answer from an
emulated rig:

- :func:`calibrate_spool` reels in whole turns and asks ``measure(turns)`` for the thread
  length reeled in since the start (mm); :func:`calibration.spool.fit_spool` fits radius
  and build-up;
- :func:`calibrate_tension` asks ``prompt(mass_kg)`` to hang each mass on the thread, reads
  Present Current while the servo holds, and fits the torque constant and holding current
  (:func:`calibration.tension.fit_tension`).
"""
from __future__ import annotations

import logging
import time
from typing import Callable, Sequence

import numpy as np

from stringfold.rig.registers import (
    CURRENT_UNIT_MA,
    TICKS_PER_REV,
    OperatingMode,
    Reg,
    has_register,
)

from .errors import CalibrationError
from .spool import SpoolFit, fit_spool
from .tension import TensionFit, fit_tension

log = logging.getLogger(__name__)

__all__ = ["CALIBRATION_CURRENT_MA", "calibrate_spool", "calibrate_tension", "hold",
           "present_current_a", "release"]


#: Goal Current (mA) the procedures allow: a snag stops the winch instead of tearing the
#: thread (XM430 only; the XL430 has no current limit).
CALIBRATION_CURRENT_MA = 500.0


def hold(bus, servo_id: int, *, num_retry: int = 2,
         current_limit_ma: float = CALIBRATION_CURRENT_MA) -> int:
    """Torque on holding where the shaft is, multi-turn; returns its ticks.

    Current-based position mode with Goal Current ``current_limit_ma`` where the model has
    a current limit (the mode change resets Goal Current to the EEPROM limit, so it is
    written after), extended position mode otherwise.
    """
    model = bus.ping(servo_id, num_retry=num_retry)
    bounded = has_register(model, Reg.CURRENT_LIMIT)
    mode = OperatingMode.CURRENT_BASED_POSITION if bounded else OperatingMode.EXTENDED_POSITION
    bus.write(Reg.TORQUE_ENABLE, servo_id, 0, num_retry=num_retry)
    bus.write(Reg.OPERATING_MODE, servo_id, int(mode), num_retry=num_retry)
    if bounded:
        bus.write(Reg.GOAL_CURRENT, servo_id, max(1, int(current_limit_ma / CURRENT_UNIT_MA)),
                  num_retry=num_retry)
    else:
        log.warning("servo %d has no current limit: a snag is stopped only by its overload "
                    "shutdown", servo_id)
    bus.write(Reg.TORQUE_ENABLE, servo_id, 1, num_retry=num_retry)
    here = bus.read(Reg.PRESENT_POSITION, servo_id, num_retry=num_retry)
    bus.write(Reg.GOAL_POSITION, servo_id, here, num_retry=num_retry)
    return here


def release(bus, servo_id: int) -> None:
    """Torque off, best effort (the end of every procedure)."""
    try:
        bus.write(Reg.TORQUE_ENABLE, servo_id, 0, num_retry=3)
    except Exception as exc:  # the operator must know the winch may still hold
        log.error("could not turn servo %d's torque off: %s", servo_id, exc)


def present_current_a(bus, servo_id: int, samples: int = 10, interval_s: float = 0.02,
                      *, num_retry: int = 2) -> float:
    """Mean Present Current over ``samples`` reads (A, signed as the servo reports it)."""
    values = []
    for _ in range(samples):
        values.append(bus.read(Reg.PRESENT_CURRENT, servo_id, num_retry=num_retry))
        time.sleep(interval_s)
    return float(np.mean(values)) * CURRENT_UNIT_MA / 1000.0


def _wait_still(bus, servo_id: int, goal: int, timeout_s: float, tolerance: int = 8) -> int:
    deadline = time.monotonic() + timeout_s
    while True:
        here = bus.read(Reg.PRESENT_POSITION, servo_id, num_retry=2)
        moving = bus.read(Reg.MOVING, servo_id, num_retry=2)
        if not moving and abs(here - goal) <= tolerance:
            return here
        if time.monotonic() > deadline:
            raise TimeoutError(f"servo {servo_id} did not reach {goal} ticks within "
                               f"{timeout_s:g} s (stopped at {here}): the spool is blocked or "
                               "the thread snagged (the current limit stalls the winch); free "
                               "it and run again (the servo is torque-off)")
        time.sleep(0.02)


def calibrate_spool(bus, servo_id: int, turns: Sequence[float],
                    measure: Callable[[float], float], *, reel_in_positive: bool = True,
                    profile_velocity: int = 50, timeout_s: float = 60.0) -> SpoolFit:
    """Reel in to each cumulative turn count of ``turns`` and fit the spool.

    Parameters
    ----------
    turns : sequence of float
        Cumulative turns from the start, increasing (e.g. 1, 2, 4, 8).
    measure : callable
        ``measure(turns) -> mm``: the thread reeled in since the start.
    profile_velocity : int
        Profile Velocity register (0.229 rpm units) for the moves.
    """
    turns = [float(n) for n in turns]
    if not turns or any(b <= a for a, b in zip(turns, turns[1:])) or turns[0] <= 0:
        raise CalibrationError("turns must be positive and increasing (cumulative from the start)")
    sense = 1 if reel_in_positive else -1
    lengths = []
    try:
        start = hold(bus, servo_id)
        bus.write(Reg.PROFILE_VELOCITY, servo_id, int(profile_velocity), num_retry=2)
        for n in turns:
            goal = start + sense * round(n * TICKS_PER_REV)
            bus.write(Reg.GOAL_POSITION, servo_id, goal, num_retry=2)
            _wait_still(bus, servo_id, goal, timeout_s)
            lengths.append(float(measure(n)))
            log.info("spool of servo %d: %.3g turns reeled %.2f mm", servo_id, n, lengths[-1])
    finally:
        release(bus, servo_id)
    return _fitted(servo_id, fit_spool, turns, lengths)


def calibrate_tension(bus, servo_id: int, masses_kg: Sequence[float], radius_mm: float,
                      prompt: Callable[[float], None], *, reel_in_positive: bool = True,
                      settle_s: float = 0.5, samples: int = 10) -> TensionFit:
    """Hold the thread, hang each mass, read the current, and fit current -> tension.

    The current is taken in the reeling-in sense (a load pulling the thread out makes the
    motor push the reeling-in way).
    """
    sense = 1.0 if reel_in_positive else -1.0
    model = bus.ping(servo_id, num_retry=2)
    if not has_register(model, Reg.CURRENT_LIMIT):
        raise CalibrationError(f"servo {servo_id} reports load, not current (an XL430): its "
                               "tension cannot be calibrated from current")
    currents = []
    try:
        hold(bus, servo_id)
        for m in masses_kg:
            prompt(float(m))
            time.sleep(settle_s)
            currents.append(sense * present_current_a(bus, servo_id, samples))
            log.info("servo %d holding %.3g kg: %.1f mA", servo_id, m, 1000 * currents[-1])
    finally:
        release(bus, servo_id)
    return _fitted(servo_id, fit_tension, masses_kg, currents, radius_mm)


def _fitted(servo_id: int, fit, *measurements):
    """``fit(*measurements)``; a measurement it refuses names the servo, now torque-off."""
    try:
        return fit(*measurements)
    except CalibrationError as exc:
        raise CalibrationError(f"{exc.reason} (the servo is torque-off)",
                               f"servo {servo_id}") from None
