"""Self-contact queries on a deforming sheet: penetration, proximity and clearance.

All queries are vectorised over candidate pairs found with a k-d tree; "non-adjacent"
excludes pairs that are close on the flat sheet (within ``exclude`` mm at rest), since
neighbouring faces touch by construction.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["coincident_ids", "edge_face_intersections", "segment_triangle_hits", "point_triangle_distance",
           "vertex_face_pairs", "min_clearance", "PoseQueries"]


def _pairs(points: np.ndarray, centres, r: float):
    """All (point, centre) index pairs closer than ``r`` (k-d trees, in C); ``centres``
    may be a prebuilt ``cKDTree``."""
    tree = centres if isinstance(centres, cKDTree) else cKDTree(centres)
    res = cKDTree(points).sparse_distance_matrix(tree, r, output_type="ndarray")
    return res["i"].astype(int), res["j"].astype(int)


def _face_geometry(V, faces):
    p = V[faces]
    centre = p.mean(axis=1)
    radius = np.linalg.norm(p - centre[:, None], axis=2).max(axis=1)
    return p, centre, radius


def coincident_ids(rest: np.ndarray, tol: float) -> np.ndarray:
    """(n,) int: one id per group of vertices that coincide on the flat sheet (within
    ``tol`` mm), e.g. the two copies of a vertex along a seam of an imported mesh.

    The touch tests take them as one vertex: an edge ending on a face's corner copy lies
    along that face's side, and on a nearly flat sheet rounding makes it "cross" it.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(rest)
    pairs = cKDTree(rest).query_pairs(tol, output_type="ndarray")
    if len(pairs) == 0:
        return np.arange(n)
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(g, directed=False)[1]


def edge_face_intersections(V: np.ndarray, faces: np.ndarray, edges: np.ndarray,
                            ids: np.ndarray | None = None) -> np.ndarray:
    """Pairs (edge, face) where a mesh edge passes through a face it does not touch.

    A sheet penetrates itself exactly when some edge crosses some face (Moller-Trumbore
    test on every candidate pair whose bounding spheres overlap). The candidates come from
    two k-d tree searches, one per half of the faces split at the median radius, each
    with the largest radius of its half (one search with the overall largest found twice
    as many pairs to throw away); the tree's distances decide the sphere overlap.

    Parameters
    ----------
    V : (n, 3) float
    faces : (f, 3) int
    edges : (e, 2) int
    ids : (n,) int, optional
        Vertex ids for the touch test (:func:`coincident_ids`); the indices by default.

    Returns
    -------
    (k, 2) int
    """
    p, centre, radius = _face_geometry(V, faces)
    a, b = V[edges[:, 0]], V[edges[:, 1]]
    mid = 0.5 * (a + b)
    half = 0.5 * np.sqrt(np.einsum("ij,ij->i", b - a, b - a))
    mid_tree = cKDTree(mid)
    big = radius > np.median(radius)
    eis, fis = [], []
    for part in (np.flatnonzero(~big), np.flatnonzero(big)):
        if len(part) == 0:
            continue
        res = mid_tree.sparse_distance_matrix(cKDTree(centre[part]), half.max() + radius[part].max(),
                                              output_type="ndarray")
        ei, fi = res["i"].astype(np.intp), part[res["j"]]
        near = res["v"] <= half[ei] + radius[fi]
        eis.append(ei[near])
        fis.append(fi[near])
    if not eis:
        return np.zeros((0, 2), dtype=int)
    ei, fi = np.concatenate(eis), np.concatenate(fis)
    fe, ee = (faces[fi], edges[ei]) if ids is None else (ids[faces[fi]], ids[edges[ei]])
    touch = ((fe == ee[:, 0:1]) | (fe == ee[:, 1:2])).any(axis=1)
    return _crossings(a, b, p, ei[~touch], fi[~touch])


