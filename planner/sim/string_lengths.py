"""String lengths on the deforming sheet and their Jacobians (used by the modes; the
thread terms of eq. 15 are :class:`planner.string_simulation.ThreadTerm`).

A thread is attached at mesh vertices; a vertex moves with the average of its copies in
its incident faces (eq. 7), so under the screw velocities ``u = (c, cbar)`` of the faces
``dp = mean_f (c_f x y_f + cbar_f)``. The length of a polyline through such points changes
by ``J u`` with ``J`` sparse over the faces around its points.

Fixed points (anchors: holes of the base plate a thread runs through) take the ids after
the mesh's vertices: end ``n + h`` of a string is anchor ``h`` (``n`` vertices), and it does
not move.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .primo import PrismModel, RigidState

__all__ = ["vertex_velocity_matrix", "length_jacobians", "end_positions"]


def end_positions(V: np.ndarray, ends: np.ndarray, anchors: np.ndarray | None = None) -> np.ndarray:
    """(k, 3) float: positions of string ends, vertex ids below ``len(V)``, anchors after.

    Parameters
    ----------
    V : (n, 3) float
    ends : (k,) int
    anchors : (h, 3) float, optional
    """
    ends = np.asarray(ends, dtype=int)
    n = len(V)
    fixed = ends >= n
    if not fixed.any():
        return V[ends]
    if anchors is None or (ends[fixed] - n).max() >= len(anchors):
        raise IndexError(f"string end {int(ends.max())} is neither a vertex (< {n}) nor an anchor")
    out = np.empty((len(ends), 3))
    out[~fixed] = V[ends[~fixed]]
    out[fixed] = np.asarray(anchors, dtype=float)[ends[fixed] - n]
    return out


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
                     velocity: sp.csr_matrix | None = None, anchors: np.ndarray | None = None):
    """Lengths and length Jacobians of straight strings between vertices ``a`` and ``b``
    (``b`` may be an anchor, ``n + h``: see the module docstring).

    Returns
    -------
    length : (m,) float
    J : (m, 6f) sparse
        ``d length = J u``.
    """
    Vm = vertex_velocity_matrix(model, state) if velocity is None else velocity
    P = model.vertex_positions(state)
    a, b = np.asarray(a, dtype=int), np.asarray(b, dtype=int)
    d = P[a] - end_positions(P, b, anchors)
    length = np.linalg.norm(d, axis=1)
    e = d / length[:, None]
    m = len(a)
    moves = b < len(P)
    # d length = e . (dp_a - dp_b): a row combination of the velocity matrix; an anchor
    # end does not move.
    rows = np.r_[np.repeat(np.arange(m), 3), np.repeat(np.flatnonzero(moves), 3)]
    cols = np.r_[(3 * a[:, None] + np.arange(3)).ravel(), (3 * b[moves][:, None] + np.arange(3)).ravel()]
    vals = np.r_[e.ravel(), -e[moves].ravel()]
    S = sp.csr_matrix((vals, (rows, cols)), shape=(m, Vm.shape[0]))
    return length, (S @ Vm).tocsr()
