"""Adaptive drive steps with one Gauss-Newton corrector per step (issue 13 item 1).

The continuation variant of :func:`~stringfold.planner.motion.drive.adaptive_drive` that
does not converge at every drive: see :func:`tracking_drive`.
"""
from __future__ import annotations

import logging
import math

import numpy as np

from ..sim.contact import contact_step
from ..sim.primo import RigidState
from .drive import DriveContext, DriveOutcome, contact_cap, refuse_pose, predicted_start, track_stall

log = logging.getLogger(__name__)

__all__ = ["tracking_drive"]


def tracking_drive(ctx: DriveContext, top: float, breakpoints: np.ndarray,
                   progress=None) -> DriveOutcome:
    """Continuation in the drive up to ``top`` (rad) with one Gauss-Newton corrector per
    step and an adaptive step, landing on every drive of ``breakpoints`` (rad, increasing).

    Each drive starts from the secant predictor (:func:`predict`, where it lowers the
    energy and does not penetrate) and takes one contact-guarded iteration, as the
    paper's stepping does. The corrector's size measures the predictor's error: the
    largest change it makes to a fold angle over ``step_tol_deg`` and to a vertex over
    ``step_tol_pos`` of the diagonal, whichever is larger (``err``). A step with
    ``err > 1`` is retried from the previous pose with half the step (never below
    ``step_deg``); after an accepted one the step is scaled by ``0.9 / sqrt(err)`` (the
    secant predictor's error grows with the square of the step), by at most 1.5, up to
    ``max_step_deg``. A step whose pose would pass the strain limit or is not finite is
    retried with half the step before the motion stops. While the barrier is in force,
    or the clearance is within reach of the next step (:func:`contact_cap`), the step is
    the smallest and there is no predictor. (Converging at every drive instead,
    :func:`adaptive_drive`, took 5 iterations per drive step on wavy pleats.)
    """
    s = ctx.settings
    h_min = math.radians(s.step_deg)
    h_max = max(math.radians(s.max_step_deg), h_min)
    tol_rad, tol_mm = math.radians(s.step_tol_deg), s.step_tol_pos * ctx.diagonal
    model = ctx.model
    h = h_min
    state = RigidState.identity(model.n_faces)
    out = DriveOutcome([(0.0, state)])
    drive, refused, best = 0.0, 0, (0.0, 0)
    previous, prev_drive = None, 0.0
    touching = False
    bps = [b for b in np.asarray(breakpoints, dtype=float) if 0 < b < top - 1e-12] + [top]
    smallest = lambda: h <= h_min * (1 + 1e-9)  # noqa: E731
    while drive < top - 1e-12:
        nxt_bp = next(b for b in bps if b > drive + 1e-12)
        nxt = min(drive + h, nxt_bp)
        if nxt_bp - nxt < 0.25 * h_min:  # no sliver of a step before a pose
            nxt = nxt_bp
        ctx.set_drive(nxt)
        ratio = (nxt - drive) / (drive - prev_drive) if previous is not None else 0.0
        start = predicted_start(ctx, state, previous, ratio) if s.predictor and not touching else state
        res, n_pairs = contact_step(model, start, ctx.pin, ctx.contact, newton=ctx.newton)
        if not res.accepted:
            if not smallest():
                h = max(0.5 * h, h_min)
                continue
            refused += 1
            drive = nxt
            if refused >= 3:
                out.end, out.drive = "locked", drive
                return out
            continue
        refused = 0
        new = res.state
        why = ctx.check(new)
        if why in ("strain", "diverged") and not smallest():
            h = max(0.5 * h, h_min)  # back off before stopping
            continue
        turned = float(np.abs(model.fold_angles(new) - model.fold_angles(start)).max())
        moved = float(np.abs(model.vertex_positions(new) - model.vertex_positions(start)).max())
        err = max(turned / tol_rad, moved / tol_mm) if np.isfinite(turned + moved) else math.inf
        log.debug("drive %.2f deg step %.2f: corrector %.3f deg %.4f mm (err %.2f), %d halvings",
                  math.degrees(nxt), math.degrees(nxt - drive), math.degrees(turned), moved, err,
                  res.halvings)
        if err > 1 and not smallest() and why is None:
            h = max(0.5 * h, h_min)
            continue
        if refuse_pose(ctx, out, new, nxt):
            return out
        step_taken = nxt - drive
        previous, prev_drive = state, drive
        drive, state = nxt, new
        out.history.append((drive, state))
        best, stalled, folded = track_stall(ctx, out, state, drive, step_taken, n_pairs > 0, best)
        if stalled:
            out.end, out.drive, out.folded = "stalled", drive, folded
            return out
        touching = n_pairs > 0
        if touching:
            h = h_min
        elif nxt < nxt_bp - 1e-12 or step_taken >= 0.5 * h:  # a step cut short by a pose says little
            grow = 1.5 if err <= 0.9 / 1.5 ** 2 else 0.9 / math.sqrt(max(err, 1e-12))
            h = min(max(h * min(grow, 1.5), h_min), h_max)
        h, near = contact_cap(ctx, previous, state, step_taken, h, h_min)
        touching = touching or near
        if progress is not None:
            progress(int(round(math.degrees(drive))), int(round(math.degrees(top))),
                     {"drive_deg": math.degrees(drive), "fold_deg": math.degrees(folded),
                      "contacts": n_pairs})
    return out
