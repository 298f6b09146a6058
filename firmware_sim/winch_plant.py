"""Winches reeling the threads of a plan: the emulated servos pull a simulated sheet.

Each winch servo carries a spool of radius ``spool_radius_mm``; turning its shaft by
``theta`` from where it was when the bus started reels in ``r * theta`` of its thread
(positive angles reel in unless ``reel_in_positive`` is False). A thread's pulled length
is its length when rigged (the plan's schedule at time 0: the flat sheet) plus its slack
(``slack_mm``, default 0) minus what was reeled in, and it drives the planner's
string-driven simulation of the precreased sheet
(:class:`stringfold.planner.StringDrivenSheet`), quasi-statically: every plant step sets the
lengths and runs a few Gauss-Newton iterations.

Tension, in newtons of the sheet's material (the plan's, ``plan.json`` ``material``, or
``WinchSettings.material``; :mod:`stringfold.planner` ``sim.material``): a taut thread
(its length on the sheet within ``thread_stretch_mm`` of its set length, or above it)
carries the pull that balances the sheet (:meth:`StringDrivenSheet.tension_n`: the sheet's
elastic forces resolved onto the threads), smoothed over plant steps
(``tension_smoothing``). A thread stretched by more than the simulation's cap ``c`` (the sheet no longer
follows: the winch reels in faster than it folds, or against a snag) also acts as a stiff
spring, ``+ stall_stiffness_n_mm * (x - c)``; while a snag holds the sheet, from ``x = 0``.
A slack thread (x = 0) pulls nothing. The load torque on the shaft is ``tension * r``
against reeling in, which the servo's motor model turns into Present Current
(``torque / Kt``, about 1.78 N m/A for the XM430-W350): a real winch's current.

Why Present Current read 0 mA before (issue 12): the tension was ``2 N * x / c`` with x the
excess the last iterations left, about 0.01 mm while the sheet follows, so about 0.01 N:
0.1 mN m on a 10 mm spool, 0.06 mA, far below Present Current's 2.69 mA step (48 N of
tension on a 0.1 mm spool). Only a sheet that no longer followed gave tension, through the
stall spring and at once in kN, and then the servo stalled at its current limit, tripped
Overload within a second and turned its torque off: 0 mA again, while the stretched thread
kept its tension in the plant (the gearbox holds).

Faults (:class:`firmware_sim.faults.PlantFault`): a broken thread exerts no tension and
no pull on the sheet from then on (its servo draws its no-load current, 0 mA in the
motor model); a snag blocks the sheet (it does not move while the snag lasts, so reeling in
stretches the thread).

Threads beyond the winches given stay slack (not pulled), with a warning.
"""
from __future__ import annotations

import logging
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from stringfold.planner import InputError

from .faults import PlantFault
from .plant import Plant
from .plant_process import ProcessPlant
from .winch_keyframes import TensionKeyframe, settle

log = logging.getLogger(__name__)

__all__ = ["WinchSettings", "WinchPlant", "plant_from_plan", "shaft_angle_for", "dry_run_summary"]


@dataclass(frozen=True)
class WinchSettings:
    """Spools and threads of the emulated winches.

    Attributes
    ----------
    spool_radius_mm : float
        Radius of every spool (mm); thread reeled in = radius x shaft angle.
    stall_stiffness_n_mm : float
        Stiffness (N/mm) of a thread stretched beyond the cap (the sheet no longer gives).
    reel_in_positive : bool
        Positive shaft angles reel in.
    iterations : int
        Gauss-Newton iterations of the sheet per plant step.
    period_s : float
        Bus time between plant steps (s; the bus calls :meth:`WinchPlant.step`).
    material : str or None
        The sheet's material (a preset of ``stringfold.planner``'s ``sim.material``); None:
        the plan's.
    slack_mm : float or sequence of float
        How much longer than rigged each thread hangs at the start (mm, >= 0; one for all or
        one per thread): it carries no tension until its winch has reeled that much in.
    thread_stretch_mm : float
        A thread within this of its set length still pulls (mm): the simulated threads are
        rigid, a real one (0.3 mm nylon, 75 mm: about 0.5 mm per N) stays taut while the
        sheet runs that far ahead of it between two plant steps.
    tension_smoothing : float
        Weight (0..1) of the previous step's tension in a taut thread's tension: the
        quasi-static estimate of a sheet a few iterations short of equilibrium jitters from
        step to step (down to 0 for a step while the thread stays stretched); a thread that
        goes slack or breaks drops to 0 at once.
    equilibrium : bool
        Real-time plant (:mod:`firmware_sim.winch_keyframes`): every step solves the sheet
        to rest at the lengths reeled (``max_iterations``, ``settle_mm``) however long that
        takes, and ends in a :class:`~firmware_sim.winch_keyframes.TensionKeyframe` the
        bus side evaluates until the next one (``stringfold sim-bus --plan`` does; default
        False: ``iterations`` per step, for the lockstep bus, whose steps take no time).
    max_iterations : int
        Most Gauss-Newton iterations of one equilibrium step.
    settle_mm : float
        The sheet is at rest when no vertex moves this much (mm) in an iteration.
    """

    spool_radius_mm: float = 10.0
    stall_stiffness_n_mm: float = 50.0
    reel_in_positive: bool = True
    iterations: int = 2
    period_s: float = 0.02
    material: str | None = None
    slack_mm: float | tuple = 0.0
    thread_stretch_mm: float = 0.3
    tension_smoothing: float = 0.5
    equilibrium: bool = False
    max_iterations: int = 6
    settle_mm: float = 0.05


