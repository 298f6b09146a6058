"""Fit one pose of the plan's markers to the markers seen: the rigid motion and residuals.

Given the markers a pose of the plan implies (centres (m, 3), corners (m, 4, 3), plan
frame, mm) and an :class:`~calibration.marker_detection.Observation`, :func:`fit_pose`
finds the plan-to-camera motion ``x_cam = R x + t`` and each marker's residual. Two fits
(``fit=``):

- ``"kabsch"``: the best rigid fit (:func:`stringfold.planner.rigid_fit`) of the planned
  centres ``c_i`` to the observed centres ``q_i``; residual ``|R c_i + t - q_i|`` (mm).
  Simple, but a single marker's depth is poorly known (a marker ``s`` px wide at depth
  ``z`` with corner errors ``e`` px is off in depth by about ``z e / s``: 16 mm markers at
  500 mm, 0.3 px, give several mm), so this measures the camera more than the sheet.
- ``"reprojection"`` (default): the Kabsch fit starts :func:`cv2.solvePnPRefineLM` on
  every corner of every seen marker (the whole sheet is the baseline); the residual of
  marker ``i`` is the RMS over its 4 corners of the distance between the fitted planned
  corner and the observed corner's viewing ray (mm, at the corner's depth,
  :func:`ray_residuals`). It sees a marker shifted across the view or turned (its corners
  move), not one slid exactly along its viewing ray. The fit is refined with a soft-L1
  loss (``robust_px``, :func:`refine_on_corners`), so that a panel off its plan keeps its
  full residual instead of dragging the fit.

:func:`tilt_angles` compares each marker's plane as seen (its own PnP pose, well
determined even where its depth is not) with the plane the fitted pose puts it in.
"""
from __future__ import annotations

import cv2
import numpy as np

from stringfold.planner import rigid_fit

from .camera_model import CameraModel
from .marker_detection import Observation, unit_normals

__all__ = ["FITS", "fit_pose", "ray_residuals", "refine_on_corners", "rms", "tilt_angles",
           "viewing_rays"]

#: the fits :func:`fit_pose` offers (see the module docstring)
FITS = ("reprojection", "kabsch")


def rms(values: np.ndarray) -> float:
    """Root mean square of ``values`` (k,), in their unit."""
    return float(np.sqrt(np.mean(np.asarray(values) ** 2)))


def viewing_rays(corners_px: np.ndarray, camera: CameraModel) -> np.ndarray:
    """Unit viewing rays of image corners.

    Parameters
    ----------
    corners_px : ndarray, shape (k, 4, 2)
        Image corners, pixels.
    camera : CameraModel

    Returns
    -------
    ndarray, shape (k, 4, 3)
        Unit directions from the camera centre, camera frame (undistorted).
    """
    und = cv2.undistortPoints(np.asarray(corners_px, dtype=float).reshape(-1, 1, 2),
                              camera.K, camera.dist).reshape(-1, 2)
    d = np.column_stack([und, np.ones(len(und))])
    return (d / np.linalg.norm(d, axis=1, keepdims=True)).reshape(-1, 4, 3)


def ray_residuals(corners_cam: np.ndarray, rays: np.ndarray) -> np.ndarray:
    """Per marker, the RMS distance of its corners from their viewing rays.

    Parameters
    ----------
    corners_cam : ndarray, shape (k, 4, 3)
        Fitted planned corners, camera frame, mm.
    rays : ndarray, shape (k, 4, 3)
        Unit viewing rays of the observed corners (:func:`viewing_rays`).

    Returns
    -------
    ndarray, shape (k,)
        mm, measured across each ray at the corner's depth.
    """
    along = np.einsum("kcd,kcd->kc", corners_cam, rays)
    lateral = np.linalg.norm(corners_cam - along[..., None] * rays, axis=-1)  # (k, 4) mm
    return np.sqrt(np.mean(lateral ** 2, axis=1))


