"""The face-pair searches of the contact queries against plain (edge, face) and
(vertex, face) searches on random poses of a folded sheet."""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from stringfold.planner import load_pattern
from stringfold.planner.mesh.meshing import mesh_pattern
from stringfold.planner.sim.collision import (PoseQueries, coincident_ids, edge_face_intersections,
                                              overlapping_faces, segment_triangle_hits,
                                              vertex_face_pairs)


def _by_edges(V, faces, edges, ids):
    """Every (edge, face) pair whose bounding spheres overlap, the touching ones dropped,
    tested by Moller-Trumbore: the reference."""
    p = V[faces]
    centre = p.mean(axis=1)
    radius = np.linalg.norm(p - centre[:, None], axis=2).max(axis=1)
    a, b = V[edges[:, 0]], V[edges[:, 1]]
    mid, half = 0.5 * (a + b), 0.5 * np.linalg.norm(b - a, axis=1)
    res = cKDTree(mid).sparse_distance_matrix(cKDTree(centre), half.max() + radius.max(),
                                              output_type="ndarray")
    ei, fi = res["i"].astype(int), res["j"].astype(int)
    near = res["v"] <= half[ei] + radius[fi]
    ei, fi = ei[near], fi[near]
    fe, ee = ids[faces[fi]], ids[edges[ei]]
    touch = ((fe == ee[:, :1]) | (fe == ee[:, 1:])).any(axis=1)
    ei, fi = ei[~touch], fi[~touch]
    hit = segment_triangle_hits(a[ei], b[ei] - a[ei], p[fi], 0.0, 1.0)
    return np.unique(np.stack([ei[hit], fi[hit]], axis=1), axis=0)


def _sheet():
    mesh = mesh_pattern(load_pattern("builtin:curved-pleat", epsilon=8.0), 8.0)
    rng = np.random.default_rng(3)
    V = mesh.vertices.copy()
    # a pleated sheet: z a wave across the strip
    V[:, 2] = 6.0 * np.sin(V[:, 0] / 7.0)
    return mesh, V, rng


def test_face_pair_penetration_test_finds_the_same_crossings():
    mesh, V0, rng = _sheet()
    ids = coincident_ids(mesh.vertices, 1e-9)
    found = 0
    for noise in (0.0, 0.5, 2.0, 5.0):
        V = V0 + noise * rng.normal(size=V0.shape)
        got = edge_face_intersections(V, mesh.faces, mesh.edges, ids)
        ref = _by_edges(V, mesh.faces, mesh.edges, ids)
        assert np.array_equal(got, ref)
        found += len(ref)
    assert found > 0  # the noisy poses do penetrate


def test_barrier_pairs_from_face_pairs_equal_a_search():
    mesh, V0, rng = _sheet()
    radius, exclude = 3.0, 12.0
    # the sheet folded over about x = xm: the far part hovers 2 mm above the near one
    x = mesh.vertices[:, 0]
    xm = 0.5 * (x.min() + x.max())
    V0 = mesh.vertices.copy()
    over = x > xm
    V0[over, 0] = 2 * xm - x[over]
    V0[over, 2] = 2.0 * np.minimum(1.0, (x[over] - xm) / 4.0)
    V = V0 + 0.05 * rng.normal(size=V0.shape)
    q = PoseQueries(V, mesh.faces, mesh.edges, radius)
    shared = PoseQueries(V, mesh.faces, mesh.edges, radius,
                         pairs=overlapping_faces(q.centre, q.radius, 0.5 * radius))
    a = vertex_face_pairs(V, mesh.faces, mesh.vertices, radius, exclude, shared)
    b = vertex_face_pairs(V, mesh.faces, mesh.vertices, radius, exclude)
    assert len(b[0]) > 0
    key = lambda r: sorted(zip(r[0].tolist(), r[1].tolist()))  # noqa: E731
    assert key(a) == key(b)
