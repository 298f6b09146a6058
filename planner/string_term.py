"""Thread lengths on the deforming sheet: Jacobians and the loop-length term (eq. 15).

A thread is attached at mesh vertices; a vertex moves with the average of its copies in
its incident faces (eq. 7), so under the screw velocities ``u = (c, cbar)`` of the faces
``dp = mean_f (c_f x y_f + cbar_f)``. The length of a polyline through such points changes
by ``J u`` with ``J`` sparse over the faces around its points.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .primo import PrismModel, RigidState

__all__ = ["vertex_velocity_matrix", "length_jacobians", "StringLengthTerm"]


def _corners(model: PrismModel):
    """Corner arrays (vertex, face) of every face corner."""
    f = model.faces
    return f.ravel(), np.repeat(np.arange(len(f)), 3)


def vertex_velocity_matrix(model: PrismModel, state: RigidState) -> sp.csr_matrix:
    """(3n, 6f) sparse: vertex velocities (eq. 7 averages) from face screw velocities."""
    v, f = _corners(model)
    y = state.apply(f, model.vertices[v])
    n = len(model.vertices)
    count = np.bincount(v, minlength=n).astype(float)
    w = 1.0 / count[v]
    # velocity of a corner: c x y + cbar = -[y]x c + cbar
    rows, cols, vals = [], [], []
    skew = np.zeros((len(v), 3, 3))
    skew[:, 0, 1], skew[:, 0, 2] = y[:, 2], -y[:, 1]
    skew[:, 1, 0], skew[:, 1, 2] = -y[:, 2], y[:, 0]
    skew[:, 2, 0], skew[:, 2, 1] = y[:, 1], -y[:, 0]  # = -[y]x
    for a in range(3):
        for b in range(3):
            rows.append(3 * v + a)
            cols.append(6 * f + b)
            vals.append(w * skew[:, a, b])
        rows.append(3 * v + a)
        cols.append(6 * f + 3 + a)
        vals.append(w)
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(3 * n, 6 * model.n_faces))


def length_jacobians(model: PrismModel, state: RigidState, a: np.ndarray, b: np.ndarray,
                     velocity: sp.csr_matrix | None = None):
    """Lengths and length Jacobians of straight strings between vertices ``a`` and ``b``.

    Returns
    -------
    length : (m,) float
    J : (m, 6f) sparse
        ``d length = J u``.
    """
    Vm = vertex_velocity_matrix(model, state) if velocity is None else velocity
    P = model.vertex_positions(state)
    d = P[a] - P[b]
    length = np.linalg.norm(d, axis=1)
    e = d / length[:, None]
    m = len(a)
    # d length = e . (dp_a - dp_b): a row combination of the velocity matrix.
    rows = np.repeat(np.arange(m), 6)
    cols = np.concatenate([3 * a[:, None] + np.arange(3), 3 * b[:, None] + np.arange(3)], axis=1).ravel()
    vals = np.concatenate([e, -e], axis=1).ravel()
    S = sp.csr_matrix((vals, (rows, cols)), shape=(m, Vm.shape[0]))
    return length, (S @ Vm).tocsr()


class StringLengthTerm:
    """Loop-length penalties ``kappa (L - l)^2`` (eq. 15), Gauss-Newton (rank one each).

    Parameters
    ----------
    model : PrismModel
    loops : list of (k,) int
        Mesh vertices each loop passes through, in order (an open polyline).
    target : (q,) float
        Prescribed loop lengths (mm).
    stiffness : float
    tension_only : bool
        A loop longer than its target pulls; a slack one (shorter) exerts no force.
    """

    def __init__(self, model: PrismModel, loops, target, stiffness: float, tension_only: bool = True):
        self.model = model
        self.loops = [np.asarray(lp) for lp in loops]
        self.target = np.asarray(target, dtype=float)
        self.kappa = float(stiffness)
        self.tension_only = tension_only
        seg_a = np.concatenate([lp[:-1] for lp in self.loops])
        seg_b = np.concatenate([lp[1:] for lp in self.loops])
        self.seg_loop = np.repeat(np.arange(len(self.loops)), [len(lp) - 1 for lp in self.loops])
        self.a, self.b = seg_a, seg_b

    def lengths(self, state: RigidState) -> np.ndarray:
        P = self.model.vertex_positions(state)
        seg = np.linalg.norm(P[self.a] - P[self.b], axis=1)
        return np.bincount(self.seg_loop, weights=seg, minlength=len(self.loops))

    def _excess(self, L):
        x = L - self.target
        return np.maximum(x, 0.0) if self.tension_only else x

    def energy(self, state: RigidState) -> float:
        return float(self.kappa * (self._excess(self.lengths(state)) ** 2).sum())

    def gauss_newton(self, state: RigidState):
        seg_len, Jseg = length_jacobians(self.model, state, self.a, self.b)
        L = np.bincount(self.seg_loop, weights=seg_len, minlength=len(self.loops))
        agg = sp.csr_matrix((np.ones(len(self.a)), (self.seg_loop, np.arange(len(self.a)))),
                            shape=(len(self.loops), len(self.a)))
        J = (agg @ Jseg).tocsr()  # (q, 6f)
        x = self._excess(L)
        active = (x > 0) | (~self.tension_only)
        grad = 2 * self.kappa * (J.T @ x)
        Ja = J[np.flatnonzero(active)]
        H = (2 * self.kappa * (Ja.T @ Ja)).tocoo()
        return H.row, H.col, H.data, np.asarray(grad).ravel()
