"""The target folding motion S(t), driven by fold angles (paper sections 4 and 6.2).

The drive angle ``alpha`` grows from 0 in steps (1 degree by default) up to each crease's
target angle (or ``max_angle_deg``); mountain and valley creases are driven with opposite
signs, facet (F, J) edges are held flat, unassigned hinges (U) are free. At each step one
Gauss-Newton iteration of the prism model follows the drive; at the end, iterations run
until the step is below ``tol_rad``. Self-contact is handled by barrier constraints
(eq. 17, :mod:`planner.contact_barrier`) and a line search that refuses any step after
which a mesh edge passes through a face, so no pose penetrates. When steps keep being
refused, or the fold angles stop growing while in contact, the sheet is locked and the
motion ends there, saying so.

Convergence criteria: a drive step is accepted when its energy (with the barrier) does not
rise and no penetration appears; the final pose when the largest face rotation of a step
is below ``tol_rad``, its relative energy gain below ``tol_energy``, or after
``final_iterations``.

Time ``t`` is fold progress: the drive over the last drive reached, so the last pose is at
``t = 1`` whatever stopped the motion.
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import asdict, dataclass, field
from enum import Enum

import numpy as np

from ..mesh.meshing import CreaseMesh
from ..sim import background
from ..sim.contact import ContactGuard
from ..sim.newton import ModifiedNewton
from ..sim.primo import PrismModel
from .sheet_model import build_model, crease_drive, default_pin_face
from .drive import DriveContext, adaptive_drive, converge, fixed_drive
from .metrics import pose_metrics
from .tracking import tracking_drive

log = logging.getLogger(__name__)

__all__ = ["FoldSettings", "FoldingMotion", "MotionStop", "build_model", "crease_drive",
           "default_pin_face", "fold_motion", "pose_metrics"]


class MotionStop(str, Enum):
    """Why a folding motion ended (``FoldingMotion.stop``; ``stop_reason`` says it in words)."""

    TARGET_REACHED = "target_reached"      # the drive of the target fold angles
    DRIVE_CAP = "drive_cap"                # the ``max_angle_deg`` cap
    NOTHING_TO_FOLD = "nothing_to_fold"    # no mountain or valley creases
    LOCKED = "locked"                      # contact: no step without penetration
    STALLED = "stalled"                    # contact: the fold angles stopped growing
    STRAIN_LIMIT = "strain_limit"          # the next pose would stretch beyond max_strain
    DIVERGED = "diverged"                  # the solver produced values that are not finite
    TIME_LIMIT = "time_limit"              # the time budget ran out

    @property
    def by_contact(self) -> bool:
        """The sheet's own contact stopped it before the target."""
        return self in (MotionStop.LOCKED, MotionStop.STALLED)


