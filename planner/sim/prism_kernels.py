"""Compiled kernels of the prism model's hot loops (issue 13): its energy, gradient and
Gauss-Newton blocks in one pass over the interior edges, and the helical update of every
face's rigid motion.

The numpy formulation in :mod:`~stringfold.planner.sim.primo` is the reference: these
kernels compute the same closed forms edge by edge (tests/test_prism_kernels.py compares
them to rounding), without the dozen (e, 3, 6) temporaries numpy needs. Measured on wavy
pleats at 5146 faces (7.6k interior edges): the Gauss-Newton blocks and gradient 2.2 ms
against 16-24 ms in numpy, and the kernels release the interpreter lock, so the
penetration test in the background runs beside them.

They are compiled by numba on first use and cached on disk (``cache=True``: the first
run compiles for a few seconds, later runs load them in about 0.2 s). No ``fastmath``
and no parallel loops: the sums run in a fixed order, so results are bit-identical from
run to run and process to process. Importing this module imports numba:
:func:`~stringfold.planner.sim.jit.kernels` imports it on first use, or gives None where
numba is missing (the numpy code then runs).
"""
from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["fold_angles", "prism_system", "prism_energy", "helical", "scatter_add"]

_jit = nb.njit(cache=True, nogil=True)


@_jit
def _posed(R, t, fi, fj, xi, xj, e, yi, yj, d):
    a, b = fi[e], fj[e]
    for p in range(3):
        for k in range(6):
            vi, vj = t[a, p], t[b, p]
            for q in range(3):
                vi += R[a, p, q] * xi[e, q, k]
                vj += R[b, p, q] * xj[e, q, k]
            yi[p, k], yj[p, k], d[p, k] = vi, vj, vi - vj

@_jit
def _energy(R, t, fi, fj, xi, xj, B, C):
    yi, yj, d = np.empty((3, 6)), np.empty((3, 6)), np.empty((3, 6))
    total = 0.0
    for e in range(fi.shape[0]):
        _posed(R, t, fi, fj, xi, xj, e, yi, yj, d)
        for p in range(3):
            for k in range(6):
                sd = 0.0
                for m in range(6):
                    sd += d[p, m] * B[m, k]
                total += d[p, k] * sd * C[e, 0, k]
    return total

@_jit
def _system(R, t, fi, fj, xi, xj, B, C, r, s, out, grad, hessian):
    yi, yj, d = np.empty((3, 6)), np.empty((3, 6)), np.empty((3, 6))
    Wd, Wyi, Wyj = np.empty((3, 6)), np.empty((3, 6)), np.empty((3, 6))
    St = np.empty((3, 3, 3))
    m = np.empty((2, 3))
    total = 0.0
    ne = fi.shape[0]
    for e in range(ne):
        a, b = fi[e], fj[e]
        _posed(R, t, fi, fj, xi, xj, e, yi, yj, d)
        for p in range(3):
            for k in range(6):
                sd, si, sj = 0.0, 0.0, 0.0
                for q in range(6):
                    w = B[q, k]
                    sd += d[p, q] * w
                    si += yi[p, q] * w
                    sj += yj[p, q] * w
                c = C[e, 0, k]
                Wd[p, k], Wyi[p, k], Wyj[p, k] = sd * c, si * c, sj * c
                total += d[p, k] * sd * c
        # gradient: 2 [sum_k y_k x (W d)_k ; sum_k (W d)_k] for face i, minus for j
        for p in range(3):
            tr = 0.0
            for k in range(6):
                tr += Wd[p, k]
            grad[6 * a + 3 + p] += 2.0 * tr
            grad[6 * b + 3 + p] -= 2.0 * tr
        for p in range(3):
            p1, p2 = (p + 1) % 3, (p + 2) % 3
            ci, cj = 0.0, 0.0
            for k in range(6):
                ci += yi[p1, k] * Wd[p2, k] - yi[p2, k] * Wd[p1, k]
                cj += yj[p1, k] * Wd[p2, k] - yj[p2, k] * Wd[p1, k]
            grad[6 * a + p] += 2.0 * ci
            grad[6 * b + p] -= 2.0 * cj
        if not hessian:
            continue
        # the closed forms of PrismModel.system_values, block by block
        for p in range(3):
            vi, vj = 0.0, 0.0
            for k in range(6):
                vi += yi[p, k] * r[e, k]
                vj += yj[p, k] * r[e, k]
            m[0, p], m[1, p] = vi, vj
            for q in range(3):
                s0, s1, s2 = 0.0, 0.0, 0.0
                for k in range(6):
                    s0 += Wyi[p, k] * yi[q, k]
                    s1 += Wyj[p, k] * yj[q, k]
                    s2 += yj[p, k] * Wyi[q, k]
                St[0, p, q], St[1, p, q], St[2, p, q] = s0, s1, s2
        for blk in range(3):
            f = 2.0 if blk < 2 else -2.0
            ia = 1 if blk == 1 else 0  # ma: mi, mj, mi
            ib = 0 if blk == 0 else 1  # mb: mi, mj, mj
            o = out[blk, e]
            tr = St[blk, 0, 0] + St[blk, 1, 1] + St[blk, 2, 2]
            for p in range(6):
                for q in range(6):
                    o[p, q] = 0.0
            for p in range(3):
                for q in range(3):
                    o[p, q] = -f * St[blk, p, q]
                o[p, p] += f * tr
                o[3 + p, 3 + p] = f * s[e]
            fa0, fa1, fa2 = f * m[ia, 0], f * m[ia, 1], f * m[ia, 2]
            fb0, fb1, fb2 = f * m[ib, 0], f * m[ib, 1], f * m[ib, 2]
            o[0, 4], o[0, 5] = -fa2, fa1
            o[1, 3], o[1, 5] = fa2, -fa0
            o[2, 3], o[2, 4] = -fa1, fa0
            o[3, 1], o[3, 2] = fb2, -fb1
            o[4, 0], o[4, 2] = -fb2, fb0
            o[5, 0], o[5, 1] = fb1, -fb0
        for p in range(6):
            for q in range(6):
                out[3, e, p, q] = out[2, e, q, p]
    return total

