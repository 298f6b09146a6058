"""The winch plant in real time: the sheet solved to equilibrium, the tensions between.

On the wall clock (``stringfold sim-bus --plan``) the simulated sheet cannot step as often
as the lockstep bus steps it: a step of the built-in plan's sheet (10 threads, about 1,900
faces) costs 0.2-0.5 s of CPU per Gauss-Newton iteration on two busy cores. Stepped like
the lockstep bus (a few iterations per step, its tension read at once) the sheet lagged
the winches by seconds: its quasi-static tension estimate, read off a sheet far from
equilibrium, came out in the hundreds of newtons (the elastic forces the iterations had
not yet balanced, resolved onto the threads), and threads stretched past the cap read as a
stall; the dry run stopped at the 15 N tension limit or on a false broken thread.

With :attr:`~firmware_sim.winch_plant.WinchSettings.equilibrium` the plant instead

- **solves** (:func:`settle`): each step sets the threads' lengths the winches have reeled
  by then and iterates the sheet at those lengths until it is at rest (its vertices move
  less than ``settle_mm`` in an iteration; at most ``max_iterations``), then reads the
  tensions once (:meth:`StringDrivenSheet.tension_n`, which is meaningful at
  equilibrium). A step takes as long as it takes; the next one starts from the lengths
  reeled when it begins, taking the threads there over its first iterations. What the
  sheet says there is what the winches get: a thread not taut (or broken) carries
  nothing, one stretched beyond the cap at rest (the sheet cannot follow: folded as far as
  it goes, or snagged) stalls. A sheet that did not come to rest within
  ``max_iterations`` keeps the last solve's tensions on its taut threads and the stalls
  judged at rest (its unbalanced forces are no tension, and it may yet follow);
- **keyframes** (:class:`TensionKeyframe`): each solve ends in a small picklable model of
  the winches' tensions that the bus side evaluates every plant period (in the bus's
  process, through :class:`~firmware_sim.plant_process.ProcessPlant`), until the next solve
  replaces it: the tension moves from the previous solve's to this one's over the time the
  solve took (continuous, one solve late: the sheet's own pace), a thread the sheet could
  not follow at the solve takes everything reeled since on its stall spring, a thread that
  breaks (a fault) or a snag act at once, from the fault schedule.

The lockstep bus keeps the stepped plant (its steps cost no virtual time), so its results
do not change.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from .faults import PlantFault

log = logging.getLogger(__name__)

__all__ = ["TensionKeyframe", "settle"]


def settle(sheet, lengths: np.ndarray, max_iterations: int, settle_mm: float,
           start: np.ndarray | None = None, ramp: int = 3) -> tuple[int, float]:
    """Set the threads to ``lengths`` (mm) and iterate the sheet until it is at rest.

    From ``start`` (the lengths of the last solve) the threads are taken to ``lengths`` over
    the first ``ramp`` iterations rather than at once: a sheet that lags the winches then
    follows them along their path instead of jumping to the end of it (a jump of a few mm
    could snap it into another fold than the gradual pull makes).

    Returns
    -------
    (int, float)
        Iterations taken and the largest vertex move of the last one (mm).
    """
    lengths = np.asarray(lengths, dtype=float)
    start = lengths if start is None else np.asarray(start, dtype=float)
    moved = math.inf
    done = 0
    for i in range(max_iterations):
        w = min(1.0, (i + 1) / max(1, ramp))
        sheet.threads.target = np.where(sheet.slack, 1e12, start + w * (lengths - start))
        before = sheet.vertices
        if sheet.iterate(1) == 0:  # no step accepted: as far as the sheet goes
            moved = 0.0
            if w >= 1.0:
                break
            continue
        done += 1
        moved = float(np.abs(sheet.vertices - before).max())
        if w >= 1.0 and moved < settle_mm:
            break
    sheet.threads.target = np.where(sheet.slack, 1e12, lengths)
    return done, moved


@dataclass
class TensionKeyframe:
    """The winches' tensions between two solves of the sheet (see the module docstring).

    Attributes
    ----------
    t_solved : float
        Bus time of the lengths the solve was given (s).
    ramp_s : float
        How long the tension takes to move from ``previous_n`` to ``tension_n`` after
        the keyframe is received (s: the time the solve took).
    tension_n : (q,) float
        Each thread's tension at the solve's equilibrium (N; 0: not taut, broken).
    previous_n : (q,) float
        The tensions the bus side was giving when the solve started (N).
    reeled_mm : (q,) float
        What each winch had reeled at ``t_solved`` (mm, since the bus started).
    stalled : (q,) bool
        Threads stretched beyond the cap at equilibrium (the sheet did not follow).
    excess_mm : (q,) float
        Their stretch beyond the cap (mm; 0 elsewhere).
    thread_of : dict
        Servo ID -> the indices of the threads its spool reels (a list: a winch may reel
        several threads by one length).
    angle0 : dict
        Servo ID -> its shaft angle when the bus started (rad).
    radius_mm, sense, stall_stiffness_n_mm : float
        The spools and the stall spring (:class:`~firmware_sim.winch_plant.WinchSettings`).
    """

    t_solved: float
    ramp_s: float
    tension_n: np.ndarray
    previous_n: np.ndarray
    reeled_mm: np.ndarray
    stalled: np.ndarray
    excess_mm: np.ndarray
    thread_of: dict
    angle0: dict
    radius_mm: float
    sense: float
    stall_stiffness_n_mm: float
    received_t: float | None = field(default=None)

    def tension_at(self, servo_id: int, shaft_angle_rad: float, t: float,
                   faults=None) -> float:
        """Thread tension of ``servo_id``'s winch at bus time ``t`` (N)."""
        ks = self.thread_of.get(servo_id)
        if not ks or servo_id not in self.angle0:
            return 0.0
        return sum(self._thread_tension(k, servo_id, shaft_angle_rad, t, faults) for k in ks)

    def _thread_tension(self, k: int, servo_id: int, shaft_angle_rad: float, t: float,
                        faults) -> float:
        active = faults.plant_faults(servo_id, t) if faults is not None else ()
        if PlantFault.BROKEN_THREAD in active:
            return 0.0
        if self.received_t is None:
            self.received_t = t
        w = 1.0 if self.ramp_s <= 0 else min(1.0, max(0.0, (t - self.received_t) / self.ramp_s))
        tension = float(self.previous_n[k] + w * (self.tension_n[k] - self.previous_n[k]))
        reeled = self.sense * (shaft_angle_rad - self.angle0[servo_id]) * self.radius_mm
        since = max(0.0, reeled - float(self.reeled_mm[k]))
        snagged = any(PlantFault.SNAG in (faults.plant_faults(sid, t) if faults is not None
                                          else ()) for sid in self.thread_of)
        if self.stalled[k] or snagged:  # the sheet does not give: reeling stretches it
            tension += self.stall_stiffness_n_mm * (float(self.excess_mm[k]) + since)
        return tension

    def load_torque(self, servo_id: int, shaft_angle_rad: float, shaft_velocity_rad_s: float,
                    t: float, faults=None) -> float:
        """The load on ``servo_id``'s shaft (N·m, the plant contract's sign)."""
        return -self.sense * self.tension_at(servo_id, shaft_angle_rad, t, faults) * \
            self.radius_mm / 1000.0
