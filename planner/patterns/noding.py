"""Planar straight-line graphs from drawn segments: noding, chains and the sheet outline.

Drawn crease patterns are messy: endpoints that nearly meet, creases that cross without a
shared vertex, T-junctions, the boundary drawn in pieces. This module turns labelled
segments into a clean planar graph:

* vertices closer than a tolerance are merged;
* segments are split where they cross, and where a vertex lies on them;
* collinear overlaps are reported (two creases drawn on top of each other);
* edges are grouped into creases (maximal smooth chains of one class);
* the boundary edges are polygonised into the sheet outline.

Spatial queries use shapely's STRtree and scipy's cKDTree; the per-pair geometry is numpy.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry.polygon import orient
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

__all__ = ["NodedGraph", "OverlapError", "node_segments", "chain_edges", "polygonize_outline"]


class OverlapError(ValueError):
    """Two input segments overlap along a line; ``segments`` holds their input indices."""

    def __init__(self, segments: tuple[int, int], point: np.ndarray):
        self.segments = segments
        self.point = point
        super().__init__(f"segments {segments} overlap near {point}")


@dataclass
class NodedGraph:
    """Result of :func:`node_segments`.

    Attributes
    ----------
    vertices : (n, 2) float
    edges : (m, 2) int
        Each edge is a piece of one input segment, ``u < v`` not implied.
    edge_segment : (m,) int
        Index of the input segment each edge came from.
    duplicates : list of (int, int)
        Input segments dropped as exact duplicates of an earlier one of the same class:
        (kept, dropped).
    """

    vertices: np.ndarray
    edges: np.ndarray
    edge_segment: np.ndarray
    duplicates: list[tuple[int, int]]


def _merge_points(points: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Cluster points closer than ``tol`` (transitively).

    Returns the cluster representatives (each cluster's first point, so coordinates stay
    exactly as drawn) and the cluster label of every point, labels in order of first
    appearance.
    """
    if len(points) == 0:
        return points.copy(), np.zeros(0, dtype=int)
    pairs = cKDTree(points).query_pairs(tol, output_type="ndarray")
    n = len(points)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    _, first, labels = np.unique(labels, return_index=True, return_inverse=True)
    order = np.argsort(first)  # relabel by first appearance
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return points[np.sort(first)], rank[labels.ravel()]


def _project(p: np.ndarray, a: np.ndarray, b: np.ndarray):
    """Parameter and distance of points ``p`` projected on segments ``a``-``b`` (rows)."""
    d = b - a
    dd = np.einsum("ij,ij->i", d, d)
    t = np.einsum("ij,ij->i", p - a, d) / np.where(dd > 0, dd, 1.0)
    foot = a + t[:, None] * d
    return t, np.linalg.norm(p - foot, axis=1)


