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
from scipy.optimize import nnls

from ..motion.folding import FoldSettings, build_model, crease_drive, default_pin_face
from ..sim import background
from ..sim.contact import ContactGuard, contact_step
from ..sim.material import get_material, newtons_per_model_unit
from ..mesh.meshing import CreaseMesh
from ..sim.primo import PrismModel, RigidState
from ..sim.string_lengths import end_positions, vertex_velocity_matrix
from ..sim.terms import Linearisation

log = logging.getLogger(__name__)

#: A thread within this of its set length counts as taut for its tension (mm): the model's
#: threads are rigid, and a real one stretches more under these loads (0.3 mm nylon, 75 mm:
#: EA about 140 N, so 0.5 mm per N).
THREAD_STRETCH_MM = 0.05
#: Gauss-Newton iterations a simulated pose settles by before its tension is read.
TENSION_SETTLE_ITERATIONS = 3
#: Every how many schedule rows the tension is settled and read (the rest interpolated).
TENSION_ROW_STRIDE = 2

from .sim_settings import SimSettings

__all__ = ["SimSettings", "ThreadTerm", "StringDrivenSheet", "simulate", "SimulatedMotion",
           "row_substeps", "schedule_tensions", "sheet_gradient", "TENSION_SETTLE_ITERATIONS", "THREAD_STRETCH_MM"]


class ThreadTerm:
    """Length terms of threads made of segments between vertices or a vertex and a fixed
    point (the anchor).

    Parameters
    ----------
    model : PrismModel
    segments : list of list of (int, int)
        Per thread its segments ``(a, b)`` between mesh vertices; ``b = -1`` is the
        (first) anchor, ``b = n + h`` anchor ``h`` (``n`` mesh vertices: a hole of the base
        plate, :mod:`~stringfold.planner.strings.anchors`).
    anchor : (3,) or (h, 3) float
        The fixed points.
    kind : {"tension", "compression"}
        A thread pulls when longer than its target; a prop pushes when shorter.
    """

    def __init__(self, model: PrismModel, segments, anchor, stiffness: float, cap: float,
                 kind: str = "tension"):
        self.model = model
        self.anchors = np.atleast_2d(np.asarray(anchor, dtype=float))
        self.kappa, self.cap, self.kind = float(stiffness), float(cap), kind
        nv = len(model.vertices)
        self.seg_a = np.array([a for th in segments for a, _ in th], dtype=int)
        self.seg_b = np.array([b for th in segments for _, b in th], dtype=int)
        self.seg_b = np.where(self.seg_b < 0, nv, self.seg_b)  # -1: the first anchor
        if (self.seg_a >= nv).any() or (self.seg_b - nv >= len(self.anchors)).any():
            raise ValueError("a thread segment starts at an anchor or names an anchor that "
                             f"does not exist ({len(self.anchors)} given)")
        self.seg_thread = np.repeat(np.arange(len(segments)), [len(th) for th in segments])
        self.n = len(segments)
        self.target = np.zeros(self.n)

    def _ends(self, V):
        return V[self.seg_a], end_positions(V, self.seg_b, self.anchors)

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

    def linearise(self, state: RigidState) -> Linearisation:
        """Gauss-Newton model of the term: a low-rank Hessian ``J^T diag(d) J`` and the
        gradient.

        ``J`` (r, 6f) holds the length gradients of the r threads in excess (taut threads,
        or props pressed), ``d = 2 kappa``; see :meth:`PrismModel.gauss_newton_step`.
        """
        L, J = self.jacobian(state)
        x = self._excess(L)
        sign = 1.0 if self.kind == "tension" else -1.0
        force = 2 * self.kappa * np.minimum(x, self.cap)  # dE/dx, capped
        grad = sign * np.asarray(J.T @ force).ravel()
        # Gauss-Newton curvature of the quadratic even where the pull is capped, so a
        # capped thread still gives the step a sensible length.
        active = np.flatnonzero(x > 0)
        return Linearisation(grad, low_rank=(J[active], np.full(len(active), 2 * self.kappa)))

    def jacobian(self, state: RigidState):
        """Every thread's length (q,) and its gradient in the face unknowns (q, 6f) sparse."""
        V = self.model.vertex_positions(state)
        pa, pb = self._ends(V)
        d = pa - pb
        seg = np.linalg.norm(d, axis=1)
        e = d / np.maximum(seg, 1e-300)[:, None]
        L = np.bincount(self.seg_thread, weights=seg, minlength=self.n)
        # dL/du through the vertex velocities (eq. 7); the anchor does not move.
        Vm = vertex_velocity_matrix(self.model, state)
        rows = np.repeat(self.seg_thread, 3)
        cols_a = (3 * self.seg_a[:, None] + np.arange(3)).ravel()
        has_b = self.seg_b < len(V)
        rows_b = np.repeat(self.seg_thread[has_b], 3)
        cols_b = (3 * self.seg_b[has_b][:, None] + np.arange(3)).ravel()
        S = sp.csr_matrix((np.r_[e.ravel(), -e[has_b].ravel()], (np.r_[rows, rows_b], np.r_[cols_a, cols_b])),
                          shape=(self.n, Vm.shape[0]))
        return L, (S @ Vm).tocsr()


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
    target, _, _ = crease_drive(mesh, model, fs)
    model.alpha = np.sign(target) * math.radians(s.rest_angle_deg)
    return model, model.alpha.copy()


