"""Getting a drive step's pose back within the strain limit (issue 13 item 6).

:func:`recover_strain` iterates at the step's drive from a pose that stretched the sheet
beyond ``max_strain``: the uniform drive's one Gauss-Newton iteration per step lags, and
the lag, not the drive, is what stretches the sheet.
"""
from __future__ import annotations

import logging
from typing import TYPE_CHECKING

from ..sim.contact import contact_step
from ..sim.primo import RigidState

if TYPE_CHECKING:
    from .drive import DriveContext

log = logging.getLogger(__name__)

__all__ = ["recover_strain"]


def recover_strain(ctx: DriveContext, state: RigidState) -> RigidState:
    """Gauss-Newton iterations at the current drive from a pose stretched beyond the strain
    limit, until its strain is below ``recover_strain`` of the limit (or after
    ``recover_iterations``, or when a step is refused). Returns the last state: the caller's
    check decides whether it may join the motion.

    The one iteration per drive step of :func:`~stringfold.planner.motion.drive.fixed_drive` lags the drive, and the lag is
    what stretches the sheet: builtin:sphere-strip, driven without a strain limit, peaked at
    1.36% strain at a 58-degree drive (mean fold 35 deg) and ended converged at 0.42%.
    """
    s = ctx.settings
    goal = getattr(s, "recover_strain", 0.75) * s.max_strain
    # longer steps along the soft modes, as in the final iterations
    kept, ctx.newton.extrapolate = ctx.newton.extrapolate, s.extrapolate
    try:
        for _ in range(getattr(s, "recover_iterations", 12)):
            res, _ = contact_step(ctx.model, state, ctx.pin, ctx.contact, newton=ctx.newton)
            if not res.accepted:
                break
            state = res.state
            why = ctx.check(state)
            if why is None and ctx.last_strain <= goal:
                break
            if why in ("diverged", "time"):
                break
    finally:
        ctx.newton.extrapolate = kept
    log.debug("strain recovery: %.3g%% at the end", 100 * getattr(ctx, "last_strain", 0.0))
    return state
