"""Stepping the drive angle of the target motion (issue 13 items 1 and 5).

Two schemes over the same contact-guarded Gauss-Newton iterations
(:func:`~stringfold.planner.sim.contact.contact_step`):

* :func:`fixed_drive`, the paper's uniform stepping: one iteration per ``step_deg``;
* :func:`adaptive_drive`, continuation in the drive: at every drive the iterations run
  until they converge (:func:`converge`), and the next drive step grows while that takes
  few iterations, shrinks (down to ``step_deg``) when it takes many or fails, and is the
  smallest while parts of the sheet are within the barrier's reach. Steps never cross a
  reported pose's drive, so poses are at the requested fold progress.

Convergence is judged on what the motion reports, not on an energy tolerance: an
iteration that moves no fold angle by more than ``tol_deg`` and no vertex by more than
``tol_pos`` of the sheet diagonal ends the iterations at a drive.
"""
from __future__ import annotations

import logging
import math

import numpy as np

from ..sim.collision import min_clearance
from ..sim.contact import contact_step
from ..sim.primo import RigidState, helical_update
from .drive_context import DriveContext, DriveOutcome, refuse_pose
from .recovery import recover_strain

log = logging.getLogger(__name__)

__all__ = ["DriveContext", "DriveOutcome", "adaptive_drive", "contact_cap", "converge", "fixed_drive",
           "lookahead", "predict", "predicted_start", "refuse_pose", "track_stall"]


def converge(ctx: DriveContext, state: RigidState, tol_deg: float, tol_pos: float,
             max_iterations: int, patience: int = 8):
    """Iterate at the current drive until an iteration moves no fold angle by more than
    ``tol_deg`` (degrees) and no vertex by more than ``tol_pos`` of the diagonal, or until
    ``patience`` iterations in a row with barrier pairs in force did not shrink the change
    by a tenth (stagnation, which contact causes; without contact a slowly shrinking change
    goes on to ``max_iterations``: wavy pleats at 20k faces stagnated after 9 final
    iterations 59 times the tolerance away, at a mean fold of 81.5 deg).

    Returns
    -------
    state : RigidState
    iterations : int
        Accepted iterations.
    converged : bool
    contacts : int
        Barrier pairs in force at the last iteration.
    """
    model = ctx.model
    a0 = model.fold_angles(state)
    V0 = model.vertex_positions(state)
    tol_rad, tol_mm = math.radians(tol_deg), tol_pos * ctx.diagonal
    done, n_pairs = 0, 0
    best, since = math.inf, 0
    for _ in range(max_iterations):
        # the next iteration's system and barrier search while the trial's test runs
        ctx.newton.lookahead = lookahead(ctx, None)
        try:
            res, n_pairs = contact_step(model, state, ctx.pin, ctx.contact, newton=ctx.newton)
        finally:
            ctx.newton.lookahead = None
        if not res.accepted:
            log.debug("converge: step refused after %d iterations", done)
            return state, done, False, n_pairs
        state = res.state
        done += 1
        a1 = model.fold_angles(state)
        V1 = model.vertex_positions(state)
        moved = float(np.abs(V1 - V0).max())
        turned = float(np.abs(a1 - a0).max())
        # (a stale factor's short step proves nothing: only a fresh one may end it)
        if turned < tol_rad and moved < tol_mm and ctx.newton.last_fresh:
            log.debug("converge: converged after %d iterations", done)
            return state, done, True, n_pairs
        # Stagnation: in contact the barrier's pairs change from iteration to iteration
        # and the changes cycle instead of falling; ``patience`` iterations without a
        # tenth less change than the best end the iterations (not converged).
        size = max(turned / tol_rad, moved / tol_mm)
        if size < 0.9 * best:
            best, since = size, 0
        elif n_pairs > 0:  # only contact cycles: slow progress without it is progress
            since += 1
            if since >= patience:
                log.debug("converge: stagnated after %d iterations (change %.3g of the tolerance)",
                          done, size)
                return state, done, False, n_pairs
        a0, V0 = a1, V1
    return state, done, False, n_pairs


def predict(state: RigidState, previous: RigidState, ratio: float, centres: np.ndarray) -> RigidState:
    """The secant predictor of continuation: every face turned on by ``ratio`` times its
    rotation from ``previous`` to ``state`` (about the same axis) and its centre (``centres``,
    (f, 3) flat) carried on along its last displacement."""
    Rr = state.R @ previous.R.transpose(0, 2, 1)
    w = 0.5 * np.stack([Rr[:, 2, 1] - Rr[:, 1, 2], Rr[:, 0, 2] - Rr[:, 2, 0],
                        Rr[:, 1, 0] - Rr[:, 0, 1]], axis=1)
    sin = np.linalg.norm(w, axis=1)
    cos = 0.5 * (np.trace(Rr, axis1=1, axis2=2) - 1)
    ang = np.arctan2(sin, cos)
    axis = w / np.where(sin > 1e-15, sin, 1.0)[:, None]
    turn = helical_update(RigidState.identity(len(ang)), np.concatenate(
        [ratio * ang[:, None] * axis, np.zeros_like(axis)], axis=1))
    R = turn.R @ state.R
    c_now = np.einsum("kij,kj->ki", state.R, centres) + state.t
    c_before = np.einsum("kij,kj->ki", previous.R, centres) + previous.t
    c_next = c_now + ratio * (c_now - c_before)
    return RigidState(R, c_next - np.einsum("kij,kj->ki", R, centres))


