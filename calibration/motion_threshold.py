"""The position threshold of a tracking verdict, calibrated on the plan's own motion.

A fixed share of the sheet diagonal is blind where the folding moves little across the
view: measured on rendered sheets (camera 500 mm away, 25 degrees off the sheet's normal),
a flat sheet held against the half-folded pose leaves a largest residual of 1.0-1.6% of the
diagonal, under a 3% threshold, while the right pose leaves 0.07% (0.36% at the end of the
fold, where panels bend). How far the plan's own poses are apart, as this camera sees them,
is the scale that tells them apart:

``motion_residual(t, dt)``: the largest per-marker residual (mm, the tracker's measure)
that the plan's pose at ``t +- dt`` would show when fitted with the pose at ``t``, seen from
the fitted camera (the neighbour's markers placed by the rigid fit of their centres on the
fitted pose, projected through the camera, fitted as an observation would be); the smaller
of the two sides (the end of the plan has one).

The position threshold at ``t`` is :data:`MOTION_FRACTION` of that, kept within
``[floor_rel, cap_rel]`` of the diagonal (:func:`position_threshold_mm`): a sheet a quarter
of the fold progress away from where it should be (``dt`` = 0.25) is a deviation by
position too. Measured on the same views (the small pleat's plan): 0.55% at t = 0.5 (flat
sheet 1.60%), 1.0% at t = 1 (right pose 0.36%).
"""
from __future__ import annotations

import logging

import numpy as np

from stringfold.planner import rigid_fit

from .marker_detection import Observation
from .pose_fitting import fit_pose, viewing_rays

log = logging.getLogger(__name__)

__all__ = ["FLOOR_REL", "MOTION_FRACTION", "PROGRESS_TOLERANCE", "motion_residual_mm",
           "position_threshold_mm"]

#: Share of the neighbouring poses' residual that is the threshold.
MOTION_FRACTION = 0.5
#: Fold progress away from ``t`` whose pose must read as a deviation (default).
PROGRESS_TOLERANCE = 0.25
#: Lowest position threshold, over the diagonal (detection noise and the bending of
#: panels the rigid markers do not follow: 0.36% at the end of the pleat's fold).
FLOOR_REL = 0.005


def _seen_as(camera, R, t, corners_near: np.ndarray, centres_near: np.ndarray,
             corners_far: np.ndarray, centres_far: np.ndarray, ids: np.ndarray) -> Observation:
    """The observation the camera would make of the ``far`` pose's markers placed where the
    fitted ``near`` pose is (rigid fit of the centres), exact corners."""
    cam_centres = centres_near @ R.T + t
    Rf, tf = rigid_fit(centres_far, cam_centres)
    corners_cam = corners_far @ Rf.T + tf  # (k, 4, 3)
    px = camera.project(corners_cam.reshape(-1, 3)).reshape(-1, 4, 2)
    k = len(ids)
    return Observation(np.asarray(ids), px, corners_cam, corners_cam.mean(axis=1), np.zeros(k),
                       tuple(camera.image_size), [])


def motion_residual_mm(tracker, t: float, R: np.ndarray, tr: np.ndarray, rows: np.ndarray,
                       ids: np.ndarray, dt: float = PROGRESS_TOLERANCE,
                       measure: str = "max") -> float | None:
    """Largest (or RMS) residual the plan's pose at ``t +- dt`` shows against the pose at
    ``t``.

    Parameters
    ----------
    tracker : SheetTracker
        Its plan poses (``points_at``), camera and fit.
    t : float
        Fold progress of the pose compared against.
    R, tr : ndarray, shapes (3, 3), (3,)
        The fitted plan-to-camera motion at ``t``.
    rows : ndarray, shape (k,)
        Layout rows of the markers seen; ``ids`` their ids.
    dt : float
        Fold progress to the neighbouring poses.
    measure : {"max", "rms"}
        Of the per-marker residuals.

    Returns
    -------
    float or None
        mm, the smaller side's; None when neither side is inside the plan's poses.
    """
    T = tracker.pose_t
    centres, corners = tracker.points_at(t)
    out = []
    for other in (t - dt, t + dt):
        if not T[0] - 1e-9 <= other <= T[-1] + 1e-9:
            continue
        c2, k2 = tracker.points_at(other)
        obs = _seen_as(tracker.camera, R, tr, corners[rows], centres[rows], k2[rows], c2[rows],
                       ids)
        rays = viewing_rays(obs.corners_px, tracker.camera)
        _, _, res, _ = fit_pose(centres[rows], corners[rows], obs, tracker.camera, rays,
                                tracker.fit, tracker.robust_px, (R, tr))
        out.append(float(res.max() if measure == "max" else np.sqrt(np.mean(res ** 2))))
    return min(out) if out else None


def position_threshold_mm(motion_mm: float | None, diagonal_mm: float, cap_rel: float,
                          floor_rel: float = FLOOR_REL,
                          fraction: float = MOTION_FRACTION) -> float:
    """``fraction * motion_mm`` within ``[floor_rel, cap_rel] * diagonal_mm`` (mm); the cap
    alone without a motion scale (a plan of one pose) or with a cap below the floor."""
    cap = cap_rel * diagonal_mm
    if motion_mm is None:
        return cap
    return float(min(cap, max(floor_rel * diagonal_mm, fraction * motion_mm)))
