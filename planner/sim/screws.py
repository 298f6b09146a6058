"""Rigid motions of the faces and their helical updates (the exponential of a screw).

:class:`RigidState` holds every face's transform ``T_k(x) = R_k x + t_k``;
:func:`helical_update` composes each with the helical motion of its screw ``(c, cbar)``,
the step of the prism model's Gauss-Newton iterations (paper eq. 13). With numba installed
the update runs as a compiled kernel (:mod:`~stringfold.planner.sim.prism_kernels`, the
same formulas); :func:`compiled` gives the model those kernels.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .jit import kernels

__all__ = ["RigidState", "compiled", "helical_update"]


def compiled():
    """The prism model's compiled kernels (:mod:`~stringfold.planner.sim.prism_kernels`)
    or None (:func:`~stringfold.planner.sim.jit.kernels`)."""
    return kernels("prism_kernels")


@dataclass
class RigidState:
    """Per-face rigid transforms.

    Attributes
    ----------
    R : (f, 3, 3) float
    t : (f, 3) float
    """

    R: np.ndarray
    t: np.ndarray

    @classmethod
    def identity(cls, n_faces: int) -> "RigidState":
        return cls(np.tile(np.eye(3), (n_faces, 1, 1)), np.zeros((n_faces, 3)))

    def copy(self) -> "RigidState":
        return RigidState(self.R.copy(), self.t.copy())

    def apply(self, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Transform ``points`` (k, 3) by the transforms of ``faces`` (k,)."""
        faces = np.asarray(faces)
        return ((np.take(self.R, faces, axis=0) @ np.asarray(points, dtype=float)[:, :, None])[:, :, 0]
                + np.take(self.t, faces, axis=0))


def _skew(v: np.ndarray) -> np.ndarray:
    """(..., 3, 3) cross-product matrices: ``skew(v) @ w == cross(v, w)``."""
    z = np.zeros(v.shape[:-1])
    return np.stack([
        np.stack([z, -v[..., 2], v[..., 1]], -1),
        np.stack([v[..., 2], z, -v[..., 0]], -1),
        np.stack([-v[..., 1], v[..., 0], z], -1),
    ], -2)


def helical_update(state: RigidState, u: np.ndarray, step: float = 1.0) -> RigidState:
    """Compose every transform with the helical motion of its screw ``step * (c, cbar)``.

    The velocity field ``v(x) = cbar + c x x`` has axis direction ``c/|c|``, a point
    ``a = c x cbar / |c|^2`` on it and pitch ``p = c.cbar / |c|^2``: rotate by ``|c|``
    about the axis and slide ``p |c|`` along it (the exponential of the twist). The
    rotation is Rodrigues' formula in closed form; one Newton-Schulz step of the polar
    decomposition re-orthonormalises the composed rotation (rounding would otherwise
    accumulate over thousands of steps; an SVD per face cost 10x more).

    Parameters
    ----------
    state : RigidState
    u : (f, 6) float
        ``(c, cbar)`` per face.
    step : float

    Returns
    -------
    RigidState
    """
    kernels = compiled()
    if kernels is not None:
        return RigidState(*kernels.helical(state.R, state.t, u, step))
    c = step * u[:, :3]
    cbar = step * u[:, 3:]
    ang = np.sqrt(np.einsum("ij,ij->i", c, c))
    small = ang < 1e-12
    safe = np.where(small, 1.0, ang)
    g = c / safe[:, None]
    sn = np.sin(ang)
    vc = 1.0 - np.cos(ang)
    # Rodrigues: I + sin K + (1 - cos) K^2 with K^2 = g g^T - I.
    rot = (vc[:, None, None] * g[:, :, None]) * g[:, None, :]
    diag = 1.0 - vc
    rot[:, 0, 0] += diag
    rot[:, 1, 1] += diag
    rot[:, 2, 2] += diag
    sg = sn[:, None] * g
    rot[:, 0, 1] -= sg[:, 2]
    rot[:, 0, 2] += sg[:, 1]
    rot[:, 1, 0] += sg[:, 2]
    rot[:, 1, 2] -= sg[:, 0]
    rot[:, 2, 0] -= sg[:, 1]
    rot[:, 2, 1] += sg[:, 0]
    a = np.cross(c, cbar) / (safe**2)[:, None]
    pitch = np.einsum("ij,ij->i", c, cbar) / safe**2
    trans = a - (rot @ a[:, :, None])[:, :, 0] + (pitch * ang)[:, None] * g
    if small.any():
        rot[small] = np.eye(3) + _skew(c[small])  # first order for a vanishing rotation
        trans[small] = cbar[small]
    R = rot @ state.R
    # Newton-Schulz: R (3 I - R^T R) / 2, the nearest rotation to second order.
    R = 1.5 * R - 0.5 * R @ (R.transpose(0, 2, 1) @ R)
    t = (rot @ state.t[:, :, None])[:, :, 0] + trans
    return RigidState(R, t)
