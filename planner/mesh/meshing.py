"""Crease-conforming triangle meshes of the flat sheet (paper section 6.3).

A constrained Delaunay triangulation (Shewchuk's Triangle) of the pattern's planar graph,
every crease edge a constrained segment, refined to a target edge length under a minimum
angle bound. Triangle may add vertices on segments (they lie on the sampled crease);
pattern vertices (crease endpoints, intersections, samples) keep their indices. The sheet
is then cut open along cut (C) creases.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import triangle
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ..patterns.model import Assignment, CreasePattern
from ..errors import PatternError

log = logging.getLogger(__name__)

__all__ = ["CreaseMesh", "mesh_pattern", "DEFAULT_MIN_ANGLE_DEG", "AREA_FACTOR",
           "pattern_triangle_input", "crease_mesh_from_triangle"]

#: Triangle's area bound over the equilateral area of the target edge length: with it the
#: mean edge length comes out near the target (measured: 0.98 L on the curved pleat).
AREA_FACTOR = 1.5
#: Default minimum triangle angle (degrees); Triangle terminates for bounds below ~33.
DEFAULT_MIN_ANGLE_DEG = 28.0


@dataclass
class CreaseMesh:
    """A triangulated flat sheet whose edges follow every crease.

    Attributes
    ----------
    vertices : (n, 3) float
        Flat positions in mm (z = 0).
    faces : (f, 3) int
        Counter-clockwise seen from +z.
    edges : (e, 2) int
        Unique edges, ``edges[:, 0] < edges[:, 1]``.
    edge_crease : (e,) int
        Crease id of each edge, -1 for edges inside panels.
    edge_faces : (e, 2) int
        The faces on each side, -1 on the boundary (and along cuts).
    crease_chains : list of (k,) int
        For each crease of the pattern, its mesh vertices in order (a closed crease
        repeats its first vertex).
    vertex_crease : (n,) int
        A crease through each vertex, -1 for panel vertices.
    pattern_vertex : (p,) int
        Mesh vertex of each pattern vertex (differs from the identity only after cuts).
    min_angle_deg : float
        The quality bound the mesh was refined to.
    edge_length : float
        The target edge length (mm).
    """

    vertices: np.ndarray
    faces: np.ndarray
    edges: np.ndarray
    edge_crease: np.ndarray
    edge_faces: np.ndarray
    crease_chains: list[np.ndarray]
    vertex_crease: np.ndarray
    pattern_vertex: np.ndarray
    min_angle_deg: float
    edge_length: float
    pattern: CreasePattern

    @property
    def face_areas(self) -> np.ndarray:
        """(f,) float: triangle areas in mm^2."""
        p = self.vertices[self.faces]
        return 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)

    @property
    def area(self) -> float:
        return float(self.face_areas.sum())

    def face_angles(self) -> np.ndarray:
        """(f, 3) float: interior angles of each triangle in radians."""
        p = self.vertices[self.faces]
        out = np.empty(self.faces.shape)
        for k in range(3):
            a = p[:, (k + 1) % 3] - p[:, k]
            b = p[:, (k + 2) % 3] - p[:, k]
            cos = np.einsum("ij,ij->i", a, b) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
            out[:, k] = np.arccos(np.clip(cos, -1.0, 1.0))
        return out

    def edge_lengths(self) -> np.ndarray:
        return np.linalg.norm(self.vertices[self.edges[:, 1]] - self.vertices[self.edges[:, 0]], axis=1)

    def summary(self) -> dict:
        ang = np.degrees(self.face_angles().min(axis=1))
        lengths = self.edge_lengths()
        return {
            "vertices": int(len(self.vertices)),
            "faces": int(len(self.faces)),
            "edges": int(len(self.edges)),
            "crease_edges": int((self.edge_crease >= 0).sum()),
            "area_mm2": round(self.area, 6),
            "edge_length_target_mm": round(self.edge_length, 6),
            "edge_length_mean_mm": round(float(lengths.mean()), 6),
            "edge_length_max_mm": round(float(lengths.max()), 6),
            "min_angle_bound_deg": self.min_angle_deg,
            "min_angle_deg": round(float(ang.min()), 6),
            "faces_below_bound": int((ang < self.min_angle_deg - 1e-6).sum()),
        }

    def to_trimesh(self):
        import trimesh

        return trimesh.Trimesh(self.vertices, self.faces, process=False)


def _unique_edges(faces: np.ndarray):
    """Unique edges of a triangle mesh and the faces beside each."""
    he = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    he_face = np.tile(np.arange(len(faces)), 3)
    key = np.sort(he, axis=1)
    edges, inverse = np.unique(key, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    edge_faces = np.full((len(edges), 2), -1)
    order = np.argsort(inverse, kind="stable")
    inv_s = inverse[order]
    first = np.r_[True, inv_s[1:] != inv_s[:-1]]
    edge_faces[inv_s[first], 0] = he_face[order][first]
    second = ~first
    edge_faces[inv_s[second], 1] = he_face[order][second]
    return edges, edge_faces, inverse


def mesh_pattern(
    pattern: CreasePattern,
    edge_length: float | None = None,
    min_angle_deg: float = DEFAULT_MIN_ANGLE_DEG,
) -> CreaseMesh:
    """Mesh a crease pattern.

    Parameters
    ----------
    pattern : CreasePattern
    edge_length : float, optional
        Target (mean) edge length in mm; default the pattern's curve sampling distance
        epsilon, as in the paper (section 6.3: epsilon is the edge length hint).
    min_angle_deg : float
        Minimum-angle quality bound; triangles near input angles smaller than it may be
        smaller (Triangle cannot do better there).

    Returns
    -------
    CreaseMesh
    """
    if edge_length is None:
        edge_length = pattern.epsilon
    if not (math.isfinite(edge_length) and edge_length > 0):
        raise PatternError(f"--edge-length must be a positive number of mm, got {edge_length}",
                           pattern.source)
    if not 0 < min_angle_deg <= 34:
        raise PatternError(f"--min-angle must be in (0, 34] degrees, got {min_angle_deg}",
                           pattern.source)
    n_faces_est = pattern.area / (math.sqrt(3) / 4 * edge_length**2)
    if n_faces_est > 5e6:
        raise PatternError(f"--edge-length {edge_length:g} mm would give about "
                           f"{n_faces_est:.3g} faces; choose a longer edge", pattern.source)
    tri_in = pattern_triangle_input(pattern, edge_length)
    max_area = AREA_FACTOR * math.sqrt(3) / 4 * edge_length**2
    opts = f"pq{min_angle_deg:.6g}a{max_area:.17g}Q"
    out = triangle.triangulate(tri_in, opts)
    return crease_mesh_from_triangle(pattern, out, min_angle_deg, edge_length)


def pattern_triangle_input(pattern: CreasePattern, piece_length) -> dict:
    """Triangle's input for a pattern: its vertices and edges as marked segments.

    Input segments longer than ``piece_length`` are split evenly so that boundary and
    crease edges get that length too (Triangle's area bound only reaches the interior).
    Segment ``i`` of the pattern is marked ``i + 2`` on all its pieces.

    Parameters
    ----------
    pattern : CreasePattern
    piece_length : float or (s,) float
        Longest piece (mm), one for all or one per pattern edge.

    Returns
    -------
    dict
        ``vertices`` (m, 2) (the pattern's first), ``segments`` (k, 2), ``segment_markers``
        (k, 1) and, with holes, ``holes`` (h, 2).
    """
    v = pattern.vertices
    segs = pattern.edges
    seg_len = np.linalg.norm(v[segs[:, 1]] - v[segs[:, 0]], axis=1)
    pieces = np.maximum(1, np.ceil(seg_len / piece_length - 1e-9).astype(int))
    owner = np.repeat(np.arange(len(segs)), pieces)
    k = np.arange(len(owner)) - np.repeat(np.cumsum(pieces) - pieces, pieces)
    t = k / pieces[owner]
    start_new = k > 0  # a new vertex at the start of every piece but the first
    new_pts = v[segs[owner, 0]] + t[:, None] * (v[segs[owner, 1]] - v[segs[owner, 0]])
    new_ids = np.full(len(owner), -1)
    new_ids[start_new] = len(v) + np.arange(start_new.sum())
    starts = np.where(start_new, new_ids, segs[owner, 0])
    ends = np.r_[starts[1:], 0]
    last = np.cumsum(pieces) - 1
    ends[last] = segs[:, 1]
    tri_in = {
        "vertices": np.concatenate([v, new_pts[start_new]]),
        "segments": np.stack([starts, ends], axis=1),
        "segment_markers": (owner + 2)[:, None],
    }
    if pattern.holes:
        import shapely

        tri_in["holes"] = np.array(
            [np.asarray(shapely.Polygon(h).representative_point().coords)[0] for h in pattern.holes]
        )
    return tri_in


def crease_mesh_from_triangle(pattern: CreasePattern, out: dict, min_angle_deg: float,
                              edge_length: float) -> CreaseMesh:
    """The CreaseMesh of a Triangle output whose segments carry the markers of
    :func:`pattern_triangle_input` (crease chains, crease edges, cuts opened).

    Parameters
    ----------
    pattern : CreasePattern
    out : dict
        Triangle's output: ``vertices`` (the pattern's first, unchanged), ``triangles``,
        ``segments`` and ``segment_markers``.
    min_angle_deg, edge_length : float
        Recorded on the mesh (the quality bound and the target edge length, mm).
    """
    v = pattern.vertices
    segs = pattern.edges
    verts2 = out["vertices"]
    faces = out["triangles"].astype(int)
    if not np.allclose(verts2[: len(v)], v):
        raise RuntimeError("Triangle renumbered the input vertices")
    # Orient counter-clockwise.
    p = verts2[faces]
    cross = (p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1]) - (p[:, 1, 1] - p[:, 0, 1]) * (p[:, 2, 0] - p[:, 0, 0])
    faces[cross < 0] = faces[cross < 0][:, [0, 2, 1]]

    # Sub-segments of each input segment, ordered along it.
    sub = out["segments"].astype(int)
    marker = out["segment_markers"].ravel().astype(int) - 2
    valid = marker >= 0
    sub, marker = sub[valid], marker[valid]
    a, b = v[segs[marker, 0]], v[segs[marker, 1]]
    d = b - a
    dd = np.einsum("ij,ij->i", d, d)
    t0 = np.einsum("ij,ij->i", verts2[sub[:, 0]] - a, d) / dd
    t1 = np.einsum("ij,ij->i", verts2[sub[:, 1]] - a, d) / dd
    flip = t0 > t1
    sub[flip] = sub[flip][:, ::-1]
    tmid = np.minimum(t0, t1)
    # Input edges are stored crease by crease, in chain order.
    order = np.lexsort((tmid, marker))
    sub, marker = sub[order], marker[order]
    crease_of_sub = pattern.edge_crease[marker]
    chains = []
    bounds = np.searchsorted(crease_of_sub, np.arange(len(pattern.creases) + 1))
    for c in range(len(pattern.creases)):
        s = sub[bounds[c] : bounds[c + 1]]
        chains.append(np.r_[s[:, 0], s[-1, 1]] if len(s) else np.zeros(0, dtype=int))

    edges, edge_faces, _ = _unique_edges(faces)
    edge_crease = np.full(len(edges), -1)
    key = np.sort(sub, axis=1)
    idx = _row_index(edges, key)
    edge_crease[idx] = crease_of_sub

    vertices = np.column_stack([verts2, np.zeros(len(verts2))])
    pattern_vertex = np.arange(len(v))
    cut_ids = [c.id for c in pattern.creases if c.assignment is Assignment.CUT]
    if cut_ids:
        vertices, faces, pattern_vertex, chains = _cut_open(
            vertices, faces, edges, edge_faces, np.isin(edge_crease, cut_ids), chains,
            pattern_vertex)
        edges, edge_faces, _ = _unique_edges(faces)
        # Relabel crease edges on the cut mesh through the chains.
        edge_crease = np.full(len(edges), -1)
        for c, chain in enumerate(chains):
            if len(chain) > 1:
                pairs = np.sort(np.stack([chain[:-1], chain[1:]], axis=1), axis=1)
                idx = _row_index(edges, pairs, missing_ok=True)
                edge_crease[idx[idx >= 0]] = c
    vertex_crease = np.full(len(vertices), -1)
    ce = edge_crease >= 0
    vertex_crease[edges[ce].ravel()] = np.repeat(edge_crease[ce], 2)
    mesh = CreaseMesh(vertices, faces, edges, edge_crease, edge_faces, chains, vertex_crease,
                      pattern_vertex, float(min_angle_deg), float(edge_length), pattern)
    log.info("meshed %s: %d faces, %d vertices", pattern.source, len(faces), len(vertices))
    return mesh


def _row_index(table: np.ndarray, rows: np.ndarray, missing_ok: bool = False) -> np.ndarray:
    """Index in ``table`` (sorted unique rows) of each row of ``rows``."""
    n = int(max(table.max(initial=0), rows.max(initial=0))) + 1
    tk = table[:, 0].astype(np.int64) * n + table[:, 1]
    rk = rows[:, 0].astype(np.int64) * n + rows[:, 1]
    pos = np.searchsorted(tk, rk)
    pos = np.minimum(pos, len(tk) - 1)
    found = tk[pos] == rk
    if not found.all():
        if not missing_ok:
            raise RuntimeError("crease sub-segment is not a mesh edge")
        pos = np.where(found, pos, -1)
    return pos


def _cut_open(vertices, faces, edges, edge_faces, is_cut, chains, pattern_vertex):
    """Duplicate vertices along cut edges so the sheet opens there.

    The corners around each vertex are grouped by the faces they can reach through
    uncut interior edges; each group becomes its own vertex. Crease chains follow the
    faces on their left (a cut chain becomes one lip of the slit).
    """
    nf = len(faces)
    corner_v = faces.ravel()  # corner id = 3 * face + k
    inner = (edge_faces[:, 1] >= 0) & ~is_cut
    e, f0, f1 = edges[inner], edge_faces[inner, 0], edge_faces[inner, 1]
    la, lb = [], []
    for end in (0, 1):
        vtx = e[:, end]
        la.append(3 * f0 + np.argmax(faces[f0] == vtx[:, None], axis=1))
        lb.append(3 * f1 + np.argmax(faces[f1] == vtx[:, None], axis=1))
    la, lb = np.concatenate(la), np.concatenate(lb)
    g = coo_matrix((np.ones(len(la)), (la, lb)), shape=(3 * nf, 3 * nf))
    _, comp = connected_components(g, directed=False)
    _, first, new_of_corner = np.unique(comp, return_index=True, return_inverse=True)
    new_of_corner = new_of_corner.ravel()
    new_vertices = vertices[corner_v[first]]
    new_faces = new_of_corner.reshape(nf, 3)
    old_of_new = corner_v[first]
    old_to_new = np.full(len(vertices), -1)
    old_to_new[old_of_new[::-1]] = np.arange(len(old_of_new))[::-1]

    # Directed half-edge (u, v) -> (face, corner of u); faces are counter-clockwise.
    n = len(vertices)
    hu = faces.ravel()
    hv = faces[:, [1, 2, 0]].ravel()
    hkey = hu.astype(np.int64) * n + hv
    order = np.argsort(hkey)
    hkey_s = hkey[order]

    def corner_of(u, v):
        key = u.astype(np.int64) * n + v
        pos = np.minimum(np.searchsorted(hkey_s, key), len(hkey_s) - 1)
        return np.where(hkey_s[pos] == key, order[pos], -1)

    new_chains = []
    for chain in chains:
        if len(chain) < 2:
            new_chains.append(chain)
            continue
        u, v = chain[:-1], chain[1:]
        cu = corner_of(u, v)  # u's corner in the face left of u -> v
        right = cu < 0
        if right.any():  # no face on the left: use the right face's corners
            cv = corner_of(v[right], u[right])
            # In the right face the half-edge runs v -> u; u is the next corner.
            cu[right] = 3 * (cv // 3) + (cv % 3 + 1) % 3
        # v's corner in the same face: the next corner after u (left) or before (right).
        cv_all = np.where(right, 3 * (cu // 3) + (cu % 3 + 2) % 3, 3 * (cu // 3) + (cu % 3 + 1) % 3)
        new_chains.append(np.r_[new_of_corner[cu], new_of_corner[cv_all[-1]]])
    return new_vertices, new_faces, old_to_new[pattern_vertex], new_chains
