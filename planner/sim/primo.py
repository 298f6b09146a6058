"""The PriMo prism deformation model (Botsch et al. 2006; paper section 6.2).

Every face k of the flat mesh carries a rigid transform ``T_k(x) = R_k x + t_k``. Across
each interior edge between faces i and j the model penalises gaps between corresponding
points of the two transformed faces:

* the edge itself (eq. 8): ``A_ij = (|d0|^2 + d0.d1 + |d1|^2) / 3`` for the gaps ``d0, d1``
  at the edge's ends, i.e. weights ``M1 = [[1/3, 1/6], [1/6, 1/3]]``;
* the prism side faces (eq. 10), the face extruded by ``+-h`` along its normal: bilinear
  over the four corners ``(a-, b-, a+, b+)`` with weights ``M1 (x) M1``.

``f = sum a_ij A_ij + lambda sum w_ij E_ij`` (eq. 11), with
``a_ij = w_ij = |e_ij|^2 / (|F_i| + |F_j|)`` (PriMo's weight; the numerics notes say both
may take it). Fold angles are driven by inclining the prism normals on both sides of a
crease edge by ``alpha / 2`` about the edge (eq. 14).

Minimisation is Gauss-Newton on instantaneous kinematics (eq. 13): every transformed point
``y`` moves as ``y + c x y + cbar``, so each gap is linear in the 6-vectors ``(c, cbar)``;
the exact helical motion of that screw updates each transform. All assembly is vectorised
over edges; the sparse solve is SuperLU in a geometric nested-dissection order, measured
here faster than cholespy at every size up to 25k faces and than SuperLU's own orderings
(benchmarks/bench_solvers.py); it needs no extra wheel. (Reusing the last factor as a preconditioner
for conjugate gradients was tried: the systems are so ill-conditioned that it took 80-250
iterations after a 1-degree step, slower than factoring anew.)
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from . import screws
from .screws import RigidState, helical_update
from .solver import nested_dissection
from .sparse_pattern import BlockPattern

log = logging.getLogger(__name__)

__all__ = ["PrismModel", "RigidState", "M1", "M_PRISM", "helical_update", "StepResult"]

M1 = np.array([[1 / 3, 1 / 6], [1 / 6, 1 / 3]])
M_PRISM = np.kron(M1, M1)  # corner order (a-, b-, a+, b+)


class PrismModel:
    """PriMo energy of a triangle mesh, its Gauss-Newton system and its rigid updates.

    Parameters
    ----------
    vertices : (n, 3) float
        Flat rest positions (z = 0).
    faces : (f, 3) int
        Counter-clockwise seen from +z.
    edges : (e, 2) int
    edge_faces : (e, 2) int
        Faces beside each edge, -1 where there is none.
    height : (e,) float or float
        Prism half-height h per interior edge (mm).
    bend : (e,) float or float
        Multiplier of the prism term per edge (0 makes a free hinge).
    lam : float
        lambda of eq. 11.
    """

    def __init__(self, vertices, faces, edges, edge_faces, height, bend=1.0, lam=0.1):
        self.vertices = np.asarray(vertices, dtype=float)
        self.faces = np.asarray(faces)
        inner = (edge_faces[:, 0] >= 0) & (edge_faces[:, 1] >= 0)
        self.edge_index = np.flatnonzero(inner)
        e = edges[inner]
        fi, fj = edge_faces[inner, 0], edge_faces[inner, 1]
        # Orient each edge a -> b so that face i lies to its left (counter-clockwise).
        nxt = self.faces[fi][:, [1, 2, 0]]
        pos_a = np.argmax(self.faces[fi] == e[:, :1], axis=1)
        a_then_b = nxt[np.arange(len(e)), pos_a] == e[:, 1]
        a = np.where(a_then_b, e[:, 0], e[:, 1])
        b = np.where(a_then_b, e[:, 1], e[:, 0])
        self.ea, self.eb, self.fi, self.fj = a, b, fi, fj
        pa, pb = self.vertices[a], self.vertices[b]
        length = np.linalg.norm(pb - pa, axis=1)
        self.edge_dir = (pb - pa) / length[:, None]  # x^i, flat
        area = self._face_areas()
        weight = length**2 / (area[fi] + area[fj])
        h = np.broadcast_to(np.asarray(height, dtype=float), (len(edges),))[inner]
        bend = np.broadcast_to(np.asarray(bend, dtype=float), (len(edges),))[inner]
        self.h = h
        # Per-edge 6x6 weights over (a, b, a-, b-, a+, b+): edge term and prism term.
        W = np.zeros((len(e), 6, 6))
        W[:, :2, :2] = weight[:, None, None] * M1
        W[:, 2:, 2:] = (lam * weight * bend)[:, None, None] * M_PRISM
        self.W = W
        # The same weights factored for the vectorised products (``_Wx``): W = B * C with
        # the constant block-diagonal B = diag(M1, M_PRISM) and per-edge column scales C.
        self._B = np.zeros((6, 6))
        self._B[:2, :2] = M1
        self._B[2:, 2:] = M_PRISM
        C = np.empty((len(e), 1, 6))
        C[:, 0, :2] = weight[:, None]
        C[:, 0, 2:] = (lam * weight * bend)[:, None]
        self._C = C
        self._r = W.sum(axis=2)  # (e, 6)
        self._s = self._r.sum(axis=1)  # (e,)
        blk = np.arange(6)
        self._grad_rows = np.r_[(6 * fi[:, None] + blk).ravel(), (6 * fj[:, None] + blk).ravel()]
        self._rest_cache, self._rest_parts = [], None
        self._state_cache: dict = {}
        self.n_faces = len(self.faces)
        nv = len(self.vertices)
        self._corners = self.vertices[self.faces]  # (f, 3 corners, 3)
        count = np.bincount(self.faces.ravel(), minlength=nv)
        self._average = sp.csr_matrix(
            (1.0 / np.maximum(count, 1)[self.faces.ravel()],
             (self.faces.ravel(), np.arange(3 * self.n_faces))), shape=(nv, 3 * self.n_faces))
        self._orders: dict[int, np.ndarray] = {}
        self._patterns: dict[int, BlockPattern] = {}
        self.alpha = np.zeros(len(e))  # drive angle per interior edge, valley positive (rad)

    def dof_order(self, pinned: int) -> np.ndarray:
        """Elimination order of the unknowns without the pinned face (cached)."""
        if pinned not in self._orders:
            xy = self.vertices[self.faces, :2].mean(axis=1)
            faces = nested_dissection(xy, self.fi, self.fj)
            faces = faces[faces != pinned]
            faces = faces - (faces > pinned)  # renumber after removing the pinned block
            self._orders[pinned] = (6 * faces[:, None] + np.arange(6)).ravel()
        return self._orders[pinned]

    def _face_areas(self):
        p = self.vertices[self.faces]
        return 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)

    # -- geometry of the point pairs ----------------------------------------------------
    def rest_points(self):
        """Rest positions of the six points per edge as seen by face i and by face j.

        Returns (xi, xj), each (e, 6, 3): (a, b, a-, b-, a+, b+). The prism normals are
        inclined by +-alpha/2 about the edge (eq. 14), face i's and face j's in opposite
        senses, so a nonzero alpha asks the two faces to turn against each other."""
        return tuple(x.transpose(0, 2, 1) for x in self._rest_t())

    def _rest_t(self):
        """Rest points of :meth:`rest_points` as (e, 3, 6) arrays (coordinates by points),
        cached for the last two drives (a uniform drive's step and the next step's system,
        assembled ahead, alternate between two)."""
        for key in self._rest_cache:
            if np.array_equal(key[0], self.alpha):
                return key[1], key[2]
        if self._rest_parts is None:
            # point k = (a or b) -+ h n (k = 2..5), n = cos(alpha/2) z -+ sin(alpha/2) side:
            # the edge ends, and the normal's z and side parts scaled by h, once per model
            z = np.array([0.0, 0.0, 1.0])
            side = np.cross(z, self.edge_dir)  # points into face i
            ends = np.stack([self.vertices[self.ea], self.vertices[self.eb]] * 3, axis=2)
            sign = np.array([0.0, 0.0, -1.0, -1.0, 1.0, 1.0]) * self.h[:, None]  # (e, 6)
            self._rest_parts = (ends, z[None, :, None] * sign[:, None, :], side[:, :, None] * sign[:, None, :])
        ends, zh, sh = self._rest_parts
        # Eq. 14 with the paper's sign (positive = mountain) turned to ours (valley
        # positive): incline by -alpha/2 on face i's side, +alpha/2 on face j's.
        half = -0.5 * self.alpha[:, None, None]
        base, tilt = ends + np.cos(half) * zh, np.sin(half) * sh
        key = (self.alpha.copy(), base - tilt, base + tilt)
        self._rest_cache = [key, *self._rest_cache[:1]]
        return key[1], key[2]

    def _posed(self, state: RigidState):
        """Transformed points (yi, yj) and gaps d, each (e, 3, 6): coordinates by points."""
        xi, xj = self._rest_t()
        # (np.take: rows gathered faster than by fancy indexing)
        R, t = state.R, state.t
        yi = np.take(R, self.fi, axis=0) @ xi + np.take(t, self.fi, axis=0)[:, :, None]
        yj = np.take(R, self.fj, axis=0) @ xj + np.take(t, self.fj, axis=0)[:, :, None]
        return yi, yj, yi - yj

    def _Wx(self, x: np.ndarray) -> np.ndarray:
        """``W x`` per edge for points ``x`` (e, 3, 6) (W symmetric: ``x W`` row-wise)."""
        return (x.reshape(-1, 6) @ self._B).reshape(x.shape) * self._C

    def gaps(self, state: RigidState):
        """Transformed points (yi, yj) and gaps d = yi - yj, each (e, 6, 3)."""
        yi, yj, d = self._posed(state)
        return yi.transpose(0, 2, 1), yj.transpose(0, 2, 1), d.transpose(0, 2, 1)

    def _cached(self, name: str, state: RigidState):
        """A value computed for this very ``state`` (same arrays) and drive, or None."""
        c = self._state_cache.get(name)
        if c is not None and c[0] is state.R and c[1] is state.t and np.array_equal(c[2], self.alpha):
            return c[3]
        return None

    def _remember(self, name: str, state: RigidState, value):
        self._state_cache[name] = (state.R, state.t, self.alpha.copy(), value)
        return value

    def energy(self, state: RigidState) -> float:
        e = self._cached("energy", state)
        if e is not None:
            return e
        kernels = screws.compiled()
        if kernels is not None:
            return self._remember("energy", state, kernels.prism_energy(
                state.R, state.t, self.fi, self.fj, *self._rest_t(), self._B, self._C))
        _, _, d = self._posed(state)
        return self._remember("energy", state, float(np.einsum("ij,ij->", d.reshape(-1, 6),
                                                                 self._Wx(d).reshape(-1, 6))))

    def gradient(self, state: RigidState) -> np.ndarray:
        """(6f,) float: gradient of the energy in the face unknowns (no Hessian)."""
        if screws.compiled() is not None:
            return self._compiled_system(state, False)[1]
        yi, yj, d = self._posed(state)
        return self._gradient(yi, yj, self._Wx(d))

    @staticmethod
    def _cross_sum(y, w):
        """sum_k y_k x w_k for (e, 3, 6) point arrays: (e, 3)."""
        P = y @ w.transpose(0, 2, 1)  # P_ab = sum_k y_ak w_bk
        return np.stack([P[:, 1, 2] - P[:, 2, 1], P[:, 2, 0] - P[:, 0, 2],
                         P[:, 0, 1] - P[:, 1, 0]], axis=1)

    def _gradient(self, yi, yj, Wd):
        # sum_kl W_kl J(y_k)^T d_l = [sum_k y_k x (W d)_k ; sum_k (W d)_k]
        tr = Wd.sum(axis=2)
        gi = np.concatenate([self._cross_sum(yi, Wd), tr], axis=1)
        gj = np.concatenate([self._cross_sum(yj, Wd), tr], axis=1)
        return np.bincount(self._grad_rows, weights=np.r_[2 * gi.ravel(), -2 * gj.ravel()],
                           minlength=6 * self.n_faces)

    def system_values(self, state: RigidState):
        """Gauss-Newton Hessian entries and gradient at ``state``.

        Returns
        -------
        values : (4 * e * 36,) float
            The blocks (ii, jj, ij, ji) of every interior edge, in
            :func:`~stringfold.planner.sim.sparse_pattern.edge_block_dofs` order
            (:meth:`block_pattern` scatters them).
        grad : (6f,) float
        """
        if screws.compiled() is not None:
            return self._compiled_system(state, True)
        yi, yj, d = self._posed(state)
        Wd = self._Wx(d)
        grad = self._gradient(yi, yj, Wd)
        self._remember("energy", state, float(np.einsum("ij,ij->", d.reshape(-1, 6), Wd.reshape(-1, 6))))
        # With J(y) = [-[y]x | I] the sums over point pairs have closed forms:
        #   sum W_kl J(a_k)^T J(b_l) = [[tr(S) I - S^T, [ma]x], [-[mb]x, s I]]
        # with S = sum W_kl a_k b_l^T, ma = sum_k r_k a_k, mb = sum_l r_l b_l, r = W 1,
        # s = sum W_kl, using [a]x [b]x = b a^T - (a.b) I.
        r = self._r[:, :, None]
        mi = (yi @ r)[:, :, 0]
        mj = (yj @ r)[:, :, 0]
        Wyi = self._Wx(yi)
        Wyj = self._Wx(yj)
        ne = len(self.fi)
        out = np.zeros((4, ne, 6, 6))
        # S^T for ii, jj and ij: (sum_k a_k (W b)_k^T)^T = sum (W b)_k a_k^T
        St = [Wyi @ yi.transpose(0, 2, 1), Wyj @ yj.transpose(0, 2, 1), yj @ Wyi.transpose(0, 2, 1)]
        pairs = ((mi, mi, 2.0), (mj, mj, 2.0), (mi, mj, -2.0))
        s2 = self._s
        for b, (ST, (ma, mb, f)) in enumerate(zip(St, pairs)):
            o = out[b]
            tr = ST[:, 0, 0] + ST[:, 1, 1] + ST[:, 2, 2]
            o[:, :3, :3] = -f * ST
            for k in range(3):
                o[:, k, k] += f * tr
                o[:, 3 + k, 3 + k] = f * s2
            fa, fb = f * ma, f * mb
            o[:, 0, 4], o[:, 0, 5] = -fa[:, 2], fa[:, 1]
            o[:, 1, 3], o[:, 1, 5] = fa[:, 2], -fa[:, 0]
            o[:, 2, 3], o[:, 2, 4] = -fa[:, 1], fa[:, 0]
            o[:, 3, 1], o[:, 3, 2] = fb[:, 2], -fb[:, 1]
            o[:, 4, 0], o[:, 4, 2] = -fb[:, 2], fb[:, 0]
            o[:, 5, 0], o[:, 5, 1] = fb[:, 1], -fb[:, 0]
        out[3] = out[2].transpose(0, 2, 1)
        return out.ravel(), grad

    def _compiled_system(self, state: RigidState, hessian: bool):
        """:meth:`system_values` (or the gradient alone) by the compiled kernel."""
        e, grad, blocks = screws.compiled().prism_system(
            state.R, state.t, self.fi, self.fj, *self._rest_t(), self._B, self._C, self._r,
            self._s, self.n_faces, hessian)
        self._remember("energy", state, e)
        return (None if blocks is None else blocks.ravel()), grad

    def block_pattern(self, pinned: int | None = None) -> BlockPattern:
        """The matrix's fixed pattern without the ``pinned`` face's unknowns, in the
        elimination order (:meth:`dof_order`); all unknowns in natural order for None
        (cached per pinned face)."""
        key = -1 if pinned is None else int(pinned)
        if key not in self._patterns:
            order = None if pinned is None else self.dof_order(pinned)
            self._patterns[key] = BlockPattern(self.n_faces, self.fi, self.fj, pinned, order)
        return self._patterns[key]

    def system(self, state: RigidState):
        """Gauss-Newton Hessian (sparse CSR, 6f x 6f) and gradient (6f,) at ``state``.

        (The exact Hessian, with the residual
        times the curvature of the screw motions, was tried: it matched finite
        differences but is rarely definite along a fold and converged no faster.)
        """
        vals, grad = self.system_values(state)
        return self.block_pattern(None).assemble(vals).tocsr(), grad

    def vertex_positions(self, state: RigidState) -> np.ndarray:
        """(n, 3) float: each vertex at the mean of its transformed corners (eq. 7)."""
        c = self._state_cache.get("V")
        if c is not None and c[0] is state.R and c[1] is state.t:
            return c[3].copy()
        y = self._corners @ state.R.transpose(0, 2, 1) + state.t[:, None, :]
        V = self._average @ y.reshape(-1, 3)
        self._state_cache["V"] = (state.R, state.t, None, V)
        return V.copy()

    def fold_angles(self, state: RigidState) -> np.ndarray:
        """(e_inner,) float: signed dihedral angle per interior edge, valley positive."""
        kernels = screws.compiled()
        if kernels is not None:
            return kernels.fold_angles(state.R, self.fi, self.fj, self.edge_dir)
        Ri = np.take(state.R, self.fi, axis=0)
        ni = Ri[:, :, 2]
        nj = np.take(state.R[:, :, 2], self.fj, axis=0)
        x = (Ri @ self.edge_dir[:, :, None])[:, :, 0]
        s = np.einsum("ij,ij->i", np.cross(ni, nj), x)
        return -np.arctan2(s, np.einsum("ij,ij->i", ni, nj))

    def gauss_newton_step(self, state: RigidState, pinned: int, terms=(), accept=None,
                          max_backtrack: int = 8, newton=None):
        """One Gauss-Newton step with a backtracking line search.

        Parameters
        ----------
        terms : sequence of EnergyTerm
            Extra energy terms (:class:`~stringfold.planner.sim.terms.EnergyTerm`): their
            ``energy(state)`` joins the line search, their ``linearise(state)`` the system:
            sparse Hessian entries (contact) are added to the sheet's, a low-rank Hessian
            ``J^T diag(d) J`` of few rows (threads) goes through the Woodbury identity so its
            long-range couplings cause no fill in the factorisation of the sheet.
        accept : callable, optional
            ``accept(state) -> bool``; a trial state it rejects (e.g. one that penetrates)
            is treated like one that raises the energy: the step is halved.
        newton : ModifiedNewton, optional
            Carries a numeric factor from step to step
            (:class:`~stringfold.planner.sim.newton.ModifiedNewton`); by default every
            step factors anew (plain Gauss-Newton). The matrix is assembled on the
            model's fixed pattern (:meth:`block_pattern`) either way.

        Returns
        -------
        StepResult
        """
        from .newton import ModifiedNewton

        newton = ModifiedNewton(self, pinned, reuse=False) if newton is None else newton
        return newton.step(state, terms, accept, max_backtrack)

    def _keep(self, pinned: int) -> np.ndarray:
        keep = np.ones(6 * self.n_faces, bool)
        keep[6 * pinned : 6 * pinned + 6] = False
        return keep


@dataclass
class StepResult:
    """Outcome of :meth:`PrismModel.gauss_newton_step`.

    ``state`` is the old one when no trial step was ``accepted``; ``step`` is the largest
    face rotation of the accepted step (radians).
    """

    state: RigidState
    energy: float
    energy_before: float
    step: float
    halvings: int
    accepted: bool
