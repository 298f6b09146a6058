"""Intel MKL PARDISO for the Gauss-Newton matrix: one symbolic analysis per sparsity
pattern, a numeric Cholesky factorisation per iteration (issue 13 item 2).

The matrix of the prism model keeps its pattern along a whole motion
(:class:`~stringfold.planner.sim.sparse_pattern.BlockPattern`), so PARDISO's analysis
(phase 11: METIS ordering, elimination tree, supernodes) runs once and every iteration is
only its numeric factorisation (phase 22) and solve (phase 33). Measured on wavy pleats at
5146 faces (30,870 unknowns, 2 cores, idle): analysis 0.16 s once, factorisation 0.045 s
on one thread (0.022 s on two), against 0.26-0.30 s for SuperLU in nested-dissection order.

The library is MKL's ``mkl_rt`` (the ``mkl`` wheel, x86_64 only), called through ctypes on
its documented C interface (``pardiso``, ``MKL_Domain_Set_Num_Threads``),
with no wrapper package in between. :func:`available` says whether it loaded; callers
fall back to SuperLU (:class:`~stringfold.planner.sim.solver.SparseSPDSolver`) when not.

Determinism: factorisation runs on :data:`THREADS` threads (2, or fewer cores, by default;
``STRINGFOLD_PARDISO_THREADS`` overrides it) in MKL's conditional numerical
reproducibility mode (``MKL_CBWR=AUTO`` unless the environment sets it, and PARDISO's
``iparm[33]``): two runs of the same motion give bit-identical poses (without it, on 2
threads they differed by 2e-8 mm). (``MKL_CBWR_Set`` crashed this mkl_rt when called
through ctypes, hence the environment variable.) ``KMP_BLOCKTIME=0`` (unless set) keeps
the idle OpenMP thread from spinning between factorisations.
"""
from __future__ import annotations

import ctypes
import glob
import logging
import os
import sys
from ctypes.util import find_library

import numpy as np
import scipy.sparse as sp

log = logging.getLogger(__name__)

__all__ = ["PardisoSPD", "available", "THREADS"]

#: Threads of PARDISO's factorisation (see the module docstring).
THREADS = int(os.environ.get("STRINGFOLD_PARDISO_THREADS", str(min(2, os.cpu_count() or 1))))

_MKL_DOMAIN_PARDISO = 4

_lib = None
_tried = False


def _load():
    """``mkl_rt`` as a ctypes library, or None (not installed, not this platform)."""
    global _lib, _tried
    if _tried:
        return _lib
    _tried = True
    if os.environ.get("STRINGFOLD_NO_PARDISO"):
        return None
    # Conditional numerical reproducibility (with iparm[33] = THREADS below): the same
    # input gives bit-identical factors on 2 threads too. MKL reads it when it loads.
    os.environ.setdefault("MKL_CBWR", "AUTO")
    # Between factorisations the second OpenMP thread sleeps instead of spinning for
    # 200 ms (it burned the other core beside every motion: 36 s of CPU time for a 19 s
    # fold; 23 s without the spin, the same wall time).
    os.environ.setdefault("KMP_BLOCKTIME", "0")
    names = []
    found = find_library("mkl_rt")
    if found:
        names.append(found)
    for base in {sys.prefix, sys.base_prefix}:
        names += sorted(glob.glob(os.path.join(base, "lib", "libmkl_rt.so*")), key=len)
    for name in names:
        try:
            lib = ctypes.CDLL(name)
            lib.pardiso  # noqa: B018 - the symbol must exist
        except (OSError, AttributeError):
            continue
        i32p = ctypes.POINTER(ctypes.c_int32)
        lib.pardiso.argtypes = [ctypes.POINTER(ctypes.c_int64), i32p, i32p, i32p, i32p, i32p,
                                ctypes.c_void_p, i32p, i32p, i32p, i32p, i32p, i32p,
                                ctypes.c_void_p, ctypes.c_void_p, i32p]
        lib.pardiso.restype = None
        _lib = lib
        log.debug("PARDISO from %s", name)
        return _lib
    return None


def available() -> bool:
    """Whether MKL PARDISO can be used here."""
    return _load() is not None


