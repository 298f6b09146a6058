"""What the drive stepping of the target motion works on (:class:`DriveContext`), what it
returns (:class:`DriveOutcome`) and the check of every new pose (:func:`refuse_pose`);
the stepping schemes are in :mod:`~stringfold.planner.motion.drive`."""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..sim.contact import ContactGuard
from ..sim.newton import ModifiedNewton
from ..sim.primo import PrismModel, RigidState

__all__ = ["DriveContext", "DriveOutcome", "refuse_pose"]


@dataclass
class DriveContext:
    """What the stepping needs of the motion being computed.

    Attributes
    ----------
    model : PrismModel
    pin : int
    contact : ContactGuard or None
    newton : ModifiedNewton
    sign, mag : (e_inner,) float
        Direction and target magnitude (rad) of every interior edge's drive.
    folds : (e_inner,) bool
        Interior edges on folding creases.
    diagonal : float
        The flat sheet's diagonal (mm).
    settings : FoldSettings
    """

    model: PrismModel
    pin: int
    contact: ContactGuard | None
    newton: ModifiedNewton
    sign: np.ndarray
    mag: np.ndarray
    folds: np.ndarray
    diagonal: float
    settings: object
    edges: np.ndarray | None = None      # (e, 2) mesh edges, for the strain check
    deadline: float | None = None        # time.perf_counter() value that ends the motion

    def check(self, state: RigidState) -> str | None:
        """Why ``state`` may not join the motion: "diverged" (values not finite),
        "strain" (an edge stretched beyond ``settings.max_strain``), "time" (past the
        deadline); None when it may."""
        why = self.shape_check(state)
        if why is not None:
            return why
        if self.deadline is not None and time.perf_counter() > self.deadline:
            return "time"
        return None

    def shape_check(self, state: RigidState) -> str | None:
        """:meth:`check` but for the time (remembered for the last state checked: a
        drive step checks its new pose more than once, the first time while its
        penetration test runs)."""
        last = getattr(self, "_checked", None)
        if last is not None and last[0] is state.R and last[1] is state.t:
            self.last_strain = last[3]
            return last[2]
        why = None
        if not (np.isfinite(state.R).all() and np.isfinite(state.t).all()):
            why = "diverged"
        elif self.edges is not None and self.settings.max_strain is not None:
            V = self.model.vertex_positions(state)
            e = self.edges
            if not hasattr(self, "_rest_lengths"):
                rest = self.model.vertices
                self._rest_lengths = np.linalg.norm(rest[e[:, 1]] - rest[e[:, 0]], axis=1)
            if not np.isfinite(V).all():
                why = "diverged"
            else:
                now = np.linalg.norm(V[e[:, 1]] - V[e[:, 0]], axis=1)
                self.last_strain = float(np.abs(now / self._rest_lengths - 1).max())
                why = "strain" if self.last_strain > self.settings.max_strain else None
        self._checked = (state.R, state.t, why, getattr(self, "last_strain", 0.0))
        return why

    @property
    def centres(self) -> np.ndarray:
        """(f, 3) float: the faces' flat centroids."""
        if not hasattr(self, "_centres"):
            self._centres = self.model.vertices[self.model.faces].mean(axis=1)
        return self._centres

    follow: bool = False                 # creases follow the sheet (see ``set_drive``)

    def set_drive(self, drive: float, state: RigidState | None = None) -> None:
        """Drive angles of every interior edge at ``drive`` (rad): each crease at
        ``min(target, drive)`` (``settings.drive == "equal"``, the paper's), or at the
        same fraction ``drive / top`` of its target (``"proportional"``, the default),
        ``top`` the largest target. While ``follow`` (and given the current ``state``),
        no edge is driven more than ``settings.follow_lead_deg`` beyond the angle it has
        folded to: creases that the sheet cannot fold at the drive's rate follow it
        instead of stretching it."""
        if getattr(self.settings, "drive", "equal") == "proportional":
            top = float(self.mag.max()) if len(self.mag) else 0.0
            mag = self.mag * (min(drive / top, 1.0) if top > 0 else 0.0)
        else:
            mag = np.minimum(self.mag, drive)
        if self.follow and state is not None:
            folded = np.maximum(self.sign * self.model.fold_angles(state), 0.0)
            mag = np.minimum(mag, folded + math.radians(getattr(self.settings, "follow_lead_deg", 2.0)))
        self.model.alpha = self.sign * mag

    def folded(self, state: RigidState) -> float:
        """Mean |fold angle| over the folding creases' edges (rad; remembered for the last
        state asked about)."""
        last = getattr(self, "_folded", None)
        if last is None or last[0] is not state.R or last[1] is not state.t:
            last = (state.R, state.t, float(np.abs(self.model.fold_angles(state)[self.folds]).mean()))
            self._folded = last
        return last[2]


@dataclass
class DriveOutcome:
    """The poses stepped through and why the stepping ended.

    ``end`` is "done", "locked" (every step refused), "stalled" (in contact without fold
    progress), "strain" (the next pose would pass the strain limit), "diverged" (values
    not finite) or "time" (past the time limit; that pose is kept); ``drive`` the drive
    then (rad), ``folded`` the mean fold (rad), ``strain`` the offending strain.
    """

    history: list
    end: str = "done"
    drive: float = 0.0
    folded: float = 0.0
    strain: float = 0.0
    follow_from: float | None = None     # drive (rad) from which the creases followed the sheet


def refuse_pose(ctx: DriveContext, out: DriveOutcome, state: RigidState, drive: float) -> bool:
    """Check a new pose; on a problem record it in ``out`` and say so (a pose past the
    time limit is kept, the others are not)."""
    why = ctx.check(state)
    if why is None:
        return False
    if why == "time":
        out.history.append((drive, state))
    out.end, out.drive = why, drive
    out.strain = getattr(ctx, "last_strain", 0.0)
    out.folded = ctx.folded(state) if why != "diverged" else 0.0
    return True
