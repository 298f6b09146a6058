"""Self-contact queries on a deforming sheet: penetration, proximity and clearance.

All queries are vectorised over candidate pairs found with a k-d tree; "non-adjacent"
excludes pairs that are close on the flat sheet (within ``exclude`` mm at rest), since
neighbouring faces touch by construction.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .jit import kernels


__all__ = ["coincident_ids", "edge_face_intersections", "face_geometry", "face_planes", "rest_geometry", "segment_triangle_hits", "point_triangle_distance",
           "vertex_face_pairs", "min_clearance", "PoseQueries"]


def _pairs(points: np.ndarray, centres, r: float):
    """All (point, centre) index pairs closer than ``r`` (k-d trees, in C); ``centres``
    may be a prebuilt ``cKDTree``."""
    tree = centres if isinstance(centres, cKDTree) else cKDTree(centres)
    res = cKDTree(points).sparse_distance_matrix(tree, r, output_type="ndarray")
    return res["i"].astype(int), res["j"].astype(int)


def face_geometry(V: np.ndarray, faces: np.ndarray):
    """Points ``V[faces]`` (f, 3, 3), centres (f, 3) and bounding radii (f,) of the faces."""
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

    A sheet penetrates itself exactly when some edge crosses some face. An edge that
    crosses face ``B`` lies in a face ``A`` that meets ``B``, so the candidates are the
    pairs of faces whose bounding spheres overlap (:func:`overlapping_faces`, one k-d
    tree of the face centres): every edge of ``A`` that does not touch ``B`` is tested
    against ``B`` and vice versa (pairs sharing a side have none). Only edges whose ends
    are not clearly on one side of the face's plane reach the Moller-Trumbore test.
    Searching face pairs finds about half as many candidates as searching (edge, face)
    pairs, most of them neighbours sharing a vertex: 3x faster at 5k faces, the same
    pairs.

    Parameters
    ----------
    V : (n, 3) float
    faces : (f, 3) int
        Every edge of ``edges`` is a side of some face.
    edges : (e, 2) int
    ids : (n,) int, optional
        Vertex ids for the touch test (:func:`coincident_ids`); the indices by default.

    Returns
    -------
    (k, 2) int
        Unique (edge, face) pairs.
    """
    p, centre, radius = face_geometry(V, faces)
    fa, fb = overlapping_faces(centre, radius)
    hit_u, hit_w, hit_f = face_pair_crossings(V, faces, p, fa, fb, ids)
    if len(hit_f) == 0:
        return np.zeros((0, 2), dtype=int)
    n = len(V)
    lo, hi = np.minimum(hit_u, hit_w), np.maximum(hit_u, hit_w)
    ekey = np.minimum(edges[:, 0], edges[:, 1]).astype(np.int64) * n + np.maximum(edges[:, 0], edges[:, 1])
    order = np.argsort(ekey)
    where = np.searchsorted(ekey[order], lo.astype(np.int64) * n + hi)
    ei = order[np.minimum(where, len(order) - 1)]
    return np.unique(np.stack([ei, hit_f], axis=1), axis=0)


def overlapping_faces(centre: np.ndarray, radius: np.ndarray, margin: float = 0.0):
    """Pairs of faces (i < j) whose bounding spheres, grown by ``margin`` each, overlap.

    Two k-d trees, one per half of the faces split at the median radius, each searched
    with the largest radius of its half (one search with the overall largest found many
    more pairs to throw away).

    Parameters
    ----------
    centre : (f, 3) float
    radius : (f,) float
    margin : float

    Returns
    -------
    i, j : (k,) int
    """
    compiled = kernels("collision_kernels")
    if compiled is not None:  # the same pairs on a grid (collision_kernels.py)
        return compiled.overlapping_pairs(centre, radius, margin)
    big = radius > np.median(radius)
    parts = [np.flatnonzero(~big), np.flatnonzero(big)]
    parts = [q for q in parts if len(q)]
    trees = [cKDTree(centre[q]) for q in parts]
    rmax = [float(radius[q].max()) + margin for q in parts]
    ii, jj = [], []
    for a in range(len(parts)):
        pr = trees[a].query_pairs(2 * rmax[a], output_type="ndarray")
        ii.append(parts[a][pr[:, 0]])
        jj.append(parts[a][pr[:, 1]])
        for b in range(a + 1, len(parts)):
            res = trees[a].sparse_distance_matrix(trees[b], rmax[a] + rmax[b], output_type="ndarray")
            ii.append(parts[a][res["i"]])
            jj.append(parts[b][res["j"]])
    i = np.concatenate(ii).astype(np.intp) if ii else np.zeros(0, np.intp)
    j = np.concatenate(jj).astype(np.intp) if jj else np.zeros(0, np.intp)
    d = np.take(centre, i, axis=0) - np.take(centre, j, axis=0)
    near = np.einsum("ij,ij->i", d, d) <= (np.take(radius, i) + np.take(radius, j) + 2 * margin) ** 2
    i, j = i[near], j[near]
    return np.minimum(i, j), np.maximum(i, j)


