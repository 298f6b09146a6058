"""Candidate strings: pairs of actuation points that stay clear of the sheet.

A thread runs on one side of the sheet (the anchor's): a string is kept only if, at every
sampled pose of the target motion, it leaves both its ends on that side and its segment
passes through no face except within ``tol`` of its ends (where it goes through its hole).
"Leaves on that side": a point a little way along the string from its end lies on the
threads' side of the face of the end's one-ring nearest to it, which is right both in the
wedge of a valley and around the ridge of a mountain. Strings shorter than a minimum or
longer than a maximum are dropped first; when more survive than a cap (the modes and the
selection grow with their number), those the target motion shortens most (relative to
their flat length, over the sampled poses) are kept: a thread can only pull (with
threads on both sides, the two sides' best in turn). Anchor
strings (:mod:`~stringfold.planner.strings.anchors`: a point tied to a fixed hole) are
pruned by the same side and cut rules and count towards the cap. Sides: ``front`` is +z of
the flat sheet (the operator's side, where valleys rise), ``back`` is -z. A thread on the
front can only pull valleys (they fold towards it); ``both`` pools the survivors of the two
sides, each candidate pruned by its own side's rules (``Candidates.sign``), so that
mountains can be pulled from the back in the same plan.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from scipy.sparse import csr_matrix

from .anchors import Anchors, place_anchors
from .points import ActuationPoints
from ..sim.collision import point_triangle_distance, segment_triangle_hits
from ..mesh.meshing import CreaseMesh

__all__ = ["Candidates", "SIDE_CHOICES", "candidate_strings", "segment_distances", "string_crossings"]

log = logging.getLogger(__name__)

SIDES = {"front": 1.0, "back": -1.0}
#: ``side`` values: the sides each prunes on (``auto`` keeps the one that keeps more,
#: ``both`` pools the two).
SIDE_CHOICES = {"auto": ("front", "back"), "front": ("front",), "back": ("back",),
                "both": ("front", "back")}
#: Pairs pruned along the motion at most this many times the count cap (the rest, those
#: the motion shortens least, are cut by the cap first).
PRE_CAP_FACTOR = 10


@dataclass
class Candidates:
    """All pairs of actuation points and which survived pruning.

    Attributes
    ----------
    a, b : (m,) int
        Actuation point indices of every pair (a < b).
    kept : (m,) bool
    too_short, wrong_side, cuts_sheet : (m,) bool
        Why a pair was pruned (several may hold).
    side : str
        ``front``, ``back`` or ``both`` (the set holds candidates of either side).
    too_long, over_cap : (m,) bool
        Longer than the length cap; cut by the count cap (among the pairs that passed
        every other rule).
    anchor : (m,) bool
        Anchor strings: ``b - len(points)`` is the hole in ``anchors``.
    anchors : Anchors
    sign : (m,) float
        The side each candidate's thread runs on: +1 front, -1 back (its pruning rules and,
        for an anchor string, its hole are that side's).
    """

    a: np.ndarray
    b: np.ndarray
    kept: np.ndarray
    too_short: np.ndarray
    wrong_side: np.ndarray
    cuts_sheet: np.ndarray
    side: str
    too_long: np.ndarray | None = None
    over_cap: np.ndarray | None = None
    anchor: np.ndarray | None = None
    anchors: Anchors | None = None
    sign: np.ndarray | None = None

    @property
    def sides(self) -> np.ndarray:
        """(m,) str: ``front`` or ``back``, the side of every candidate."""
        sign = self.sign if self.sign is not None else np.full(len(self.a), SIDES[self.side])
        return np.where(sign > 0, "front", "back")

    def counts(self) -> dict:
        """How many pairs each rule cut, each pair counted once, in the order the rules run,
        and how many each side kept (``kept_front``, ``kept_back``); a pool of both sides
        counts every pair once per side."""
        zeros = np.zeros(len(self.a), bool)
        long_ = (self.too_long if self.too_long is not None else zeros) & ~self.too_short
        length_ok = ~(self.too_short | long_)
        return {"before_pruning": int(len(self.a)), "after_pruning": int(self.kept.sum()),
                "too_short": int(self.too_short.sum()), "too_long": int(long_.sum()),
                "wrong_side": int((self.wrong_side & length_ok).sum()),
                "cuts_sheet": int((self.cuts_sheet & ~self.wrong_side & length_ok).sum()),
                "over_cap": int((self.over_cap if self.over_cap is not None else zeros).sum()),
                "anchor_strings": int((self.anchor if self.anchor is not None else zeros).sum()),
                "anchor_strings_kept": int((self.kept & (self.anchor if self.anchor is not None
                                                         else zeros)).sum()),
                "side": self.side,
                "kept_front": int((self.kept & (self.sides == "front")).sum()),
                "kept_back": int((self.kept & (self.sides == "back")).sum())}


def _leaves_on_side(V, faces, ring, v, d, sgn, delta):
    """(k,) bool: ``v + delta d`` is on side ``sgn`` of the nearest face of v's one-ring."""
    rows = ring[v]
    counts = np.diff(rows.indptr)
    owner = np.repeat(np.arange(len(v)), counts)
    f = rows.indices
    x = V[v] + delta * d
    dist = point_triangle_distance(x[owner], V[faces[f]])
    order = np.lexsort((dist, owner))
    first = order[np.r_[0, np.flatnonzero(np.diff(owner[order])) + 1]]
    nearest = f[first]
    p = V[faces[nearest]]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    return sgn * np.einsum("ij,ij->i", n, x - p[:, 0]) > 0