@_jit
def _helical(R0, t0, u, step, R, t):
    rot = np.empty((3, 3))
    M = np.empty((3, 3))
    for f in range(u.shape[0]):
        c0, c1, c2 = step * u[f, 0], step * u[f, 1], step * u[f, 2]
        b0, b1, b2 = step * u[f, 3], step * u[f, 4], step * u[f, 5]
        ang = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
        if ang < 1e-12:  # first order for a vanishing rotation
            rot[0, 0], rot[0, 1], rot[0, 2] = 1.0, -c2, c1
            rot[1, 0], rot[1, 1], rot[1, 2] = c2, 1.0, -c0
            rot[2, 0], rot[2, 1], rot[2, 2] = -c1, c0, 1.0
            tr0, tr1, tr2 = b0, b1, b2
        else:
            g0, g1, g2 = c0 / ang, c1 / ang, c2 / ang
            sn, vc = np.sin(ang), 1.0 - np.cos(ang)
            g = (g0, g1, g2)
            for p in range(3):
                for q in range(3):
                    rot[p, q] = (vc * g[p]) * g[q]
            dg = 1.0 - vc
            rot[0, 0] += dg
            rot[1, 1] += dg
            rot[2, 2] += dg
            rot[0, 1] -= sn * g2
            rot[0, 2] += sn * g1
            rot[1, 0] += sn * g2
            rot[1, 2] -= sn * g0
            rot[2, 0] -= sn * g1
            rot[2, 1] += sn * g0
            a2 = ang * ang
            a0 = (c1 * b2 - c2 * b1) / a2
            a1 = (c2 * b0 - c0 * b2) / a2
            a2_ = (c0 * b1 - c1 * b0) / a2
            pitch = (c0 * b0 + c1 * b1 + c2 * b2) / a2
            pa = pitch * ang
            tr0 = a0 - (rot[0, 0] * a0 + rot[0, 1] * a1 + rot[0, 2] * a2_) + pa * g0
            tr1 = a1 - (rot[1, 0] * a0 + rot[1, 1] * a1 + rot[1, 2] * a2_) + pa * g1
            tr2 = a2_ - (rot[2, 0] * a0 + rot[2, 1] * a1 + rot[2, 2] * a2_) + pa * g2
        for p in range(3):
            for q in range(3):
                M[p, q] = rot[p, 0] * R0[f, 0, q] + rot[p, 1] * R0[f, 1, q] + rot[p, 2] * R0[f, 2, q]
            t[f, p] = rot[p, 0] * t0[f, 0] + rot[p, 1] * t0[f, 1] + rot[p, 2] * t0[f, 2]
        t[f, 0] += tr0
        t[f, 1] += tr1
        t[f, 2] += tr2
        # Newton-Schulz: R (3 I - R^T R) / 2
        for p in range(3):
            for q in range(3):
                acc = 0.0
                for k in range(3):
                    mtm = M[0, k] * M[0, q] + M[1, k] * M[1, q] + M[2, k] * M[2, q]
                    acc += M[p, k] * mtm
                R[f, p, q] = 1.5 * M[p, q] - 0.5 * acc
    return 0


