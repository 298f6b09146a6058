"""Barrier constraints against self-penetration (paper eq. 17), for Gauss-Newton.

For a vertex that has come close to a face it is not near on the flat sheet, every copy
of the vertex (its corner in each incident face, the ``p_i^j`` of eq. 7) must stay on the
side of the face's plane where it was: ``side * n_k . (y - b_k) > 0`` with ``n_k`` and
``b_k`` the face's normal and barycentre, both moved by the face's transform. The
inequality is enforced by the log barrier of incremental potential contact,
``kappa * -(s - dhat)^2 log(s / dhat)`` for ``0 < s < dhat``: zero beyond ``dhat``,
infinite at contact; the line search never leaves the feasible side.

:class:`ContactGuard` finds the pairs in reach on the current pose and tests penetration;
:func:`contact_step` is one Gauss-Newton step of the sheet with both (the target motion and
the string-driven simulation step with it).
"""
from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix

from .collision import (PoseQueries, coincident_ids, edge_face_intersections, face_geometry,
                        rest_geometry, vertex_face_pairs)
from . import background
from .fans import FanCertificate
from .newton import ModifiedNewton
from .primo import PrismModel, RigidState
from .terms import Linearisation

__all__ = ["ContactBarrier", "ContactGuard", "contact_step"]


def _barrier(s, dhat):
    """b, b', b'' of the IPC barrier at distances ``s`` (all < dhat)."""
    r = s / dhat
    log = np.log(np.where(r > 0, r, 1.0))
    d = s - dhat
    b = -d * d * log
    b1 = -2 * d * log - d * d / s
    b2 = -2 * log - 4 * d / s + d * d / (s * s)
    return b, b1, b2


class ContactBarrier:
    """Barrier terms for a fixed set of (corner, face) pairs.

    Parameters
    ----------
    model : PrismModel
    corner_face, corner_vertex : (k,) int
        Each pair's vertex copy: the face it belongs to and the vertex.
    face : (k,) int
        The face it must not pass through.
    side : (k,) float
        +1 or -1: the side of the face's plane the copy is on now.
    dhat : float
        Distance (mm) below which the barrier acts.
    kappa : float
        Stiffness, in the units of the model's energy per mm^2.
    """

    def __init__(self, model: PrismModel, corner_face, corner_vertex, face, side, dhat, kappa):
        self.model = model
        self.cf = np.asarray(corner_face)
        self.cv = np.asarray(corner_vertex)
        self.fk = np.asarray(face)
        self.side = np.asarray(side, dtype=float)
        self.dhat = float(dhat)
        self.kappa = float(kappa)
        self.centre = model.vertices[model.faces[self.fk]].mean(axis=1)

    def __len__(self) -> int:
        return len(self.fk)

    def distances(self, state: RigidState):
        y = state.apply(self.cf, self.model.vertices[self.cv])
        n = state.R[self.fk][:, :, 2]  # R z
        b = state.apply(self.fk, self.centre)
        s = self.side * np.einsum("ij,ij->i", n, y - b)
        return s, y, n

    def energy(self, state: RigidState) -> float:
        if len(self) == 0:
            return 0.0
        s, _, _ = self.distances(state)
        if (s <= 0).any():
            return float("inf")
        act = s < self.dhat
        return float(self.kappa * _barrier(s[act], self.dhat)[0].sum())

    def linearise(self, state: RigidState) -> Linearisation:
        """Sparse (COO) Hessian entries and gradient of the active pairs (6f unknowns)."""
        n_dof = 6 * self.model.n_faces
        s, y, n = self.distances(state)
        act = (s > 0) & (s < self.dhat)
        if not act.any():
            e = np.zeros(0, dtype=int)
            return Linearisation(np.zeros(n_dof), sparse=(e, e, np.zeros(0)))
        s, y, n = s[act], y[act], n[act]
        side = self.side[act][:, None]
        _, b1, b2 = _barrier(s, self.dhat)
        # ds/du: corner's face [y x n, n], barrier face [n x y, -n] (rigid-invariant).
        gf = side * np.concatenate([np.cross(y, n), n], axis=1)
        gk = side * np.concatenate([np.cross(n, y), -n], axis=1)
        grad_s = np.concatenate([gf, gk], axis=1)  # (k, 12)
        blk = np.arange(6)
        dofs = np.concatenate([6 * self.cf[act][:, None] + blk, 6 * self.fk[act][:, None] + blk], axis=1)
        Hk = self.kappa * np.maximum(b2, 0)[:, None, None] * grad_s[:, :, None] * grad_s[:, None, :]
        rows = np.repeat(dofs, 12, axis=1).ravel()
        cols = np.tile(dofs, (1, 12)).ravel()
        grad = np.bincount(dofs.ravel(), weights=(self.kappa * b1[:, None] * grad_s).ravel(),
                           minlength=n_dof)
        return Linearisation(grad, sparse=(rows, cols, Hk.ravel()))


