"""Self-contact queries on a deforming sheet: penetration, proximity and clearance.

All queries are vectorised over candidate pairs found with a k-d tree; "non-adjacent"
excludes pairs that are close on the flat sheet (within ``exclude`` mm at rest), since
neighbouring faces touch by construction.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["edge_face_intersections", "segment_triangle_hits", "point_triangle_distance",
           "vertex_face_pairs", "min_clearance"]


def _pairs(points: np.ndarray, centres: np.ndarray, r: float):
    """All (point, centre) index pairs closer than ``r`` (k-d trees, in C)."""
    res = cKDTree(points).sparse_distance_matrix(cKDTree(centres), r, output_type="ndarray")
    return res["i"].astype(int), res["j"].astype(int)


def _face_geometry(V, faces):
    p = V[faces]
    centre = p.mean(axis=1)
    radius = np.linalg.norm(p - centre[:, None], axis=2).max(axis=1)
    return p, centre, radius


def edge_face_intersections(V: np.ndarray, faces: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Pairs (edge, face) where a mesh edge passes through a face it does not touch.

    A sheet penetrates itself exactly when some edge crosses some face (Moller-Trumbore
    test on every candidate pair whose bounding spheres overlap).

    Parameters
    ----------
    V : (n, 3) float
    faces : (f, 3) int
    edges : (e, 2) int

    Returns
    -------
    (k, 2) int
    """
    p, centre, radius = _face_geometry(V, faces)
    a, b = V[edges[:, 0]], V[edges[:, 1]]
    mid = 0.5 * (a + b)
    half = 0.5 * np.linalg.norm(b - a, axis=1)
    ei, fi = _pairs(mid, centre, half.max() + radius.max())
    if len(ei) == 0:
        return np.zeros((0, 2), dtype=int)
    touch = (faces[fi] == edges[ei, 0:1]).any(axis=1) | (faces[fi] == edges[ei, 1:2]).any(axis=1)
    near = np.linalg.norm(mid[ei] - centre[fi], axis=1) <= half[ei] + radius[fi]
    ei, fi = ei[~touch & near], fi[~touch & near]
    hit = segment_triangle_hits(a[ei], b[ei] - a[ei], p[fi], 0.0, 1.0)
    return np.stack([ei[hit], fi[hit]], axis=1)


def segment_triangle_hits(o: np.ndarray, d: np.ndarray, tri: np.ndarray, t_lo, t_hi) -> np.ndarray:
    """(k,) bool: segment ``o + t d`` meets triangle ``tri`` (k, 3, 3) strictly inside it
    at a parameter ``t_lo < t < t_hi`` (Moller-Trumbore, row by row; ``t_lo``/``t_hi``
    may be arrays)."""
    v0, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    h = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, h)
    scale = np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1) * np.linalg.norm(d, axis=1)
    ok = np.abs(det) > 1e-14 * scale
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = o - v0
    u = np.einsum("ij,ij->i", s, h) * inv
    q = np.cross(s, e1)
    v = np.einsum("ij,ij->i", d, q) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    return ok & (u > 0) & (v > 0) & (u + v < 1) & (t > t_lo) & (t < t_hi)


def point_triangle_distance(x: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Distances from points ``x`` (k, 3) to triangles ``tri`` (k, 3, 3), row by row."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    ab, ac, ap = b - a, c - a, x - a
    n = np.cross(ab, ac)
    nn = np.einsum("ij,ij->i", n, n)
    # Projection onto the plane and its barycentric coordinates.
    w = np.einsum("ij,ij->i", np.cross(ab, ap), n) / nn
    v = np.einsum("ij,ij->i", np.cross(ap, ac), n) / nn
    inside = (v >= 0) & (w >= 0) & (v + w <= 1)
    plane = np.abs(np.einsum("ij,ij->i", ap, n)) / np.sqrt(nn)

    def seg(p, q):
        pq = q - p
        t = np.clip(np.einsum("ij,ij->i", x - p, pq) / np.einsum("ij,ij->i", pq, pq), 0, 1)
        return np.linalg.norm(x - (p + t[:, None] * pq), axis=1)

    edge = np.minimum(np.minimum(seg(a, b), seg(b, c)), seg(c, a))
    return np.where(inside, plane, edge)


def vertex_face_pairs(V: np.ndarray, faces: np.ndarray, rest: np.ndarray, radius: float,
                      exclude: float):
    """Vertices and faces closer than ``radius`` that are at least ``exclude`` apart at rest.

    Returns
    -------
    vi, fi : (k,) int
    dist : (k,) float
    """
    p, centre, rad = _face_geometry(V, faces)
    vi, fi = _pairs(V, centre, radius + rad.max())
    if len(vi) == 0:
        return vi, fi, np.zeros(0)
    rest_c = rest[faces].mean(axis=1)
    rest_r = np.linalg.norm(rest[faces] - rest_c[:, None], axis=2).max(axis=1)
    far = np.linalg.norm(rest[vi] - rest_c[fi], axis=1) - rest_r[fi] >= exclude
    vi, fi = vi[far], fi[far]
    d = point_triangle_distance(V[vi], p[fi])
    close = d < radius
    return vi[close], fi[close], d[close]


def min_clearance(V: np.ndarray, faces: np.ndarray, rest: np.ndarray, exclude: float,
                  search: float) -> float:
    """Smallest distance (mm) from a vertex to a face not near it on the flat sheet.

    Only pairs within ``search`` are examined; ``inf`` when none is that close.
    """
    _, _, d = vertex_face_pairs(V, faces, rest, search, exclude)
    return float(d.min()) if len(d) else float("inf")