@dataclass(frozen=True)
class FoldSettings:
    """Parameters of the target motion (lengths relative to the mean edge length).

    Attributes
    ----------
    lam : float
        lambda of eq. 11 (bending against stretching).
    height : float
        Prism half-height h over the mean edge length; strain scales with lam * h^2
        (measured on wavy pleats driven to 180 degrees: 0.25 -> 4.3% max strain,
        0.15 -> 1.6%, 0.1 -> 0.75%).
    crease_height : float
        h at crease edges over h: below 1 models precreasing (weaker creases). The target
        motion uses full height; string-driven folding the reduced one.
    step_deg : float
        Drive increment (with adaptive steps the smallest).
    max_angle_deg : float or None
        Cap on the drive; by default each crease's target angle.
    default_target_deg : float
        Target of M/V creases whose file gives none.
    poses : int
        Poses kept, evenly spaced in t (the flat sheet included).
    contact : bool
        Prevent self-penetration.
    contact_distance : float
        Barrier activation distance over the mean edge length.
    contact_exclude : float
        Points closer than this (over the mean edge length) on the flat sheet are
        neighbours, never contacts.
    contact_stiffness : float
        Barrier stiffness relative to the mean prism weight.
    stall_steps : int
        Steps without fold progress while in contact that mean the sheet is locked.
    final_iterations : int
        Most Gauss-Newton iterations at the final drive.
    final_tol_deg, final_tol_pos : float
        The final iterations stop when one changes no fold angle by more than
        ``final_tol_deg`` degrees and moves no vertex by more than ``final_tol_pos`` of the
        sheet diagonal.
    max_strain : float or None
        Largest relative edge change a pose may have (every accepted step is checked;
        non-finite values stop the motion as diverged); the motion stops before the first
        pose beyond it (adaptive steps back off to the smallest first), saying which
        creases lag their drive most. None: no limit.
    time_limit : float or None
        Seconds after which the motion ends with the poses it has.
    translation_ridge : float
        The Tikhonov term on the Gauss-Newton matrix's diagonal relative to its largest
        translation entry (:meth:`~stringfold.planner.sim.sparse_pattern.BlockPattern.assemble`);
        0: 1e-12 of the largest entry (before issue 13). That one damps the soft modes so
        much that Gauss-Newton converges only linearly (about 0.85 per iteration on wavy
        pleats); 1e-10 (default) converges quadratically: wavy pleats at 5146 faces to
        100 deg, 112 instead of 125 iterations, max strain 0.39% instead of 0.98% (the
        1-degree steps lag less), final mean fold 95.8 instead of 95.0 deg. The
        string-driven simulation steps with the same ridge (the default of
        :class:`~stringfold.planner.sim.newton.ModifiedNewton`): with the ridge in the
        target motion alone, the three-pleat plan of tests/test_plan_validation.py
        tracked its target within 8.2% of the diagonal (refused), with it in both 2.2%
        (2.5% with neither).
    polish_ridge : float
        ``translation_ridge`` of the final iterations only (0: as the drive's). 1e-10 makes
        them converge quadratically (wavy pleats at 1462 faces: 6 instead of 57
        iterations) to the same minimum; the drive keeps the damping of the soft modes,
        whose one iteration per step tracks the drive with less strain (with 1e-10 there
        2-degree steps stopped at 70 degrees on the strain limit).
    adaptive : bool
        Adaptive drive steps (continuation, :func:`~stringfold.planner.motion.drive.adaptive_drive`)
        from ``step_deg``, the smallest step, up to ``max_step_deg``, converging at every
        drive to ``step_tol_deg`` and ``step_tol_pos`` within ``step_iterations``; the step
        grows while a drive converges within ``fast_iterations``. By default the paper's
        uniform stepping, one iteration per ``step_deg``: on wavy pleats the adaptive
        steps took as many iterations per degree (Gauss-Newton converges linearly here)
        and, converged close to contact, locked where uniform steps pass.
    pin_face : int or None
        The face held fixed; default the face nearest the sheet's centre.
    reuse_factor : bool
        With adaptive steps, reuse a numeric factor across Gauss-Newton iterations while
        its steps keep lowering the energy as predicted (modified Newton,
        :class:`~stringfold.planner.sim.newton.ModifiedNewton`). Off by default: on wavy
        pleats the stale factors' directions needed so many more iterations (halvings)
        that the motion took 2-3x longer than factoring at every iteration.
    fixed_predictor : bool
        Start every uniform drive step from the secant predictor (as adaptive steps do).
        Off by default: on wavy pleats at 1462 faces it saved 1 of 106 iterations.
    extrapolate : float
        Longest step along a Gauss-Newton direction in the final iterations and with
        adaptive steps (see :class:`~stringfold.planner.sim.newton.ModifiedNewton`); 1 or
        less: none.
    drive : {"proportional", "equal"}
        How the drive angle sets each crease's: "proportional" (default) drives every
        crease at the same fraction of its target, the drive being that of the largest
        target; "equal" (the paper's) drives every crease at the drive until it reaches
        its target. Equal angles on creases of different targets (builtin:sphere-strip:
        valleys 60, mountains 90 deg) is no motion of the designed fold: it stretched the
        strip beyond 1% at a 31-degree drive, proportional angles fold it to its targets.
    recover_iterations, recover_strain : int, float
        A uniform drive step whose pose passes ``max_strain`` is iterated at its drive
        (:func:`~stringfold.planner.motion.drive.recover_strain`) up to
        ``recover_iterations`` times, until its strain is below ``recover_strain`` of the
        limit; the motion stops on the strain limit only when that fails.
    follow_lead_deg : float
        When that fails too, the creases follow the sheet from there on: no edge is driven
        more than this beyond the angle it has folded to
        (:meth:`~stringfold.planner.motion.drive.DriveContext.set_drive`), so creases that
        the sheet cannot fold at the drive's rate (rigidly foldable patterns, whose creases
        fold at rates of their own) stop stretching it; the motion ends on the strain limit
        when the fold stops growing (0: stop at once). They also follow from the
        ``follow_after``-th step that needed iterating back (the Huffman tower: 345
        iterations for 55 steps); while they follow, ``follow_after`` more end the motion.
    """

    lam: float = 0.1
    height: float = 0.1
    crease_height: float = 1.0
    step_deg: float = 1.0
    max_angle_deg: float | None = None
    default_target_deg: float = 180.0
    poses: int = 21
    contact: bool = True
    contact_distance: float = 0.3
    contact_exclude: float = 3.0
    contact_stiffness: float = 1.0
    stall_steps: int = 15
    final_iterations: int = 60
    final_tol_deg: float = 0.01
    final_tol_pos: float = 1e-4
    adaptive: bool = False
    max_strain: float | None = 0.01
    translation_ridge: float = 1e-10
    polish_ridge: float = 1e-10
    time_limit: float | None = None
    max_step_deg: float = 10.0
    step_iterations: int = 8
    fast_iterations: int = 3
    step_tol_deg: float = 0.5
    step_tol_pos: float = 1e-2
    pin_face: int | None = None
    reuse_factor: bool = False
    extrapolate: float = 8.0
    predictor: bool = True
    fixed_predictor: bool = False
    drive: str = "proportional"
    recover_iterations: int = 12
    recover_strain: float = 0.75
    follow_lead_deg: float = 2.0
    follow_after: int = 3


