"""Actuation modes and target fields (paper sections 4 and 6.2, "Mode computation").

At a pose of the target motion, shortening string i by ``dl`` adds the Gauss-Newton string
term ``kappa (len_i - (len_i - dl))^2`` to the prism energy; the system (16) becomes
``(H + 2 kappa J_i^T J_i) u = -2 kappa dl J_i^T``, whose solution is, by Sherman-Morrison,
a multiple of ``H^-1 J_i^T``. So every mode at one pose comes from one factorisation of the
prism Hessian ``H`` (assembled on the model's fixed pattern; cholespy's Cholesky, whose
solves with hundreds of right-hand sides are far cheaper than SuperLU's, or SuperLU when
cholespy is missing: :class:`~stringfold.planner.sim.solver.ManyRHSSolver`) and one
right-hand side per candidate (the rank-one string term never
makes the matrix indefinite). Vertex fields are the eq. 7 averages of the face screws.

Fields are compared with the area-weighted inner product of eq. 2 (lumped: each vertex
carries a third of its faces' flat area), modulo rigid motion (the six rigid fields of the
pose are projected out, so the pinned face does not matter), and normalised (section 6.1).
The target field ``X_j = dS/dt`` is a central difference of the motion's poses.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ..motion.folding import FoldSettings, build_model, crease_drive, default_pin_face
from ..mesh.meshing import CreaseMesh
from ..sim.primo import RigidState
from ..sim.solver import ManyRHSSolver
from ..sim.string_lengths import length_jacobians, vertex_velocity_matrix

log = logging.getLogger(__name__)

__all__ = ["ModeSet", "vertex_masses", "rigid_basis", "compute_modes", "target_field"]


def vertex_masses(mesh: CreaseMesh) -> np.ndarray:
    """(n,) float: a third of the flat area of each vertex's faces (mm^2)."""
    a = mesh.face_areas
    return np.bincount(mesh.faces.ravel(), weights=np.repeat(a / 3, 3), minlength=len(mesh.vertices))


def rigid_basis(P: np.ndarray, mass: np.ndarray) -> np.ndarray:
    """(3n, 6) orthonormal (mass inner product) basis of the rigid velocity fields at P."""
    n = len(P)
    centre = (mass[:, None] * P).sum(axis=0) / mass.sum()
    r = P - centre
    cols = []
    for k in range(3):
        t = np.zeros((n, 3))
        t[:, k] = 1
        cols.append(t.ravel())
        w = np.zeros(3)
        w[k] = 1
        cols.append(np.cross(w, r).ravel())
    B = np.stack(cols, axis=1)
    sq = np.sqrt(np.repeat(mass, 3))[:, None]
    Q, _ = np.linalg.qr(sq * B)
    return Q / sq


