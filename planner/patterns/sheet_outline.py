"""The sheet outline: polygonised from the boundary edges, or, for a pattern drawn without
a boundary, taken from its creases (their outer face, else their convex hull).

Used by :func:`~.builder.build_pattern`; :mod:`.noding` re-exports :func:`polygonize_outline`.
"""
from __future__ import annotations

import numpy as np
import shapely
from scipy.spatial import cKDTree
from shapely.geometry.polygon import orient

__all__ = ["crease_outline", "outline_edges", "polygonize_outline"]


def polygonize_outline(vertices: np.ndarray, edges: np.ndarray, tol: float):
    """The sheet from its boundary edges.

    The sheet is the union of the faces that the boundary edges enclose (files may draw
    boundary-coloured lines inside the sheet too); its exterior is the outline and its
    interior rings are holes.

    Returns
    -------
    outer : (k, 2) float or None
        Counter-clockwise outer ring (not closed); None when no edge loop closes.
    holes : list of (k, 2) float
        Clockwise inner rings.
    status : (m,) int
        Per boundary edge: 0 on the outline or a hole, 1 inside the sheet, 2 outside.
    pieces : int
        Number of separate sheet polygons (the largest is used).
    """
    lines = shapely.linestrings(vertices[edges])
    faces = shapely.get_parts(shapely.polygonize(lines))
    status = np.full(len(edges), 2)
    if len(faces) == 0:
        return None, [], status, 0
    union = shapely.union_all(faces)
    parts = sorted(shapely.get_parts(union), key=lambda p: p.area, reverse=True)
    sheet = orient(parts[0], sign=1.0)
    outer = np.asarray(sheet.exterior.coords)[:-1]
    holes = [np.asarray(r.coords)[:-1] for r in sheet.interiors]
    ring = shapely.buffer(sheet.boundary, tol)
    on_ring = shapely.covers(ring, lines)
    mids = 0.5 * (vertices[edges[:, 0]] + vertices[edges[:, 1]])
    inside = shapely.contains_xy(sheet, mids[:, 0], mids[:, 1])
    status[inside] = 1
    status[on_ring] = 0
    return outer, holes, status, len(parts)


def crease_outline(vertices: np.ndarray, edges: np.ndarray, tol: float):
    """The outline of a pattern drawn without a boundary.

    The outer face of the creases (the exterior of the union of the faces they enclose)
    when it holds every crease, else their convex hull. Returns ``(ring, how)`` with the
    ring counter-clockwise and not closed, or ``(None, reason)`` when the creases span no
    area.
    """
    used = np.unique(edges)
    pts = vertices[used]
    lines = shapely.linestrings(vertices[edges])
    faces = shapely.get_parts(shapely.polygonize(lines))
    if len(faces):
        parts = shapely.get_parts(shapely.union_all(faces))
        if len(parts) == 1:
            face = shapely.Polygon(parts[0].exterior)
            grown = shapely.buffer(face, tol)
            shapely.prepare(grown)
            if shapely.contains_xy(grown, pts[:, 0], pts[:, 1]).all():
                ring = np.asarray(shapely.geometry.polygon.orient(face, 1.0).exterior.coords)[:-1]
                return ring, "the outline of the creases' outer face"
    hull = shapely.convex_hull(shapely.multipoints(pts))
    if not isinstance(hull, shapely.Polygon) or hull.area <= tol * tol:
        return None, "the creases span no area"
    ring = np.asarray(shapely.geometry.polygon.orient(hull, 1.0).exterior.coords)[:-1]
    return ring, "the convex hull of the creases"


def outline_edges(vertices: np.ndarray, edges: np.ndarray, ring: np.ndarray, snap: float):
    """Edges along a ring whose corners are graph vertices, and the sides to add.

    Returns ``(on_ring, new_edges)``: a mask of the existing edges that lie on the ring,
    and (k, 2) vertex pairs for the stretches of the ring no edge covers (between
    consecutive graph vertices along each side, so nothing needs noding again).
    """
    n = len(vertices)
    corner = cKDTree(vertices).query(ring)[1]
    key = np.minimum(edges[:, 0], edges[:, 1]).astype(np.int64) * n + np.maximum(edges[:, 0], edges[:, 1])
    by_key = np.argsort(key)
    sorted_key = key[by_key]
    a, b = ring, np.roll(ring, -1, axis=0)
    tree = shapely.STRtree(shapely.linestrings(np.stack([a, b], axis=1)))
    vi, si = tree.query(shapely.points(vertices), predicate="dwithin", distance=snap)
    # Graph vertices along each side, in order (the side's corners at its ends).
    d = b[si] - a[si]
    t = np.einsum("ij,ij->i", vertices[vi] - a[si], d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300)
    inner = (vi != corner[si]) & (vi != corner[(si + 1) % len(ring)])
    vi, si, t = vi[inner], si[inner], t[inner]
    side = np.r_[np.arange(len(ring)), si, np.arange(len(ring))]
    along = np.r_[np.full(len(ring), -np.inf), t, np.full(len(ring), np.inf)]
    vert = np.r_[corner, vi, np.roll(corner, -1)]
    o = np.lexsort((along, side))
    side, vert = side[o], vert[o]
    same = side[1:] == side[:-1]
    p, q = vert[:-1][same], vert[1:][same]
    k = np.minimum(p, q).astype(np.int64) * n + np.maximum(p, q)
    at = np.minimum(np.searchsorted(sorted_key, k), len(sorted_key) - 1)
    found = sorted_key[at] == k
    on_ring = np.zeros(len(edges), bool)
    on_ring[by_key[at[found]]] = True
    return on_ring, np.stack([p[~found], q[~found]], axis=1).astype(int)