#: Most sample points along segments tested at once (bounds the memory of the cut test:
#: about 1 kB per sample with its neighbouring faces).
SAMPLES_PER_BATCH = 200_000
#: Largest (segments x faces) table of one batch's candidate pairs marked in a boolean array
#: (bytes) rather than sorted to distinct pairs.
MARK_LIMIT = 64_000_000


def _segments_hit_faces(A, B, V, faces, exclude_a, exclude_b, tol, step):
    """(m,) bool: segment A-B passes through a face farther than ``tol`` from its ends.

    In batches of at most :data:`SAMPLES_PER_BATCH` samples, so memory stays bounded
    however many segments there are.
    """
    m = len(A)
    if m == 0:
        return np.zeros(0, bool)
    length = np.linalg.norm(B - A, axis=1)
    n_samp = np.maximum(2, np.ceil(length / step).astype(int) + 1)
    if n_samp.sum() > SAMPLES_PER_BATCH:
        out = np.zeros(m, bool)
        bounds = np.searchsorted(np.cumsum(n_samp), np.arange(SAMPLES_PER_BATCH, n_samp.sum(),
                                                                SAMPLES_PER_BATCH))
        for lo, hi in zip(np.r_[0, bounds], np.r_[bounds, m]):
            if hi > lo:
                out[lo:hi] = _segments_hit_faces(A[lo:hi], B[lo:hi], V, faces, exclude_a[lo:hi],
                                                 exclude_b[lo:hi], tol, step)
        return out
    seg = np.repeat(np.arange(m), n_samp)
    # sample k of segment j at k / (n_j - 1), vectorised
    local = np.arange(len(seg)) - np.repeat(np.cumsum(n_samp) - n_samp, n_samp)
    frac = local / np.repeat(n_samp - 1, n_samp)
    pts = A[seg] + frac[:, None] * (B - A)[seg]
    p = V[faces]
    centre = p.mean(axis=1)
    rad = np.linalg.norm(p - centre[:, None], axis=2).max()
    res = cKDTree(pts).sparse_distance_matrix(cKDTree(centre), 0.5 * step + rad, output_type="ndarray")
    # distinct (segment, face) pairs, as one int64 key each (a 1-D unique sorts several
    # times faster than rows; millions of pairs when strings lie along a nearly flat sheet)
    key = seg[res["i"]].astype(np.int64) * len(faces) + res["j"]
    if m * len(faces) <= MARK_LIMIT:  # marking is linear; sorting millions of keys is not
        mark = np.zeros(m * len(faces), bool)
        mark[key] = True
        key = np.flatnonzero(mark)
    else:
        key = np.unique(key)
    if len(key) == 0:
        return np.zeros(m, bool)
    si, fi = np.divmod(key, len(faces))
    touch = (faces[fi] == exclude_a[si, None]).any(axis=1) | (faces[fi] == exclude_b[si, None]).any(axis=1)
    si, fi = si[~touch], fi[~touch]
    margin = tol / length[si]
    hit = segment_triangle_hits(A[si], B[si] - A[si], p[fi], margin, 1 - margin)
    out = np.zeros(m, bool)
    out[si[hit]] = True
    return out