def _normalise(X: np.ndarray, mass3: np.ndarray, rigid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project out rigid motion and scale every column to unit norm; return norms too."""
    X = X - rigid @ (rigid.T @ (mass3[:, None] * X))
    norm = np.sqrt(np.einsum("ij,ij,i->j", X, X, mass3))
    return X / np.where(norm > 0, norm, 1.0), norm


@dataclass
class ModeSet:
    """Normalised fields at the time samples, and their Gram matrices.

    Attributes
    ----------
    times : (n,) float
    G : (n, m, m) float
        ``G[j, a, b] = <X_aj, X_bj>``.
    bvec : (n, m) float
        ``<X_aj, X_j>``.
    c : (n,) float
        ``|X_j|^2`` (1 after normalisation).
    valid : (m,) bool
        Candidates whose mode is not (numerically) a rigid motion at every time.
    seconds_factor, seconds_solve : float
        Time in factorisations and in solves over all time samples.
    """

    times: np.ndarray
    G: np.ndarray
    bvec: np.ndarray
    c: np.ndarray
    valid: np.ndarray
    seconds_factor: float
    seconds_solve: float
    fields: list | None = None  # per time, (3n, m) normalised modes (kept on request)
    targets: list | None = None


def target_field(times_all: np.ndarray, V_all: np.ndarray, t: float) -> tuple[int, np.ndarray]:
    """Index of the pose nearest ``t`` and ``dS/dt`` there by central differences."""
    k = int(np.abs(times_all - t).argmin())
    lo, hi = max(k - 1, 0), min(k + 1, len(times_all) - 1)
    return k, (V_all[hi] - V_all[lo]) / (times_all[hi] - times_all[lo])


def compute_modes(mesh: CreaseMesh, motion, times: np.ndarray, va: np.ndarray,
                  vb: np.ndarray, settings: FoldSettings | None = None,
                  keep_fields: bool = False, anchors: np.ndarray | None = None) -> ModeSet:
    """Modes of strings ``va``-``vb`` (mesh vertices) at ``times`` of a motion.

    Parameters
    ----------
    motion : FoldingMotion
        Its ``t``, ``drive_deg``, ``R``, ``trans`` and ``vertices`` are used.
    times : (n,) float
        Time samples t_j.
    settings : FoldSettings
        The prism model's parameters (the motion's own by default).
    anchors : (h, 3) float, optional
        Fixed holes: a string end ``vb = n + h`` (``n`` mesh vertices) is hole h, and the
        string's mode is the pull of its point towards it.
    """
    import time

    s = settings or getattr(motion, "settings", None) or FoldSettings()
    model, _ = build_model(mesh, s)
    target, _, _ = crease_drive(mesh, model, s)
    pin = default_pin_face(mesh)
    mass = vertex_masses(mesh)
    mass3 = np.repeat(mass, 3)
    pattern = model.block_pattern(pin)  # reduced, in elimination order
    n_t, m = len(times), len(va)
    G = np.zeros((n_t, m, m))
    bvec = np.zeros((n_t, m))
    c = np.zeros(n_t)
    valid = np.zeros(m, bool)
    t_fac = t_sol = 0.0
    fields, targets = [], []
    for j, t in enumerate(times):
        k, Xt = target_field(motion.t, motion.vertices, t)
        state = RigidState(motion.R[k], motion.trans[k])
        model.alpha = np.sign(target) * np.minimum(np.abs(target), np.radians(motion.drive_deg[k]))
        vals, _ = model.system_values(state)
        Hk = pattern.assemble(vals, 1e-12)
        t0 = time.perf_counter()
        solver = ManyRHSSolver(Hk)
        t_fac += time.perf_counter() - t0
        Vm = vertex_velocity_matrix(model, state)
        _, J = length_jacobians(model, state, va, vb, Vm, anchors=anchors)
        rhs = -J[:, pattern.full_of].T.toarray()  # shortening: d length = -1
        t0 = time.perf_counter()
        U = pattern.scatter(solver.solve(rhs))
        t_sol += time.perf_counter() - t0
        X = Vm @ U  # (3n, m) vertex fields
        scale = np.sqrt(np.einsum("ij,ij,i->j", X, X, mass3)) + 1e-300
        P = model.vertex_positions(state)
        rigid = rigid_basis(P, mass)
        X, norm = _normalise(X, mass3, rigid)
        valid |= norm > 1e-9 * scale  # not (numerically) a rigid motion
        Xt, _ = _normalise(Xt.reshape(-1, 1), mass3, rigid)
        WX = mass3[:, None] * X
        G[j] = X.T @ WX
        bvec[j] = (WX.T @ Xt).ravel()
        c[j] = float(np.einsum("i,i,i->", Xt.ravel(), Xt.ravel(), mass3))
        if keep_fields:
            fields.append(X)
            targets.append(Xt.ravel())
    log.info("modes: %d candidates x %d times, factor %.2f s, solves %.2f s", m, n_t, t_fac, t_sol)
    return ModeSet(np.asarray(times), G, bvec, c, valid, t_fac, t_sol,
                   fields if keep_fields else None, targets if keep_fields else None)