class StringDrivenSheet:
    """The precreased sheet and its threads, stepped one length setting at a time.

    :func:`simulate` runs a whole schedule on it; the emulated winches of
    :mod:`firmware_sim` step it as their threads are reeled in.

    Parameters
    ----------
    mesh : CreaseMesh
    thread_segments : list of list of (int, int)
        See :class:`ThreadTerm`.
    anchor : (3,) or (h, 3) float
    settings : SimSettings, optional
    props : tuple of (list of list of (int, int), (p,) float), optional
        Spacers as segments and their lengths.
    relax : bool
        Relax the flat sheet first (below); False leaves it flat (for a sheet that is then
        put in a pose, as :func:`schedule_tensions` does).

    On construction the flat sheet relaxes under its rest angles alone (threads slack),
    which picks the folding side.

    Attributes
    ----------
    material : Material
        ``settings.material``'s preset.
    newtons_per_unit : float
        N of tension per unit of the model's pull (N/mm per unit of model energy; see
        :func:`planner.sim.material.newtons_per_model_unit`).

    Raises
    ------
    InputError
        ``settings.material`` is no preset.
    """

    def __init__(self, mesh: CreaseMesh, thread_segments, anchor=None, settings: SimSettings | None = None,
                 props=None, relax: bool = True):
        s = self.settings = settings or SimSettings()
        self.mesh = mesh
        self.material = get_material(s.material)
        self.model, _ = sim_model(mesh, s)
        self.newtons_per_unit = newtons_per_model_unit(self.model, self.material)
        self.pin = default_pin_face(mesh)
        anchor = np.zeros(3) if anchor is None else np.asarray(anchor, dtype=float)
        weight = float(self.model.W[:, 0, 0].mean() * 3)
        self.threads = ThreadTerm(self.model, thread_segments, anchor, s.stiffness * weight, s.cap)
        self.terms = [self.threads]
        if props is not None and len(props[1]):
            # A prop is a rigid spacer: ten times stiffer than a thread and never capped.
            spacer = ThreadTerm(self.model, props[0], anchor, 10 * s.stiffness * weight, 1e12,
                                "compression")
            spacer.target = np.asarray(props[1], dtype=float)
            self.terms.append(spacer)
        self.contact = (ContactGuard(mesh, self.model, float(mesh.edge_lengths().mean()), FoldSettings())
                        if s.contact else None)
        self.rest_edge = mesh.edge_lengths()
        self.state = RigidState.identity(len(mesh.faces))
        self.slack = np.zeros(self.threads.n, dtype=bool)
        self.contact_pairs = 0
        self.threads.target = self.threads.lengths(self.state) + 1e9  # slack while relaxing
        self.iterate(s.relax_iterations if relax else 0)
        self._V = self.model.vertex_positions(self.state)

    def iterate(self, n: int) -> int:
        """Run up to ``n`` contact-guarded Gauss-Newton iterations; returns how many took."""
        done = 0
        for _ in range(n):
            res, self.contact_pairs = contact_step(self.model, self.state, self.pin,
                                                   self.contact, self.terms)
            if not res.accepted:
                break
            self.state = res.state
            done += 1
        self._V = self.model.vertex_positions(self.state)
        return done

    def pull(self, lengths, iterations: int | None = None) -> None:
        """Set every thread's length (mm) and let the sheet follow.

        Threads marked :attr:`slack` (a broken thread) exert no force whatever their length.
        """
        target = np.asarray(lengths, dtype=float).copy()
        target[self.slack] = 1e12
        self.threads.target = target
        self.iterate(self.settings.iterations_per_step if iterations is None else iterations)

    @property
    def vertices(self) -> np.ndarray:
        """(n, 3) float: vertex positions now (mm)."""
        return self._V

    def thread_lengths(self) -> np.ndarray:
        """(q,) float: each thread's pulled length on the sheet now (mm)."""
        return self.threads.lengths(self.state, self._V)

    def excess(self) -> np.ndarray:
        """(q,) float: how much longer than its set length each thread is (mm, >= 0): the
        stretch that carries its tension."""
        x = np.maximum(self.thread_lengths() - self.threads.target, 0.0)
        x[self.slack] = 0.0
        return x

    def thread_pull(self, stretch_mm: float = THREAD_STRETCH_MM) -> np.ndarray:
        """(q,) float: the pull of each taut thread that balances the sheet now, in model
        units (energy per mm of thread; 0 for a slack thread).

        The quasi-static tension: the forces of the sheet's elasticity (its rest angles
        included), of the contact barrier and of the props on the face unknowns, resolved
        onto the taut threads' length gradients by non-negative least squares (threads only
        pull). Unlike the thread terms' own penalty ``2 kappa x`` it does not depend on how
        far the last Gauss-Newton iterations left the threads stretched. Taut means within
        ``stretch_mm`` of the set length (default :data:`THREAD_STRETCH_MM`; the threads are
        rigid in the model, a real one stretches more than that under these loads).
        """
        out = np.zeros(self.threads.n)
        L, J = self.threads.jacobian(self.state)
        taut = np.flatnonzero((L > self.threads.target - stretch_mm) & ~self.slack)
        if not len(taut):
            return out
        g = sheet_gradient(self.model, self.state)
        for term in self.terms[1:]:
            g = g + term.linearise(self.state).grad
        if self.contact is not None and self.contact_pairs:  # the last step met contact
            barrier = self.contact.barrier(self.state, self._V)
            if len(barrier):
                g = g + barrier.linearise(self.state).grad
        keep = np.ones(g.size, dtype=bool)
        keep[6 * self.pin:6 * self.pin + 6] = False  # the pinned face does not move
        A = J[taut].toarray()[:, keep].T
        out[taut], _ = nnls(A, -g[keep])
        return out

    def tension_n(self, stretch_mm: float = THREAD_STRETCH_MM) -> np.ndarray:
        """(q,) float: :meth:`thread_pull` in newtons for the sheet's material."""
        return self.thread_pull(stretch_mm) * self.newtons_per_unit

    def max_strain(self) -> float:
        V = self._V
        now = np.linalg.norm(V[self.mesh.edges[:, 1]] - V[self.mesh.edges[:, 0]], axis=1)
        return float(np.abs(now / self.rest_edge - 1).max())