class ContactGuard:
    """Builds barrier pairs and checks for penetration on the current pose.

    Parameters
    ----------
    mesh : CreaseMesh
    model : PrismModel
    mean_edge : float
        The mesh's mean edge length, mm: the barrier's reach and the flat-sheet exclusion
        are multiples of it.
    s : FoldSettings
        ``contact_distance``, ``contact_exclude`` and ``contact_stiffness``.
    """

    def __init__(self, mesh, model: PrismModel, mean_edge: float, s):
        self.mesh, self.model = mesh, model
        self.dhat = s.contact_distance * mean_edge
        self.exclude = s.contact_exclude * mean_edge
        self.kappa = s.contact_stiffness * float(np.mean(model.W[:, 0, 0]) * 3)
        f = mesh.faces
        n = len(mesh.vertices)
        rows = f.ravel()
        cols = np.repeat(np.arange(len(f)), 3)
        self.vertex_faces = csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, len(f)))
        # Vertices that coincide on the flat sheet (a seam of an imported mesh) touch.
        self.ids = coincident_ids(mesh.vertices, 1e-9 * max(mesh.pattern.diagonal, 1.0))
        self.rest_faces = rest_geometry(mesh.vertices, f)
        self.fans = FanCertificate(f, n, self.ids)

    def queries(self, V: np.ndarray, geometry=None) -> PoseQueries:
        """The spatial structure of pose ``V`` for its barrier and the penetration tests of
        the steps from it (margin: twice the barrier's reach; ``geometry``: the faces'
        :func:`~stringfold.planner.sim.collision.face_geometry` on ``V``, when known)."""
        return PoseQueries(V, self.mesh.faces, self.mesh.edges, 2 * self.dhat, self.ids,
                           geometry=geometry, fans=self.fans)

    def barrier(self, state: RigidState, V: np.ndarray,
                queries: PoseQueries | None = None) -> ContactBarrier:
        """Barrier pairs of the vertices within twice the barrier's reach of a face they
        are not near on the flat sheet (``queries``: the pose's :meth:`queries`)."""
        vi, fk, _ = vertex_face_pairs(V, self.mesh.faces, self.mesh.vertices,
                                      2 * self.dhat, self.exclude, queries, self.rest_faces)
        # Expand each vertex to its copies in its incident faces.
        vf = self.vertex_faces[vi]
        counts = np.diff(vf.indptr)
        cv = np.repeat(vi, counts)
        ck = np.repeat(fk, counts)
        cf = vf.indices
        bar = ContactBarrier(self.model, cf, cv, ck, np.ones(len(cf)), self.dhat, self.kappa)
        sgn, _, _ = bar.distances(state)
        keep = sgn != 0
        side = np.sign(sgn[keep])
        return ContactBarrier(self.model, cf[keep], cv[keep], ck[keep], side, self.dhat, self.kappa)

    def _pose(self, state: RigidState):
        """Vertex positions and face geometry of ``state``: those the last trial test
        computed when it was of this state (the trial the line search accepted), so the
        next step's search does not compute them again."""
        last = getattr(self, "_tested", None)
        if last is not None and last[0] is state.R and last[1] is state.t:
            return last[2], last[3]
        V = self.model.vertex_positions(state)
        return V, face_geometry(V, self.mesh.faces)

    def search(self, state: RigidState, V: np.ndarray | None = None):
        """The pose's :meth:`queries` and :meth:`barrier`."""
        if V is None:
            V, geometry = self._pose(state)
        else:
            geometry = None
        queries = self.queries(V, geometry)
        return queries, self.barrier(state, V, queries)

    def trial_penetrates(self, queries: PoseQueries, state: RigidState) -> bool:
        """Whether the line search's trial ``state`` penetrates (``queries``: those of the
        pose it steps from); keeps the trial's positions and face geometry for
        :meth:`search`."""
        V = self.model.vertex_positions(state)
        geometry = face_geometry(V, self.mesh.faces)
        self._tested = (state.R, state.t, V, geometry)
        return queries.penetrates(V, geometry)

    def prefetch(self, state: RigidState) -> None:
        """Start :meth:`search` of ``state`` in the background for a :func:`contact_step`
        from it (a likely next state: the trial the line search is testing)."""
        self._prefetched = (state.R, state.t, background.submit(self.search, state))

    def _search_job(self, state: RigidState):
        pre, self._prefetched = getattr(self, "_prefetched", None), None
        if pre is not None and pre[0] is state.R and pre[1] is state.t:
            return pre[2]
        return background.submit(self.search, state)

    def penetrates(self, state: RigidState) -> bool:
        V = self.model.vertex_positions(state)
        return len(edge_face_intersections(V, self.mesh.faces, self.mesh.edges, self.ids)) > 0


def contact_step(model: PrismModel, state: RigidState, pin: int, contact: "ContactGuard | None",
                 terms=(), newton=None):
    """One Gauss-Newton step with the contact barrier of the current pose and a line
    search that refuses penetrating states (plain step when ``contact`` is None).

    ``newton`` (a :class:`~stringfold.planner.sim.newton.ModifiedNewton`) carries a
    numeric factor from step to step; without it every step factors anew.

    Returns the StepResult and the number of barrier pairs in force.
    """
    terms = list(terms)
    if contact is None:
        return model.gauss_newton_step(state, pin, terms, None, newton=newton), 0
    # the barrier's pair search in the background while the system is assembled
    job = contact._search_job(state)

    def barrier_terms():
        barrier = job.result()[1]
        return [barrier] if len(barrier) else []

    accept = lambda st: not contact.trial_penetrates(job.result()[0], st)  # noqa: E731
    if newton is None:
        newton = ModifiedNewton(model, pin, reuse=False)
    res = newton.step(state, terms, accept, pending=barrier_terms)
    return res, len(job.result()[1])