def _below_anchor(mesh: CreaseMesh, V: np.ndarray, sgn: float):
    """The anchor below the final pose on a side, and the direction to it."""
    import trimesh

    normals = sgn * trimesh.Trimesh(V, mesh.faces, process=False).vertex_normals
    d = normals.mean(axis=0)
    d /= max(np.linalg.norm(d), 1e-12)
    return V.mean(axis=0) + 0.5 * mesh.pattern.diagonal * d, d


def _anchor_candidates(spec, points, mesh, poses, moving, ring, sgn, mean_edge, tol):
    """Anchor strings of one side: holes, their points, hole per string, pruning flags."""
    final = poses[-1]
    below, direction = _below_anchor(mesh, final, sgn)
    holes, hole_of_point = place_anchors(spec, below, direction, final[points.vertex])
    hp = np.flatnonzero(hole_of_point >= 0)
    hole_of = hole_of_point[hp]
    wrong = np.zeros(len(hp), bool)
    cuts = np.zeros(len(hp), bool)
    pv = points.vertex[hp]
    for V in moving:
        live = ~(wrong | cuts)
        if not live.any():
            break
        idx = np.flatnonzero(live)
        target = holes.position[hole_of[idx]]
        d = target - V[pv[idx]]
        d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
        bad = ~_leaves_on_side(V, mesh.faces, ring, pv[idx], d, sgn, 0.3 * mean_edge)
        wrong[idx[bad]] = True
        idx = idx[~bad]
        hit = _segments_hit_faces(V[pv[idx]], holes.position[hole_of[idx]], V, mesh.faces,
                                  pv[idx], np.full(len(idx), -1), tol, mean_edge)
        cuts[idx[hit]] = True
    return holes, hp, hole_of, wrong, cuts


def candidate_strings(points: ActuationPoints, mesh: CreaseMesh, poses: np.ndarray,
                      min_length: float, side: str = "auto", tol: float | None = None,
                      max_length: float = np.inf, max_count: int | None = None,
                      anchors: str = "none") -> Candidates:
    """Prune all pairs of actuation points against the sampled poses of the target motion.

    Parameters
    ----------
    points : ActuationPoints
    mesh : CreaseMesh
    poses : (p, n, 3) float
        Vertex positions at the sampled times (the flat pose may be among them; it is
        skipped, every string lies in the flat sheet).
    min_length : float
        Shortest string kept (mm, on the flat sheet).
    side : {"auto", "front", "back", "both"}
        The side of the sheet the threads run on; ``auto`` picks the side that keeps more,
        ``both`` pools the survivors of the two sides (each candidate pruned by its side's
        rules, ``Candidates.sign``), the count cap over the pool.
    tol : float, optional
        Distance from an end within which the string may touch the sheet (mm); default
        one mean edge length.
    max_length : float
        Longest string kept (mm, on the flat sheet).
    max_count : int, optional
        Most strings kept: beyond it, those the motion shortens most (see the module
        docstring). None: no cap.
    anchors : str
        ``--anchors`` spec of the anchor strings (``none``, ``below``, ``grid:MM``).
    """
    k = len(points)
    ia, ib = np.triu_indices(k, 1)
    va, vb = points.vertex[ia], points.vertex[ib]
    flat_len = np.linalg.norm(points.position[ia] - points.position[ib], axis=1)
    too_long = flat_len > max_length
    too_short = flat_len < min_length
    # both length rules run first: they are cheap and bound the pruning along the motion
    too_short_or_long = too_short | too_long
    mean_edge = float(mesh.edge_lengths().mean())
    tol = mean_edge if tol is None else tol
    moving = [V for V in poses if np.abs(V[:, 2] - V[0, 2]).max() > 1e-9 * mesh.pattern.diagonal]
    pre_cut = np.zeros(len(ia), bool)
    if max_count is not None and (~too_short_or_long).sum() > PRE_CAP_FACTOR * max_count:
        # many points (a pattern with hundreds of creases): before the costly pruning along
        # the motion, keep the pairs the motion shortens most (a thread only pulls), so time
        # and memory stay bounded; they count as cut by the cap
        live = np.flatnonzero(~too_short_or_long)
        shortening = np.zeros(len(live))
        for V in moving:
            L = np.linalg.norm(V[va[live]] - V[vb[live]], axis=1)
            shortening = np.maximum(shortening, 1 - L / flat_len[live])
        order = np.lexsort((live, -shortening))
        pre_cut[live[order[PRE_CAP_FACTOR * max_count:]]] = True
        too_short_or_long = too_short_or_long | pre_cut
        log.info("candidate strings: %d pairs; the %d the motion shortens most are pruned "
                 "along it", len(live), PRE_CAP_FACTOR * max_count)
    f = mesh.faces
    ring = csr_matrix((np.ones(f.size), (f.ravel(), np.repeat(np.arange(len(f)), 3))),
                      shape=(len(mesh.vertices), len(f)))
    names = SIDE_CHOICES[side] if side in SIDE_CHOICES else (side,)
    if any(n not in SIDES for n in names):
        raise ValueError(f"side must be one of {', '.join(SIDE_CHOICES)}, got {side!r}")
    result = {}
    for name in names:
        result[name] = _prune_side(name, points, mesh, poses, moving, ring, va, vb, ia, ib,
                                   too_short, too_long, pre_cut, too_short_or_long, mean_edge,
                                   tol, anchors)
    if side == "both":
        best = _pooled(result["front"], result["back"], k)
    else:
        best = max(result.values(), key=lambda c: (int(c.kept.sum()), c.side == "front"))
    if max_count is not None and best.kept.sum() > max_count:
        _apply_cap(best, points, mesh, moving, max_count)
    return best