class PardisoSPD:
    """PARDISO's Cholesky factorisation of SPD matrices of one fixed sparsity pattern.

    Parameters
    ----------
    indptr, indices : (n + 1,) int, (nnz,) int
        The full symmetric pattern in CSC (equivalently CSR) form, sorted indices.
    order : (n,) int, optional
        A fill-reducing order to use instead of METIS (PARDISO's ``perm``).

    Notes
    -----
    Only the upper triangle is passed to PARDISO (matrix type 2, real SPD); :meth:`factor`
    takes the values of the full pattern's data array and picks them out.
    """

    def __init__(self, indptr: np.ndarray, indices: np.ndarray, order: np.ndarray | None = None):
        lib = _load()
        if lib is None:
            raise ImportError("MKL PARDISO (libmkl_rt) is not available")
        self._lib = lib
        indptr = np.asarray(indptr)
        indices = np.asarray(indices)
        self.n = n = len(indptr) - 1
        col = np.repeat(np.arange(n), np.diff(indptr))
        # CSC lower triangle (row >= column) == CSR upper triangle of the symmetric matrix.
        keep = indices >= col
        self.upper = np.flatnonzero(keep)
        counts = np.bincount(col[keep], minlength=n)
        self.ia = np.ascontiguousarray(np.r_[0, np.cumsum(counts)], dtype=np.int32)
        self.ja = np.ascontiguousarray(indices[keep], dtype=np.int32)
        self.pt = np.zeros(64, dtype=np.int64)
        self.iparm = np.zeros(64, dtype=np.int32)
        self.iparm[0] = 1     # no solver defaults: the values below
        self.iparm[1] = 2     # METIS nested dissection
        self.iparm[7] = 0     # no iterative refinement
        self.iparm[9] = 8     # pivot perturbation 1e-8 (not used for SPD)
        self.iparm[17] = -1   # report nonzeros of the factor
        # classic parallel factorisation: reproducible. (The two-level one, iparm[23] = 1,
        # solves 3-4x faster, 3 instead of 11 ms at 5146 faces, and gave the same bits run
        # after run in one environment, but not in a sweep's dask worker, whose plans then
        # differed from the same plan run in the foreground.)
        self.iparm[23] = 0
        self.iparm[26] = 0    # no matrix checker
        self.iparm[33] = THREADS  # threads of the reproducible (CNR) mode
        self.iparm[34] = 1    # zero-based indices
        self.perm = np.zeros(n, dtype=np.int32)
        if order is not None:
            # PARDISO's perm[i] is the position of unknown i in the elimination order.
            self.perm[np.asarray(order)] = np.arange(n, dtype=np.int32)
            self.iparm[4] = 1
        self._a = np.zeros(len(self.ja))
        self._alive = False
        self._factored = False
        self._threads()
        self._call(11, self._a, np.zeros(1), np.zeros(1), 1)
        self._alive = True

    def _threads(self) -> None:
        try:
            self._lib.MKL_Domain_Set_Num_Threads(ctypes.c_int(THREADS), ctypes.c_int(_MKL_DOMAIN_PARDISO))
        except AttributeError:  # pragma: no cover
            pass

    def _call(self, phase: int, a: np.ndarray, b: np.ndarray, x: np.ndarray, nrhs: int) -> None:
        i32 = ctypes.c_int32
        err = i32(0)
        i32p = ctypes.POINTER(i32)
        self._lib.pardiso(self.pt.ctypes.data_as(ctypes.POINTER(ctypes.c_int64)),
                          ctypes.byref(i32(1)), ctypes.byref(i32(1)), ctypes.byref(i32(2)),
                          ctypes.byref(i32(phase)), ctypes.byref(i32(self.n)),
                          a.ctypes.data, self.ia.ctypes.data_as(i32p),
                          self.ja.ctypes.data_as(i32p), self.perm.ctypes.data_as(i32p),
                          ctypes.byref(i32(nrhs)), self.iparm.ctypes.data_as(i32p),
                          ctypes.byref(i32(0)), b.ctypes.data, x.ctypes.data, ctypes.byref(err))
        if err.value != 0:
            raise np.linalg.LinAlgError(f"PARDISO phase {phase} failed with error {err.value}"
                                        + (" (matrix not positive definite)" if err.value == -4 else ""))

    def factor(self, data: np.ndarray) -> None:
        """Numeric factorisation of the matrix with the full pattern's values ``data`` (nnz,)."""
        self._a = np.ascontiguousarray(np.asarray(data, dtype=np.float64)[self.upper])
        self._threads()
        self._call(22, self._a, np.zeros(1), np.zeros(1), 1)
        self._factored = True

    def solve(self, b: np.ndarray) -> np.ndarray:
        """Solutions for ``b`` (n,) or (n, k) with the last factor."""
        if not self._factored:
            raise RuntimeError("factor() first")
        b = np.asarray(b, dtype=np.float64)
        nrhs = 1 if b.ndim == 1 else b.shape[1]
        bf = np.asfortranarray(b)
        x = np.zeros_like(bf, order="F")
        self._call(33, self._a, bf, x, nrhs)
        return np.ascontiguousarray(x)

    @property
    def factor_nnz(self) -> int:
        """Nonzeros of the Cholesky factor (after the analysis)."""
        return int(self.iparm[17])

    def __del__(self):
        if getattr(self, "_alive", False):
            try:
                self._call(-1, self._a, np.zeros(1), np.zeros(1), 1)
            except Exception:  # pragma: no cover - interpreter shutdown
                pass
            self._alive = False


def csc_pattern(A: sp.spmatrix) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(indptr, indices, data) of ``A`` as sorted CSC."""
    A = sp.csc_matrix(A)
    A.sort_indices()
    return A.indptr, A.indices, A.data