def node_segments(
    p0: np.ndarray,
    p1: np.ndarray,
    tol: float,
    segment_class: np.ndarray | None = None,
    snap_tol: float | None = None,
    max_rounds: int = 4,
) -> NodedGraph:
    """Node a set of segments into a planar graph.

    Parameters
    ----------
    p0, p1 : (m, 2) float
        Segment endpoints.
    tol : float
        Vertices closer than this are one vertex.
    snap_tol : float, optional
        A vertex closer than this to a segment splits it (T-junction); default ``tol / 8``,
        smaller than the merge distance so that a crease running nearly along another is
        not snapped onto it.
    segment_class : (m,) int, optional
        An input segment drawn twice with the same class is kept once (and reported);
        any other overlap is an error.

    Returns
    -------
    NodedGraph

    Raises
    ------
    OverlapError
        When two segments share a stretch longer than ``tol``.
    """
    m = len(p0)
    snap = tol / 8 if snap_tol is None else snap_tol
    vertices, labels = _merge_points(np.concatenate([p0, p1]), tol)
    edges = np.stack([labels[:m], labels[m:]], axis=1)
    edge_segment = np.arange(m)
    keep = edges[:, 0] != edges[:, 1]
    edges, edge_segment = edges[keep], edge_segment[keep]
    cls = np.zeros(m, dtype=int) if segment_class is None else np.asarray(segment_class)
    key = np.concatenate([np.sort(edges, axis=1), cls[edge_segment, None]], axis=1)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.ravel()
    dropped = np.flatnonzero(first[inverse] != np.arange(len(edges)))
    duplicates = [(int(edge_segment[first[inverse[d]]]), int(edge_segment[d])) for d in dropped]
    keep = np.ones(len(edges), bool)
    keep[dropped] = False
    edges, edge_segment = edges[keep], edge_segment[keep]

    for _ in range(max_rounds):
        a, b = vertices[edges[:, 0]], vertices[edges[:, 1]]
        lines = shapely.linestrings(np.stack([a, b], axis=1))
        tree = shapely.STRtree(lines)
        # Vertex on a segment's interior: T-junctions and the ends of collinear overlaps.
        vpts = shapely.points(vertices)
        vi, ei = tree.query(vpts, predicate="dwithin", distance=snap)
        not_end = (edges[ei, 0] != vi) & (edges[ei, 1] != vi)
        vi, ei = vi[not_end], ei[not_end]
        t, dist = _project(vertices[vi], a[ei], b[ei])
        seglen = np.linalg.norm(b[ei] - a[ei], axis=1)
        inner = (dist <= snap) & (t * seglen > tol) & ((1 - t) * seglen > tol)
        split_e, split_t, split_v = ei[inner], t[inner], vi[inner]

        # Proper crossings of two segments away from their endpoints.
        ia, ib = tree.query(lines, predicate="intersects")
        sel = ia < ib
        ia, ib = ia[sel], ib[sel]
        share = (
            (edges[ia, 0] == edges[ib, 0]) | (edges[ia, 0] == edges[ib, 1])
            | (edges[ia, 1] == edges[ib, 0]) | (edges[ia, 1] == edges[ib, 1])
        )
        ia, ib = ia[~share], ib[~share]
        da, db = b[ia] - a[ia], b[ib] - a[ib]
        denom = da[:, 0] * db[:, 1] - da[:, 1] * db[:, 0]
        la, lb = np.linalg.norm(da, axis=1), np.linalg.norm(db, axis=1)
        proper = np.abs(denom) > 1e-12 * la * lb
        ia, ib, da, db, denom = ia[proper], ib[proper], da[proper], db[proper], denom[proper]
        w = a[ib] - a[ia]
        ta = (w[:, 0] * db[:, 1] - w[:, 1] * db[:, 0]) / denom
        tb = (w[:, 0] * da[:, 1] - w[:, 1] * da[:, 0]) / denom
        la, lb = la[proper], lb[proper]
        cross = (
            (ta * la > tol) & ((1 - ta) * la > tol) & (tb * lb > tol) & ((1 - tb) * lb > tol)
        )
        ia, ib, ta, tb = ia[cross], ib[cross], ta[cross], tb[cross]
        if len(split_e) == 0 and len(ia) == 0:
            break
        xpts = a[ia] + ta[:, None] * (b[ia] - a[ia])
        # New crossing vertices merge with each other and with existing vertices nearby
        # (existing ones come first, so they keep their positions and numbers).
        n0 = len(vertices)
        vertices, lab = _merge_points(np.concatenate([vertices, xpts]), tol)
        remap, xv = lab[:n0], lab[n0:]
        edges = remap[edges]
        split_v = remap[split_v]
        split_e = np.concatenate([split_e, ia, ib])
        split_t = np.concatenate([split_t, ta, tb])
        split_v = np.concatenate([split_v, xv, xv])
        edges, edge_segment = _split_edges(edges, edge_segment, split_e, split_t, split_v)

    # Duplicate edges are collinear overlaps (or one element drawn twice).
    key = np.sort(edges, axis=1)
    _, first, inverse, counts = np.unique(
        key, axis=0, return_index=True, return_inverse=True, return_counts=True
    )
    if (counts > 1).any():
        dup = np.flatnonzero(counts[inverse.ravel()] > 1)
        e0 = dup[0]
        others = dup[(inverse.ravel()[dup] == inverse.ravel()[e0]) & (dup != e0)]
        segs = (int(edge_segment[e0]), int(edge_segment[others[0]]))
        raise OverlapError(segs, vertices[edges[e0]].mean(axis=0))
    return NodedGraph(vertices, edges, edge_segment, duplicates)


def _split_edges(edges, edge_segment, split_e, split_t, split_v):
    """Split edges at parameters ``split_t`` (one vertex ``split_v`` each)."""
    if len(split_e) == 0:
        return edges, edge_segment
    m = len(edges)
    # Points along each edge: its two ends (t = 0, 1) and the split vertices.
    pe = np.concatenate([np.arange(m), np.arange(m), split_e])
    pt = np.concatenate([np.zeros(m), np.ones(m), split_t])
    pv = np.concatenate([edges[:, 0], edges[:, 1], split_v])
    order = np.lexsort((pt, pe))
    pe, pv = pe[order], pv[order]
    same = pe[1:] == pe[:-1]
    u, v, owner = pv[:-1][same], pv[1:][same], pe[:-1][same]
    keep = u != v
    return np.stack([u[keep], v[keep]], axis=1), edge_segment[owner[keep]]


