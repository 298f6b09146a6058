"""Rigid alignment of point sets in correspondence, and the distance of two poses after it.

One rigid fit for the whole project (validation against the target, the report, sheet
tracking in calibration): :func:`rigid_fit`, the least-squares rotation and translation
without scaling or reflection (Kabsch), computed by :func:`trimesh.registration.procrustes`.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["align_rigidly", "hausdorff_rel", "rigid_fit"]


def rigid_fit(moving: np.ndarray, fixed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rigid motion that best takes ``moving`` onto ``fixed`` (least squares).

    Parameters
    ----------
    moving, fixed : (n, 3) float
        Corresponding points (n >= 3, not all on one line), mm.

    Returns
    -------
    R : (3, 3) float
        Rotation, det +1.
    t : (3,) float
        Translation, mm: ``fixed ~ moving @ R.T + t``.
    """
    from trimesh.registration import procrustes

    M, _, _ = procrustes(np.asarray(moving, dtype=float), np.asarray(fixed, dtype=float),
                         reflection=False, translation=True, scale=False, return_cost=True)
    return M[:3, :3], M[:3, 3]


def align_rigidly(moving: np.ndarray, fixed: np.ndarray) -> np.ndarray:
    """``moving`` (n, 3) moved by the rigid motion that best fits it onto ``fixed`` (n, 3),
    vertices in correspondence (:func:`rigid_fit`)."""
    R, t = rigid_fit(moving, fixed)
    return np.asarray(moving, dtype=float) @ R.T + t


def hausdorff_rel(target: np.ndarray, simulated: np.ndarray, diagonal: float) -> float:
    """Symmetric Hausdorff distance of two poses of one mesh after the best rigid fit,
    over the sheet diagonal.

    Parameters
    ----------
    target, simulated : (n, 3) float
        The same mesh's vertices in two poses, mm.
    diagonal : float
        The flat sheet's diagonal, mm.
    """
    fitted = align_rigidly(simulated, target)
    d1, _ = cKDTree(target).query(fitted)
    d2, _ = cKDTree(fitted).query(target)
    return float(max(d1.max(), d2.max()) / diagonal)
