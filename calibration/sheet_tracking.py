"""Track the folding sheet with a calibrated camera: where is it along the plan?

:meth:`SheetTracker.observe` finds the sheet's ArUco markers in an image
(:class:`cv2.aruco.ArucoDetector`, subpixel corner refinement) and, per marker,
:func:`cv2.solvePnP` with ``SOLVEPNP_IPPE_SQUARE`` gives its corners and centre in the
camera frame (mm). :meth:`SheetTracker.match` compares them with the markers each target
pose of the plan implies (each marker carried by the barycentric map of its face,
precomputed for every pose: centres (p, m, 3), corners (p, m, 4, 3)): per pose the best
rigid fit (Kabsch) of the observed centres to the pose's centres, the pose of least RMS
residual, then the fold progress refined between neighbouring poses with the markers
interpolated linearly. :meth:`SheetTracker.compare_to` gives the residual against the pose
at a given fold progress (is the sheet where the schedule says it should be now?).

Two fits (``fit=``):

- ``"kabsch"``: residual of marker ``i`` = ``|R c_i + t - q_i|``, planned centre ``c_i``,
  observed centre ``q_i`` (mm). Simple, but a single marker's depth is poorly known (a
  marker ``s`` px wide at depth ``z`` with corner errors ``e`` px is off in depth by about
  ``z e / s``: 16 mm markers at 500 mm, 0.3 px, give several mm), so this measures the
  camera more than the sheet.
- ``"reprojection"`` (default): the Kabsch fit starts :func:`cv2.solvePnPRefineLM` on
  every corner of every seen marker (the whole sheet is the baseline); the residual of
  marker ``i`` is the RMS over its 4 corners of the distance between the fitted planned
  corner and the observed corner's viewing ray (mm, at the corner's depth). It sees a
  marker shifted across the view or turned (its corners move), not one slid exactly along
  its viewing ray. The fit is refined with a soft-L1 loss (``robust_px``, default 1 px,
  :func:`scipy.optimize.least_squares` on :func:`cv2.projectPoints`), so that a panel off
  its plan keeps its full residual instead of dragging the fit; the fold progress
  minimises this robust cost.

Residuals are in mm and over the flat sheet's diagonal (the plan's validation measures in
the same unit). A result is flagged ``deviation`` when the chosen measure (default the
largest residual, like the plan's Hausdorff check) exceeds ``threshold_rel`` (default 3% of
the diagonal), or when a marker's plane as seen (its own PnP pose, well determined even
where its depth is not) is turned more than ``angle_threshold_deg`` (default 10 degrees)
from where the fitted pose puts it. The angle covers the positional residual's blind spot:
measured on rendered sheets (camera 500 mm away), comparing a pose at t = 0.6 with the flat
sheet leaves only 1.7-1.9% of positional residual but 26-34 degrees of marker tilt; the
right pose gives under 2 degrees.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import cv2
import numpy as np

from .camera import CameraModel, aruco_dictionary
from .markers import MarkerLayout, marker_points
from .schemas import CalibrationError

__all__ = ["Observation", "SheetTracker", "TrackResult", "TrackingError", "kabsch"]

log = logging.getLogger(__name__)


class TrackingError(CalibrationError):
    """The image cannot be matched to the plan (too few markers, ...)."""


def kabsch(P: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Best rigid motion taking points P onto Q (least squares, no scaling).

    Parameters
    ----------
    P, Q : ndarray, shape (k, 3)
        Corresponding points, mm.

    Returns
    -------
    R : ndarray, shape (3, 3)
        Rotation (det +1).
    t : ndarray, shape (3,)
        Translation, mm: ``Q ~ P @ R.T + t``.
    residuals : ndarray, shape (k,)
        ``|R p_i + t - q_i|``, mm.
    """
    P = np.asarray(P, dtype=float)
    Q = np.asarray(Q, dtype=float)
    pc, qc = P.mean(0), Q.mean(0)
    Hm = (P - pc).T @ (Q - qc)
    U, _, Vt = np.linalg.svd(Hm)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0])
    R = Vt.T @ D @ U.T
    t = qc - R @ pc
    res = np.linalg.norm(P @ R.T + t - Q, axis=1)
    return R, t, res


