"""The fixed sparsity pattern of the prism model's Gauss-Newton matrix (issue 13 item 3).

The matrix couples the 6 unknowns of every face with those of the faces across its
interior edges; its pattern never changes along a motion. :class:`BlockPattern` computes,
once per mesh and pinned face, the CSC structure of the matrix with the pinned face's rows
and columns dropped and the unknowns already in the elimination order, and for every entry
the assembly produces (the four 6x6 blocks of every interior edge, in
:meth:`PrismModel.system_values <stringfold.planner.sim.primo.PrismModel.system_values>`'s
order) its slot in the CSC data array. Assembling is then one sparse product (entries to
slots) into the data array: no COO to CSR conversion and no fancy indexing per step.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .jit import kernels

__all__ = ["BlockPattern", "edge_block_dofs"]


def edge_block_dofs(fi: np.ndarray, fj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns (full 6f numbering) of the blocks (ii, jj, ij, ji) of every edge.

    Parameters
    ----------
    fi, fj : (e,) int
        The faces beside each interior edge.

    Returns
    -------
    rows, cols : (4 * e * 36,) int
        Entry by entry in the order of ``np.concatenate([Hii.ravel(), Hjj.ravel(),
        Hij.ravel(), Hij.transpose(0, 2, 1).ravel()])`` for (e, 6, 6) blocks.
    """
    blk = np.arange(6)
    ri = 6 * np.asarray(fi)[:, None] + blk
    rj = 6 * np.asarray(fj)[:, None] + blk
    rows = np.concatenate([np.repeat(r, 6, axis=1).ravel() for r in (ri, rj, ri, rj)])
    cols = np.concatenate([np.tile(c, (1, 6)).ravel() for c in (ri, rj, rj, ri)])
    return rows, cols


