"""Anisotropic refinement of a crease-conforming triangulation in a metric (paper section 6.3).

Triangle knows no metric, so anisotropy is added after it, with two of Bossen and Heckbert's
local operations, in batches (numpy, no loop over faces):

- edge splits: every edge longer than ``split`` in the metric ``Q`` (``sqrt(d^T Q d)``) is
  split at its midpoint, the longest first, one edge per triangle per batch; a split
  segment (crease or boundary) stays a segment, its new vertex on it;
- metric Delaunay flips: an edge that is not a segment is flipped when the opposite vertex
  lies inside the circumcircle measured in the metric at the centre of the edge's two
  triangles (the same for both diagonals, so flips cannot cycle) and the flip keeps both
  triangles positive; one flip per triangle per batch, until none is left.

Starting from an isotropic mesh of the field's *larger* principal size, the splits refine
across the curvature only, and the flips turn the triangles' long sides along the rulings.
No vertex is moved or removed (no smoothing or collapses): the triangles are as good as the
splits make them, and the minimum-angle bound of the isotropic mesh no longer holds.
"""
from __future__ import annotations

import logging

import numpy as np

log = logging.getLogger(__name__)

__all__ = ["refine_in_metric"]


def _edges(faces: np.ndarray):
    """Unique edges (sorted ends), the faces beside each (-1: none) and each face's edges.

    Returns
    -------
    edges : (e, 2) int
    edge_faces : (e, 2) int
    face_edges : (f, 3) int
        Edge of corner k to corner k + 1 of each face.
    """
    f = len(faces)
    he = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    edges, inv = np.unique(np.sort(he, axis=1), axis=0, return_inverse=True)
    inv = inv.ravel()
    face_of = np.tile(np.arange(f), 3)
    edge_faces = np.full((len(edges), 2), -1)
    order = np.argsort(inv, kind="stable")
    s = inv[order]
    first = np.r_[True, s[1:] != s[:-1]]
    edge_faces[s[first], 0] = face_of[order][first]
    edge_faces[s[~first], 1] = face_of[order][~first]
    return edges, edge_faces, inv.reshape(3, f).T


def _keys(pairs: np.ndarray, n: int) -> np.ndarray:
    p = np.sort(pairs, axis=1).astype(np.int64)
    return p[:, 0] * n + p[:, 1]


def _one_per_face(cand: np.ndarray, prio: np.ndarray, edge_faces: np.ndarray, nf: int) -> np.ndarray:
    """Candidates that have the highest priority in each of their faces (an independent set)."""
    prio = np.where(cand, prio + 1e-9 * np.arange(len(prio)) / max(len(prio), 1), -np.inf)
    best = np.full(nf + 1, -np.inf)
    ef = np.where(edge_faces < 0, nf, edge_faces)
    np.maximum.at(best, ef[:, 0], prio)
    np.maximum.at(best, ef[:, 1], prio)
    best[nf] = -np.inf
    ok0 = best[ef[:, 0]] == prio
    ok1 = (edge_faces[:, 1] < 0) | (best[ef[:, 1]] == prio)
    return cand & ok0 & ok1


def _metric_length(P, e, metric_at):
    d = P[e[:, 1]] - P[e[:, 0]]
    Q = metric_at(0.5 * (P[e[:, 0]] + P[e[:, 1]]))
    return np.sqrt(np.maximum(np.einsum("ki,kij,kj->k", d, Q, d), 0.0))


def _split(P, faces, seg, marker, metric_at, split: float):
    """One batch of splits; returns the new arrays and how many edges were split."""
    n, nf = len(P), len(faces)
    edges, edge_faces, face_edges = _edges(faces)
    L = _metric_length(P, edges, metric_at)
    sel = _one_per_face(L > split, L, edge_faces, nf)
    k = int(sel.sum())
    if k == 0:
        return P, faces, seg, marker, 0
    ids = np.flatnonzero(sel)
    new_v = n + np.arange(k)
    P = np.concatenate([P, 0.5 * (P[edges[ids, 0]] + P[edges[ids, 1]])])
    mid_of = np.full(len(edges), -1)
    mid_of[ids] = new_v
    # Faces: the corner k -> k + 1 edge split at m gives (x, m, z) and (m, y, z).
    fe = mid_of[face_edges]  # (f, 3)
    hit_f, hit_k = np.nonzero(fe >= 0)
    x = faces[hit_f, hit_k]
    y = faces[hit_f, (hit_k + 1) % 3]
    z = faces[hit_f, (hit_k + 2) % 3]
    m = fe[hit_f, hit_k]
    faces = faces.copy()
    faces[hit_f] = np.stack([x, m, z], axis=1)
    faces = np.concatenate([faces, np.stack([m, y, z], axis=1)])
    # Segments: (u, v) split at m becomes (u, m) and (m, v) with the same marker.
    skey = _keys(seg, len(P))
    ekey = _keys(edges[ids], len(P))
    order = np.argsort(ekey)
    pos = np.minimum(np.searchsorted(ekey[order], skey), k - 1)
    is_split = ekey[order][pos] == skey
    mids = new_v[order][pos[is_split]]
    s_old = seg[is_split]
    seg = np.concatenate([seg[~is_split], np.stack([s_old[:, 0], mids], axis=1),
                          np.stack([mids, s_old[:, 1]], axis=1)])
    marker = np.concatenate([marker[~is_split], marker[is_split], marker[is_split]])
    return P, faces, seg, marker, k