@dataclass
class Observation:
    """Markers seen in one image.

    Attributes
    ----------
    ids : ndarray, shape (k,), int
        ArUco ids of the layout's markers seen (sorted).
    corners_px : ndarray, shape (k, 4, 2)
        Their refined image corners (ArUco order), pixels.
    corners_cam : ndarray, shape (k, 4, 3)
        Their corners in the camera frame, mm.
    centres_cam : ndarray, shape (k, 3)
        Their centres in the camera frame, mm.
    reprojection_px : ndarray, shape (k,)
        RMS reprojection error of each marker's pose, pixels.
    image_size : tuple of int
        (width, height), pixels.
    unknown_ids : list of int
        Ids detected that are not in the layout (or seen twice), ignored.
    seconds : float
        Time spent detecting and estimating, s.
    """

    ids: np.ndarray
    corners_px: np.ndarray
    corners_cam: np.ndarray
    centres_cam: np.ndarray
    reprojection_px: np.ndarray
    image_size: tuple[int, int]
    unknown_ids: list
    seconds: float = 0.0
    #: (k, 2, 3) unit normals of each marker's two IPPE pose solutions, camera frame (a
    #: small square seen nearly head-on is ambiguous between two tilts: both are kept)
    normals_cam: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.ids)

    def to_dict(self) -> dict:
        return {"units": {"corners_px": "px", "centres_cam": "mm, camera frame (x right, "
                          "y down, z forward)", "seconds": "s"},
                "ids": self.ids.tolist(), "corners_px": self.corners_px.round(4).tolist(),
                "centres_cam": self.centres_cam.round(4).tolist(),
                "reprojection_px": self.reprojection_px.round(5).tolist(),
                "image_size": list(self.image_size), "unknown_ids": list(self.unknown_ids),
                "seconds": self.seconds}


