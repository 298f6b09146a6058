"""Winches reeling the threads of a plan: the emulated servos pull a simulated sheet.

Each winch servo carries a spool of radius ``spool_radius_mm``; turning its shaft by
``theta`` from where it was when the bus started reels in ``r * theta`` of its thread
(positive angles reel in unless ``reel_in_positive`` is False). A thread's pulled length
is its length when rigged (the plan's schedule at time 0: the flat sheet) minus what was
reeled in, and it drives the planner's string-driven simulation of the precreased sheet
(:class:`stringfold.planner.StringDrivenSheet`), quasi-statically: every plant step
sets the lengths and runs a few Gauss-Newton iterations.

Tension: a thread longer on the sheet than its set length is stretched by the excess x;
the simulation's pull grows with x up to the cap ``c`` (the plan's ``tension_cap``) and then
stays constant. The plant maps that to ``tension_n * x / c`` newtons up to the cap, and
beyond it the thread and the blocked sheet act as a stiff spring, ``tension_n +
stall_stiffness_n_mm * (x - c)``, so a winch that reels in faster than the sheet can
follow, or against a snag, sees its load rise until the servo stalls or trips its overload
shutdown. The load torque on the shaft is ``tension * r`` against reeling in. A slack
thread (x = 0) pulls nothing.

Faults (:class:`firmware_sim.faults.PlantFault`): a broken thread exerts no tension and
no pull on the sheet from then on; a snag blocks the sheet (it does not move while the
snag lasts, so reeling in stretches the thread).

Threads beyond the winches given stay slack (not pulled), with a warning.
"""
from __future__ import annotations

import logging
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stringfold.planner import InputError

from .faults import PlantFault
from .plant import Plant
from .plant_process import ProcessPlant

log = logging.getLogger(__name__)

__all__ = ["WinchSettings", "WinchPlant", "plant_from_plan", "shaft_angle_for", "dry_run_summary"]


@dataclass(frozen=True)
class WinchSettings:
    """Spools and threads of the emulated winches.

    Attributes
    ----------
    spool_radius_mm : float
        Radius of every spool (mm); thread reeled in = radius x shaft angle.
    tension_n : float
        Thread tension (N) at which the simulated pull reaches its cap.
    stall_stiffness_n_mm : float
        Stiffness (N/mm) of a thread stretched beyond the cap (the sheet no longer gives).
    reel_in_positive : bool
        Positive shaft angles reel in.
    iterations : int
        Gauss-Newton iterations of the sheet per plant step.
    period_s : float
        Bus time between plant steps (s; the bus calls :meth:`WinchPlant.step`).
    """

    spool_radius_mm: float = 10.0
    tension_n: float = 2.0
    stall_stiffness_n_mm: float = 50.0
    reel_in_positive: bool = True
    iterations: int = 2
    period_s: float = 0.02


