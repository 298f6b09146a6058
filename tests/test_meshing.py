"""Crease-conforming meshes: creases are mesh-edge chains, area, quality, export."""
from __future__ import annotations


import numpy as np
import pytest
import shapely
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from stringfold.planner import load_pattern
from stringfold.planner import export_mesh, mesh_pattern

SHARED_SVG = ["Curved_wavy_pleats.svg", "SimpleFolds_simpleVertex.svg", "Bases_waterbombBase.svg",
              "Bistable_curvedPleatSimple.svg", "Tessellations_miura-ori.svg",
              "Curved_curvedcrease2.svg", "Curved_huffmanTower.svg"]
SHARED_FOLD = ["crane-cp-bmvfcj.fold", "diagonal-cp.fold", "simple.fold", "square-twist.fold"]
BUILTIN = ["builtin:curved-pleat", "builtin:curved-crease", "builtin:straight-crease"]


def all_patterns(shared):
    return ([shared / "origamisimulator" / n for n in SHARED_SVG]
            + [shared / "fold" / n for n in SHARED_FOLD] + BUILTIN)


@pytest.fixture(scope="module")
def meshes(shared_patterns):
    out = {}
    for spec in all_patterns(shared_patterns):
        p = load_pattern(spec)
        out[str(spec).split("/")[-1]] = (p, mesh_pattern(p))
    return out


def test_every_crease_is_a_chain_of_mesh_edges(meshes):
    for name, (p, m) in meshes.items():
        edge_index = {tuple(e): i for i, e in enumerate(m.edges.tolist())}
        for c, chain in zip(p.creases, m.crease_chains):
            pairs = np.sort(np.stack([chain[:-1], chain[1:]], axis=1), axis=1)
            assert all(tuple(e) in edge_index for e in pairs.tolist()), (name, c.id)
            idx = [edge_index[tuple(e)] for e in pairs.tolist()]
            assert (m.edge_crease[idx] == c.id).all(), (name, c.id)
            # The chain starts and ends where the crease does.
            ends = m.vertices[chain[[0, -1]], :2]
            assert np.allclose(ends, p.crease_points(c)[[0, -1]]), (name, c.id)
        # Exactly the crease edges are labelled.
        assert (m.edge_crease >= 0).sum() == sum(len(ch) - 1 for ch in m.crease_chains), name


def test_chains_reproduce_the_sampled_curves(meshes):
    for name, (p, m) in meshes.items():
        tol = p.epsilon / 10
        for c, chain in zip(p.creases, m.crease_chains):
            curve = shapely.LineString(p.crease_points(c))
            pts = m.vertices[chain, :2]
            d = shapely.distance(curve, shapely.points(pts))
            assert d.max() <= tol, (name, c.id, d.max())
            # every sample of the curve is a vertex of the chain
            dist, _ = cKDTree(pts).query(p.crease_points(c))
            assert dist.max() <= 1e-9 * p.diagonal, (name, c.id)


def test_mesh_area_equals_sheet_area(meshes):
    for name, (p, m) in meshes.items():
        assert m.area == pytest.approx(p.area, rel=1e-9), name
        assert m.to_trimesh().area == pytest.approx(p.area, rel=1e-9), name


def _small_input_angle_vertices(p, limit_deg):
    v, e = p.vertices, p.edges
    ends = np.concatenate([e[:, 0], e[:, 1]])
    other = np.concatenate([e[:, 1], e[:, 0]])
    ang = np.arctan2(v[other, 1] - v[ends, 1], v[other, 0] - v[ends, 0])
    order = np.lexsort((ang, ends))
    ends, ang = ends[order], ang[order]
    small = []
    for vi in np.unique(ends):
        a = ang[ends == vi]
        if len(a) > 1 and np.degrees(np.diff(np.r_[a, a[0] + 2 * np.pi]).min()) < limit_deg:
            small.append(vi)
    return np.array(small, dtype=int)


def test_quality_bound_holds_except_near_sharp_crease_angles(meshes):
    for name, (p, m) in meshes.items():
        min_ang = np.degrees(m.face_angles().min(axis=1))
        bad = np.flatnonzero(min_ang < m.min_angle_deg - 1e-6)
        sharp = _small_input_angle_vertices(p, 60.0)
        if len(sharp) == 0:
            assert len(bad) == 0, name
            continue
        # Triangle leaves small angles only in the neighbourhood of input angles below
        # 60 degrees; measured here within a few target edge lengths of one.
        centres = m.vertices[m.faces[bad], :2].mean(axis=1)
        if len(bad):
            d, _ = cKDTree(p.vertices[sharp]).query(centres)
            assert d.max() <= 5 * m.edge_length, name


def test_patterns_without_sharp_angles_meet_the_bound_everywhere():
    for spec in BUILTIN:
        m = mesh_pattern(load_pattern(spec), min_angle_deg=30)
        assert np.degrees(m.face_angles().min()) >= 30 - 1e-6


def test_edge_length_controls_resolution():
    for spec in ("builtin:straight-crease", "builtin:curved-pleat"):
        sizes = {}
        for length in (10.0, 5.0):
            m = mesh_pattern(load_pattern(spec, epsilon=length), length)
            lengths = m.edge_lengths()
            assert 0.8 * length < lengths.mean() < 1.2 * length, (spec, length)
            assert lengths.max() < 2 * length
            sizes[length] = len(m.faces)
        assert 3 < sizes[5.0] / sizes[10.0] < 5  # faces scale with 1 / length^2


def test_cut_opens_the_sheet(meshes):
    p, m = meshes["crane-cp-bmvfcj.fold"]
    cut = [c.id for c in p.creases if c.assignment.value == "C"]
    n_cut = len(m.crease_chains[cut[0]]) - 1
    boundary = m.edge_faces[:, 1] < 0
    # Both lips of the slit are boundary edges, and the sheet stays one piece.
    assert boundary.sum() == sum(len(m.crease_chains[c.id]) - 1
                                 for c in p.creases if c.assignment.value == "B") + 2 * n_cut
    inner = ~boundary
    nf = len(m.faces)
    adj = coo_matrix((np.ones(inner.sum()), (m.edge_faces[inner, 0], m.edge_faces[inner, 1])),
                     shape=(nf, nf))
    assert connected_components(adj, directed=False)[0] == 1
    # The slit's tip stays joined: one copy of it, two of every other slit vertex.
    chain = p.creases[cut[0]].vertices
    flat = m.vertices[:, :2]
    n_at = [int((np.linalg.norm(flat - p.vertices[v], axis=1) < 1e-9).sum()) for v in chain]
    assert sorted(n_at)[0] == 1 and sorted(n_at)[-1] == 2


@pytest.mark.parametrize("suffix", [".ply", ".obj", ".fold"])
def test_export_round_trip(tmp_path, suffix):
    p = load_pattern("builtin:curved-crease")
    m = mesh_pattern(p)
    out = tmp_path / f"m{suffix}"
    export_mesh(m, out)
    if suffix == ".fold":
        back = load_pattern(out)
        counts = back.counts_by_assignment()
        assert counts["V"] == 1 and counts["B"] == 4  # panel edges come back as F
        assert back.area == pytest.approx(p.area, rel=1e-9)
        (v,) = [c for c in back.creases if c.assignment.value == "V"]
        assert len(v.vertices) == len(m.crease_chains[[c.id for c in p.creases
                                                       if c.assignment.value == "V"][0]])
    else:
        tm = trimesh.load(out, process=False)
        assert len(tm.faces) == len(m.faces)
        assert tm.area == pytest.approx(p.area, rel=1e-9)
