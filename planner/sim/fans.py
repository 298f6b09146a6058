"""Vertex fans that cannot cross themselves, so that the penetration test can skip the face
pairs that meet only at such a vertex (issue 13 item 4).

Two faces ``A`` and ``B`` that share exactly one vertex ``v`` lie in the fan of ``v``: a side
of ``A`` can pass through ``B`` only if the two faces' sectors at ``v`` (the cones from ``v``
over them) meet somewhere but at ``v``. Project the fan along its mean normal ``n``: when
every face of the fan keeps its orientation (``n_f . n > 0``), each sector projects to a
proper angular sector, and consecutive sectors follow each other around ``v``. Their angles
then add up to ``2 pi w`` for a closed fan (``w`` the number of turns) and the sectors
overlap only if ``w > 1``; an open fan (on the boundary) cannot overlap while its angles
add up to less than ``2 pi``. A point common to two sectors projects into both, so a fan
whose projection does not overlap has no crossing pair: certifying it is exact (no
tolerance beyond rounding), and cheap (one pass over the face corners).

On a sheet that folds without wrapping a fan around itself every vertex is certified:
wavy pleats at 5146 faces left 2.8k of 26k candidate face pairs to the exact test. Only
vertices whose fan is one manifold cycle or path are certified (not where the mesh is
non-manifold, nor vertices with coincident copies, :func:`~stringfold.planner.sim.collision.
coincident_ids`, whose fans the mesh splits).
"""
from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

__all__ = ["FanCertificate"]


class FanCertificate:
    """The fans of a mesh's vertices, certified pose by pose (:meth:`flat`).

    Parameters
    ----------
    faces : (f, 3) int
        Consistently oriented triangles.
    n_vertices : int
    ids : (n,) int, optional
        Vertex ids of the touch tests (:func:`~stringfold.planner.sim.collision.
        coincident_ids`): vertices that share an id with another are never certified.
    """

    def __init__(self, faces: np.ndarray, n_vertices: int, ids: np.ndarray | None = None):
        faces = np.asarray(faces)
        f = len(faces)
        self.n = int(n_vertices)
        # corner k = 3 face + c: its vertex and the two following ones (counter-clockwise)
        self.v = faces.ravel()
        self.a1 = faces[:, [1, 2, 0]].ravel()
        self.a2 = faces[:, [2, 0, 1]].ravel()
        self.face = np.repeat(np.arange(f), 3)
        corner = np.arange(3 * f)
        # the two edges of the fan at each corner; corners of one vertex sharing an edge touch
        other = np.r_[self.a1, self.a2]
        key = np.minimum(np.r_[self.v, self.v], other).astype(np.int64) * self.n + np.maximum(np.r_[self.v, self.v], other)
        # (the edge of a corner identifies its vertex too: keys are per vertex and edge)
        key = key * 2 + (np.r_[self.v, self.v] > other)
        cs = np.r_[corner, corner]
        order = np.argsort(key, kind="stable")
        key, cs = key[order], cs[order]
        starts = np.r_[0, np.flatnonzero(np.diff(key)) + 1]
        sizes = np.diff(np.r_[starts, len(key)])
        manifold = np.ones(self.n, bool)
        manifold[self.v[cs[starts[sizes > 2]]]] = False  # an edge of more than two faces
        boundary = np.bincount(self.v[cs[starts[sizes == 1]]], minlength=self.n)
        pairs = starts[sizes == 2]
        g = coo_matrix((np.ones(len(pairs)), (cs[pairs], cs[pairs + 1])), shape=(3 * f, 3 * f))
        _, comp = connected_components(g, directed=False)
        # one fan per vertex: its corners form one connected component
        fans = np.zeros(self.n, int)
        first = np.unique(np.stack([self.v, comp], axis=1), axis=0)[:, 0]
        np.add.at(fans, first, 1)
        single = np.ones(self.n, bool)
        if ids is not None:
            single = np.bincount(ids, minlength=int(ids.max()) + 1)[ids] == 1
        self.closed = boundary == 0
        self.eligible = manifold & (fans == 1) & ((boundary == 0) | (boundary == 2)) & single
        self.ids = ids

    def flat(self, V: np.ndarray, normal: np.ndarray) -> np.ndarray:
        """(n,) bool by vertex (or by id, given ``ids``): the fans certified at pose ``V``.

        Parameters
        ----------
        V : (n, 3) float
        normal : (f, 3) float
            ``(p1 - p0) x (p2 - p0)`` per face (:func:`~stringfold.planner.sim.collision.
            face_planes`).
        """
        nbar = np.stack([np.bincount(self.v, weights=np.repeat(normal[:, k], 3), minlength=self.n)
                         for k in range(3)], axis=1)
        size = np.sqrt(np.einsum("ij,ij->i", nbar, nbar))
        nhat = nbar / np.where(size > 0, size, 1.0)[:, None]
        nf = np.take(normal, self.face, axis=0)
        nv = np.take(nhat, self.v, axis=0)
        up = np.einsum("ij,ij->i", nf, nv)  # (a1 - v) x (a2 - v) . nhat: the projected sine
        tilted = up <= 1e-9 * np.sqrt(np.einsum("ij,ij->i", nf, nf))
        o = np.take(V, self.v, axis=0)
        e1, e2 = np.take(V, self.a1, axis=0) - o, np.take(V, self.a2, axis=0) - o
        cos = (np.einsum("ij,ij->i", e1, e2)
               - np.einsum("ij,ij->i", e1, nv) * np.einsum("ij,ij->i", e2, nv))
        total = np.bincount(self.v, weights=np.arctan2(up, cos), minlength=self.n)
        turns = np.where(self.closed, total < 3 * np.pi, total < 2 * np.pi * (1 - 1e-9))
        ok = (self.eligible & (size > 0) & turns
              & (np.bincount(self.v, weights=tilted, minlength=self.n) == 0))
        if self.ids is None:
            return ok
        by_id = np.zeros(int(self.ids.max()) + 1, bool)
        by_id[self.ids[ok]] = True
        return by_id
