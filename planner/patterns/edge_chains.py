"""Crease chains: drawn edges grouped into maximal smooth chains of one class.

Chains are walked by pointer jumping, O(m log m) for m edges. Used by
:func:`~.builder.build_pattern`; :mod:`.noding` re-exports :func:`chain_edges`.
"""
from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

__all__ = ["chain_edges"]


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
