"""Planar straight-line graphs from drawn segments: noding, chains and the sheet outline.

Drawn crease patterns are messy: endpoints that nearly meet, creases that cross without a
shared vertex, T-junctions, the boundary drawn in pieces. This module turns labelled
segments into a clean planar graph:

* vertices closer than a tolerance are merged;
* segments are split where they cross, and where a vertex lies on them;
* collinear overlaps are reported (two creases drawn on top of each other); a short
  stretch two crossing creases share because crossings closer than the tolerance merged
  is kept once (reported);
* edges are grouped into creases (maximal smooth chains of one class);
* the boundary edges are polygonised into the sheet outline.

Spatial queries use shapely's STRtree and scipy's cKDTree; the per-pair geometry is numpy,
in blocks of bounded size, and the number of candidate pairs can be capped (a file over the
cap is refused before the pairs are tested). Noding n segments with k candidate pairs is
O((n + k) log n); chains are walked by pointer jumping, O(m log m) for m edges.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import shapely
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from .edge_chains import chain_edges
from .limits import LimitError
from .sheet_outline import polygonize_outline

__all__ = ["NodedGraph", "OverlapError", "PairLimitError", "node_segments", "chain_edges",
           "polygonize_outline"]

log = logging.getLogger(__name__)


class OverlapError(ValueError):
    """Two input segments overlap along a line; ``segments`` holds their input indices."""

    def __init__(self, segments: tuple[int, int], point: np.ndarray, sin_angle: float = 0.0):
        self.segments = segments
        self.point = point
        #: Sine of the angle between the two input segments: near 0 for a true collinear
        #: overlap; larger where crossings closer than the merge distance collapsed.
        self.sin_angle = sin_angle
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
    collapsed : list of (int, int)
        Input segments whose short shared stretch (crossings closer than the merge
        distance, merged) was kept once, on the first: (kept, dropped).
    """

    vertices: np.ndarray
    edges: np.ndarray
    edge_segment: np.ndarray
    duplicates: list[tuple[int, int]]
    collapsed: list[tuple[int, int]] = field(default_factory=list)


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


class PairLimitError(LimitError):
    """More candidate segment pairs than allowed; ``count`` is exact or an estimate (the
    pattern builder raises it again naming the file)."""

    def __init__(self, count: int, limit: int, estimated: bool):
        self.estimated = estimated
        super().__init__("pairs of segments with overlapping bounding boxes", count, limit,
                         "max_segment_pairs", estimated=estimated)


#: Pairs handled per vectorised block (bounds the temporaries of the pair geometry).
_PAIR_BLOCK = 262_144


def _pair_key(u: np.ndarray, v: np.ndarray, n: int) -> np.ndarray:
    """int64 key of unordered vertex pairs."""
    lo, hi = np.minimum(u, v).astype(np.int64), np.maximum(u, v).astype(np.int64)
    return lo * max(int(n), 1) + hi


def _bbox_pairs(tree, geoms, query: np.ndarray, limit: int | None, self_query: bool,
                keep=None, rng_seed: int = 0):
    """Blocks (ia, ib) of pairs (query[i], j) of overlapping bounding boxes, each unordered
    pair once.

    The tree is queried in blocks whose size adapts to the pairs found so far, so each
    block holds about ``_PAIR_BLOCK`` pairs; with ``limit``, the search stops as soon as
    the pairs exceed it (the queries are made in a random order, so the count found so far
    estimates the total) with :class:`PairLimitError`. ``keep(ia, ib)``, optional, filters
    each block.
    """
    q = np.asarray(query)
    if limit is not None and len(q) > 1:
        q = q[np.random.default_rng(rng_seed).permutation(len(q))]
    total, done, raw, size = 0, 0, 0, 8
    while done < len(q):
        block = q[done : done + size]
        ia, ib = tree.query(geoms[block])
        ia = block[ia]
        done += len(block)
        raw += len(ia)
        sel = ia != ib
        if self_query:
            sel &= ia < ib
        if keep is not None:
            sel &= keep(ia, ib)
        ia, ib = ia[sel], ib[sel]
        total += len(ia)
        if limit is not None and total > limit:
            # In a self query each pair is kept from the query of its lower index, so the
            # share of queries made estimates the share of pairs found.
            est = int(round(total * len(q) / done))
            raise PairLimitError(est if done < len(q) else total, limit, done < len(q))
        yield ia, ib
        per_query = max(raw / done, 1.0)
        size = int(min(max(_PAIR_BLOCK / per_query, 1), 4 * size, 65_536))