def face_pair_crossings(V, faces, p, fa, fb, ids=None, planes=None, certified=None):
    """The sides of face ``fa[k]`` that pass through face ``fb[k]`` and vice versa,
    among the sides that do not touch the other face.

    Parameters
    ----------
    V : (n, 3) float
    faces : (f, 3) int
    p : (f, 3, 3) float
        ``V[faces]``.
    fa, fb : (k,) int
        Candidate face pairs.
    ids : (n,) int, optional
        Vertex ids for the touch test.
    planes : ((f, 3) float, (f,) float), optional
        :func:`face_planes` of ``p``.
    certified : (n_ids,) bool, optional
        Vertices (by id) whose fans cannot cross themselves
        (:meth:`~stringfold.planner.sim.fans.FanCertificate.flat`): pairs that share one
        of them and no other vertex are not tested.

    Returns
    -------
    u, w : (h,) int
        The crossing sides' end vertices.
    face : (h,) int
        The face each passes through.
    """
    fid = faces if ids is None else ids[faces]
    # (np.take on columns: rows gathered several times faster than by fancy indexing)
    cols = [np.ascontiguousarray(fid[:, c]) for c in range(3)]
    A = [np.take(col, fa) for col in cols]
    B = [np.take(col, fb) for col in cols]
    # (column by column: numpy's reductions over a length-3 axis are slow)
    a_in_b = [(a == B[0]) | (a == B[1]) | (a == B[2]) for a in A]
    b_in_a = [(b == A[0]) | (b == A[1]) | (b == A[2]) for b in B]
    shared = a_in_b[0].astype(np.int8) + a_in_b[1] + a_in_b[2]
    keep = shared <= 1  # sharing a side: none
    if certified is not None:  # sharing a vertex whose fan cannot cross itself: none
        vertex = np.where(a_in_b[0], A[0], np.where(a_in_b[1], A[1], A[2]))
        keep &= (shared == 0) | ~np.take(certified, vertex)
    fa, fb = fa[keep], fb[keep]
    a_in_b = [x[keep] for x in a_in_b]
    b_in_a = [x[keep] for x in b_in_a]
    normal, e12 = face_planes(p) if planes is None else planes
    us, ws, sus, sws, fs = [], [], [], [], []
    for src, dst, inside in ((fa, fb, a_in_b), (fb, fa, b_in_a)):
        n, o = np.take(normal, dst, axis=0), np.take(p[:, 0], dst, axis=0)
        # signed distances of src's corners to dst's plane (from a corner of dst: rounding
        # stays that of the local coordinates)
        s = [np.einsum("kj,kj->k", np.take(p[:, c], src, axis=0) - o, n) for c in range(3)]
        for c in range(3):
            d = (c + 1) % 3
            # side c -> c + 1 touches dst at neither end (``side_hits`` then keeps those
            # with ends not clearly on one side)
            k = np.flatnonzero(~(inside[c] | inside[d]))
            us.append(faces[src[k], c])
            ws.append(faces[src[k], d])
            sus.append(s[c][k])
            sws.append(s[d][k])
            fs.append(dst[k])
    u, w, f = np.concatenate(us), np.concatenate(ws), np.concatenate(fs)
    hit = side_hits(V, p, normal, e12, u, w, np.concatenate(sus), np.concatenate(sws), f)
    return u[hit], w[hit], f[hit]