@dataclass
class FoldingMotion:
    """Poses of the sheet from flat to folded.

    Attributes
    ----------
    mesh : CreaseMesh
    t : (p,) float
        Fold progress of each pose, 0 (flat) to 1 (last pose).
    drive_deg : (p,) float
        Drive angle reached at each pose (not the fold angle: see ``metrics``).
    R : (p, f, 3, 3) float
    trans : (p, f, 3) float
        Rigid transform of every face at every pose.
    vertices : (p, n, 3) float
        Vertex positions (eq. 7 averages) in mm.
    metrics : list of dict
        Per pose, see :func:`pose_metrics`.
    stop_reason : str
        Why the motion ended, in words (``stop`` says it as a value).
    seconds : float
    settings : FoldSettings
    stop : MotionStop
    """

    mesh: CreaseMesh
    t: np.ndarray
    drive_deg: np.ndarray
    R: np.ndarray
    trans: np.ndarray
    vertices: np.ndarray
    metrics: list[dict]
    stop_reason: str
    seconds: float
    settings: FoldSettings
    fold_angle_deg: np.ndarray = field(repr=False, default=None)  # (p, e) per mesh edge
    steps: int = 0
    stop: MotionStop = MotionStop.TARGET_REACHED
    iterations: int = 0       # Gauss-Newton iterations (drive steps and final ones)
    factorisations: int = 0   # numeric factorisations among them

    def summary(self) -> dict:
        """JSON-ready description (``motion.json``)."""
        return {
            "source": self.mesh.pattern.source,
            "units": {"length": "mm", "angle": "deg", "time": "s"},
            "faces": int(len(self.mesh.faces)),
            "vertices": int(len(self.mesh.vertices)),
            "seconds": round(self.seconds, 3),
            "drive_steps": self.steps,
            "iterations": self.iterations,
            "factorisations": self.factorisations,
            "stop": self.stop.value,
            "stop_reason": self.stop_reason,
            "settings": asdict(self.settings),
            "poses": self.metrics,
        }