def _crossings(a, b, edges, blocks, tol):
    """Proper crossings among blocks of candidate edge pairs.

    A crossing counts when it lies in the interior (farther than ``tol`` from both ends) of
    at least one of the two edges; near the end of the other, that end is where they meet
    (the crossing point merges into it).
    """
    res_a, res_b, res_ta, res_tb = [], [], [], []
    for ja, jb in blocks:
        ea, eb = edges[ja], edges[jb]
        share = ((ea[:, 0] == eb[:, 0]) | (ea[:, 0] == eb[:, 1])
                 | (ea[:, 1] == eb[:, 0]) | (ea[:, 1] == eb[:, 1]))
        ja, jb = ja[~share], jb[~share]
        da, db = b[ja] - a[ja], b[jb] - a[jb]
        denom = da[:, 0] * db[:, 1] - da[:, 1] * db[:, 0]
        la, lb = np.hypot(da[:, 0], da[:, 1]), np.hypot(db[:, 0], db[:, 1])
        proper = np.abs(denom) > 1e-12 * la * lb
        ja, jb, da, db, denom, la, lb = (x[proper] for x in (ja, jb, da, db, denom, la, lb))
        w = a[jb] - a[ja]
        ta = (w[:, 0] * db[:, 1] - w[:, 1] * db[:, 0]) / denom
        tb = (w[:, 0] * da[:, 1] - w[:, 1] * da[:, 0]) / denom
        meet = (ta >= 0) & (ta <= 1) & (tb >= 0) & (tb <= 1)
        in_a = (ta * la > tol) & ((1 - ta) * la > tol)
        in_b = (tb * lb > tol) & ((1 - tb) * lb > tol)
        ok = meet & (in_a | in_b)
        res_a.append(ja[ok])
        res_b.append(jb[ok])
        res_ta.append(ta[ok])
        res_tb.append(tb[ok])
    if not res_a:
        z = np.zeros(0)
        return z.astype(np.intp), z.astype(np.intp), z, z
    return (np.concatenate(res_a), np.concatenate(res_b), np.concatenate(res_ta),
            np.concatenate(res_tb))


def _on_edges(vertices, edges, a, b, vi, ei, snap, tol):
    """Vertex-edge pairs where the vertex lies on the edge's interior (a T-junction)."""
    not_end = (edges[ei, 0] != vi) & (edges[ei, 1] != vi)
    vi, ei = vi[not_end], ei[not_end]
    t, dist = _project(vertices[vi], a[ei], b[ei])
    seglen = np.linalg.norm(b[ei] - a[ei], axis=1)
    inner = (dist <= snap) & (t * seglen > tol) & ((1 - t) * seglen > tol)
    return ei[inner], t[inner], vi[inner]


