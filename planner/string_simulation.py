"""String-driven folding (paper section 4, "Simulation", eq. 15) and its validation.

The sheet is the prism model of a precreased sheet: creases are weak (prism height
``crease_height`` times the panels') and remember a small rest angle in their fold
direction (``rest_angle_deg``); with both, strings fold it into the target rather than
into a nearby shape of about the same energy (measured on a feasibility prototype; either
alone failed). Threads pull through loop-length terms ``kappa (L - l)^2`` that act only in
tension (a slack thread exerts no force) and whose pull is capped at the winch's
(``tension_cap``: beyond an excess of ``cap`` mm the penalty grows linearly, so the force
stays at ``2 kappa cap``). Props are the opposite: a spacer of length l keeps two points at
least l apart. Self-contact as in the target motion.

A schedule gives every loop's length at times t_k; at each step the lengths are set and a
few Gauss-Newton iterations follow. The first step relaxes the flat sheet under its rest
angles alone, which picks the folding side.

Validation: at each scheduled time the simulated sheet is aligned rigidly to the target
pose at the same fold progress t (Kabsch on the mesh vertices, which correspond one to one)
and the symmetric Hausdorff distance between the two vertex sets is taken, relative to the
sheet diagonal.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from .folding_motion import ContactGuard, FoldSettings, _crease_drive, _pin_face, build_model, contact_step
from .meshing import CreaseMesh
from .primo import PrismModel, RigidState
from .string_term import vertex_velocity_matrix

log = logging.getLogger(__name__)

__all__ = ["SimSettings", "ThreadTerm", "simulate", "hausdorff_rel", "SimulatedMotion"]


@dataclass(frozen=True)
class SimSettings:
    """Parameters of the string-driven sheet.

    ``crease_height`` and ``rest_angle_deg`` model precreasing; ``stiffness`` is the loop
    term's kappa relative to the mean prism edge weight; ``cap`` the thread excess (mm)
    beyond which the pull no longer grows (the winch's tension limit).
    """

    crease_height: float = 0.1
    rest_angle_deg: float = 10.0
    stiffness: float = 20.0
    cap: float = 2.0
    iterations_per_step: int = 2
    relax_iterations: int = 20
    contact: bool = True


class ThreadTerm:
    """Length terms of threads made of segments between vertices or a vertex and a fixed
    point (the anchor).

    Parameters
    ----------
    model : PrismModel
    segments : list of list of (int, int)
        Per thread its segments ``(a, b)`` between mesh vertices; ``b = -1`` is the anchor.
    anchor : (3,) float
    kind : {"tension", "compression"}
        A thread pulls when longer than its target; a prop pushes when shorter.
    """

    def __init__(self, model: PrismModel, segments, anchor, stiffness: float, cap: float,
                 kind: str = "tension"):
        self.model = model
        self.anchor = np.asarray(anchor, dtype=float)
        self.kappa, self.cap, self.kind = float(stiffness), float(cap), kind
        self.seg_a = np.array([a for th in segments for a, _ in th], dtype=int)
        self.seg_b = np.array([b for th in segments for _, b in th], dtype=int)
        self.seg_thread = np.repeat(np.arange(len(segments)), [len(th) for th in segments])
        self.n = len(segments)
        self.target = np.zeros(self.n)

    def _ends(self, V):
        pa = V[self.seg_a]
        pb = np.where(self.seg_b[:, None] >= 0, V[np.maximum(self.seg_b, 0)], self.anchor)
        return pa, pb

    def lengths(self, state: RigidState, V=None) -> np.ndarray:
        V = self.model.vertex_positions(state) if V is None else V
        pa, pb = self._ends(V)
        seg = np.linalg.norm(pa - pb, axis=1)
        return np.bincount(self.seg_thread, weights=seg, minlength=self.n)

    def _excess(self, L):
        x = L - self.target if self.kind == "tension" else self.target - L
        return np.maximum(x, 0.0)

    def energy(self, state: RigidState) -> float:
        x = self._excess(self.lengths(state))
        quad = np.minimum(x, self.cap)
        return float(self.kappa * (quad**2 + 2 * self.cap * (x - quad)).sum())

    def gauss_newton(self, state: RigidState):
        V = self.model.vertex_positions(state)
        pa, pb = self._ends(V)
        d = pa - pb
        seg = np.linalg.norm(d, axis=1)
        e = d / np.maximum(seg, 1e-300)[:, None]
        L = np.bincount(self.seg_thread, weights=seg, minlength=self.n)
        x = self._excess(L)
        # dL/du through the vertex velocities (eq. 7); the anchor does not move.
        Vm = vertex_velocity_matrix(self.model, state)
        rows = np.repeat(self.seg_thread, 3)
        cols_a = (3 * self.seg_a[:, None] + np.arange(3)).ravel()
        has_b = self.seg_b >= 0
        rows_b = np.repeat(self.seg_thread[has_b], 3)
        cols_b = (3 * self.seg_b[has_b][:, None] + np.arange(3)).ravel()
        S = sp.csr_matrix((np.r_[e.ravel(), -e[has_b].ravel()], (np.r_[rows, rows_b], np.r_[cols_a, cols_b])),
                          shape=(self.n, Vm.shape[0]))
        J = (S @ Vm).tocsr()
        sign = 1.0 if self.kind == "tension" else -1.0
        force = 2 * self.kappa * np.minimum(x, self.cap)  # dE/dx, capped
        grad = sign * (J.T @ force)
        # Gauss-Newton curvature of the quadratic even where the pull is capped, so a
        # capped thread still gives the step a sensible length.
        active = np.flatnonzero(x > 0)
        Ja = J[active]
        H = (2 * self.kappa * (Ja.T @ Ja)).tocoo()
        return H.row, H.col, H.data, np.asarray(grad).ravel()


@dataclass
class SimulatedMotion:
    """Poses of the string-driven sheet at the scheduled times."""

    t: np.ndarray
    R: np.ndarray
    trans: np.ndarray
    vertices: np.ndarray
    loop_lengths: np.ndarray  # (k, q) achieved thread lengths
    max_rel_edge_change: np.ndarray  # (k,)


def sim_model(mesh: CreaseMesh, s: SimSettings) -> tuple[PrismModel, np.ndarray]:
    """The precreased prism model and its rest-angle drive."""
    fs = FoldSettings(crease_height=s.crease_height)
    model, _ = build_model(mesh, fs)
    target, _, _ = _crease_drive(mesh, model, fs)
    model.alpha = np.sign(target) * math.radians(s.rest_angle_deg)
    return model, model.alpha.copy()


def simulate(mesh: CreaseMesh, thread_segments, anchor, schedule_t: np.ndarray,
             schedule_lengths: np.ndarray, settings: SimSettings | None = None,
             props=None, progress=None) -> SimulatedMotion:
    """Pull the threads along a schedule.

    Parameters
    ----------
    thread_segments : list of list of (int, int)
        See :class:`ThreadTerm`.
    anchor : (3,) float
    schedule_t : (k,) float
        Fold progress of each step.
    schedule_lengths : (k, q) float
        Thread length of every loop at every step (mm).
    props : tuple of (list of list of (int, int), (p,) float), optional
        Spacers as segments and their lengths.
    """
    s = settings or SimSettings()
    model, _ = sim_model(mesh, s)
    pin = _pin_face(mesh)
    weight = float(model.W[:, 0, 0].mean() * 3)
    threads = ThreadTerm(model, thread_segments, anchor, s.stiffness * weight, s.cap)
    terms = [threads]
    if props is not None and len(props[1]):
        # A prop is a rigid spacer: ten times stiffer than a thread and never capped.
        spacer = ThreadTerm(model, props[0], anchor, 10 * s.stiffness * weight, 1e12, "compression")
        spacer.target = np.asarray(props[1], dtype=float)
        terms.append(spacer)
    contact = ContactGuard(mesh, model, float(mesh.edge_lengths().mean()), FoldSettings()) if s.contact else None

    def step(state, extra_terms, n_iter):
        for _ in range(n_iter):
            res, _ = contact_step(model, state, pin, contact, extra_terms)
            if not res.accepted:
                break
            state = res.state
        return state

    state = RigidState.identity(len(mesh.faces))
    threads.target = threads.lengths(state) + 1e9  # slack while the creases relax
    state = step(state, terms, s.relax_iterations)
    rest = mesh.edge_lengths()
    R, T, Vs, L, strain = [], [], [], [], []
    for k, t in enumerate(schedule_t):
        threads.target = np.asarray(schedule_lengths[k], dtype=float)
        state = step(state, terms, s.iterations_per_step)
        V = model.vertex_positions(state)
        now = np.linalg.norm(V[mesh.edges[:, 1]] - V[mesh.edges[:, 0]], axis=1)
        R.append(state.R.copy())
        T.append(state.t.copy())
        Vs.append(V)
        L.append(threads.lengths(state, V))
        strain.append(float(np.abs(now / rest - 1).max()))
        if progress is not None:
            progress(k + 1, len(schedule_t), {"t": float(t)})
    return SimulatedMotion(np.asarray(schedule_t), np.array(R), np.array(T), np.array(Vs),
                           np.array(L), np.array(strain))


def hausdorff_rel(target: np.ndarray, simulated: np.ndarray, diagonal: float) -> float:
    """Symmetric Hausdorff distance of two poses of one mesh after the best rigid fit,
    over the sheet diagonal."""
    ca, cb = target.mean(axis=0), simulated.mean(axis=0)
    U, _, Vt = np.linalg.svd((simulated - cb).T @ (target - ca))
    D = np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))])
    fitted = (simulated - cb) @ (U @ D @ Vt) + ca
    d1, _ = cKDTree(target).query(fitted)
    d2, _ = cKDTree(fitted).query(target)
    return float(max(d1.max(), d2.max()) / diagonal)
