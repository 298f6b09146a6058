"""Compiled kernels of the contact queries (issue 13 item 4): the face pairs whose
bounding spheres overlap, found on a uniform grid, and the penetration test of those
pairs.

The numpy code of :mod:`~stringfold.planner.sim.collision` is the reference:
:func:`overlapping_pairs` finds the pairs of
:func:`~stringfold.planner.sim.collision.overlapping_faces` (two k-d trees) and
:func:`any_crossing` decides as :func:`~stringfold.planner.sim.collision.face_pair_crossings`
with the same arithmetic, pair by pair, stopping at the first crossing
(tests/test_prism_kernels.py). Measured on wavy pleats at 5146 faces, 34k pairs: the pairs
3.6 instead of 7.4 ms, the crossings 0.6 instead of 3.4 ms, and neither holds the
interpreter lock. Imported through :func:`~stringfold.planner.sim.jit.kernels` (numba at
the top).
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

__all__ = ["any_crossing", "overlapping_pairs", "vertex_face_candidates"]


@nb.njit(cache=True, nogil=True)
def _grid(lo, hi, h_min, n):
    """Cell size (at least ``h_min``) and cells per axis of a grid over the box ``lo`` ..
    ``hi`` with no more than 8 cells per item (``n`` items)."""
    h = max(h_min, (hi - lo).max() / (8.0 * n + 8.0), 1e-300)
    while ((hi[0] - lo[0]) / h + 1.0) * ((hi[1] - lo[1]) / h + 1.0) * ((hi[2] - lo[2]) / h + 1.0) > 8.0 * n + 8.0:
        h *= 1.5
    dims = np.empty(3, np.int64)
    for k in range(3):
        dims[k] = int((hi[k] - lo[k]) / h) + 1
    return h, dims


@nb.njit(cache=True, nogil=True)
def _pairs(centre, radius, margin, r_cut):
    n = centre.shape[0]
    lo, hi = np.empty(3), np.empty(3)
    for k in range(3):
        lo[k], hi[k] = centre[:, k].min(), centre[:, k].max()
    # cells at least twice the small faces' reach wide
    h, dims = _grid(lo, hi, 2.0 * (r_cut + margin), n)
    cell = np.empty((n, 3), np.int64)
    small = radius <= r_cut
    # counting sort of the small faces by cell: start[c] .. start[c + 1] in ``order``
    n_cells = dims[0] * dims[1] * dims[2]
    start = np.zeros(n_cells + 1, np.int64)
    key = np.empty(n, np.int64)
    for i in range(n):
        for k in range(3):
            cell[i, k] = min(int((centre[i, k] - lo[k]) / h), dims[k] - 1)
        key[i] = (cell[i, 0] * dims[1] + cell[i, 1]) * dims[2] + cell[i, 2]
        if small[i]:
            start[key[i] + 1] += 1
    for c in range(n_cells):
        start[c + 1] += start[c]
    big = np.flatnonzero(~small)
    fill = start[:-1].copy()
    order = np.empty(start[n_cells], np.int64)
    for i in range(n):
        if small[i]:
            order[fill[key[i]]] = i
            fill[key[i]] += 1
    # the candidates of every face bound the pairs: one allocation, no growing
    reach = np.ones(n, np.int64)
    cap = 0
    for i in range(n):
        if not small[i]:
            reach[i] = int(math.ceil((radius[i] + r_cut + 2.0 * margin) / h))
            cap += len(big)
        lo0, hi0 = max(cell[i, 0] - reach[i], 0), min(cell[i, 0] + reach[i], dims[0] - 1)
        lo1, hi1 = max(cell[i, 1] - reach[i], 0), min(cell[i, 1] + reach[i], dims[1] - 1)
        lo2, hi2 = max(cell[i, 2] - reach[i], 0), min(cell[i, 2] + reach[i], dims[2] - 1)
        for a in range(lo0, hi0 + 1):
            for b in range(lo1, hi1 + 1):
                k0 = (a * dims[1] + b) * dims[2]
                cap += start[k0 + hi2 + 1] - start[k0 + lo2]
    pi = np.empty(cap, np.int64)
    pj = np.empty(cap, np.int64)
    m = 0
    for i in range(n):
        lo0, hi0 = max(cell[i, 0] - reach[i], 0), min(cell[i, 0] + reach[i], dims[0] - 1)
        lo1, hi1 = max(cell[i, 1] - reach[i], 0), min(cell[i, 1] + reach[i], dims[1] - 1)
        lo2, hi2 = max(cell[i, 2] - reach[i], 0), min(cell[i, 2] + reach[i], dims[2] - 1)
        ci0, ci1, ci2, ri = centre[i, 0], centre[i, 1], centre[i, 2], radius[i] + 2.0 * margin
        for a in range(lo0, hi0 + 1):
            for b in range(lo1, hi1 + 1):
                k0 = (a * dims[1] + b) * dims[2]
                for q in range(start[k0 + lo2], start[k0 + hi2 + 1]):
                    j = order[q]
                    # small-small pairs from their lower index; big-small from the big face
                    if small[i] and j <= i:
                        continue
                    d0, d1, d2 = ci0 - centre[j, 0], ci1 - centre[j, 1], ci2 - centre[j, 2]
                    rr = ri + radius[j]
                    if d0 * d0 + d1 * d1 + d2 * d2 <= rr * rr:
                        pi[m], pj[m] = min(i, j), max(i, j)
                        m += 1
        if not small[i]:  # big-big pairs from their lower index
            for j in big:
                if j <= i:
                    continue
                d0, d1, d2 = ci0 - centre[j, 0], ci1 - centre[j, 1], ci2 - centre[j, 2]
                rr = ri + radius[j]
                if d0 * d0 + d1 * d1 + d2 * d2 <= rr * rr:
                    pi[m], pj[m] = i, j
                    m += 1
    return pi[:m].copy(), pj[:m].copy()


def overlapping_pairs(centre: np.ndarray, radius: np.ndarray, margin: float = 0.0):
    """:func:`~stringfold.planner.sim.collision.overlapping_faces` (the same arguments and
    pairs) on a grid: faces up to twice the median radius go into cells twice their
    largest radius plus the margin wide, so each meets its partners in the 27 cells around
    its own; larger ones search as many cells as their radius reaches, and each other."""
    centre = np.ascontiguousarray(centre, dtype=np.float64)
    radius = np.ascontiguousarray(radius, dtype=np.float64)
    if len(radius) == 0:
        return np.zeros(0, np.intp), np.zeros(0, np.intp)
    r_cut = float(min(2.0 * np.median(radius), radius.max()))
    i, j = _pairs(centre, radius, float(margin), r_cut)
    return i.astype(np.intp, copy=False), j.astype(np.intp, copy=False)


@nb.njit(cache=True, nogil=True)
def _side_crosses(V, p, normal, e12, u, w, su, sw, dst):
    """:func:`~stringfold.planner.sim.collision.side_hits` for one side."""
    scale = abs(su) + abs(sw)
    if not su * sw <= 1e-9 * scale * scale:
        return False
    a0, a1, a2 = V[u, 0], V[u, 1], V[u, 2]
    d0, d1, d2 = V[w, 0] - a0, V[w, 1] - a1, V[w, 2] - a2
    if not abs(sw - su) > 0.5e-14 * e12[dst] * np.sqrt(d0 * d0 + d1 * d1 + d2 * d2):
        return False  # parallel to the plane
    # Moller-Trumbore (segment_triangle_hits), 0 < t < 1
    v0, v1, v2 = p[dst, 0, 0], p[dst, 0, 1], p[dst, 0, 2]
    f0, f1, f2 = p[dst, 1, 0] - v0, p[dst, 1, 1] - v1, p[dst, 1, 2] - v2
    g0, g1, g2 = p[dst, 2, 0] - v0, p[dst, 2, 1] - v1, p[dst, 2, 2] - v2
    h0, h1, h2 = d1 * g2 - d2 * g1, d2 * g0 - d0 * g2, d0 * g1 - d1 * g0
    det = f0 * h0 + f1 * h1 + f2 * h2
    size = (np.sqrt(f0 * f0 + f1 * f1 + f2 * f2) * np.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
            * np.sqrt(d0 * d0 + d1 * d1 + d2 * d2))
    if not abs(det) > 1e-14 * size:
        return False
    inv = 1.0 / det
    s0, s1, s2 = a0 - v0, a1 - v1, a2 - v2
    uu = (s0 * h0 + s1 * h1 + s2 * h2) * inv
    q0, q1, q2 = s1 * f2 - s2 * f1, s2 * f0 - s0 * f2, s0 * f1 - s1 * f0
    vv = (d0 * q0 + d1 * q1 + d2 * q2) * inv
    t = (g0 * q0 + g1 * q1 + g2 * q2) * inv
    return uu > 0 and vv > 0 and uu + vv < 1 and t > 0.0 and t < 1.0


@nb.njit(cache=True, nogil=True)
def _any_crossing(V, faces, fid, p, normal, e12, fa, fb, certified, use_certified):
    inside = np.empty(3, np.bool_)
    s = np.empty(3)
    for k in range(fa.shape[0]):
        a, b = fa[k], fb[k]
        shared = 0
        vertex = -1
        for c in range(3):
            x = fid[a, c]
            if x == fid[b, 0] or x == fid[b, 1] or x == fid[b, 2]:
                shared += 1
                if vertex < 0:
                    vertex = x
        if shared > 1:
            continue  # sharing a side
        if shared == 1 and use_certified and certified[vertex]:
            continue  # sharing a vertex whose fan cannot cross itself
        for direction in range(2):
            src, dst = (a, b) if direction == 0 else (b, a)
            n0, n1, n2 = normal[dst, 0], normal[dst, 1], normal[dst, 2]
            o0, o1, o2 = p[dst, 0, 0], p[dst, 0, 1], p[dst, 0, 2]
            for c in range(3):
                x = fid[src, c]
                inside[c] = x == fid[dst, 0] or x == fid[dst, 1] or x == fid[dst, 2]
                s[c] = (p[src, c, 0] - o0) * n0 + (p[src, c, 1] - o1) * n1 + (p[src, c, 2] - o2) * n2
            for c in range(3):
                e = (c + 1) % 3
                if inside[c] or inside[e]:
                    continue
                if _side_crosses(V, p, normal, e12, faces[src, c], faces[src, e], s[c], s[e], dst):
                    return True
    return False


def any_crossing(V, faces, fid, p, normal, e12, fa, fb, certified=None) -> bool:
    """Whether a side of face ``fa[k]`` passes through face ``fb[k]`` or the other way
    round, for some k (:func:`~stringfold.planner.sim.collision.face_pair_crossings`
    finds them all; the arguments are its, with ``fid`` the vertex ids of the faces'
    corners, (f, 3) int, and ``normal``, ``e12`` its ``planes``)."""
    use = certified is not None
    cert = np.asarray(certified, dtype=np.bool_) if use else np.zeros(1, np.bool_)
    f64 = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
    i64 = lambda a: np.ascontiguousarray(a, dtype=np.intp)  # noqa: E731
    return bool(_any_crossing(f64(V), i64(faces), i64(fid), f64(p), f64(normal), f64(e12),
                              i64(fa), i64(fb), cert, use))


@nb.njit(cache=True, nogil=True)
def _vertex_face(V, centre, rad, radius, rest, rest_c, rest_r, exclude, n_faces, size):
    nv = V.shape[0]
    lo, hi = np.empty(3), np.empty(3)
    for k in range(3):
        lo[k] = min(V[:, k].min(), centre[:, k].min())
        hi[k] = max(V[:, k].max(), centre[:, k].max())
    # every face is listed in the cells its sphere grown by ``radius`` overlaps; a vertex
    # looks in its own cell only
    h, dims = _grid(lo, hi, 2.0 * (size + radius), n_faces)
    box = np.empty((n_faces, 6), np.int64)
    n_cells = dims[0] * dims[1] * dims[2]
    start = np.zeros(n_cells + 1, np.int64)
    for f in range(n_faces):
        reach = rad[f] + radius
        for k in range(3):
            box[f, k] = max(int((centre[f, k] - reach - lo[k]) / h), 0)
            box[f, 3 + k] = min(int((centre[f, k] + reach - lo[k]) / h), dims[k] - 1)
        for a in range(box[f, 0], box[f, 3] + 1):
            for b in range(box[f, 1], box[f, 4] + 1):
                for c in range(box[f, 2], box[f, 5] + 1):
                    start[(a * dims[1] + b) * dims[2] + c + 1] += 1
    for c in range(n_cells):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    listed = np.empty(start[n_cells], np.int64)
    for f in range(n_faces):
        for a in range(box[f, 0], box[f, 3] + 1):
            for b in range(box[f, 1], box[f, 4] + 1):
                for c in range(box[f, 2], box[f, 5] + 1):
                    key = (a * dims[1] + b) * dims[2] + c
                    listed[fill[key]] = f
                    fill[key] += 1
    cap = 0
    cells = np.empty(nv, np.int64)
    for v in range(nv):
        key = 0
        for k in range(3):
            key = key * dims[k] + min(int((V[v, k] - lo[k]) / h), dims[k] - 1)
        cells[v] = key
        cap += start[key + 1] - start[key]
    vi = np.empty(cap, np.int64)
    fi = np.empty(cap, np.int64)
    m = 0
    for v in range(nv):
        x0, x1, x2 = V[v, 0], V[v, 1], V[v, 2]
        r0, r1, r2 = rest[v, 0], rest[v, 1], rest[v, 2]
        for q in range(start[cells[v]], start[cells[v] + 1]):
            f = listed[q]
            d0, d1, d2 = x0 - centre[f, 0], x1 - centre[f, 1], x2 - centre[f, 2]
            reach = radius + rad[f]
            if d0 * d0 + d1 * d1 + d2 * d2 > reach * reach:
                continue
            # near on the flat sheet: never a contact
            g0, g1, g2 = r0 - rest_c[f, 0], r1 - rest_c[f, 1], r2 - rest_c[f, 2]
            apart = rest_r[f] + exclude
            if g0 * g0 + g1 * g1 + g2 * g2 >= apart * apart:
                vi[m], fi[m] = v, f
                m += 1
    return vi[:m].copy(), fi[:m].copy()


def vertex_face_candidates(V, centre, rad, radius, rest, rest_c, rest_r, exclude):
    """The (vertex, face) pairs of :func:`~stringfold.planner.sim.collision.vertex_face_pairs`
    to measure: the vertex within ``radius`` of the face's bounding sphere (``centre``,
    ``rad``) and, on the flat sheet ``rest``, at least ``exclude`` beyond the face's (rest
    ``rest_c``, ``rest_r``); by vertex, in a fixed order.

    Returns
    -------
    vi, fi : (k,) int
    """
    f64 = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
    if len(rad) == 0 or len(V) == 0:
        return np.zeros(0, np.intp), np.zeros(0, np.intp)
    vi, fi = _vertex_face(f64(V), f64(centre), f64(rad), float(radius), f64(rest), f64(rest_c),
                          f64(rest_r), float(exclude), len(rad), float(np.median(rad)))
    return vi.astype(np.intp, copy=False), fi.astype(np.intp, copy=False)