def node_segments(
    p0: np.ndarray,
    p1: np.ndarray,
    tol: float,
    segment_class: np.ndarray | None = None,
    snap_tol: float | None = None,
    max_rounds: int = 4,
    max_pairs: int | None = None,
    collapse_len: float | None = None,
) -> NodedGraph:
    """Node a set of segments into a planar graph.

    Crossing candidates come from shapely's STRtree (bounding boxes), queried in blocks;
    the pair geometry is vectorised numpy. The first round tests every segment; later
    rounds (needed only where merging moved a vertex) test only the edges at moved
    vertices, so the work is O((n + k) log n) for n segments and k candidate pairs.

    Parameters
    ----------
    p0, p1 : (m, 2) float
        Segment endpoints.
    tol : float
        Vertices closer than this are one vertex.
    segment_class : (m,) int, optional
        An input segment drawn twice with the same class is kept once (and reported);
        any other overlap is an error.
    snap_tol : float, optional
        A vertex closer than this to a segment splits it (T-junction); default ``tol / 8``,
        smaller than the merge distance so that a crease running nearly along another is
        not snapped onto it.
    max_rounds : int
        Rounds of crossing tests after merges moved vertices.
    max_pairs : int, optional
        Refuse (:class:`PairLimitError`) when more segment pairs than this have overlapping
        bounding boxes, before any of them is tested.
    collapse_len : float, optional
        An edge that two segments share, at most this long, where they are not parallel
        (at least ``COLLAPSE_MIN_DEG`` apart), is a collapsed crossing: kept once, on the
        first segment, and reported in ``collapsed``. Default ``COLLAPSE_MAX_TOLS * tol``.

    Returns
    -------
    NodedGraph

    Raises
    ------
    OverlapError
        When two segments share a stretch longer than ``tol`` (unless it is a collapsed
        crossing: see ``collapse_len``).
    PairLimitError
    """
    m = len(p0)
    snap = tol / 8 if snap_tol is None else snap_tol
    vertices, labels = _merge_points(np.concatenate([p0, p1]), tol)
    edges = np.stack([labels[:m], labels[m:]], axis=1)
    edge_segment = np.arange(m)
    keep = edges[:, 0] != edges[:, 1]
    edges, edge_segment = edges[keep], edge_segment[keep]
    cls = np.zeros(m, dtype=np.int64) if segment_class is None else np.asarray(segment_class)
    key = _pair_key(edges[:, 0], edges[:, 1], len(vertices))
    order = np.lexsort((np.arange(len(edges)), cls[edge_segment], key))
    ks, cs = key[order], cls[edge_segment][order]
    repeat = np.r_[False, (ks[1:] == ks[:-1]) & (cs[1:] == cs[:-1])]
    # The first of each run of equal (key, class): index of the run's first element.
    run_first = order[np.maximum.accumulate(np.where(~repeat, np.arange(len(order)), 0))]
    dropped = order[repeat]
    duplicates = [(int(edge_segment[f]), int(edge_segment[d]))
                  for f, d in zip(run_first[repeat], dropped)]
    duplicates.sort(key=lambda fd: fd[1])
    keep = np.ones(len(edges), bool)
    keep[dropped] = False
    edges, edge_segment = edges[keep], edge_segment[keep]

    dirty_v = None  # round 1 tests everything
    for round_no in range(max_rounds):
        if dirty_v is not None and not dirty_v.any():
            break  # nothing moved: the last round's splits are exact
        a, b = vertices[edges[:, 0]], vertices[edges[:, 1]]
        lines = shapely.linestrings(np.stack([a, b], axis=1))
        tree = shapely.STRtree(lines)
        if dirty_v is None:
            # The limit applies to the drawn segments (the first round), which is what a
            # file's size decides; later rounds see only edges moved by merges.
            blocks = _bbox_pairs(tree, lines, np.arange(len(edges)), max_pairs, True)
            ia, ib, ta, tb = _crossings(a, b, edges, blocks, tol)  # refuses first, if so
            vi, ei = tree.query(shapely.points(vertices), predicate="dwithin", distance=snap)
        else:
            dirty_e = np.flatnonzero(dirty_v[edges[:, 0]] | dirty_v[edges[:, 1]])
            moved = np.zeros(len(edges), bool)
            moved[dirty_e] = True
            blocks = _bbox_pairs(tree, lines, dirty_e, None, False,
                                 keep=lambda ia, ib: ~moved[ib] | (ia < ib))
            ia, ib, ta, tb = _crossings(a, b, edges, blocks, tol)
            # Moved vertices near any edge, and any vertex near a moved edge.
            dv = np.flatnonzero(dirty_v)
            vi1, ei1 = tree.query(shapely.points(vertices[dv]), predicate="dwithin",
                                  distance=snap)
            sub = shapely.STRtree(lines[dirty_e])
            vi2, ei2 = sub.query(shapely.points(vertices), predicate="dwithin", distance=snap)
            vi = np.concatenate([dv[vi1], vi2])
            ei = np.concatenate([ei1, dirty_e[ei2]])
            if len(vi):
                pair = np.unique(vi.astype(np.int64) * len(edges) + ei)
                vi, ei = pair // len(edges), pair % len(edges)
        del tree, lines, blocks
        split_e, split_t, split_v = _on_edges(vertices, edges, a, b, vi, ei, snap, tol)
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
        # Vertices where a merge moved a point, or where a T-junction bends an edge: the
        # edges there are tested again in the next round.
        size = np.bincount(lab, minlength=len(vertices))
        dirty_v = size > 1
        dirty_v[split_v] = True
        split_e = np.concatenate([split_e, ia, ib])
        split_t = np.concatenate([split_t, ta, tb])
        split_v = np.concatenate([split_v, xv, xv])
        edges, edge_segment = _split_edges(edges, edge_segment, split_e, split_t, split_v)
        if round_no == max_rounds - 1:
            log.debug("noding stopped after %d rounds", max_rounds)

    # Duplicate edges: collinear overlaps, or crossings closer than the merge distance
    # that collapsed (three creases meeting near one point, drawn a little apart).
    if collapse_len is None:
        collapse_len = COLLAPSE_MAX_TOLS * tol
    edges, edge_segment, collapsed = _resolve_duplicates(vertices, edges, edge_segment,
                                                         p0, p1, collapse_len)
    return NodedGraph(vertices, edges, edge_segment, duplicates, collapsed)