def refine_on_corners(points: np.ndarray, image_px: np.ndarray, camera: CameraModel,
                      R: np.ndarray, t: np.ndarray, robust_px: float | None = 1.0
                      ) -> tuple[np.ndarray, np.ndarray, float | None]:
    """Refine a rigid motion on the reprojection of corners.

    :func:`cv2.solvePnPRefineLM` from ``(R, t)``, then with ``robust_px`` a soft-L1 fit of
    that scale (:func:`scipy.optimize.least_squares` on :func:`cv2.projectPoints`), so that
    a few displaced markers do not drag the fit.

    Parameters
    ----------
    points : ndarray, shape (n, 3)
        Planned corners, plan frame, mm.
    image_px : ndarray, shape (n, 2)
        Where they are seen, pixels.
    camera : CameraModel
    R, t : ndarray, shapes (3, 3), (3,)
        Starting plan-to-camera motion (``x_cam = R x + t``, mm).
    robust_px : float or None
        Scale of the soft-L1 loss, pixels; None for plain least squares.

    Returns
    -------
    R, t : ndarray, shapes (3, 3), (3,)
        The refined motion.
    cost : float or None
        The robust cost at the solution (None without ``robust_px``).
    """
    K, dist = camera.K, camera.dist
    rvec, tvec = cv2.solvePnPRefineLM(points, image_px, K, dist, cv2.Rodrigues(R)[0],
                                      np.asarray(t, dtype=float).reshape(3, 1).copy())
    x = np.concatenate([rvec.ravel(), tvec.ravel()])
    cost = None
    if robust_px:
        from scipy.optimize import least_squares

        def f(x):
            proj, _ = cv2.projectPoints(points, x[:3], x[3:], K, dist)
            return (proj.reshape(-1, 2) - image_px).ravel()

        def jac(x):
            _, J = cv2.projectPoints(points, x[:3], x[3:], K, dist)
            return J[:, :6]

        sol = least_squares(f, x, jac=jac, loss="soft_l1", f_scale=robust_px, x_scale="jac")
        x, cost = sol.x, float(sol.cost)
    return cv2.Rodrigues(x[:3])[0], x[3:].copy(), cost


def fit_pose(centres: np.ndarray, corners: np.ndarray, obs: Observation, camera: CameraModel,
             rays: np.ndarray, fit: str = "reprojection", robust_px: float | None = 1.0,
             guess: tuple[np.ndarray, np.ndarray] | None = None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Rigid fit of one pose's markers to the observation.

    Parameters
    ----------
    centres : ndarray, shape (k, 3)
        Planned centres of the markers seen, in ``obs``'s order, plan frame, mm
        (k >= 3, not all on one line: the caller checks the count).
    corners : ndarray, shape (k, 4, 3)
        Their planned corners, ArUco order, mm.
    obs : Observation
        The markers seen.
    camera : CameraModel
    rays : ndarray, shape (k, 4, 3)
        :func:`viewing_rays` of ``obs.corners_px`` (computed once per observation).
    fit : {"reprojection", "kabsch"}
        See the module docstring.
    robust_px : float or None
        Soft-L1 scale of the ``"reprojection"`` refinement, pixels; None for plain least
        squares.
    guess : (R, t), optional
        Start of the ``"reprojection"`` refinement instead of the centres' Kabsch fit.

    Returns
    -------
    R, t : ndarray, shapes (3, 3), (3,)
        Plan frame to camera frame (``x_cam = R x + t``, mm).
    residuals : ndarray, shape (k,)
        Per marker, mm.
    objective : float
        What a search over fold progress minimises: the RMS residual (mm), or the robust
        cost with ``robust_px``.
    """
    R, tr = rigid_fit(centres, obs.centres_cam)
    if fit == "kabsch":
        res = np.linalg.norm(centres @ R.T + tr - obs.centres_cam, axis=1)
        return R, tr, res, rms(res)
    if guess is not None:
        R, tr = guess
    P = corners.reshape(-1, 3)
    R, tr, objective = refine_on_corners(P, obs.corners_px.reshape(-1, 2), camera, R, tr,
                                         robust_px)
    res = ray_residuals((P @ R.T + tr).reshape(-1, 4, 3), rays)
    return R, tr, res, rms(res) if objective is None else objective


def tilt_angles(corners: np.ndarray, R: np.ndarray, obs: Observation) -> np.ndarray:
    """Per marker seen, the angle between its plane as seen and as the fitted pose puts it.

    Parameters
    ----------
    corners : ndarray, shape (k, 4, 3)
        Planned corners of the markers seen, in ``obs``'s order, plan frame, mm.
    R : ndarray, shape (3, 3)
        The fitted rotation, plan to camera frame.
    obs : Observation
        With ``normals_cam``, the nearer of each marker's two IPPE tilts counts; without,
        the plane of ``corners_cam``.

    Returns
    -------
    ndarray, shape (k,)
        Degrees.
    """
    fitted_n = unit_normals(corners @ R.T)
    if obs.normals_cam is not None:
        cos = np.einsum("ksd,kd->ks", obs.normals_cam, fitted_n).max(axis=1)
    else:
        cos = np.einsum("ij,ij->i", unit_normals(obs.corners_cam), fitted_n)
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))