@dataclass
class TrackResult:
    """The sheet against the plan.

    Attributes
    ----------
    t_est : float
        Fold progress of the best-fitting pose (for :meth:`SheetTracker.compare_to`, the
        progress asked about).
    rms_mm, max_mm : float
        RMS and largest per-marker residual after the rigid fit, mm (see the module
        docstring for the two fits).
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

    @property
    def normal_deg_max(self) -> float:
        return float(self.normal_deg.max()) if len(self.normal_deg) else 0.0

    @property
    def matched(self) -> int:
        return len(self.ids_matched)

    def to_dict(self) -> dict:
        return {"units": {"*_mm": "mm", "*_rel": "fraction of the sheet diagonal",
                          "t": "mm, plan frame to camera frame"},
                "mode": self.mode, "fit": self.fit, "t_est": float(self.t_est), "rms_mm": float(self.rms_mm),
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
                "angle_threshold_deg": float(self.angle_threshold_deg)}


def _unit_normals(corners: np.ndarray) -> np.ndarray:
    """(k, 3) unit normals of squares given by their corners (k, 4, 3), ArUco order."""
    n = np.cross(corners[:, 2] - corners[:, 0], corners[:, 3] - corners[:, 1])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


class SheetTracker:
    """Marker-based tracking of a folding sheet against its plan.

    Parameters
    ----------
    camera : CameraModel or path
        Intrinsics (or a ``camera.json``).
    layout : MarkerLayout or path
        The sheet's markers (or a ``markers.json``), made for the plan's mesh.
    record : planner.plan_document.PlanRecord or path
        The plan (or its folder).
    threshold_rel : float
        Deviation threshold over the sheet diagonal (default 0.03).
    measure : {"max", "rms"}
        Residual the threshold applies to.
    min_markers : int
        Fewest markers to match (at least 3 for a rigid fit; default 4).
    corner_refinement : {"subpix", "apriltag"}
        ArUco corner refinement: cornerSubPix (fast; corners about 0.3 px inside the
        square on rendered sheets) or AprilTag edge fitting (unbiased, about 40 times
        slower).
    fit : {"reprojection", "kabsch"}
        Residual and fit, see the module docstring.
    robust_px : float or None
        With ``fit="reprojection"``, refine the rigid fit with a soft-L1 loss of this scale
        (pixels) so that a few displaced markers do not drag the fit (and their residuals
        show in full); None for plain least squares.

    Raises
    ------
    CalibrationError
        A layout made for another mesh, or bad arguments.
    """

    def __init__(self, camera, layout, record, threshold_rel: float = 0.03,
                 measure: str = "max", min_markers: int = 4, angle_threshold_deg: float = 10.0,
                 corner_refinement: str = "subpix", fit: str = "reprojection",
                 robust_px: float | None = 1.0):
        if not isinstance(camera, CameraModel):
            camera = CameraModel.load(camera)
        if not isinstance(layout, MarkerLayout):
            layout = MarkerLayout.load(layout)
        if not hasattr(record, "arrays"):
            from stringfold.planner.formats.plan_files import read_plan
            record = read_plan(record)
        if measure not in ("max", "rms"):
            raise CalibrationError(f"measure must be 'max' or 'rms', not {measure!r}", "tracker")
        if fit not in ("reprojection", "kabsch"):
            raise CalibrationError(f"fit must be 'reprojection' or 'kabsch', not {fit!r}",
                                   "tracker")
        self.fit = fit
        self.robust_px = robust_px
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
                                   "plan's (make it with calibration.markers.layout_for_plan)",
                                   "markers")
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
        h = layout.marker_mm / 2
        self._obj = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]], dtype=np.float64)
        params = cv2.aruco.DetectorParameters()
        params.markerBorderBits = int(layout.border_bits)
        if corner_refinement == "subpix":
            # cornerSubPix with a window of 0.3 of the marker's side: lowest noise measured on
            # rendered sheets (corners about 0.3 px inside the true square, std 0.06-0.17 px)
            params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
            params.cornerRefinementWinSize = 6
            params.relativeCornerRefinmentWinSize = 0.3
            params.cornerRefinementMaxIterations = 50
            params.cornerRefinementMinAccuracy = 0.01
            self._corner_offset = 0.0
        elif corner_refinement == "apriltag":
            # edge fitting: unbiased, 40x slower; its corners are in pixel-corner coordinates
            # (the top-left pixel spans 0..1), OpenCV's pixel centres are at integers
            params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_APRILTAG
            self._corner_offset = 0.5
        else:
            raise CalibrationError(f"corner_refinement must be 'subpix' or 'apriltag', not "
                                   f"{corner_refinement!r}", "tracker")
        self.corner_refinement = corner_refinement
        self.detector = cv2.aruco.ArucoDetector(aruco_dictionary(layout.dictionary), params)

    # ------------------------------------------------------------------ observe

    def observe(self, image: np.ndarray) -> Observation:
        """Detect the layout's markers and estimate each one's pose.

        Parameters
        ----------
        image : ndarray, shape (h, w) or (h, w, 3), uint8
            Size should be ``camera.image_size`` (a warning is logged otherwise).

        Returns
        -------
        Observation
        """
        import time

        t0 = time.perf_counter()
        img = np.asarray(image)
        if img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        size = (img.shape[1], img.shape[0])
        if size != self.camera.image_size:
            log.warning("image is %d x %d px, the camera model is for %d x %d", *size,
                        *self.camera.image_size)
        corners, ids, _ = self.detector.detectMarkers(img)
        ids = [] if ids is None else ids.ravel().tolist()
        seen: dict[int, np.ndarray] = {}
        unknown = []
        for mid, c in zip(ids, corners):
            if mid not in self._index or mid in seen:
                unknown.append(int(mid))
                continue
            seen[mid] = np.asarray(c, dtype=np.float64).reshape(4, 2) - self._corner_offset
        for mid in unknown:
            seen.pop(mid, None)  # seen twice: neither can be trusted
        if unknown:
            log.info("ignored marker ids %s (not in the layout or seen twice)", unknown)
        poses = {}
        tilts = {}
        for mid in sorted(seen):
            n, rvecs, tvecs, _ = cv2.solvePnPGeneric(self._obj, seen[mid], self.camera.K,
                                                     self.camera.dist,
                                                     flags=cv2.SOLVEPNP_IPPE_SQUARE)
            if n:  # solutions come best first
                poses[mid] = (rvecs[0], tvecs[0])
                # -z of the marker frame: the normal _unit_normals gives its corners
                normals = [-cv2.Rodrigues(r)[0][:, 2] for r in rvecs[:2]]
                tilts[mid] = np.array(normals + normals[:1])[:2]
            else:
                log.warning("marker %d: solvePnP found no pose; left out", mid)
        keep = sorted(poses)
        k = len(keep)
        cpx = np.zeros((k, 4, 2))
        ccam = np.zeros((k, 4, 3))
        cen = np.zeros((k, 3))
        rep = np.zeros(k)
        for j, mid in enumerate(keep):
            c = seen[mid]
            rvec, tvec = poses[mid]
            Rm = cv2.Rodrigues(rvec)[0]
            proj, _ = cv2.projectPoints(self._obj, rvec, tvec, self.camera.K, self.camera.dist)
            rep[j] = np.sqrt(np.mean(np.sum((proj.reshape(4, 2) - c) ** 2, axis=1)))
            cpx[j] = c
            ccam[j] = self._obj @ Rm.T + tvec.ravel()
            cen[j] = tvec.ravel()
        normals = np.array([tilts[mid] for mid in keep]).reshape(k, 2, 3)
        return Observation(np.array(keep, dtype=int), cpx, ccam, cen, rep, size,
                           sorted(set(unknown)), time.perf_counter() - t0, normals)

    # ------------------------------------------------------------------ match

    def _rows(self, obs: Observation) -> np.ndarray:
        if len(obs) < self.min_markers:
            raise TrackingError(
                f"only {len(obs)} of the sheet's {len(self.layout)} markers seen (ids "
                f"{obs.ids.tolist()}); matching needs at least {self.min_markers}: uncover "
                "markers, light the sheet or bring the camera closer", "match")
        return np.array([self._index[int(i)] for i in obs.ids])

    def points_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Marker centres and corners of the target pose at fold progress ``t``.

        Linear between the neighbouring target poses.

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

    def _rays(self, obs: Observation) -> np.ndarray:
        """Unit viewing rays of the observed corners, (k, 4, 3), camera frame."""
        und = cv2.undistortPoints(obs.corners_px.reshape(-1, 1, 2), self.camera.K,
                                  self.camera.dist).reshape(-1, 2)
        d = np.column_stack([und, np.ones(len(und))])
        return (d / np.linalg.norm(d, axis=1, keepdims=True)).reshape(-1, 4, 3)

    def _fit(self, centres: np.ndarray, corners: np.ndarray, rows: np.ndarray,
             obs: Observation, rays: np.ndarray, guess=None):
        """Rigid fit of one pose's markers to the observation.

        Returns (R, t, residuals (k,) mm, objective): the objective is what the fold
        progress minimises (the RMS residual, or the robust cost with ``robust_px``).
        """
        R, tr, res = kabsch(centres[rows], obs.centres_cam)
        if self.fit == "kabsch":
            return R, tr, res, float(np.sqrt(np.mean(res ** 2)))
        if guess is not None:
            R, tr = guess
        P = corners[rows].reshape(-1, 3)
        img = obs.corners_px.reshape(-1, 2)
        K, dist = self.camera.K, self.camera.dist
        rvec, tvec = cv2.solvePnPRefineLM(P, img, K, dist, cv2.Rodrigues(R)[0],
                                          tr.reshape(3, 1).copy())
        x = np.concatenate([rvec.ravel(), tvec.ravel()])
        objective = None
        if self.robust_px:
            from scipy.optimize import least_squares

            def f(x):
                proj, _ = cv2.projectPoints(P, x[:3], x[3:], K, dist)
                return (proj.reshape(-1, 2) - img).ravel()

            def jac(x):
                _, J = cv2.projectPoints(P, x[:3], x[3:], K, dist)
                return J[:, :6]

            sol = least_squares(f, x, jac=jac, loss="soft_l1", f_scale=self.robust_px,
                                x_scale="jac")
            x, objective = sol.x, float(sol.cost)
        R = cv2.Rodrigues(x[:3])[0]
        tr = x[3:].copy()
        X = (P @ R.T + tr).reshape(-1, 4, 3)
        along = np.einsum("kcd,kcd->kc", X, rays)
        lateral = np.linalg.norm(X - along[..., None] * rays, axis=-1)  # (k, 4) mm
        res = np.sqrt(np.mean(lateral ** 2, axis=1))
        if objective is None:
            objective = float(np.sqrt(np.mean(res ** 2)))
        return R, tr, res, objective

    def _result(self, t: float, fitted, obs: Observation, pose_rms: np.ndarray,
                mode: str) -> TrackResult:
        R, tr, res, _ = fitted
        rms, mx = float(np.sqrt(np.mean(res ** 2))), float(res.max())
        value = mx if self.measure == "max" else rms
        _, corners = self.points_at(t)
        fitted_n = _unit_normals(corners[self._rows(obs)] @ R.T)
        if obs.normals_cam is not None:  # the nearer of a marker's two IPPE tilts
            cos = np.einsum("ksd,kd->ks", obs.normals_cam, fitted_n).max(axis=1)
        else:
            cos = np.einsum("ij,ij->i", _unit_normals(obs.corners_cam), fitted_n)
        angles = np.degrees(np.arccos(np.clip(cos, -1, 1)))
        dev = (value > self.threshold_rel * self.diagonal_mm
               or (len(angles) and angles.max() > self.angle_threshold_deg))
        missing = np.setdiff1d(self.layout.ids, obs.ids)
        return TrackResult(float(t), rms, mx, rms / self.diagonal_mm, mx / self.diagonal_mm,
                           self.diagonal_mm, self.threshold_rel, self.measure, bool(dev),
                           obs.ids.copy(), missing, res, R, tr, self.pose_t.copy(), pose_rms,
                           mode, self.fit, angles, self.angle_threshold_deg)

    def match(self, observation: Observation) -> TrackResult:
        """The fold progress that fits the observation best, and how well.

        Every target pose is fitted (Kabsch of the marker centres, then with ``fit =
        "reprojection"`` refined on all marker corners); the best pose's neighbourhood is
        searched for the progress of least RMS residual, the pose centres and corners
        interpolated linearly between neighbouring poses.

        Raises
        ------
        TrackingError
            Fewer than ``min_markers`` markers seen.
        """
        from scipy.optimize import minimize_scalar

        rows = self._rows(observation)
        rays = self._rays(observation)

        def rms(res):
            return float(np.sqrt(np.mean(res ** 2)))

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
        fitted = self._fit(*self.points_at(t), rows, observation, self._rays(observation))
        return self._result(float(t), fitted, observation, np.zeros(0), "compare")

    def track(self, image: np.ndarray) -> TrackResult:
        """:meth:`match` of :meth:`observe`."""
        return self.match(self.observe(image))