#: Thread lengths within this of an equilibrium's (mm) leave the sheet where it rests.
_SAME_MM = 1e-4


class WinchPlant(Plant):
    """One winch per thread of a plan, pulling a :class:`StringDrivenSheet`.

    Parameters
    ----------
    sheet : StringDrivenSheet
        Its material gives the tensions in N.
    servo_ids : sequence of int
        ``servo_ids[w]`` is winch w's servo; its spool reels every thread of that winch
        by one length (the threads' tensions add on its shaft).
    rigged_lengths : (q,) float
        Each thread's pulled length when rigged (mm).
    settings : WinchSettings, optional
    winch_of_thread : (q,) int, optional
        The winch of every thread (a plan's ``schedule.winch``, from 0); by default one
        winch per thread.

    Attributes
    ----------
    record : PlanRecord or None
        The plan the plant was built from (set by :func:`plant_from_plan`).
    slack_mm : (q,) float
        Each thread's slack at the start (mm).
    tension : (q,) float
        Each thread's tension after the last step (N).

    Raises
    ------
    InputError
        ``rigged_lengths`` not one per thread, a servo ID given twice, or a negative slack.
    """

    def __init__(self, sheet, servo_ids: Sequence[int], rigged_lengths, settings: WinchSettings | None = None,
                 winch_of_thread=None):
        super().__init__()
        self.record = None
        self.settings = s = settings or WinchSettings()
        self.period_s = s.period_s
        self.sheet = sheet
        q = sheet.threads.n
        self.rigged = np.asarray(rigged_lengths, dtype=float)
        if self.rigged.shape != (q,):
            raise InputError(f"rigged_lengths: expected {q} threads, got {self.rigged.shape}")
        try:
            self.slack_mm = np.broadcast_to(np.asarray(s.slack_mm, dtype=float), (q,)).copy()
        except ValueError:
            raise InputError(f"slack_mm: one value or one per thread ({q}), got {s.slack_mm!r}") from None
        if not (np.isfinite(self.slack_mm).all() and (self.slack_mm >= 0).all()):
            raise InputError(f"slack_mm must be finite and >= 0, got {s.slack_mm!r}")
        if not (0 <= s.tension_smoothing < 1 and s.thread_stretch_mm >= 0):
            raise InputError("tension_smoothing must be in [0, 1) and thread_stretch_mm >= 0, "
                             f"got {s.tension_smoothing!r}, {s.thread_stretch_mm!r}")
        ids = [int(i) for i in servo_ids]
        if len(set(ids)) != len(ids):
            raise InputError(f"servo IDs repeat: {ids}")
        winch = np.arange(q) if winch_of_thread is None else np.asarray(winch_of_thread, dtype=int)
        if winch.shape != (q,) or (q and (winch.min() < 0)):
            raise InputError(f"winch_of_thread: expected {q} winch indices >= 0, got {winch_of_thread!r}")
        self.winch_of_thread = winch
        n_winches = int(winch.max()) + 1 if q else 0
        #: servo ID -> the threads its spool reels
        self.thread_of = {sid: np.flatnonzero(winch == w).tolist() for w, sid in enumerate(ids[:n_winches])}
        if len(ids) < n_winches:
            idle = np.flatnonzero(winch >= len(ids))
            log.warning("%d servos for %d winches: threads %s stay slack", len(ids), n_winches,
                        ", ".join(f"L{k + 1}" for k in idle))
            sheet.slack[idle] = True
        self.angle0: dict[int, float] = {}
        self.angle: dict[int, float] = {}
        self.tension = np.zeros(q)
        self.pull = np.zeros(q)  # the sheet's part of the tension (N), smoothed
        self.peak_tension = np.zeros(q)
        self.t = 0.0
        self.steps = 0
        self.iterations = 0  # Gauss-Newton iterations of the sheet so far
        self.solves_at_rest = 0  # equilibrium steps that ended with the sheet at rest
        self._rest = None  # (faults, lengths) of the last step that ended at rest
        self._solved: np.ndarray | None = None  # the lengths of the last solve
        self._keyframe: TensionKeyframe | None = None
        self._lock = threading.Lock()
        self._snapshot = self._make_snapshot(np.zeros(q))

    # ---------------------------------------------------------------- the contract
    def load_torque(self, servo_id: int, shaft_angle_rad: float,
                    shaft_velocity_rad_s: float, t: float) -> float:
        ks = self.thread_of.get(servo_id)
        if not ks:
            return 0.0
        self.angle0.setdefault(servo_id, shaft_angle_rad)
        self.angle[servo_id] = shaft_angle_rad
        r = self.settings.spool_radius_mm / 1000.0
        sense = 1.0 if self.settings.reel_in_positive else -1.0
        return -sense * float(self.tension[ks].sum()) * r

    @property
    def answers_after_step(self) -> bool:
        """In its own process, answer each step with :meth:`torque_model` once it is done
        (:class:`~firmware_sim.plant_process.ProcessPlant`): the equilibrium plant."""
        return self.settings.equilibrium

    def torque_model(self) -> TensionKeyframe | None:
        """The latest keyframe of the equilibrium plant (None before its first step)."""
        return self._keyframe

    def _faults_now(self, t: float) -> bool:
        """Mark the threads broken by ``t`` slack; whether a snag holds the sheet."""
        faults = {sid: self.faults.plant_faults(sid, t) if self.faults is not None else ()
                  for sid in self.thread_of}
        for sid, ks in self.thread_of.items():
            for k in ks:
                if PlantFault.BROKEN_THREAD in faults[sid] and not self.sheet.slack[k]:
                    log.info("plant: thread L%d of servo %d broke at %.2f s", k + 1, sid, t)
                    self.sheet.slack[k] = True
        return any(PlantFault.SNAG in f for f in faults.values())

    def step(self, t: float) -> None:
        if self.settings.equilibrium:
            self._step_to_equilibrium(t)
            return
        s = self.settings
        reeled = self.reeled_mm()
        snagged = self._faults_now(t)
        self.iterations += 0 if snagged else s.iterations
        self.sheet.pull(self.rigged + self.slack_mm - reeled, 0 if snagged else s.iterations)
        x = self.sheet.excess()
        cap = 0.0 if snagged else self.sheet.settings.cap
        pull = self.sheet.tension_n(s.thread_stretch_mm)
        taut = (self.sheet.thread_lengths() > self.sheet.threads.target - s.thread_stretch_mm) \
            & ~self.sheet.slack
        pull = np.where(taut, s.tension_smoothing * self.pull + (1 - s.tension_smoothing) * pull,
                        0.0)
        self.pull = pull
        tension = pull + s.stall_stiffness_n_mm * np.maximum(x - cap, 0.0)
        tension[self.sheet.slack] = 0.0
        self._finish_step(t, tension, reeled)

    def _finish_step(self, t: float, tension: np.ndarray, reeled: np.ndarray) -> None:
        self.tension = tension
        self.peak_tension = np.maximum(self.peak_tension, tension)
        self.t = t
        self.steps += 1
        snap = self._make_snapshot(reeled)
        with self._lock:
            self._snapshot = snap

    def _step_to_equilibrium(self, t: float) -> None:
        """One step of the real-time plant (:mod:`firmware_sim.winch_keyframes`)."""
        s = self.settings
        started = time.monotonic()
        reeled = self.reeled_mm()
        snagged = self._faults_now(t)
        lengths = self.rigged + self.slack_mm - reeled
        key = (snagged, self.sheet.slack.tobytes())
        if self._rest is not None and self._rest[0] == key and \
                np.abs(self._rest[1] - lengths).max() < _SAME_MM:
            self._finish_step(t, self.tension, reeled)  # at rest where it was: nothing to do
            return
        at_rest = True
        if snagged:  # the sheet is held: it does not move
            self.sheet.threads.target = np.where(self.sheet.slack, 1e12, lengths)
        else:
            done, moved = settle(self.sheet, lengths, s.max_iterations, s.settle_mm,
                                 start=self._solved)
            self.iterations += done
            at_rest = moved < s.settle_mm
            log.debug("plant: solve at %.2f s: %d iteration(s), the sheet moved %.3f mm in the "
                      "last (%s), %.2f s", t, done, moved, "at rest" if at_rest else "moving",
                      time.monotonic() - started)
        self.solves_at_rest += at_rest
        over = np.maximum(self.sheet.excess() - (0.0 if snagged else self.sheet.settings.cap),
                          0.0)
        last = self._keyframe
        if not at_rest:  # a moving sheet may still follow: the stalls judged at rest stand
            over = np.zeros_like(over) if last is None else np.where(
                last.stalled, last.excess_mm + np.maximum(reeled - last.reeled_mm, 0.0), 0.0)
        taut = (self.sheet.thread_lengths() > self.sheet.threads.target - s.thread_stretch_mm) \
            & ~self.sheet.slack
        previous = last.tension_n if last is not None else np.zeros_like(over)
        # the quasi-static tension is a tension only at rest; a sheet still moving keeps
        # the last one on its taut threads (its elastic forces are not yet balanced)
        pull = np.where(taut, self.sheet.tension_n(s.thread_stretch_mm) if at_rest else
                        previous, 0.0)
        pull[self.sheet.slack] = 0.0
        over[self.sheet.slack] = 0.0
        self.pull = pull
        self._keyframe = TensionKeyframe(
            t_solved=t, ramp_s=time.monotonic() - started, tension_n=pull.copy(),
            previous_n=previous, reeled_mm=reeled, stalled=over > 0, excess_mm=over,
            thread_of={sid: list(ks) for sid, ks in self.thread_of.items()}, angle0=dict(self.angle0),
            radius_mm=s.spool_radius_mm, sense=1.0 if s.reel_in_positive else -1.0,
            stall_stiffness_n_mm=s.stall_stiffness_n_mm)
        self._rest = (key, lengths) if at_rest else None
        self._solved = lengths
        self._finish_step(t, pull + s.stall_stiffness_n_mm * over, reeled)

    # ---------------------------------------------------------------- observers
    def reeled_mm(self) -> np.ndarray:
        """(q,) float: thread reeled in by each winch since the bus started (mm), slack
        taken up included."""
        out = np.zeros(self.sheet.threads.n)
        sense = 1.0 if self.settings.reel_in_positive else -1.0
        for sid, ks in self.thread_of.items():
            if sid in self.angle:
                out[ks] = sense * (self.angle[sid] - self.angle0[sid]) * self.settings.spool_radius_mm
        return out

    def _make_snapshot(self, reeled) -> dict:
        total = np.asarray(reeled, dtype=float).copy()
        taken = np.clip(total, 0.0, self.slack_mm)
        return {"t": self.t, "steps": self.steps, "vertices": self.sheet.vertices.copy(),
                "reeled_mm": total - taken, "reeled_total_mm": total,
                "slack_mm": self.slack_mm.copy(), "slack_taken_up_mm": taken,
                "thread_lengths_mm": self.sheet.thread_lengths(),
                "tension_n": self.tension.copy(), "peak_tension_n": self.peak_tension.copy(),
                "slack": self.sheet.slack.copy(), "max_strain": self.sheet.max_strain(),
                "iterations": self.iterations, "solves_at_rest": self.solves_at_rest,
                "material": self.sheet.material.name}

    def snapshot(self) -> dict:
        """The sheet after the last plant step, safe to call from any thread.

        Keys: ``t`` (s), ``steps``, ``vertices`` (n, 3) mm, ``reeled_mm`` (q,): reeled in
        since the schedule's time 0 (after the slack was taken up), ``reeled_total_mm``
        (q,): since the bus started, ``slack_mm`` (q,) the slack at the start and
        ``slack_taken_up_mm`` (q,) how much of it is reeled in, ``thread_lengths_mm`` (q,),
        ``tension_n`` (q,) now and ``peak_tension_n`` (q,) the highest so far (N), ``slack``
        (q,) bool (not pulled: no winch, or broken), ``max_strain``, ``material`` (name).
        """
        with self._lock:
            return dict(self._snapshot)