def chain_edges(
    vertices: np.ndarray,
    edges: np.ndarray,
    edge_class: np.ndarray,
    corner_angle: float,
    edge_source: np.ndarray | None = None,
    force_break: np.ndarray | None = None,
) -> list[tuple[np.ndarray, bool, np.ndarray]]:
    """Group edges into maximal smooth chains of one class.

    At a vertex where exactly two edges of a class meet, they continue each other when
    the turn between them is below ``corner_angle`` (radians), whichever element drew
    them (curves drawn in pieces are one crease). Where more than two edges of a class
    meet, only edges of one drawn element continue through (a line crossing another stays
    one line; lines drawn separately to a common vertex stay separate), straightest first.

    Parameters
    ----------
    vertices : (n, 2) float
    edges : (m, 2) int
    edge_class : (m,) int
        Edges of different classes never join.
    corner_angle : float
    edge_source : (m,) int, optional
        The drawn element of each edge (see above); default all different.
    force_break : (m,) int, optional
        Edges with different values never join (e.g. a crease id read from a file).

    Returns
    -------
    list of (vertex_chain, closed, edge_ids)
        ``vertex_chain`` (k,) int in order; for a closed chain the first vertex is repeated
        at the end. ``edge_ids`` (k-1,) the edges in the same order.
    """
    m = len(edges)
    if force_break is not None:
        _, edge_class = np.unique(
            np.stack([edge_class, force_break], axis=1), axis=0, return_inverse=True
        )
        edge_class = edge_class.ravel()
    # Half-edge ends: (vertex, edge, direction away from the vertex).
    end_v = np.concatenate([edges[:, 0], edges[:, 1]])
    end_e = np.concatenate([np.arange(m), np.arange(m)])
    other = np.concatenate([edges[:, 1], edges[:, 0]])
    direction = vertices[other] - vertices[end_v]
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    key = end_v.astype(np.int64) * (int(edge_class.max(initial=0)) + 1) + edge_class[end_e]
    order = np.argsort(key, kind="stable")
    key_s = key[order]
    starts = np.flatnonzero(np.r_[True, key_s[1:] != key_s[:-1]])
    sizes = np.diff(np.r_[starts, len(key_s)])
    cos_lim = -np.cos(corner_angle)  # continuing edges point in nearly opposite directions
    links_a, links_b = [], []
    # Degree-2 groups (the vast majority): vectorised.
    two = starts[sizes == 2]
    ha, hb = order[two], order[two + 1]
    ok = np.einsum("ij,ij->i", direction[ha], direction[hb]) <= cos_lim
    links_a.append(ha[ok])
    links_b.append(hb[ok])
    # Junctions of three or more edges of one class: greedy straightest pairs.
    for s, size in zip(starts[sizes > 2], sizes[sizes > 2]):
        h = order[s : s + size]
        cos = direction[h] @ direction[h].T
        if edge_source is not None:
            src = edge_source[end_e[h]]
            cos = np.where(src[:, None] == src[None, :], cos, np.inf)
        else:
            cos = np.full_like(cos, np.inf)
        iu, ju = np.triu_indices(size, 1)
        cand = np.argsort(cos[iu, ju])
        used = np.zeros(size, bool)
        for c in cand:
            i, j = iu[c], ju[c]
            if cos[i, j] > cos_lim:
                break
            if not used[i] and not used[j]:
                used[i] = used[j] = True
                links_a.append(np.array([h[i]]))
                links_b.append(np.array([h[j]]))
    la = np.concatenate(links_a).astype(int)
    lb = np.concatenate(links_b).astype(int)
    # Linked ends join their edges; connected components are the chains.
    graph = coo_matrix((np.ones(len(la)), (end_e[la], end_e[lb])), shape=(m, m))
    n_chains, chain_of = connected_components(graph, directed=False)
    # Half-edge partner through a link.
    partner = np.full(2 * m, -1)
    partner[la], partner[lb] = lb, la
    chains = []
    members = np.argsort(chain_of, kind="stable")
    bounds = np.r_[0, np.cumsum(np.bincount(chain_of, minlength=n_chains))]
    for c in range(n_chains):
        ids = members[bounds[c] : bounds[c + 1]]
        # An unlinked end starts an open chain; otherwise the chain is closed.
        ends = np.concatenate([ids, ids + m])
        free = ends[partner[ends] < 0]
        start = free[0] if len(free) else ids[0]  # half-edge at the start vertex
        chain_v, chain_e = [end_v[start]], []
        h = start
        closed = len(free) == 0
        for _ in range(len(ids)):
            e = end_e[h]
            chain_e.append(e)
            far = h + m if h < m else h - m  # the other end of this edge
            chain_v.append(end_v[far])
            nxt = partner[far]
            if nxt < 0 or end_e[nxt] == end_e[start]:
                break
            h = nxt
        chains.append((np.array(chain_v), closed, np.array(chain_e)))
    return chains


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