def _prune_side(name, points, mesh, poses, moving, ring, va, vb, ia, ib, too_short, too_long,
                pre_cut, too_short_or_long, mean_edge, tol, anchors) -> Candidates:
    """The pairs and anchor strings of one side, pruned along the motion (no count cap)."""
    f = mesh.faces
    k = len(points)
    sgn = SIDES[name]
    wrong = np.zeros(len(ia), bool)
    cuts = np.zeros(len(ia), bool)
    for V in moving:
        live = ~(wrong | cuts | too_short_or_long)
        if not live.any():
            break
        # only the pairs still in play (the pre-cap may have left a few thousand of
        # a hundred thousand)
        idx = np.flatnonzero(live)
        d = V[vb[idx]] - V[va[idx]]
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        delta = 0.3 * mean_edge
        bad = ~(_leaves_on_side(V, f, ring, va[idx], d, sgn, delta)
                & _leaves_on_side(V, f, ring, vb[idx], -d, sgn, delta))
        wrong[idx[bad]] = True
        idx = idx[~bad]
        hit = _segments_hit_faces(V[va[idx]], V[vb[idx]], V, f, va[idx], vb[idx], tol, mean_edge)
        cuts[idx[hit]] = True
    kept = ~(too_short_or_long | wrong | cuts)
    holes, hp, hole_of, h_wrong, h_cuts = _anchor_candidates(
        anchors, points, mesh, poses, moving, ring, sgn, mean_edge, tol)
    m_h = len(hp)
    no = np.zeros(m_h, bool)
    m = len(ia) + m_h
    return Candidates(
        np.r_[ia, hp], np.r_[ib, k + hole_of], np.r_[kept, ~(h_wrong | h_cuts)],
        np.r_[too_short, no], np.r_[wrong, h_wrong], np.r_[cuts, h_cuts], name,
        np.r_[too_long, no], np.r_[pre_cut & ~too_short & ~too_long, no],
        np.r_[np.zeros(len(ia), bool), np.ones(m_h, bool)], holes, np.full(m, sgn))


def _pooled(front: Candidates, back: Candidates, k: int) -> Candidates:
    """Both sides' candidates in one set: the front's, then the back's (their anchor strings
    to the back's holes, numbered after the front's). A pair that survives on both sides is
    kept once, on the front (its actuation mode does not depend on the side)."""
    hf = len(front.anchors)
    b_end = np.where(back.anchor, back.b + hf, back.b)
    n = int((~front.anchor).sum())  # both sides list every pair first, in one order
    back_kept = back.kept.copy()
    back_kept[:n] &= ~front.kept[:n]
    holes = Anchors(np.r_[front.anchors.position, back.anchors.position],
                    np.r_[front.anchors.grid_index, back.anchors.grid_index],
                    front.anchors.mode, front.anchors.spacing)
    return Candidates(
        np.r_[front.a, back.a], np.r_[front.b, b_end], np.r_[front.kept, back_kept],
        np.r_[front.too_short, back.too_short], np.r_[front.wrong_side, back.wrong_side],
        np.r_[front.cuts_sheet, back.cuts_sheet], "both",
        np.r_[front.too_long, back.too_long], np.r_[front.over_cap, back.over_cap],
        np.r_[front.anchor, back.anchor], holes, np.r_[front.sign, back.sign])