class WinchPlant(Plant):
    """One winch per thread of a plan, pulling a :class:`StringDrivenSheet`.

    Parameters
    ----------
    sheet : StringDrivenSheet
    servo_ids : sequence of int
        ``servo_ids[k]`` reels thread k.
    rigged_lengths : (q,) float
        Each thread's pulled length when rigged (mm).
    settings : WinchSettings, optional

    Attributes
    ----------
    record : PlanRecord or None
        The plan the plant was built from (set by :func:`plant_from_plan`).

    Raises
    ------
    InputError
        ``rigged_lengths`` not one per thread, or a servo ID given twice.
    """

    def __init__(self, sheet, servo_ids: Sequence[int], rigged_lengths, settings: WinchSettings | None = None):
        super().__init__()
        self.record = None
        self.settings = s = settings or WinchSettings()
        self.period_s = s.period_s
        self.sheet = sheet
        q = sheet.threads.n
        self.rigged = np.asarray(rigged_lengths, dtype=float)
        if self.rigged.shape != (q,):
            raise InputError(f"rigged_lengths: expected {q} threads, got {self.rigged.shape}")
        ids = [int(i) for i in servo_ids]
        if len(set(ids)) != len(ids):
            raise InputError(f"servo IDs repeat: {ids}")
        self.thread_of = {sid: k for k, sid in enumerate(ids[:q])}
        if len(ids) < q:
            log.warning("%d winches for %d threads: threads %s stay slack", len(ids), q,
                        ", ".join(f"L{k + 1}" for k in range(len(ids), q)))
            sheet.slack[len(ids):] = True
        self.angle0: dict[int, float] = {}
        self.angle: dict[int, float] = {}
        self.tension = np.zeros(q)
        self.t = 0.0
        self.steps = 0
        self._lock = threading.Lock()
        self._snapshot = self._make_snapshot(np.zeros(q))

    # ---------------------------------------------------------------- the contract
    def load_torque(self, servo_id: int, shaft_angle_rad: float,
                    shaft_velocity_rad_s: float, t: float) -> float:
        k = self.thread_of.get(servo_id)
        if k is None:
            return 0.0
        self.angle0.setdefault(servo_id, shaft_angle_rad)
        self.angle[servo_id] = shaft_angle_rad
        r = self.settings.spool_radius_mm / 1000.0
        sense = 1.0 if self.settings.reel_in_positive else -1.0
        return -sense * float(self.tension[k]) * r

    def step(self, t: float) -> None:
        s = self.settings
        reeled = self.reeled_mm()
        faults = {sid: self.faults.plant_faults(sid, t) if self.faults is not None else ()
                  for sid in self.thread_of}
        for sid, k in self.thread_of.items():
            if PlantFault.BROKEN_THREAD in faults[sid] and not self.sheet.slack[k]:
                log.info("plant: thread L%d of servo %d broke at %.2f s", k + 1, sid, t)
                self.sheet.slack[k] = True
        snagged = any(PlantFault.SNAG in f for f in faults.values())
        lengths = self.rigged - reeled
        self.sheet.pull(lengths, 0 if snagged else s.iterations)
        x = self.sheet.excess()
        cap = self.sheet.settings.cap
        tension = np.where(x <= cap, s.tension_n * x / cap,
                           s.tension_n + s.stall_stiffness_n_mm * (x - cap))
        tension[self.sheet.slack] = 0.0
        self.tension = tension
        self.t = t
        self.steps += 1
        snap = self._make_snapshot(reeled)
        with self._lock:
            self._snapshot = snap

    # ---------------------------------------------------------------- observers
    def reeled_mm(self) -> np.ndarray:
        """(q,) float: thread reeled in by each winch since the bus started (mm)."""
        out = np.zeros(self.sheet.threads.n)
        sense = 1.0 if self.settings.reel_in_positive else -1.0
        for sid, k in self.thread_of.items():
            if sid in self.angle:
                out[k] = sense * (self.angle[sid] - self.angle0[sid]) * self.settings.spool_radius_mm
        return out

    def _make_snapshot(self, reeled) -> dict:
        return {"t": self.t, "steps": self.steps, "vertices": self.sheet.vertices.copy(),
                "reeled_mm": np.asarray(reeled, dtype=float).copy(),
                "thread_lengths_mm": self.sheet.thread_lengths(),
                "tension_n": self.tension.copy(), "slack": self.sheet.slack.copy(),
                "max_strain": self.sheet.max_strain()}

    def snapshot(self) -> dict:
        """The sheet after the last plant step, safe to call from any thread.

        Keys: ``t`` (s), ``steps``, ``vertices`` (n, 3) mm, ``reeled_mm`` (q,),
        ``thread_lengths_mm`` (q,), ``tension_n`` (q,), ``slack`` (q,) bool, ``max_strain``.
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
    out = {"units": {"length": "mm", "tension": "N", "time": "s"},
           "t": round(snap["t"], 3), "plant_steps": snap["steps"],
           "winches": [{"servo": sid, "loop": f"L{k + 1}",
                        "reeled_mm": round(float(snap["reeled_mm"][k]), 4),
                        "tension_n": round(float(snap["tension_n"][k]), 4),
                        "slack": bool(snap["slack"][k])}
                       for sid, k in sorted(plant.thread_of.items(), key=lambda x: x[1])],
           "max_strain": round(snap["max_strain"], 6)}
    record = plant.record
    if record is not None:
        target = record.arrays["target_vertices"][-1]
        diag = float(np.hypot(*np.ptp(record.arrays["rest_vertices"][:, :2], axis=0)))
        out["source"] = record.doc["source"]
        out["hausdorff_rel_to_final_target"] = round(hausdorff_rel(target, snap["vertices"], diag), 6)
        sched = record.doc["schedule"]["length_mm"]
        out["schedule_reel_mm"] = [round(a - b, 4) for a, b in zip(sched[0], sched[-1])]
    return out


def plant_from_plan(plan_dir: str | Path, servo_ids: Sequence[int],
                    settings: WinchSettings | None = None) -> WinchPlant:
    """Winches for the threads of the plan in ``plan_dir`` (``stringfold plan`` output).

    The sheet is rebuilt from the plan's inputs and checked against its ``plan.npz``; the
    simulation uses the plan's precreasing and tension cap.

    Raises
    ------
    stringfold.planner.PatternError
        A missing or damaged plan, or a pattern that no longer gives the plan's sheet.
    """
    from stringfold.planner import PatternError, SimSettings, StringDrivenSheet, read_plan

    record = read_plan(plan_dir)
    if not record.arrays:
        raise PatternError("plan.npz is missing: the winches need the plan's sheet", str(plan_dir))
    mesh = record.rebuild_mesh()
    sim = SimSettings(**record.doc["options"]["sim"])
    sheet = StringDrivenSheet(mesh, record.thread_segments(), record.doc["anchor_mm"], sim)
    rigged = np.asarray(record.doc["schedule"]["length_mm"][0], dtype=float)
    plant = WinchPlant(sheet, servo_ids, rigged, settings)
    plant.record = record
    log.info("winch plant: %d threads of %s on servos %s, spool radius %.1f mm", len(rigged),
             record.doc["source"], list(servo_ids)[: len(rigged)], plant.settings.spool_radius_mm)
    return plant


def shaft_angle_for(reel_mm: float, settings: WinchSettings) -> float:
    """Shaft angle (rad) from the start that reels in ``reel_mm`` of thread."""
    sense = 1.0 if settings.reel_in_positive else -1.0
    return sense * reel_mm / settings.spool_radius_mm