class BlockPattern:
    """CSC structure of the (reduced, permuted) Gauss-Newton matrix and its scatter map.

    Parameters
    ----------
    n_faces : int
    fi, fj : (e,) int
        Faces beside each interior edge.
    pinned : int or None
        The face whose unknowns are dropped (None keeps all).
    order : (n,) int, optional
        Elimination order of the kept unknowns (indices into the kept numbering, as
        :meth:`PrismModel.dof_order` returns); identity when None.
    by_blocks : bool, optional
        Build the structure from the 6x6 blocks (every face's whole diagonal block in the
        pattern); by default when ``order`` keeps each face's unknowns together, as
        :meth:`PrismModel.dof_order` does. False: entry by entry (only diagonal entries
        for a face without interior edges).

    Attributes
    ----------
    n : int
        Unknowns kept.
    full_of : (n,) int
        For every position of the permuted system, its unknown in the full 6f numbering.
    slot : (4 * e * 36,) int
        Slot of each assembled entry in the data array (``nnz`` for a dropped entry).
    diag : (n,) int
        Slot of every diagonal entry.
    """

    def __init__(self, n_faces: int, fi, fj, pinned: int | None = None, order=None,
                 by_blocks: bool | None = None):
        n_full = 6 * n_faces
        keep = np.ones(n_full, bool)
        if pinned is not None:
            keep[6 * pinned : 6 * pinned + 6] = False
        kept = np.flatnonzero(keep)
        self.n = len(kept)
        order = np.arange(self.n) if order is None else np.asarray(order)
        self.full_of = kept[order]
        self.pos = np.full(n_full, -1)
        self.pos[self.full_of] = np.arange(self.n)
        self.diag_translation = (kept % 6) >= 3  # the diagonal's translation unknowns
        blocks = order.reshape(-1, 6) if len(order) % 6 == 0 else None
        if by_blocks is not False and blocks is not None and \
                np.array_equal(blocks, blocks[:, :1] + np.arange(6)) and not (blocks[:, 0] % 6).any():
            self._by_blocks(n_faces, np.asarray(fi), np.asarray(fj), pinned, blocks[:, 0] // 6)
            return
        rows, cols = edge_block_dofs(fi, fj)
        # Every diagonal entry is in the pattern (a face without interior edges included).
        d = np.arange(n_full)
        pr = self.pos[np.r_[rows, d]]
        pc = self.pos[np.r_[cols, d]]
        ok = (pr >= 0) & (pc >= 0)
        key = pc.astype(np.int64) * self.n + pr  # column-major: CSC
        uniq, inv = np.unique(key[ok], return_inverse=True)
        self.nnz = len(uniq)
        self.indices = (uniq % self.n).astype(np.int32)
        col = uniq // self.n
        self.indptr = np.searchsorted(col, np.arange(self.n + 1)).astype(np.int32)
        slot = np.full(len(key), self.nnz)
        slot[ok] = inv
        self.slot = slot[: len(rows)]
        self.diag = slot[len(rows):][keep]

    def _by_blocks(self, n_faces: int, fi, fj, pinned, face_order) -> None:
        """The same structure from the 6x6 blocks when every face's unknowns stay together
        (``face_order``: the kept faces, numbered without the pinned one, in elimination
        order): one unique over the blocks instead of over their 36 entries each (at 5k
        faces 20 instead of 80-200 ms). Every face gets its whole diagonal block."""
        kept_faces = np.arange(n_faces) if pinned is None else np.delete(np.arange(n_faces), pinned)
        nb = len(face_order)
        fpos = np.full(n_faces, -1)
        fpos[kept_faces[face_order]] = np.arange(nb)
        every = np.arange(n_faces)
        # blocks (row face, column face): ii, jj, ij, ji of every edge, then every diagonal
        I = fpos[np.concatenate([fi, fj, fi, fj, every])]
        J = fpos[np.concatenate([fi, fj, fj, fi, every])]
        ok = (I >= 0) & (J >= 0)
        uniq, inv = np.unique(J[ok].astype(np.int64) * nb + I[ok], return_inverse=True)
        col, row = uniq // nb, uniq % nb
        count = np.bincount(col, minlength=nb)  # blocks per block column
        first = np.r_[0, np.cumsum(count)[:-1]]
        # block u's entry (p, q) (row 6 row[u] + p, column 6 col[u] + q) is at
        # start[u] + 6 q count[col[u]] + p: column by column, rows sorted within each
        start = 36 * first[col] + 6 * (np.arange(len(uniq)) - first[col])
        q = np.arange(6)
        self.nnz = 36 * len(uniq)
        self.indptr = np.r_[(36 * first[:, None] + 6 * q * count[:, None]).ravel(), self.nnz].astype(np.int32)
        at = start[:, None, None] + 6 * q[:, None] * count[col][:, None, None] + q  # (u, q, p)
        self.indices = np.empty(self.nnz, np.int32)
        self.indices[at.ravel()] = np.broadcast_to(6 * row[:, None, None] + q, at.shape).ravel()
        u = np.full(len(I), -1)
        u[ok] = inv
        ne = len(fi)
        ub = u[: 4 * ne]
        # assembled entries block by block, row-major (p, q) within each
        slot = (start[ub][:, None, None] + 6 * q * count[col[ub]][:, None, None]
                + q[:, None])  # (block, p, q)
        slot[ub < 0] = self.nnz
        self.slot = slot.ravel()
        ud = u[4 * ne:][kept_faces]  # the kept faces' diagonal blocks, natural order
        self.diag = (start[ud][:, None] + 6 * q * count[col[ud]][:, None] + q).ravel()

    def assemble(self, values: np.ndarray, ridge: float = 0.0,
                 translation_ridge: float = 0.0) -> sp.csc_matrix:
        """The permuted, reduced matrix from the assembly's entries (duplicates add up).

        Parameters
        ----------
        values : (4 * e * 36,) float
            Entries in :func:`edge_block_dofs` order.
        ridge : float
            Added to every diagonal entry, relative to the largest one (a tiny Tikhonov
            term keeps the factorisation definite where a hinge is free).
        translation_ridge : float
            Added to every diagonal entry, relative to the largest translation entry. The
            rotation entries grow with the squared distance from the origin (the screws are
            about it), so a ridge relative to the largest entry damps the sheet's soft
            modes: 1e-12 of it made Gauss-Newton converge linearly (rate about 0.85 on
            wavy pleats), 1e-9 of the translation entries (about 1e-14 of the largest
            there) quadratically.
        """
        return self.matrix(self.summed(values), ridge, translation_ridge)

    def summed(self, values: np.ndarray) -> np.ndarray:
        """(nnz,) float: the data array of the entries ``values`` (:meth:`assemble`'s)."""
        compiled = kernels("prism_kernels")
        if compiled is not None:  # one pass over the entries (4.5 ms as a sparse product at 5k faces)
            return compiled.scatter_add(values, self.slot, self.nnz + 1)[: self.nnz]
        if getattr(self, "_sum", None) is None:
            # entries to slots as one sparse product (1.7x faster than np.bincount)
            k = len(self.slot)
            self._sum = sp.csr_matrix((np.ones(k), (self.slot, np.arange(k))), shape=(self.nnz + 1, k))
        return (self._sum @ values)[: self.nnz]

    def matrix(self, data: np.ndarray, ridge: float = 0.0, translation_ridge: float = 0.0) -> sp.csc_matrix:
        """The matrix of a data array (nnz,) (changed in place by the ridges of :meth:`assemble`)."""
        if ridge:
            data[self.diag] += ridge * np.abs(data[self.diag]).max()
        if translation_ridge:
            data[self.diag] += translation_ridge * np.abs(data[self.diag[self.diag_translation]]).max()
        A = sp.csc_matrix((data, self.indices, self.indptr), shape=(self.n, self.n))
        A.has_sorted_indices = True  # (as built: no check of 1.2M indices)
        return A

    def extra(self, rows, cols, values) -> sp.csc_matrix:
        """Entries outside the assembly (full numbering; pinned ones dropped), permuted."""
        pr, pc = self.pos[np.asarray(rows)], self.pos[np.asarray(cols)]
        ok = (pr >= 0) & (pc >= 0)
        return sp.csc_matrix((np.asarray(values)[ok], (pr[ok], pc[ok])), shape=(self.n, self.n))

    def solver(self):
        """The pattern's :class:`~stringfold.planner.sim.solver.PatternSolver` (created on
        first use, so its symbolic analysis runs once per pattern)."""
        if getattr(self, "_solver", None) is None:
            from .solver import PatternSolver

            self._solver = PatternSolver(self.indptr, self.indices)
        return self._solver

    def gather(self, v: np.ndarray) -> np.ndarray:
        """Full-numbered vector(s) (6f, ...) to the permuted system's (n, ...)."""
        return v[self.full_of]

    def scatter(self, x: np.ndarray) -> np.ndarray:
        """The permuted system's vector(s) (n, ...) to full numbering, zero at the pin."""
        out = np.zeros((len(self.pos),) + x.shape[1:])
        out[self.full_of] = x
        return out
