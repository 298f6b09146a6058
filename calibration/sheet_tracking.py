"""Track the folding sheet with a calibrated camera: where is it along the plan?

:class:`SheetTracker` holds the markers each target pose of the plan implies (each marker
carried by the barycentric map of its face, precomputed for every pose: centres (p, m, 3),
corners (p, m, 4, 3), mm). :meth:`SheetTracker.observe` finds the markers in an image
(:class:`~calibration.marker_detection.MarkerDetector`); :meth:`SheetTracker.match` fits
every target pose to them (:func:`~calibration.pose_fitting.fit_pose`: rigid fit, then
with ``fit="reprojection"`` a robust refinement on every corner), takes the pose of least
objective, then refines the fold progress between neighbouring poses with the markers
interpolated linearly. :meth:`SheetTracker.compare_to` gives the residual against the pose
at a given fold progress (is the sheet where the schedule says it should be now?).

Residuals are in mm and over the flat sheet's diagonal (the plan's validation measures in
the same unit). A result is flagged ``deviation`` by position when the chosen measure
(default the largest residual, like the plan's Hausdorff check) exceeds the position
threshold: for :meth:`SheetTracker.compare_to` (is the sheet where it should be at t?)
calibrated on the plan's own motion around t (:mod:`calibration.motion_threshold`: half
the residual the plan's pose ``progress_tolerance`` away would show from this camera, at
most ``threshold_rel``), for :meth:`SheetTracker.match` (is the sheet on the plan's path at
all?) ``threshold_rel`` (default 3% of the diagonal: a sheet the threads fold follows its
target within the plan's validation tolerance, not exactly); and by tilt when a marker's plane as seen (its own PnP pose, well determined even
where its depth is not) is turned more than ``angle_threshold_deg`` (default 10 degrees)
from where the fitted pose puts it (:func:`~calibration.pose_fitting.tilt_angles`). The
angle covers the positional residual's blind spot: measured on rendered sheets (camera
500 mm away), comparing a pose at t = 0.6 with the flat sheet leaves only 1.7-1.9% of
positional residual but 26-34 degrees of marker tilt; the right pose gives under 2 degrees.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from .camera_model import CameraModel
from .errors import CalibrationError, TrackingError
from .marker_detection import MarkerDetector, Observation
from .marker_layout import MarkerLayout, marker_points
from .motion_threshold import PROGRESS_TOLERANCE, motion_residual_mm, position_threshold_mm
from .pose_fitting import FITS, fit_pose, rms, tilt_angles, viewing_rays

__all__ = ["SheetTracker", "TrackResult"]

log = logging.getLogger(__name__)


@dataclass
class TrackResult:
    """The sheet against the plan.

    Attributes
    ----------
    t_est : float
        Fold progress of the best-fitting pose (for :meth:`SheetTracker.compare_to`, the
        progress asked about).
    rms_mm, max_mm : float
        RMS and largest per-marker residual after the rigid fit, mm (see
        :mod:`calibration.pose_fitting` for the two fits).
    rms_rel, max_rel : float
        The same over the sheet diagonal.
    diagonal_mm : float
        The flat sheet's diagonal, mm.
    threshold_rel : float
        Deviation threshold over the diagonal.
    measure : str
        ``"max"`` or ``"rms"``: which residual the threshold applies to.
    deviation : bool
        The measure exceeds the threshold.
    ids_matched : ndarray, shape (k,)
        Marker ids used.
    ids_missing : ndarray, shape (m - k,)
        Layout markers not seen.
    residuals_mm : ndarray, shape (k,)
        Per matched marker, mm.
    R, t : ndarray, shapes (3, 3), (3,)
        Plan frame to camera frame (``x_cam = R x_plan + t``, mm).
    pose_t : ndarray, shape (p,)
        Fold progress of the plan's target poses.
    pose_rms_mm : ndarray, shape (p,)
        RMS residual against every target pose, mm (empty for ``compare_to``).
    mode : str
        ``"match"`` or ``"compare"``.
    fit : str
        ``"reprojection"`` or ``"kabsch"``.
    normal_deg : ndarray, shape (k,)
        Per matched marker, the angle between its plane as seen (its own PnP pose) and as
        the fitted pose puts it, degrees: what the positional residual cannot see along the
        viewing rays (measured on rendered sheets: under 2 degrees at the right pose, 9-12
        at a pose 0.2 of fold progress away, 13-50 against the flat sheet).
    angle_threshold_deg : float
        ``deviation`` is also set when the largest ``normal_deg`` exceeds this.
    position_threshold_mm : float
        The position threshold, mm: for ``"compare"`` calibrated on the plan's motion at
        ``t_est`` (:mod:`calibration.motion_threshold`), at most ``threshold_rel`` of the
        diagonal; for ``"match"`` that.
    by_position, by_tilt : bool
        Which checks found the deviation (``deviation`` is either).
    ids_position, ids_tilt : ndarray, shape (j,)
        The markers beyond each threshold (residual above the position threshold, tilt
        above ``angle_threshold_deg``).
    t_fitted : float or None
        For ``"compare"``, the fold progress the sheet fits best when the caller also ran
        :meth:`SheetTracker.match` (``t_est`` is the progress asked about); for ``"match"``
        ``t_est`` itself.
    """

    t_est: float
    rms_mm: float
    max_mm: float
    rms_rel: float
    max_rel: float
    diagonal_mm: float
    threshold_rel: float
    measure: str
    deviation: bool
    ids_matched: np.ndarray
    ids_missing: np.ndarray
    residuals_mm: np.ndarray
    R: np.ndarray
    t: np.ndarray
    pose_t: np.ndarray
    pose_rms_mm: np.ndarray
    mode: str = "match"
    fit: str = "reprojection"
    normal_deg: np.ndarray = field(default_factory=lambda: np.zeros(0))
    angle_threshold_deg: float = 10.0
    position_threshold_mm: float = float("nan")
    by_position: bool = False
    by_tilt: bool = False
    ids_position: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    ids_tilt: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    t_fitted: float | None = None

    @property
    def position_threshold_rel(self) -> float:
        return self.position_threshold_mm / self.diagonal_mm

    def checks(self) -> tuple[str, str]:
        """The position and the tilt check in words: ``("max 1.50% of the diagonal >
        0.50%", "markers tilted up to 27.6 deg > 10 deg")`` (``<=`` when passed)."""
        value = self.max_rel if self.measure == "max" else self.rms_rel
        position = (f"{self.measure} {100 * value:.2f}% of the diagonal "
                    f"{'>' if self.by_position else '<='} "
                    f"{100 * self.position_threshold_rel:.2f}%")
        tilt = (f"markers tilted up to {self.normal_deg_max:.1f} deg "
                f"{'>' if self.by_tilt else '<='} {self.angle_threshold_deg:g} deg")
        return position, tilt

    def reasons(self) -> str:
        """Which checks found the deviation, with their markers (empty when none):
        ``"by position (max ...: markers 3, 7) and by tilt (...: marker 3)"``."""
        position, tilt = self.checks()
        why = []
        if self.by_position:
            why.append(f"by position ({position}: {_ids_text(self.ids_position)})")
        if self.by_tilt:
            why.append(f"by tilt ({tilt}: {_ids_text(self.ids_tilt)})")
        return " and ".join(why)

    @property
    def normal_deg_max(self) -> float:
        return float(self.normal_deg.max()) if len(self.normal_deg) else 0.0

    @property
    def matched(self) -> int:
        return len(self.ids_matched)

    def to_dict(self) -> dict:
        return {"units": {"*_mm": "mm", "*_rel": "fraction of the sheet diagonal",
                          "t": "mm, plan frame to camera frame"},
                "mode": self.mode, "fit": self.fit, "t_est": float(self.t_est),
                "rms_mm": float(self.rms_mm),
                "max_mm": float(self.max_mm), "rms_rel": float(self.rms_rel),
                "max_rel": float(self.max_rel), "diagonal_mm": float(self.diagonal_mm),
                "threshold_rel": float(self.threshold_rel), "measure": self.measure,
                "deviation": bool(self.deviation), "matched": self.matched,
                "ids_matched": self.ids_matched.tolist(),
                "ids_missing": self.ids_missing.tolist(),
                "residuals_mm": self.residuals_mm.round(4).tolist(),
                "R": self.R.round(9).tolist(), "t": self.t.round(6).tolist(),
                "pose_t": self.pose_t.round(6).tolist(),
                "pose_rms_mm": self.pose_rms_mm.round(4).tolist(),
                "normal_deg": self.normal_deg.round(3).tolist(),
                "normal_deg_max": round(self.normal_deg_max, 3),
                "angle_threshold_deg": float(self.angle_threshold_deg),
                "position_threshold_mm": round(float(self.position_threshold_mm), 4),
                "position_threshold_rel": round(float(self.position_threshold_rel), 6),
                "by_position": bool(self.by_position), "by_tilt": bool(self.by_tilt),
                "ids_position": self.ids_position.tolist(),
                "ids_tilt": self.ids_tilt.tolist(),
                "t_fitted": None if self.t_fitted is None else float(self.t_fitted)}


def _ids_text(ids, most: int = 12) -> str:
    ids = [int(i) for i in ids]
    return ("marker " if len(ids) == 1 else "markers ") + ", ".join(map(str, ids[:most])) + (
        f" and {len(ids) - most} more" if len(ids) > most else "")


class SheetTracker:
    """Marker-based tracking of a folding sheet against its plan.

    Parameters
    ----------
    camera : CameraModel or path
        Intrinsics (or a ``camera.json``).
    layout : MarkerLayout or path
        The sheet's markers (or a ``markers.json``), made for the plan's mesh.
    record : stringfold.planner.PlanRecord or path
        The plan (or its folder).
    threshold_rel : float
        Upper bound of the position threshold over the sheet diagonal (default 0.03).
    measure : {"max", "rms"}
        Residual the threshold applies to.
    min_markers : int
        Fewest markers to match (at least 3 for a rigid fit; default 4).
    angle_threshold_deg : float
        Deviation when a marker's plane is turned more than this from the fit, degrees.
    corner_refinement : {"subpix", "apriltag"}
        ArUco corner refinement (:class:`~calibration.marker_detection.MarkerDetector`).
    fit : {"reprojection", "kabsch"}
        Residual and fit, see :mod:`calibration.pose_fitting`.
    robust_px : float or None
        With ``fit="reprojection"``, refine the rigid fit with a soft-L1 loss of this scale
        (pixels) so that a few displaced markers do not drag the fit (and their residuals
        show in full); None for plain least squares.
    progress_tolerance : float or None
        The plan's pose this much fold progress away from a result's must read as a
        deviation by position (:mod:`calibration.motion_threshold`); None: the position
        threshold is ``threshold_rel`` of the diagonal throughout.

    Raises
    ------
    CalibrationError
        A layout made for another mesh, or bad arguments.
    """

    def __init__(self, camera, layout, record, threshold_rel: float = 0.03,
                 measure: str = "max", min_markers: int = 4, angle_threshold_deg: float = 10.0,
                 corner_refinement: str = "subpix", fit: str = "reprojection",
                 robust_px: float | None = 1.0,
                 progress_tolerance: float | None = PROGRESS_TOLERANCE):
        if not isinstance(camera, CameraModel):
            camera = CameraModel.load(camera)
        if not isinstance(layout, MarkerLayout):
            layout = MarkerLayout.load(layout)
        if not hasattr(record, "arrays"):
            from stringfold.planner import read_plan

            record = read_plan(record)
        if measure not in ("max", "rms"):
            raise CalibrationError(f"measure must be 'max' or 'rms', not {measure!r}", "tracker")
        if fit not in FITS:
            raise CalibrationError(f"fit must be 'reprojection' or 'kabsch', not {fit!r}",
                                   "tracker")
        self.fit = fit
        self.robust_px = robust_px
        if progress_tolerance is not None and not progress_tolerance > 0:
            raise CalibrationError(f"progress_tolerance must be positive, not "
                                   f"{progress_tolerance}", "tracker")
        self.progress_tolerance = progress_tolerance
        if min_markers < 3:
            raise CalibrationError("min_markers must be at least 3 (a rigid fit needs three "
                                   "points)", "tracker")
        self.camera, self.layout, self.record = camera, layout, record
        self.threshold_rel, self.measure, self.min_markers = threshold_rel, measure, min_markers
        self.angle_threshold_deg = float(angle_threshold_deg)
        z = record.arrays
        self.faces = np.asarray(z["faces"])
        rest = np.asarray(z["rest_vertices"], dtype=float)
        if layout.faces.max(initial=-1) >= len(self.faces) or not np.allclose(
                rest[self.faces[layout.faces]][..., :2], layout.face_uv, atol=1e-6):
            raise CalibrationError("the marker layout was made for another mesh than this "
                                   "plan's (make it with "
                                   "calibration.marker_placement.layout_for_plan)", "markers")
        ext = rest[:, :2].max(0) - rest[:, :2].min(0)
        self.diagonal_mm = float(np.hypot(*ext))
        self.pose_t = np.asarray(z["target_t"], dtype=float)
        if np.any(np.diff(self.pose_t) <= 0):
            raise CalibrationError("target_t must increase", "plan.npz")
        #: (p, m, 3) marker centres of every target pose, plan frame, mm
        #: (p, m, 4, 3) their corners
        self.pose_centres, self.pose_corners = marker_points(z["target_vertices"], self.faces,
                                                             layout)
        self._index = layout.index_of()
        self.detector = MarkerDetector(camera, layout, corner_refinement)
        self.corner_refinement = corner_refinement

    def observe(self, image: np.ndarray) -> Observation:
        """The layout's markers in ``image`` (:meth:`MarkerDetector.observe
        <calibration.marker_detection.MarkerDetector.observe>`).

        Raises
        ------
        CalibrationError
            An image of another size than the camera file's (a setup error: the
            intrinsics would not hold, and the sheet would read as deviating).
        """
        h, w = np.asarray(image).shape[:2]
        cw, ch = self.camera.image_size
        if (w, h) != (cw, ch):
            raise CalibrationError(
                f"the image is {w} x {h} px but the camera file is for {cw} x {ch} px: "
                "take the image at the calibrated size, or calibrate the camera at this one "
                "('stringfold calibrate camera')", "camera")
        return self.detector.observe(image)

    def _rows(self, obs: Observation) -> np.ndarray:
        """The layout rows of the markers seen; a rigid fit needs ``min_markers`` (>= 3)."""
        if len(obs) < self.min_markers:
            raise TrackingError(
                f"only {len(obs)} of the sheet's {len(self.layout)} markers seen (ids "
                f"{obs.ids.tolist()}); matching needs at least {self.min_markers}: uncover "
                "markers, light the sheet or bring the camera closer", "match")
        return np.array([self._index[int(i)] for i in obs.ids])

    def points_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Marker centres and corners of the target pose at fold progress ``t``.

        Linear between the neighbouring target poses (``t`` clipped to the plan's).

        Returns
        -------
        centres : ndarray, shape (m, 3)
            Plan frame, mm.
        corners : ndarray, shape (m, 4, 3)
            ArUco corner order, plan frame, mm.
        """
        T = self.pose_t
        t = float(np.clip(t, T[0], T[-1]))
        j = int(np.clip(np.searchsorted(T, t, side="right") - 1, 0, len(T) - 2))
        s = (t - T[j]) / (T[j + 1] - T[j])
        return ((1 - s) * self.pose_centres[j] + s * self.pose_centres[j + 1],
                (1 - s) * self.pose_corners[j] + s * self.pose_corners[j + 1])

    def centres_at(self, t: float) -> np.ndarray:
        """Marker centres of the target pose at fold progress ``t``, shape (m, 3), mm."""
        return self.points_at(t)[0]

    def _fit(self, centres: np.ndarray, corners: np.ndarray, rows: np.ndarray,
             obs: Observation, rays: np.ndarray, guess=None):
        """:func:`~calibration.pose_fitting.fit_pose` of one pose's markers (all m of them,
        ``rows`` from :meth:`_rows`): (R, t, residuals (k,) mm, objective)."""
        return fit_pose(centres[rows], corners[rows], obs, self.camera, rays, self.fit,
                        self.robust_px, guess)

    def _result(self, t: float, fitted, obs: Observation, pose_rms: np.ndarray,
                mode: str) -> TrackResult:
        R, tr, res, _ = fitted
        rms_mm, mx = rms(res), float(res.max())
        value = mx if self.measure == "max" else rms_mm
        rows = self._rows(obs)
        _, corners = self.points_at(t)
        angles = tilt_angles(corners[rows], R, obs)
        motion = None
        if mode == "compare" and self.progress_tolerance is not None:
            motion = motion_residual_mm(self, t, R, tr, rows, obs.ids, self.progress_tolerance,
                                        self.measure)
        pos_mm = position_threshold_mm(motion, self.diagonal_mm, self.threshold_rel)
        by_position = bool(value > pos_mm)
        by_tilt = bool(len(angles) and angles.max() > self.angle_threshold_deg)
        missing = np.setdiff1d(self.layout.ids, obs.ids)
        return TrackResult(float(t), rms_mm, mx, rms_mm / self.diagonal_mm, mx / self.diagonal_mm,
                           self.diagonal_mm, self.threshold_rel, self.measure,
                           by_position or by_tilt, obs.ids.copy(), missing, res, R, tr,
                           self.pose_t.copy(), pose_rms, mode, self.fit, angles,
                           self.angle_threshold_deg, pos_mm, by_position, by_tilt,
                           obs.ids[res > pos_mm].copy(),
                           obs.ids[angles > self.angle_threshold_deg].copy(),
                           float(t) if mode == "match" else None)

    def match(self, observation: Observation) -> TrackResult:
        """The fold progress that fits the observation best, and how well.

        Every target pose is fitted (Kabsch of the marker centres, then with ``fit =
        "reprojection"`` refined on all marker corners); the best pose's neighbourhood is
        searched for the progress of least objective, the pose centres and corners
        interpolated linearly between neighbouring poses.

        Raises
        ------
        TrackingError
            Fewer than ``min_markers`` markers seen.
        """
        from scipy.optimize import minimize_scalar

        rows = self._rows(observation)
        rays = viewing_rays(observation.corners_px, self.camera)
        fits = [self._fit(C, Kc, rows, observation, rays)
                for C, Kc in zip(self.pose_centres, self.pose_corners)]
        pose_rms = np.array([rms(f[2]) for f in fits])
        i = int(np.argmin([f[3] for f in fits]))
        best_t, best = float(self.pose_t[i]), fits[i]
        guess = fits[i][:2]
        T = self.pose_t
        for a, b in ((i - 1, i), (i, i + 1)):
            if a < 0 or b >= len(T):
                continue
            r = minimize_scalar(
                lambda s: self._fit(*self.points_at(s), rows, observation, rays, guess)[3],
                bounds=(T[a], T[b]), method="bounded", options={"xatol": 1e-4})
            cand = self._fit(*self.points_at(r.x), rows, observation, rays, guess)
            if cand[3] < best[3]:
                best_t, best = float(r.x), cand
        out = self._result(best_t, best, observation, pose_rms, "match")
        log.info("t_est %.3f: %d markers, rms %.2f mm, max %.2f mm%s", out.t_est, out.matched,
                 out.rms_mm, out.max_mm, " DEVIATION" if out.deviation else "")
        return out

    def compare_to(self, t: float, observation: Observation) -> TrackResult:
        """The residual against the target pose at fold progress ``t`` (0..1).

        Raises
        ------
        TrackingError
            Fewer than ``min_markers`` markers seen.
        CalibrationError
            ``t`` outside the plan's poses.
        """
        if not self.pose_t[0] - 1e-9 <= t <= self.pose_t[-1] + 1e-9:
            raise CalibrationError(f"fold progress {t} outside the plan's "
                                   f"[{self.pose_t[0]}, {self.pose_t[-1]}]", "compare_to")
        rows = self._rows(observation)
        fitted = self._fit(*self.points_at(t), rows, observation,
                           viewing_rays(observation.corners_px, self.camera))
        return self._result(float(t), fitted, observation, np.zeros(0), "compare")

    def track(self, image: np.ndarray) -> TrackResult:
        """:meth:`match` of :meth:`observe`."""
        return self.match(self.observe(image))