def _flip(P, faces, seg, metric_at):
    """One batch of metric Delaunay flips; returns the faces and how many were flipped."""
    nf = len(faces)
    edges, edge_faces, face_edges = _edges(faces)
    inner = edge_faces[:, 1] >= 0
    is_seg = np.isin(_keys(edges, len(P)), _keys(seg, len(P)))
    cand_idx = np.flatnonzero(inner & ~is_seg)
    if len(cand_idx) == 0:
        return faces, 0
    f0, f1 = edge_faces[cand_idx, 0], edge_faces[cand_idx, 1]
    # In f0 the edge runs a -> b (corner k -> k + 1), c is f0's third corner.
    k0 = np.argmax(face_edges[f0] == cand_idx[:, None], axis=1)
    a = faces[f0, k0]
    b = faces[f0, (k0 + 1) % 3]
    c = faces[f0, (k0 + 2) % 3]
    k1 = np.argmax(face_edges[f1] == cand_idx[:, None], axis=1)
    d = faces[f1, (k1 + 2) % 3]
    # The metric at the quad's centre: the same for both diagonals, so flips cannot cycle.
    Q = metric_at(0.25 * (P[a] + P[b] + P[c] + P[d]))
    Lc = np.linalg.cholesky(Q)  # Q = L L^T; metric coordinates p L
    pa, pb, pc, pd = (np.einsum("ki,kij->kj", P[v], Lc) for v in (a, b, c, d))

    def orient(p, q, r):
        return (q[:, 0] - p[:, 0]) * (r[:, 1] - p[:, 1]) - (q[:, 1] - p[:, 1]) * (r[:, 0] - p[:, 0])

    # Incircle of (a, b, c) (counter-clockwise in metric space too: det L > 0) against d.
    m = np.stack([pa - pd, pb - pd, pc - pd], axis=1)
    w = (m ** 2).sum(axis=2)
    incircle = (m[:, 0, 0] * (m[:, 1, 1] * w[:, 2] - w[:, 1] * m[:, 2, 1])
                - m[:, 0, 1] * (m[:, 1, 0] * w[:, 2] - w[:, 1] * m[:, 2, 0])
                + w[:, 0] * (m[:, 1, 0] * m[:, 2, 1] - m[:, 1, 1] * m[:, 2, 0]))
    scale = np.einsum("kij,kij->k", m, m) ** 2
    Pa, Pb, Pc, Pd = P[a], P[b], P[c], P[d]
    area0 = orient(Pa, Pb, Pc)
    convex = (orient(Pa, Pd, Pc) > 1e-9 * area0) & (orient(Pd, Pb, Pc) > 1e-9 * area0)
    want = (incircle > 1e-9 * scale) & convex
    full = np.zeros(len(edges), bool)
    full[cand_idx] = want
    prio = np.zeros(len(edges))
    prio[cand_idx] = incircle / np.maximum(scale, 1e-300)
    sel = _one_per_face(full, prio, edge_faces, nf)[cand_idx]
    if not sel.any():
        return faces, 0
    faces = faces.copy()
    faces[f0[sel]] = np.stack([a[sel], d[sel], c[sel]], axis=1)
    faces[f1[sel]] = np.stack([d[sel], b[sel], c[sel]], axis=1)
    return faces, int(sel.sum())


def refine_in_metric(out: dict, metric_at, split: float = 1.5, max_batches: int = 200) -> dict:
    """Split and flip a Triangle output until its edges fit the metric.

    Parameters
    ----------
    out : dict
        Triangle's output (``vertices`` (n, 2), ``triangles`` (f, 3) counter-clockwise,
        ``segments`` (s, 2), ``segment_markers`` (s, 1)).
    metric_at : callable
        ``metric_at(xy (k, 2)) -> (k, 2, 2)``, symmetric positive definite, 1/mm^2.
    split : float
        Metric length above which an edge is split.
    max_batches : int
        Split batches at most (each followed by flips to convergence).

    Returns
    -------
    dict
        The same keys; the input vertices keep their indices, new ones follow.
    """
    P = np.asarray(out["vertices"], dtype=float)
    faces = np.asarray(out["triangles"], dtype=int)
    seg = np.asarray(out["segments"], dtype=int)
    marker = np.asarray(out["segment_markers"], dtype=int).ravel()
    splits = flips = 0
    for _ in range(max_batches):
        P, faces, seg, marker, k = _split(P, faces, seg, marker, metric_at, split)
        splits += k
        for _ in range(100):
            faces, j = _flip(P, faces, seg, metric_at)
            flips += j
            if j == 0:
                break
        if k == 0:
            break
    log.debug("metric refinement: %d splits, %d flips, %d faces", splits, flips, len(faces))
    return {"vertices": P, "triangles": faces, "segments": seg,
            "segment_markers": marker[:, None]}