@_jit
def _scatter(values, slot, out):
    for k in range(values.shape[0]):
        out[slot[k]] += values[k]
    return 0


@_jit
def _fold_angles(R, fi, fj, edge_dir, out):
    for e in range(fi.shape[0]):
        a, b = fi[e], fj[e]
        n0, n1, n2 = R[a, 0, 2], R[a, 1, 2], R[a, 2, 2]
        m0, m1, m2 = R[b, 0, 2], R[b, 1, 2], R[b, 2, 2]
        d0, d1, d2 = edge_dir[e, 0], edge_dir[e, 1], edge_dir[e, 2]
        x0 = R[a, 0, 0] * d0 + R[a, 0, 1] * d1 + R[a, 0, 2] * d2
        x1 = R[a, 1, 0] * d0 + R[a, 1, 1] * d1 + R[a, 1, 2] * d2
        x2 = R[a, 2, 0] * d0 + R[a, 2, 1] * d1 + R[a, 2, 2] * d2
        sn = (n1 * m2 - n2 * m1) * x0 + (n2 * m0 - n0 * m2) * x1 + (n0 * m1 - n1 * m0) * x2
        out[e] = -np.arctan2(sn, n0 * m0 + n1 * m1 + n2 * m2)
    return 0


def fold_angles(R, fi, fj, edge_dir) -> np.ndarray:
    """(e,) float: the signed dihedral angles of :meth:`PrismModel.fold_angles
    <stringfold.planner.sim.primo.PrismModel.fold_angles>` (face normals: the rotations'
    third columns; ``edge_dir`` (e, 3) the flat edge directions)."""
    out = np.empty(len(fi))
    _fold_angles(*_f64(R), *_int(fi, fj), *_f64(edge_dir), out)
    return out


def prism_energy(R, t, fi, fj, xi, xj, B, C) -> float:
    """The prism energy (eq. 11) of the rigid motions ``R`` (f, 3, 3), ``t`` (f, 3) with the
    rest points ``xi``, ``xj`` (e, 3, 6) of faces ``fi``, ``fj`` (e,) and the weights
    ``W = B * C`` (``B`` (6, 6), ``C`` (e, 1, 6))."""
    return float(_energy(*_f64(R, t), *_int(fi, fj), *_f64(xi, xj, B, C)))


def prism_system(R, t, fi, fj, xi, xj, B, C, r, s, n_faces: int, hessian: bool = True):
    """Energy, gradient (6f,) and, with ``hessian``, the Gauss-Newton blocks (4, e, 6, 6)
    (ii, jj, ij, ji) of :meth:`PrismModel.system_values
    <stringfold.planner.sim.primo.PrismModel.system_values>`; ``r`` (e, 6) and ``s`` (e,)
    are the row sums and the total of every edge's W."""
    out = np.empty((4, len(fi), 6, 6) if hessian else (4, 0, 6, 6))
    grad = np.zeros(6 * n_faces)
    e = _system(*_f64(R, t), *_int(fi, fj), *_f64(xi, xj, B, C, r, s), out, grad, bool(hessian))
    return float(e), grad, (out if hessian else None)


def helical(R0, t0, u, step: float):
    """Rotations (f, 3, 3) and translations (f, 3) after the helical update of
    :func:`~stringfold.planner.sim.primo.helical_update`."""
    R0, t0, u = _f64(R0, t0, u)
    R, t = np.empty_like(R0), np.empty_like(t0)
    _helical(R0, t0, u, float(step), R, t)
    return R, t


def scatter_add(values: np.ndarray, slot: np.ndarray, size: int) -> np.ndarray:
    """(size,) float: ``out[slot[k]] += values[k]`` for every k, in order (the sparse
    matrix's data array from the assembled entries, as
    :meth:`~stringfold.planner.sim.sparse_pattern.BlockPattern.assemble` sums them)."""
    out = np.zeros(size)
    _scatter(*_f64(values), *_int(slot), out)
    return out


# One compiled version per kernel: arguments as C-contiguous float64 and intp arrays (a
# transposed view or int32 faces would compile another, a second or two at first use).
def _f64(*arrays):
    return [np.ascontiguousarray(a, dtype=np.float64) for a in arrays]


def _int(*arrays):
    return [np.ascontiguousarray(a, dtype=np.intp) for a in arrays]