def _crossings(a, b, p, ei, fi) -> np.ndarray:
    """(k, 2) int: the pairs (edge ei, face fi) whose segment ``a -> b`` passes through
    the triangle ``p`` strictly inside both. Only pairs whose ends are not clearly on one
    side of the face's plane reach the Moller-Trumbore test (a crossing inside the
    segment has its ends strictly on both sides; the tolerance keeps rounding out)."""
    n = np.cross(p[fi, 1] - p[fi, 0], p[fi, 2] - p[fi, 0])
    sa = np.einsum("ij,ij->i", a[ei] - p[fi, 0], n)
    sb = np.einsum("ij,ij->i", b[ei] - p[fi, 0], n)
    scale = np.abs(sa) + np.abs(sb)
    both = sa * sb <= 1e-9 * scale * scale
    ei, fi = ei[both], fi[both]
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
                      exclude: float, queries: "PoseQueries | None" = None):
    """Vertices and faces closer than ``radius`` that are at least ``exclude`` apart at rest.

    ``queries`` (the :class:`PoseQueries` of the same ``V``) lends its face geometry and
    k-d tree.

    Returns
    -------
    vi, fi : (k,) int
    dist : (k,) float
    """
    if queries is None:
        p, centre, rad = _face_geometry(V, faces)
        tree = centre
    else:
        p, centre, rad, tree = queries.p, queries.centre, queries.radius, queries.tree
    vi, fi = _pairs(V, tree, radius + rad.max())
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

    Only pairs within ``search`` are examined; ``inf`` when none is that close. Exact
    distances are computed only for the pairs whose bounding-sphere lower bound
    ``|v - centre| - radius`` is below the best upper bound ``|v - centre|`` (a point of
    the face), so the result is that of examining every pair.
    """
    p, centre, rad = _face_geometry(V, faces)
    vi, fi = _pairs(V, centre, search + rad.max())
    if len(vi) == 0:
        return float("inf")
    rest_c = rest[faces].mean(axis=1)
    rest_r = np.linalg.norm(rest[faces] - rest_c[:, None], axis=2).max(axis=1)
    far = np.linalg.norm(rest[vi] - rest_c[fi], axis=1) - rest_r[fi] >= exclude
    vi, fi = vi[far], fi[far]
    if len(vi) == 0:
        return float("inf")
    to_centre = np.linalg.norm(V[vi] - centre[fi], axis=1)
    bound = min(float(to_centre.min()), search)
    maybe = to_centre - rad[fi] <= bound
    d = point_triangle_distance(V[vi[maybe]], p[fi[maybe]])
    d = d[d < search]
    return float(d.min()) if len(d) else float("inf")


class PoseQueries:
    """The spatial structure of one pose, shared by the contact barrier's pair search and
    the penetration tests of the line search's trial states from that pose.

    On construction: face geometry and a k-d tree of the face centres (the barrier's
    vertex-face search uses them). The first trial gets the full test (one search, as
    many pairs as bounding spheres overlap); from the second on, the (edge, face) pairs not
    sharing a vertex whose bounding spheres on this pose are less than ``margin`` apart
    are found once, and a trial whose vertices all moved by less than ``margin / 2`` is
    tested on them alone: every point of the sheet moved by at most the largest vertex
    displacement, so spheres further apart cannot meet. A trial that moved further gets
    the full test. (Building the pairs for every pose cost more than it saved: most steps
    have one trial.)

    Parameters
    ----------
    V : (n, 3) float
    faces : (f, 3) int
    edges : (e, 2) int
    margin : float
        mm.
    ids : (n,) int, optional
        Vertex ids for the touch tests (:func:`coincident_ids`).
    """

    def __init__(self, V: np.ndarray, faces: np.ndarray, edges: np.ndarray, margin: float,
                 ids: np.ndarray | None = None):
        self.V, self.faces, self.edges, self.margin = V, faces, edges, float(margin)
        self.ids = ids
        self.p, self.centre, self.radius = _face_geometry(V, faces)
        self.tree = cKDTree(self.centre)
        self.ei = self.fi = None
        self.full_tests = 0
        self.local_tests = 0

    def _near_pairs(self) -> None:
        V, faces, edges = self.V, self.faces, self.edges
        a, b = V[edges[:, 0]], V[edges[:, 1]]
        mid = 0.5 * (a + b)
        half = 0.5 * np.linalg.norm(b - a, axis=1)
        ei, fi = _pairs(mid, self.tree, half.max() + self.radius.max() + self.margin)
        ids = np.arange(len(V)) if self.ids is None else self.ids
        fe, ee = ids[faces[fi]], ids[edges[ei]]
        touch = (fe == ee[:, 0:1]).any(axis=1) | (fe == ee[:, 1:2]).any(axis=1)
        gap = np.linalg.norm(mid[ei] - self.centre[fi], axis=1) - half[ei] - self.radius[fi]
        keep = ~touch & (gap < self.margin)
        self.ei, self.fi = ei[keep], fi[keep]

    def penetrates(self, V: np.ndarray) -> bool:
        """Whether a trial pose ``V`` (n, 3) of the same mesh has an edge through a face."""
        moved = float(np.sqrt(np.einsum("ij,ij->i", V - self.V, V - self.V).max()))
        if self.full_tests + self.local_tests == 0 or not moved < 0.5 * self.margin:
            self.full_tests += 1
            return len(edge_face_intersections(V, self.faces, self.edges, self.ids)) > 0
        if self.ei is None:
            self._near_pairs()
        self.local_tests += 1
        if len(self.ei) == 0:
            return False
        return len(_crossings(V[self.edges[:, 0]], V[self.edges[:, 1]], V[self.faces],
                              self.ei, self.fi)) > 0