def _early_stop(mesh: CreaseMesh, model: PrismModel, ctx, out, history):
    """Kind and words of a motion ended by the strain limit, divergence or the clock."""
    at = f"t = {out.drive / max(float(np.abs(ctx.sign * ctx.mag).max()), 1e-300):.2f}"
    if out.end == "time":
        return MotionStop.TIME_LIMIT, (f"stopped by the time limit of {ctx.settings.time_limit:g} s "
                                       f"at a drive of {math.degrees(out.drive):.1f} deg ({at})")
    # The creases furthest behind their drive at the last good pose are the conflicting ones.
    ctx.set_drive(history[-1][0])
    lag = np.abs(model.alpha) - np.abs(model.fold_angles(history[-1][1]))
    crease = mesh.edge_crease[model.edge_index]
    worst = []
    for i in np.argsort(-lag):
        if ctx.folds[i] and crease[i] >= 0 and f"C{crease[i]}" not in worst:
            worst.append(f"C{crease[i]}")
        if len(worst) == 2:
            break
    names = " and ".join(worst) or "the creases"
    if out.end == "diverged":
        return MotionStop.DIVERGED, (f"the solver diverged at a drive of {math.degrees(out.drive):.1f} deg "
                                     f"({at}); the motion ends at the last finite pose ({names} lag most)")
    why = (f"strain {100 * out.strain:.2f}%" if out.strain > ctx.settings.max_strain
           else "the fold stopped growing")
    return MotionStop.STRAIN_LIMIT, (
        f"creases {names} cannot reach their target angles together without stretching the "
        f"sheet beyond {100 * ctx.settings.max_strain:g}%: locked at {at} (drive "
        f"{math.degrees(out.drive):.1f} deg, {why})")


def fold_motion(mesh: CreaseMesh, settings: FoldSettings | None = None, progress=None) -> FoldingMotion:
    """Compute the angle-driven folding motion of a mesh.

    Parameters
    ----------
    mesh : CreaseMesh
    settings : FoldSettings, optional
    progress : callable, optional
        Called as ``progress(done, total, info)`` after every drive step.

    Returns
    -------
    FoldingMotion
    """
    with background.sequential_blas():
        return _fold_motion(mesh, settings or FoldSettings(), progress)


