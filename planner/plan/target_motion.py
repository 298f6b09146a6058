"""The plan's target motion: uniform drive steps, or adaptive ones where those lag.

The paper's uniform stepping (one Gauss-Newton iteration per degree of drive,
:func:`~stringfold.planner.motion.drive.fixed_drive`) lags its drive on some sheets, and its
final iterations then catch up at once: the last pose jumps. ``builtin:sphere-strip``
(default mesh): mean fold 53 deg at t = 0.94 and 68 at t = 1, a last step 5.8 times the
median step. The string-driven sheet is compared with every target pose, and no schedule
leads it from a lagging pose to a settled one. Adaptive steps, converged at every pose
(:func:`~stringfold.planner.motion.drive.adaptive_drive`), have no such jump, but on the
reach table (``benchmarks/bench_reach.py``) fewer plans validate against them where the
uniform motion does not jump (apricot 5.8% instead of 4.7%, waterbomb 6.0% instead of
4.0%, miura-ori 5.9% instead of 5.0%). So ``steps="auto"`` (default) keeps the uniform
motion unless its last step is more than :data:`JUMP_RATIO` times its median step, and
then folds the sheet again with adaptive steps. On that table the last step of every
other pattern is at most 3.9 times the median (the crane's, whose motion follows its
creases from 7 degrees), of most at most 2.
"""
from __future__ import annotations

import dataclasses
import logging

import numpy as np

from ..mesh.adaptive import remeshed_motion
from ..motion.folding import FoldingMotion, FoldSettings, fold_motion
from .options import MOTION_STEPS

log = logging.getLogger(__name__)

__all__ = ["JUMP_RATIO", "MOTION_STEPS", "last_pose_jump", "target_motion"]

#: ``steps="auto"``: a uniform motion whose last step in mean fold is more than this many
#: times its median step is folded again with adaptive steps.
JUMP_RATIO = 4.0


def last_pose_jump(motion: FoldingMotion) -> float:
    """The last step of a motion over its median step, in mean |fold angle| (0 when the
    motion has fewer than four poses or does not fold).

    Parameters
    ----------
    motion : FoldingMotion
        ``motion.metrics[k]["mean_abs_fold_angle_deg"]`` for every pose k.
    """
    fold = np.array([m["mean_abs_fold_angle_deg"] for m in motion.metrics], dtype=float)
    if len(fold) < 4:
        return 0.0
    step = np.abs(np.diff(fold))
    moving = step[step > 1e-9]
    if len(moving) == 0:
        return 0.0
    return float(step[-1] / np.median(moving))


def target_motion(pattern, mesh, settings: FoldSettings, steps: str = "auto", remesh=None,
                  progress=None):
    """Fold ``mesh`` for the plan (see the module docstring).

    Parameters
    ----------
    pattern : CreasePattern
    mesh : CreaseMesh
        The uniform mesh (the pilot's when remeshing).
    settings : FoldSettings
        The motion's settings; ``settings.adaptive`` is set from ``steps``.
    steps : {"auto", "uniform", "adaptive"}
    remesh : RemeshSettings, optional
        Remesh from the pilot motion's folded pose first
        (:func:`~stringfold.planner.mesh.adaptive.remeshed_motion`).
    progress : callable, optional
        ``progress(done, total, info)`` of the motion (a second pass is tagged
        ``"pass": "adaptive"``).

    Returns
    -------
    mesh : CreaseMesh
    motion : FoldingMotion
    remesh_record : RemeshRecord or None
    stepping : dict
        ``steps`` ("uniform" or "adaptive", what the motion used), ``asked`` (``steps``)
        and, with ``auto``, ``last_pose_jump`` of the uniform motion and ``why``.
    """
    if steps not in MOTION_STEPS:
        raise ValueError(f"steps={steps!r}: must be one of {', '.join(MOTION_STEPS)}")
    s = dataclasses.replace(settings, adaptive=steps == "adaptive")
    record = None
    if remesh is None:
        motion = fold_motion(mesh, s, progress)
    else:
        mesh, motion, record, _ = remeshed_motion(pattern, mesh, s, remesh, progress)
    stepping = {"steps": "adaptive" if s.adaptive else "uniform", "asked": steps}
    if steps != "auto":
        return mesh, motion, record, stepping
    jump = last_pose_jump(motion)
    stepping["last_pose_jump"] = round(jump, 3)
    if jump <= JUMP_RATIO:
        return mesh, motion, record, stepping
    why = (f"the uniform motion's last step was {jump:.1f} times its median step (it lagged "
           "its drive and caught up at the end): folded again with adaptive steps, "
           "converged at every pose")
    log.info("target motion: %s", why)
    tagged = None if progress is None else (
        lambda done, total, info: progress(done, total, {**info, "pass": "adaptive"}))
    # the same sheet (a remeshed one keeps the pilot's prism height: motion.settings has it)
    again = dataclasses.replace(motion.settings, adaptive=True)
    motion = fold_motion(mesh, again, tagged)
    stepping.update(steps="adaptive", why=why)
    return mesh, motion, record, stepping