def dry_run_summary(plant: WinchPlant | ProcessPlant) -> dict:
    """JSON-ready account of a dry run: what each winch reeled, the tensions, and how far
    the simulated sheet is from the plan's final target (rigid fit, over the diagonal).

    ``plant`` is the winch plant or the :class:`~firmware_sim.plant_process.ProcessPlant`
    that ran it in its own process (the sheet is then its snapshot from that process,
    the last one once it has ended; the plan and the servo map are the local copy's).

    Raises
    ------
    PlantProcessError
        The plant's process ended without a snapshot.
    """
    from stringfold.planner import hausdorff_rel

    snap = plant.snapshot()
    if isinstance(plant, ProcessPlant):
        plant = plant.plant
    def mm(key, k):
        return round(float(snap[key][k]), 4)

    out = {"units": {"length": "mm", "tension": "N", "time": "s"},
           "t": round(snap["t"], 3), "plant_steps": snap["steps"],
           "material": snap["material"],
           # per winch (servo): its threads share one reel; their tensions add on its shaft
           "winches": [{"servo": sid, "loop": "+".join(f"L{k + 1}" for k in ks),
                        "loops": [f"L{k + 1}" for k in ks],
                        "reeled_mm": mm("reeled_mm", ks[0]),
                        "slack_mm": mm("slack_mm", ks[0]),
                        "slack_taken_up_mm": mm("slack_taken_up_mm", ks[0]),
                        "tension_n": round(float(np.sum(snap["tension_n"][ks])), 4),
                        "peak_tension_n": round(float(np.sum(snap["peak_tension_n"][ks])), 4),
                        "slack": bool(np.all(snap["slack"][ks]))}
                       for sid, ks in sorted(plant.thread_of.items(), key=lambda x: x[1][0])],
           "max_strain": round(snap["max_strain"], 6)}
    if "iterations" in snap:
        out["plant_iterations"] = snap["iterations"]
        out["plant_solves_at_rest"] = snap.get("solves_at_rest", 0)
    record = plant.record
    if record is not None:
        target = record.arrays["target_vertices"][-1]
        diag = float(np.hypot(*np.ptp(record.arrays["rest_vertices"][:, :2], axis=0)))
        out["source"] = record.doc["source"]
        out["hausdorff_rel_to_final_target"] = round(hausdorff_rel(target, snap["vertices"], diag), 6)
        sched = record.doc["schedule"]["length_mm"]
        first = [ks[0] for _, ks in sorted(plant.thread_of.items(), key=lambda x: x[1][0])]
        out["schedule_reel_mm"] = [round(sched[0][k] - sched[-1][k], 4) for k in first]
    return out