def simulate(mesh: CreaseMesh, thread_segments, anchor, schedule_t: np.ndarray,
             schedule_lengths: np.ndarray, settings: SimSettings | None = None,
             props=None, progress=None) -> SimulatedMotion:
    """Pull the threads along a schedule.

    Parameters
    ----------
    thread_segments : list of list of (int, int)
        See :class:`ThreadTerm`.
    anchor : (3,) or (h, 3) float
    schedule_t : (k,) float
        Fold progress of each step.
    schedule_lengths : (k, q) float
        Thread length of every loop at every step (mm).
    props : tuple of (list of list of (int, int), (p,) float), optional
        Spacers as segments and their lengths.
    """
    with background.sequential_blas():
        return _simulate(StringDrivenSheet(mesh, thread_segments, anchor, settings, props),
                         schedule_t, schedule_lengths, progress)


def _simulate(sheet, schedule_t, schedule_lengths, progress) -> SimulatedMotion:
    lengths = np.asarray(schedule_lengths, dtype=float)
    substeps = row_substeps(lengths, sheet.settings.substep_ratio)
    R, T, Vs, L, strain = [], [], [], [], []
    for k, t in enumerate(schedule_t):
        for j in range(1, substeps[k]):  # a big row in steps of the usual size
            sheet.pull(lengths[k - 1] + (lengths[k] - lengths[k - 1]) * (j / substeps[k]))
        sheet.pull(lengths[k])
        R.append(sheet.state.R.copy())
        T.append(sheet.state.t.copy())
        Vs.append(sheet.vertices)
        L.append(sheet.thread_lengths())
        strain.append(sheet.max_strain())
        if progress is not None:
            progress(k + 1, len(schedule_t), {"t": float(t)})
    return SimulatedMotion(np.asarray(schedule_t), np.array(R), np.array(T), np.array(Vs),
                           np.array(L), np.array(strain))