def predicted_start(ctx: DriveContext, state: RigidState, previous, ratio: float) -> RigidState:
    """The predicted state where it is better than ``state`` at the current drive and does
    not penetrate, else ``state``."""
    if previous is None or ratio <= 0:
        return state
    guess = predict(state, previous, ratio, ctx.centres)
    if not ctx.model.energy(guess) < ctx.model.energy(state):
        return state
    if ctx.contact is not None and ctx.contact.penetrates(guess):
        return state
    return guess


def contact_cap(ctx: DriveContext, previous: RigidState, state: RigidState, taken: float,
                 h: float, h_min: float) -> tuple[float, bool]:
    """The next drive step kept short of contact: vertices moved by ``moved`` over the last
    step ``taken``; the next one (moving them about ``moved h / taken``) may use at most
    half of the clearance beyond the barrier's reach. Returns the step and whether the
    sheet is within that reach (the smallest step then)."""
    if ctx.contact is None:
        return h, False
    g = ctx.contact
    V1 = ctx.model.vertex_positions(state)
    moved = float(np.abs(V1 - ctx.model.vertex_positions(previous)).max())
    # Only a clearance below ``2 dhat`` plus twice the next step's movement can cap the
    # step, so the search goes no further (the neighbourhood-wide search cost 0.2 s per
    # step at 5k faces).
    reach = 2 * g.dhat + (2 * moved * h / taken if taken > 0 else 0.0)
    gap = min_clearance(V1, g.mesh.faces, g.mesh.vertices, g.exclude, reach)
    room = gap - 2 * g.dhat
    if room <= 0:
        return h_min, True
    if moved > 0 and math.isfinite(gap):
        h = min(h, taken * 0.5 * room / moved)
    return max(h, h_min), False


def track_stall(ctx, outcome, state, drive, h, in_contact, best):
    """Fold progress bookkeeping; returns (best, stalled?)."""
    folded = ctx.folded(state)
    if folded > best[0] + 0.05 * h:
        return (folded, 0), False, folded
    if in_contact:
        best = (best[0], best[1] + 1)
        return best, best[1] >= ctx.settings.stall_steps, folded
    return best, False, folded


def lookahead(ctx: DriveContext, drive: float):
    """A :attr:`ModifiedNewton.lookahead <stringfold.planner.sim.newton.ModifiedNewton.lookahead>`
    for the step to ``drive`` (rad; None: the next iteration at the current drive) from the
    trial being tested: its barrier search starts in the background and its system is
    assembled, the model's drive left as it was."""
    model, newton = ctx.model, ctx.newton

    def ahead(trial: RigidState):
        if ctx.contact is not None:
            ctx.contact.prefetch(trial)
        saved = model.alpha
        try:
            if drive is not None:
                ctx.set_drive(drive, trial)
            return newton.system_ahead(trial)
        finally:
            model.alpha = saved
            ctx.shape_check(trial)  # the trial's strain and fold, while its test runs
            ctx.folded(trial)

    return ahead