def plant_from_plan(plan_dir: str | Path, servo_ids: Sequence[int],
                    settings: WinchSettings | None = None) -> WinchPlant:
    """Winches for the threads of the plan in ``plan_dir`` (``stringfold plan`` output).

    The sheet is rebuilt from the plan's inputs and checked against its ``plan.npz``; the
    simulation uses the plan's precreasing, tension cap and material (``settings.material``
    overrides it; a plan from before materials is of the default one).

    Raises
    ------
    stringfold.planner.PatternError
        A missing or damaged plan, or a pattern that no longer gives the plan's sheet.
    stringfold.planner.InputError
        An unknown ``settings.material``, or bad settings.
    """
    from stringfold.planner import PatternError, SimSettings, StringDrivenSheet, read_plan

    settings = settings or WinchSettings()
    record = read_plan(plan_dir)
    if not record.arrays:
        raise PatternError("plan.npz is missing: the winches need the plan's sheet", str(plan_dir))
    mesh = record.rebuild_mesh()
    sim = SimSettings(**{**record.doc["options"]["sim"], "material": record.material.name})
    if settings.material is not None:
        sim = replace(sim, material=settings.material)
    sheet = StringDrivenSheet(mesh, record.thread_segments(), record.fixed_points, sim)
    rigged = np.asarray(record.doc["schedule"]["length_mm"][0], dtype=float)
    plant = WinchPlant(sheet, servo_ids, rigged, settings,
                       winch_of_thread=np.asarray(record.doc["schedule"]["winch"]) - 1)
    plant.record = record
    log.info("winch plant: %d threads of %s (%s) on servos %s, spool radius %.1f mm, slack "
             "%s mm", len(rigged), record.doc["source"], sheet.material.name,
             list(servo_ids)[: len(rigged)], settings.spool_radius_mm,
             np.array2string(plant.slack_mm, precision=2))
    return plant


def shaft_angle_for(reel_mm: float, settings: WinchSettings) -> float:
    """Shaft angle (rad) from the start that reels in ``reel_mm`` of thread."""
    sense = 1.0 if settings.reel_in_positive else -1.0
    return sense * reel_mm / settings.spool_radius_mm