def side_hits(V, p, normal, e12, u, w, su, sw, dst) -> np.ndarray:
    """(k,) bool: side ``u -> w`` passes through face ``dst``, given the signed distances
    ``su``, ``sw`` of its ends from ``dst``'s plane (measured from ``dst``'s first corner
    along the unnormalised ``normal``).

    Only sides with ends not clearly on one side of the plane and not parallel to it reach
    the Moller-Trumbore test (:func:`~stringfold.planner.sim.collision.segment_triangle_hits`).

    Parameters
    ----------
    V : (n, 3) float
    p : (f, 3, 3) float
        ``V[faces]``.
    normal : (f, 3) float
        ``(p1 - p0) x (p2 - p0)`` per face.
    e12 : (f,) float
        ``|p1 - p0| |p2 - p0|`` per face.
    u, w : (k,) int
        The sides' end vertices.
    su, sw : (k,) float
    dst : (k,) int
        The face each side is tested against.
    """
    scale = np.abs(su) + np.abs(sw)
    k = np.flatnonzero(su * sw <= 1e-9 * scale * scale)
    hit = np.zeros(len(u), bool)
    if len(k) == 0:
        return hit
    # (np.take: rows gathered 4x faster than by fancy indexing)
    a = np.take(V, u[k], axis=0)
    ab = np.take(V, w[k], axis=0) - a
    dk = dst[k]
    # a side parallel to the plane (|ab . n| = |s_w - s_u|): Moller-Trumbore's
    # determinant test refuses it (at 1e-14; half that here, for rounding)
    tilt = np.abs(sw[k] - su[k]) > 0.5e-14 * np.take(e12, dk) * np.sqrt(np.einsum("ij,ij->i", ab, ab))
    k, a, ab = k[tilt], a[tilt], ab[tilt]
    if len(k):
        hit[k] = segment_triangle_hits(a, ab, np.take(p, dst[k], axis=0), 0.0, 1.0)
    return hit