def fixed_drive(ctx: DriveContext, top: float, progress=None) -> DriveOutcome:
    """The paper's stepping: one Gauss-Newton iteration per ``step_deg`` up to ``top``."""
    step = math.radians(ctx.settings.step_deg)
    n_steps = int(math.ceil(top / step - 1e-9)) if top > 0 else 0
    state = RigidState.identity(ctx.model.n_faces)
    out = DriveOutcome([(0.0, state)])
    refused, best = 0, (0.0, 0)
    previous, prev_drive, drive_now, n_pairs = None, 0.0, 0.0, 0
    use_predictor = getattr(ctx.settings, "fixed_predictor", False)
    follow_from, flat, recoveries = None, (0.0, 0), 0
    for k in range(1, n_steps + 1):
        drive = min(k * step, top)
        ctx.set_drive(drive, state)
        start = state
        if use_predictor and previous is not None and n_pairs == 0:
            start = predicted_start(ctx, state, previous, (drive - drive_now) / (drive_now - prev_drive))
        # while the trial's penetration test runs, the next step's system and barrier search
        ctx.newton.lookahead = lookahead(ctx, min((k + 1) * step, top)) if k < n_steps else None
        try:
            res, n_pairs = contact_step(ctx.model, start, ctx.pin, ctx.contact, newton=ctx.newton)
        finally:
            ctx.newton.lookahead = None
        if not res.accepted:
            refused += 1
            if refused >= 3:
                out.end, out.drive = "locked", drive
                return out
            continue
        refused = 0
        new = res.state
        budget = not ctx.follow or recoveries < 2 * getattr(ctx.settings, "follow_after", 3)
        if budget and ctx.check(new) == "strain":
            # One iteration per step lags the drive; the lag stretches the sheet. Iterate
            # at this drive until the strain is back well within the limit (while the
            # creases follow, a few more times only: each costs up to a dozen iterations).
            new = recover_strain(ctx, new)
            recoveries += 1
            again = recoveries >= getattr(ctx.settings, "follow_after", 3)
            if ((again or ctx.check(new) == "strain") and not ctx.follow
                    and getattr(ctx.settings, "follow_lead_deg", 0.0) > 0):
                # The creases cannot all fold at the drive's rate: from here they follow
                # the sheet (rigidly foldable patterns fold at rates of their own).
                ctx.follow, follow_from = True, drive
                log.info("creases follow the sheet from a drive of %.1f deg", math.degrees(drive))
                ctx.set_drive(drive, state)
                res, n_pairs = contact_step(ctx.model, state, ctx.pin, ctx.contact, newton=ctx.newton)
                new = res.state if res.accepted else state
                if ctx.check(new) == "strain":
                    new = recover_strain(ctx, new)
        if refuse_pose(ctx, out, new, drive):
            return out
        previous, prev_drive = state, drive_now
        state, drive_now = new, drive
        out.history.append((drive, state))
        best, stalled, folded = track_stall(ctx, out, state, drive, step, n_pairs > 0, best)
        if stalled:
            out.end, out.drive, out.folded = "stalled", drive, folded
            return out
        if ctx.follow:
            # following creases that stopped folding: the sheet cannot fold further
            flat = (folded, 0) if folded > flat[0] + 0.01 * step else (flat[0], flat[1] + 1)
            if flat[1] >= ctx.settings.stall_steps:
                out.end, out.drive, out.folded = "strain", drive, folded
                out.strain = getattr(ctx, "last_strain", 0.0)
                out.follow_from = follow_from
                return out
        out.follow_from = follow_from
        if progress is not None:
            progress(k, n_steps, {"drive_deg": math.degrees(drive), "fold_deg": math.degrees(folded),
                                  "contacts": n_pairs})
    return out


def adaptive_drive(ctx: DriveContext, top: float, breakpoints: np.ndarray,
                   progress=None) -> DriveOutcome:
    """Continuation in the drive up to ``top`` (rad), landing on every drive of
    ``breakpoints`` (rad, increasing).

    The step starts at and never goes below ``step_deg``, and grows by half while a drive
    converges within ``fast_iterations`` and no barrier is in force, up to
    ``max_step_deg``; a drive that does not converge within ``step_iterations`` is
    retried from the previous pose with half the step. While the barrier is in force the
    step is the smallest and one iteration follows each (as in :func:`fixed_drive`). At the
    smallest step a drive that converges only partly is kept (the next drive continues
    from it) and one whose every iteration is refused counts towards a lock. Each drive
    starts from the secant predictor (:func:`predict`) where that lowers the energy and
    does not penetrate.
    """
    s = ctx.settings
    h_min, h_max = math.radians(s.step_deg), max(math.radians(s.max_step_deg), math.radians(s.step_deg))
    h = h_min
    state = RigidState.identity(ctx.model.n_faces)
    out = DriveOutcome([(0.0, state)])
    drive, refused, best = 0.0, 0, (0.0, 0)
    previous, prev_drive = None, 0.0
    touching = False
    bps = [b for b in np.asarray(breakpoints, dtype=float) if 0 < b < top - 1e-12] + [top]
    while drive < top - 1e-12:
        nxt_bp = next(b for b in bps if b > drive + 1e-12)
        nxt = min(drive + h, nxt_bp)
        if nxt_bp - nxt < 0.25 * h_min:  # no sliver of a step before a pose
            nxt = nxt_bp
        ctx.set_drive(nxt)
        ratio = (nxt - drive) / (drive - prev_drive) if previous is not None else 0.0
        start = predicted_start(ctx, state, previous, ratio) if s.predictor and not touching else state
        # In contact the smallest steps track the drive with one iteration each (the
        # paper's stepping): converging there would cost many iterations per degree.
        tracking = touching and h <= h_min * (1 + 1e-9)
        new, its, ok, n_pairs = converge(ctx, start, s.step_tol_deg, s.step_tol_pos,
                                         1 if tracking else s.step_iterations)
        if not ok and not tracking and h > h_min * (1 + 1e-9):
            h = max(0.5 * h, h_min)
            continue
        if its == 0:
            refused += 1
            drive = nxt
            if refused >= 3:
                out.end, out.drive = "locked", drive
                return out
            continue
        refused = 0
        why = ctx.check(new)
        if why in ("strain", "diverged") and h > h_min * (1 + 1e-9):
            h = max(0.5 * h, h_min)  # back off before stopping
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
        elif ok and its <= s.fast_iterations:
            h = min(1.5 * h, h_max)
        h, near = contact_cap(ctx, previous, state, step_taken, h, h_min)
        touching = touching or near
        if progress is not None:
            progress(int(round(math.degrees(drive))), int(round(math.degrees(top))),
                     {"drive_deg": math.degrees(drive), "fold_deg": math.degrees(folded),
                      "contacts": n_pairs})
    return out

