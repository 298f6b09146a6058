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
from shapely.geometry.polygon import orient
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from .limits import LimitError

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
    # Junctions of three or more edges of one class: only ends of one drawn element
    # continue each other. Where an element passes a junction once (two ends), the pair is
    # forced (vectorised); where it passes several times, straightest pairs first.
    big = sizes > 2
    if edge_source is not None and big.any():
        grp = np.repeat(np.arange(len(starts))[big], sizes[big])
        h = order[_ranges(starts[big], sizes[big])]
        src = edge_source[end_e[h]]
        o = np.lexsort((h, src, grp))
        g_o, s_o, h_o = grp[o], src[o], h[o]
        run = np.flatnonzero(np.r_[True, (g_o[1:] != g_o[:-1]) | (s_o[1:] != s_o[:-1])])
        run_len = np.diff(np.r_[run, len(o)])
        two = run[run_len == 2]
        ha, hb = h_o[two], h_o[two + 1]
        ok = np.einsum("ij,ij->i", direction[ha], direction[hb]) <= cos_lim
        links_a.append(ha[ok])
        links_b.append(hb[ok])
        for r, n in zip(run[run_len > 2], run_len[run_len > 2]):
            hh = h_o[r : r + n]  # an element through one vertex three times or more
            cos = direction[hh] @ direction[hh].T
            iu, ju = np.triu_indices(len(hh), 1)
            cand = np.argsort(cos[iu, ju], kind="stable")
            used = np.zeros(len(hh), bool)
            for c in cand:
                i, j = iu[c], ju[c]
                if cos[i, j] > cos_lim:
                    break
                if not used[i] and not used[j]:
                    used[i] = used[j] = True
                    links_a.append(np.array([hh[i]]))
                    links_b.append(np.array([hh[j]]))
    la = np.concatenate(links_a).astype(int)
    lb = np.concatenate(links_b).astype(int)
    # Linked ends join their edges; connected components are the chains.
    graph = coo_matrix((np.ones(len(la)), (end_e[la], end_e[lb])), shape=(m, m))
    n_chains, chain_of = connected_components(graph, directed=False)
    # Half-edge partner through a link.
    partner = np.full(2 * m, -1)
    partner[la], partner[lb] = lb, la
    return _walk_chains(end_v, end_e, partner, chain_of, n_chains, m)


def _ranges(starts: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """Concatenated ``arange(s, s + n)`` for each start and size."""
    total = int(sizes.sum())
    step = np.ones(total, dtype=np.int64)
    first = np.r_[0, np.cumsum(sizes)[:-1]]
    step[first] = starts - np.r_[0, (starts + sizes - 1)[:-1]]
    step[0] = starts[0]
    return np.cumsum(step)


def _walk_chains(end_v, end_e, partner, chain_of, n_chains, m):
    """Each chain's vertices and edges in order, by pointer jumping (no per-edge loop).

    A chain starts at its lowest free half-edge (an open chain) or at its lowest edge (a
    closed one); half-edge ``h`` continues to ``partner[opposite(h)]``.
    """
    opp = np.r_[np.arange(m, 2 * m), np.arange(m)]
    succ = np.where(partner[opp] >= 0, partner[opp], -1)
    he = np.arange(2 * m)
    chain_h = chain_of[end_e]
    free = partner < 0
    big = np.iinfo(np.int64).max
    start = np.full(n_chains, big, dtype=np.int64)
    np.minimum.at(start, chain_h[free], he[free])
    closed = start == big
    first_e = np.full(n_chains, big, dtype=np.int64)
    np.minimum.at(first_e, chain_of, np.arange(m))
    start[closed] = first_e[closed]
    # Break each closed cycle before its start, in both orientations.
    if closed.any():
        s_c = start[closed]
        pred = np.full(2 * m, -1)
        ok = succ >= 0
        pred[succ[ok]] = he[ok]
        succ[pred[s_c]] = -1
        succ[opp[s_c]] = -1
    # Distance to the end of the path and the end itself, by pointer jumping.
    jump = np.where(succ >= 0, succ, he)
    dist = (succ >= 0).astype(np.int64)
    for _ in range(max(1, int(np.ceil(np.log2(2 * m + 1))) + 1)):
        dist = dist + dist[jump]
        jump = jump[jump]
    fwd = jump == jump[start[chain_h]]  # on the path from the chain's start
    h_f = he[fwd]
    pos = dist[start[chain_h[h_f]]] - dist[h_f]
    o = np.lexsort((pos, chain_h[h_f]))
    h_f = h_f[o]
    counts = np.bincount(chain_h[h_f], minlength=n_chains)
    cuts = np.cumsum(counts)[:-1]
    e_all = end_e[h_f]
    v_from, v_to = end_v[h_f], end_v[opp[h_f]]
    chains = []
    for c, (hs_e, vf, vt) in enumerate(zip(np.split(e_all, cuts), np.split(v_from, cuts),
                                          np.split(v_to, cuts))):
        chains.append((np.concatenate((vf[:1], vt)), bool(closed[c]), hs_e))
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