def face_planes(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unnormalised normals ``(p1 - p0) x (p2 - p0)`` (f, 3) and ``|p1 - p0| |p2 - p0|``
    (f,) of faces ``p`` (f, 3, 3)."""
    q0 = p[:, 0]
    e1, e2 = p[:, 1] - q0, p[:, 2] - q0
    return np.cross(e1, e2), np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1)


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


def rest_geometry(rest: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centres (f, 3) and bounding radii (f,) of the faces on the flat sheet (mm), for
    :func:`vertex_face_pairs`' ``rest_faces``."""
    rest_c = rest[faces].mean(axis=1)
    return rest_c, np.linalg.norm(rest[faces] - rest_c[:, None], axis=2).max(axis=1)


def vertex_face_pairs(V: np.ndarray, faces: np.ndarray, rest: np.ndarray, radius: float,
                      exclude: float, queries: "PoseQueries | None" = None, rest_faces=None):
    """Vertices and faces closer than ``radius`` that are at least ``exclude`` apart at rest.

    ``queries`` (the :class:`PoseQueries` of the same ``V``) lends its face geometry and
    k-d tree, or its face pairs within ``radius`` (then no search: a vertex within
    ``radius`` of a face lies on a face whose bounding sphere is within ``radius`` of that
    face's; face pairs whose every vertex-face candidate is near at rest are dropped first).
    ``rest_faces``: :func:`rest_geometry` of ``rest``, when the caller keeps it.

    Returns
    -------
    vi, fi : (k,) int
    dist : (k,) float
    """
    rest_c, rest_r = rest_geometry(rest, faces) if rest_faces is None else rest_faces
    if queries is None:
        p, centre, rad = face_geometry(V, faces)
    else:
        p, centre, rad = queries.p, queries.centre, queries.radius
    compiled = kernels("collision_kernels")
    if queries is not None and queries.pairs is not None and queries.margin >= radius:
        fa, fb = queries.pairs
        apart = np.linalg.norm(rest_c[fa] - rest_c[fb], axis=1)
        vs, fs = [], []
        for src, dst in ((fa, fb), (fb, fa)):
            some = apart + rest_r[src] - rest_r[dst] >= exclude  # a vertex of src may be far
            vs.append(faces[src[some]].ravel())
            fs.append(np.repeat(dst[some], 3))
        key = np.unique(np.concatenate(vs).astype(np.int64) * len(faces) + np.concatenate(fs))
        vi, fi = (key // len(faces)).astype(np.intp), (key % len(faces)).astype(np.intp)
    elif compiled is not None:  # the same pairs from a grid (collision_kernels.py)
        vi, fi = compiled.vertex_face_candidates(V, centre, rad, radius, rest, rest_c, rest_r, exclude)
    else:
        vi, fi = _pairs(V, centre if queries is None else queries.tree, radius + rad.max())
    if len(vi) == 0:
        return vi, fi, np.zeros(0)
    # (np.take: rows gathered faster than by fancy indexing)
    gap = np.take(rest, vi, axis=0) - np.take(rest_c, fi, axis=0)
    far = np.einsum("ij,ij->i", gap, gap) >= (np.take(rest_r, fi) + exclude) ** 2
    vi, fi = vi[far], fi[far]
    d = point_triangle_distance(np.take(V, vi, axis=0), np.take(p, fi, axis=0))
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
    p, centre, rad = face_geometry(V, faces)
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

    On construction: face geometry; a k-d tree of the face centres on first use (the
    barrier's vertex-face search uses them, or ``pairs`` when given). The first trial gets the full
    test (:func:`edge_face_intersections`' face-pair search on the trial). From the second
    trial on, the face pairs within ``margin`` on this pose (:func:`overlapping_faces`)
    are tested alone for a trial whose vertices all moved by less than ``margin / 2``:
    every point of the sheet moved by at most the largest vertex displacement, so faces
    further apart cannot meet. A trial that moved further gets the full test. (Keeping
    the accepted trial's face pairs within ``margin`` for the next pose's barrier, instead
    of its own search, cost more than it saved: twice the pairs, 78 instead of 67 ms per
    step at 5k faces.)

    Parameters
    ----------
    V : (n, 3) float
    faces : (f, 3) int
    edges : (e, 2) int
    margin : float
        mm.
    ids : (n,) int, optional
        Vertex ids for the touch tests (:func:`coincident_ids`).
    pairs : (i, j), optional
        The face pairs within ``margin`` on ``V`` (:func:`overlapping_faces` with ``margin / 2``).
    geometry : ((f, 3, 3), (f, 3), (f,)) float, optional
        :func:`face_geometry` of ``V`` (the points, centres and bounding radii of the
        faces), when the caller has it.
    fans : FanCertificate, optional
        The mesh's :class:`~stringfold.planner.sim.fans.FanCertificate`: the tests skip the
        face pairs meeting only at a vertex whose fan it certifies on the trial (the same
        verdicts, a third of the time at 5k faces).
    """

    def __init__(self, V: np.ndarray, faces: np.ndarray, edges: np.ndarray, margin: float,
                 ids: np.ndarray | None = None, pairs=None, geometry=None, fans=None):
        self.V, self.faces, self.edges, self.margin = V, faces, edges, float(margin)
        self.ids, self.fans = ids, fans
        self.p, self.centre, self.radius = face_geometry(V, faces) if geometry is None else geometry
        self._tree = None
        self.pairs = pairs
        self.full_tests = 0
        self.local_tests = 0

    @property
    def tree(self) -> cKDTree:
        """k-d tree of the face centres (built on first use)."""
        if self._tree is None:
            self._tree = cKDTree(self.centre)
        return self._tree

    def _crossing(self, V, p, fa, fb) -> bool:
        planes = face_planes(p)
        certified = None if self.fans is None else self.fans.flat(V, planes[0])
        compiled = kernels("collision_kernels")
        if compiled is not None:  # the same verdict, up to the first crossing
            fid = self.faces if self.ids is None else self.ids[self.faces]
            return compiled.any_crossing(V, self.faces, fid, p, *planes, fa, fb, certified)
        return len(face_pair_crossings(V, self.faces, p, fa, fb, self.ids, planes, certified)[2]) > 0

    def penetrates(self, V: np.ndarray, geometry=None) -> bool:
        """Whether a trial pose ``V`` (n, 3) of the same mesh has an edge through a face
        (``geometry``: :func:`face_geometry` of ``V``, when the caller has it)."""
        moved = float(np.sqrt(np.einsum("ij,ij->i", V - self.V, V - self.V).max()))
        if self.full_tests + self.local_tests == 0 or not moved < 0.5 * self.margin:
            self.full_tests += 1
            p, centre, radius = face_geometry(V, self.faces) if geometry is None else geometry
            return self._crossing(V, p, *overlapping_faces(centre, radius))
        if self.pairs is None:
            self.pairs = overlapping_faces(self.centre, self.radius, 0.5 * self.margin)
        self.local_tests += 1
        fa, fb = self.pairs
        return len(fa) > 0 and self._crossing(V, V[self.faces], fa, fb)