def _apply_cap(best: Candidates, points, mesh, moving, max_count: int) -> None:
    """Keep the ``max_count`` survivors the motion shortens most (in place); of a pool of
    both sides, taken from the two sides in turn."""
    k = len(points)
    live = np.flatnonzero(best.kept)
    ends_a = points.vertex[best.a[live]]
    ends_b = np.where(best.anchor[live], -1, points.vertex[np.minimum(best.b[live], k - 1)])
    hole = np.where(best.anchor[live], best.b[live] - k, 0)
    hole_xyz = best.anchors.position[hole] if len(best.anchors) else np.zeros((len(live), 3))

    def lengths(V):
        pb = np.where(best.anchor[live][:, None], hole_xyz, V[ends_b])
        return np.linalg.norm(V[ends_a] - pb, axis=1)

    L0 = lengths(mesh.vertices)
    shortening = np.zeros(len(live))
    for V in moving:
        shortening = np.maximum(shortening, 1 - lengths(V) / L0)
    order = np.lexsort((live, -shortening))  # most shortened first, ties by index
    if best.side == "both":
        # the sides take turns (each side's best first): the front's many valleys do not
        # crowd out the few strings that can pull a mountain from the back
        rank = np.empty(len(live), int)
        sgn = best.sign[live][order]
        for value in (1.0, -1.0):
            on = sgn == value
            rank[order[on]] = np.arange(int(on.sum()))
        order = np.lexsort((live, best.sign[live] < 0, rank))
    cut = live[order[max_count:]]
    best.kept[cut] = False
    best.over_cap[cut] = True


def segment_distances(p0, p1, q0, q1) -> np.ndarray:
    """Distances between segments p0-p1 and q0-q1, row by row (all (k, 3))."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a = np.einsum("ij,ij->i", d1, d1)
    e = np.einsum("ij,ij->i", d2, d2)
    f = np.einsum("ij,ij->i", d2, r)
    c = np.einsum("ij,ij->i", d1, r)
    b = np.einsum("ij,ij->i", d1, d2)
    denom = a * e - b * b
    s = np.where(denom > 1e-12 * a * e, np.clip((b * f - c * e) / np.where(denom > 0, denom, 1), 0, 1), 0.0)
    t = (b * s + f) / e
    t_c = np.clip(t, 0, 1)
    s = np.where(t < 0, np.clip(-c / a, 0, 1), np.where(t > 1, np.clip((b - c) / a, 0, 1), s))
    t = t_c
    return np.linalg.norm((p0 + s[:, None] * d1) - (q0 + t[:, None] * d2), axis=1)


def string_crossings(va: np.ndarray, vb: np.ndarray, poses: np.ndarray, times: np.ndarray,
                     clearance: float) -> list[dict]:
    """Pairs of strings (by index) that come closer than ``clearance`` along the motion.

    Strings sharing an end are skipped. Returns ``{"strings": [i, j], "t": t,
    "distance_mm": d}`` at the closest approach.
    """
    s = len(va)
    i, j = np.triu_indices(s, 1)
    share = (va[i] == va[j]) | (va[i] == vb[j]) | (vb[i] == va[j]) | (vb[i] == vb[j])
    i, j = i[~share], j[~share]
    if len(i) == 0:
        return []
    d = np.stack([segment_distances(V[va[i]], V[vb[i]], V[va[j]], V[vb[j]]) for V in poses])
    worst = d.argmin(axis=0)
    dmin = d[worst, np.arange(len(i))]
    out = []
    for k in np.flatnonzero(dmin < clearance):
        out.append({"strings": [int(i[k]), int(j[k])], "t": float(times[worst[k]]),
                    "distance_mm": round(float(dmin[k]), 4)})
    return out