#: By default, a duplicate edge of two segments is a collapsed crossing (kept once) when it
#: is at most this many merge distances long and the segments differ in direction by at
#: least ``COLLAPSE_MIN_DEG``; otherwise the segments overlap (an error).
COLLAPSE_MAX_TOLS = 4.0
COLLAPSE_MIN_DEG = 1.0


def _resolve_duplicates(vertices, edges, edge_segment, p0, p1, collapse_len):
    key = _pair_key(edges[:, 0], edges[:, 1], len(vertices))
    order = np.lexsort((edge_segment, key))
    ks = key[order]
    rep = np.flatnonzero(ks[1:] == ks[:-1]) + 1  # positions repeating the one before
    if len(rep) == 0:
        return edges, edge_segment, []
    # Each repeat against the first edge of its run.
    start = np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]])
    run_first = order[start[np.searchsorted(start, rep, side="right") - 1]]
    dup = order[rep]
    sa, sb = edge_segment[run_first], edge_segment[dup]
    da, db = p1[sa] - p0[sa], p1[sb] - p0[sb]
    sin = np.abs(da[:, 0] * db[:, 1] - da[:, 1] * db[:, 0]) / np.maximum(
        np.linalg.norm(da, axis=1) * np.linalg.norm(db, axis=1), 1e-300)
    length = np.linalg.norm(vertices[edges[dup, 0]] - vertices[edges[dup, 1]], axis=1)
    ok = (length <= collapse_len) & (sin >= np.sin(np.radians(COLLAPSE_MIN_DEG)))
    if not ok.all():
        i = np.flatnonzero(~ok)[0]
        raise OverlapError((int(sa[i]), int(sb[i])), vertices[edges[dup[i]]].mean(axis=0),
                           float(sin[i]))
    keep = np.ones(len(edges), bool)
    keep[dup] = False
    collapsed = sorted(zip(sa.tolist(), sb.tolist()), key=lambda ab: ab[1])
    return edges[keep], edge_segment[keep], collapsed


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