def _fold_motion(mesh: CreaseMesh, s: FoldSettings, progress) -> FoldingMotion:
    t0 = time.perf_counter()
    model, mean_edge = build_model(mesh, s)
    target, folds, uncapped = crease_drive(mesh, model, s)
    top = float(np.abs(target).max()) if folds.any() else 0.0
    step = math.radians(s.step_deg)
    n_steps = int(math.ceil(top / step - 1e-9)) if top > 0 else 0
    pin = default_pin_face(mesh) if s.pin_face is None else s.pin_face
    contact = ContactGuard(mesh, model, mean_edge, s) if s.contact else None
    newton = ModifiedNewton(model, pin, reuse=s.reuse_factor,
                            extrapolate=s.extrapolate if s.adaptive else 0.0,
                            translation_ridge=s.translation_ridge)
    sign = np.sign(target)
    mag = np.abs(target)

    want = np.linspace(0.0, 1.0, max(2, s.poses))
    ctx = DriveContext(model, pin, contact, newton, sign, mag, folds, mesh.pattern.diagonal, s,
                       mesh.edges, None if s.time_limit is None else t0 + s.time_limit)
    if s.adaptive and s.step_iterations <= 1:
        out = tracking_drive(ctx, top, want * top, progress)
    elif s.adaptive:
        out = adaptive_drive(ctx, top, want * top, progress)
    else:
        out = fixed_drive(ctx, top, progress)
    history = out.history
    if n_steps == 0:
        kind, stop = MotionStop.NOTHING_TO_FOLD, "nothing to fold: the pattern has no mountain or valley creases"
    elif out.end == "locked":
        kind = MotionStop.LOCKED
        stop = (f"locked by contact at a drive of {math.degrees(out.drive):.1f} deg: every "
                "step towards more folding would make the sheet penetrate itself")
    elif out.end == "stalled":
        kind = MotionStop.STALLED
        stop = (f"locked by contact at a drive of {math.degrees(out.drive):.1f} deg: the "
                f"fold angles stopped growing (mean {math.degrees(out.folded):.1f} deg) "
                "while parts of the sheet touch")
    elif out.end in ("strain", "diverged", "time"):
        kind, stop = _early_stop(mesh, model, ctx, out, history)
    elif top < uncapped - 1e-12:
        kind, stop = MotionStop.DRIVE_CAP, f"reached the drive cap of {s.max_angle_deg:g} deg"
    else:
        kind = MotionStop.TARGET_REACHED
        stop = f"reached the drive of the target fold angles ({math.degrees(top):.1f} deg)"
    # Converge at the final drive: until an iteration changes no fold angle by more than
    # ``final_tol_deg`` and moves no vertex by more than ``final_tol_pos`` of the diagonal.
    if len(history) > 1 and not kind.by_contact and kind not in (MotionStop.TIME_LIMIT,
                                                                  MotionStop.DIVERGED):
        newton.extrapolate = s.extrapolate  # longer steps along the soft modes
        if s.polish_ridge:  # quadratic convergence at the final drive
            newton.translation_ridge = s.polish_ridge
        ctx.set_drive(history[-1][0], history[-1][1])
        # (following creases are driven just beyond where they are: no target to converge to)
        state, _, _, _ = converge(ctx, history[-1][1], s.final_tol_deg, s.final_tol_pos,
                                  s.final_iterations // 3 if ctx.follow else s.final_iterations)
        if ctx.check(state) in ("strain", "diverged"):  # keep the last good pose
            state = history[-1][1]
        history[-1] = (history[-1][0], state)

    # Poses evenly spaced in fold progress.
    drives = np.array([h[0] for h in history])
    last = drives[-1] if drives[-1] > 0 else 1.0
    if len(history) <= 1:
        want = np.zeros(1)
    idx = np.unique(np.abs(drives[None, :] / last - want[:, None]).argmin(axis=1))
    R, T, Vs, metrics, angles = [], [], [], [], []
    for i in idx:
        st = history[i][1]
        V = model.vertex_positions(st)
        ctx.set_drive(drives[i])
        m, per_edge = pose_metrics(mesh, model, st, V, s.contact_exclude * mean_edge,
                                   2 * s.contact_distance * mean_edge)
        m = {"t": round(float(drives[i] / last), 6), "drive_deg": round(math.degrees(drives[i]), 4), **m}
        R.append(st.R)
        T.append(st.t)
        Vs.append(V)
        metrics.append(m)
        angles.append(per_edge)
    if getattr(out, "follow_from", None) is not None:
        stop += (f"; from a drive of {math.degrees(out.follow_from):.1f} deg the creases followed "
                 "the sheet (driven at most "
                 f"{s.follow_lead_deg:g} deg beyond their angles: they cannot all fold at the drive's rate)")
    if metrics and kind is not MotionStop.NOTHING_TO_FOLD:
        stop += f"; creases reached a mean of {metrics[-1]['mean_abs_fold_angle_deg']:.1f} deg"
    seconds = time.perf_counter() - t0
    log.info("folded %d faces in %.1f s (%d drive steps, %d iterations, %d factorisations): %s",
             len(mesh.faces), seconds, len(history) - 1, newton.steps, newton.factorisations, stop)
    return FoldingMotion(
        mesh=mesh, t=drives[idx] / last, drive_deg=np.degrees(drives[idx]), R=np.array(R),
        trans=np.array(T), vertices=np.array(Vs), metrics=metrics, stop_reason=stop,
        seconds=seconds, settings=s, fold_angle_deg=np.array(angles), steps=len(history) - 1,
        stop=kind, iterations=newton.steps, factorisations=newton.factorisations,
    )