def row_substeps(lengths: np.ndarray, ratio: float) -> np.ndarray:
    """(k,) int: the steps :func:`simulate` pulls each schedule row in (see
    :class:`SimSettings` ``substep_ratio``; the first row 1).

    Parameters
    ----------
    lengths : (k, q) float
        Thread lengths at every row (mm).
    ratio : float
        Largest row change allowed in one step, over the median row change (0: no limit).
    """
    n = np.ones(len(lengths), dtype=int)
    if ratio <= 0 or len(lengths) < 2 or lengths.shape[1] == 0:
        return n
    change = np.abs(np.diff(lengths, axis=0)).max(axis=1)
    moving = change[change > 0]
    if len(moving) == 0:
        return n
    n[1:] = np.maximum(np.ceil(change / (ratio * np.median(moving)) - 1e-9), 1).astype(int)
    return n


def sheet_gradient(model: PrismModel, state: RigidState) -> np.ndarray:
    """(6f,) float: gradient of the prism energy in the face unknowns (the gradient half of
    :meth:`PrismModel.system`, without assembling its Hessian)."""
    yi, yj, d = model.gaps(state)
    Wd = np.einsum("ekl,ela->eka", model.W, d)
    blk = np.arange(6)
    ri = 6 * model.fi[:, None] + blk
    rj = 6 * model.fj[:, None] + blk
    gi = 2 * np.concatenate([np.cross(yi, Wd).sum(axis=1), Wd.sum(axis=1)], axis=1)
    gj = -2 * np.concatenate([np.cross(yj, Wd).sum(axis=1), Wd.sum(axis=1)], axis=1)
    return np.bincount(np.r_[ri.ravel(), rj.ravel()], weights=np.r_[gi.ravel(), gj.ravel()],
                       minlength=6 * model.n_faces)


def schedule_tensions(mesh: CreaseMesh, thread_segments, anchor, motion: SimulatedMotion,
                      schedule_lengths: np.ndarray, settings: SimSettings | None = None,
                      props=None, iterations: int = TENSION_SETTLE_ITERATIONS,
                      stride: int = TENSION_ROW_STRIDE) -> np.ndarray:
    """(k, q) float: each thread's tension (N, the settings' material) at each row of a
    simulated schedule.

    Every ``stride``-th row's pose of ``motion`` (the output of :func:`simulate` for these
    lengths; the last row too) settles by ``iterations`` more Gauss-Newton iterations on a
    copy before :meth:`StringDrivenSheet.tension_n` is taken: a schedule's few iterations
    per row leave the sheet short of equilibrium, and its unbalanced forces would read as
    tension (up to ten times the settled value on the built-in pleat; settled, it changes
    little with more). The rows between are interpolated. A row whose pose cannot settle
    (every step refused: threads at the edge of slack) keeps its higher figure, so the peak
    is an upper estimate. The simulated poses, and so every geometric figure, are not
    touched.
    """
    sheet = StringDrivenSheet(mesh, thread_segments, anchor, settings, props, relax=False)
    n = len(motion.t)
    rows = np.unique(np.r_[np.arange(0, n, max(1, int(stride))), n - 1])
    at = np.zeros((len(rows), sheet.threads.n))
    for i, k in enumerate(rows):
        sheet.state = RigidState(motion.R[k].copy(), motion.trans[k].copy())
        sheet.pull(schedule_lengths[k], iterations)
        at[i] = sheet.tension_n()
    return np.stack([np.interp(np.arange(n), rows, col) for col in at.T], axis=1)
