"""Anchor strings: a point of the sheet tied to a fixed hole (issue 14 item 2)."""
from __future__ import annotations

import numpy as np
import pytest

from stringfold.planner import load_pattern
from stringfold.planner.errors import PatternError
from stringfold.planner.mesh.meshing import mesh_pattern
from stringfold.planner.motion.folding import FoldSettings, build_model
from stringfold.planner.plan.simulation import SimSettings, StringDrivenSheet
from stringfold.planner.sim.primo import RigidState, helical_update
from stringfold.planner.sim.string_lengths import length_jacobians
from stringfold.planner.strings.anchors import parse_anchors, place_anchors
from stringfold.planner.strings.candidates import candidate_strings
from stringfold.planner.strings.points import actuation_points


@pytest.fixture(scope="module")
def mesh():
    return mesh_pattern(load_pattern("builtin:curved-pleat", epsilon=10.0), 10.0)


def test_anchor_length_jacobian_matches_finite_differences(mesh):
    model, _ = build_model(mesh, FoldSettings())
    rng = np.random.default_rng(1)
    state = helical_update(RigidState.identity(len(mesh.faces)), 0.02 * rng.normal(size=(len(mesh.faces), 6)))
    n = len(mesh.vertices)
    holes = np.array([[50.0, 40.0, -80.0], [120.0, 90.0, -60.0]])
    a = np.array([3, 17, 40])
    b = np.array([n + 0, 25, n + 1])  # two anchor strings and one between points
    L, J = length_jacobians(model, state, a, b, anchors=holes)
    P = model.vertex_positions(state)
    assert np.isclose(L[0], np.linalg.norm(P[3] - holes[0]))
    assert np.isclose(L[1], np.linalg.norm(P[17] - P[25]))
    u = 1e-6 * rng.normal(size=(len(mesh.faces), 6))
    L2, _ = length_jacobians(model, helical_update(state, u), a, b, anchors=holes)
    assert np.allclose(L2 - L, J @ u.ravel(), rtol=1e-3, atol=1e-12)


def test_a_thread_to_a_hole_pulls_its_point_towards_the_hole(mesh):
    n = len(mesh.vertices)
    corner = int(np.argmax(mesh.vertices[:, 0] + mesh.vertices[:, 1]))
    hole = mesh.vertices[corner] + np.array([0.0, 0.0, 60.0])
    sheet = StringDrivenSheet(mesh, [[(corner, n)]], hole[None], SimSettings())
    start = np.linalg.norm(mesh.vertices[corner] - hole)
    for target in np.linspace(start, start - 20.0, 6)[1:]:
        sheet.pull(np.array([target]), iterations=6)
    V = sheet.vertices
    assert np.linalg.norm(V[corner] - hole) < start - 15.0  # the corner rose towards it
    assert V[corner, 2] > 15.0


def test_grid_holes_lie_below_each_points_final_position_and_prune(mesh):
    pts = actuation_points(mesh, "midpoints")
    V0 = mesh.vertices
    cx = V0[:, 0].mean()
    poses = []
    for ang in np.radians([0, 30, 60]):
        V = V0.copy()
        right = V0[:, 0] > cx
        r = V0[right, 0] - cx
        V[right, 0] = cx + r * np.cos(ang)
        V[right, 2] = r * np.sin(ang)
        poses.append(V)
    poses = np.array(poses)
    c = candidate_strings(pts, mesh, poses, 10.0, "front", anchors="grid:30")
    counts = c.counts()
    assert counts["anchor_strings"] == len(pts)
    holes = c.anchors.position
    assert len(holes) >= 2 and c.anchors.mode == "grid"
    anchored = np.flatnonzero(c.anchor)
    assert (c.b[anchored] >= len(pts)).all() and (c.b[~c.anchor] < len(pts)).all()
    # each point's hole is the nearest grid hole to it on the plate
    for k in anchored:
        p = poses[-1][pts.vertex[c.a[k]]]
        d = np.linalg.norm(holes - p, axis=1)
        assert d[c.b[k] - len(pts)] <= d.min() + 30.0
    off, _ = place_anchors("none", holes[0], np.array([0, 0, 1.0]), poses[-1][pts.vertex])
    assert len(off) == 0


@pytest.mark.parametrize("spec", ["grid", "grid:0", "grid:-3", "below:4", "plate"])
def test_bad_anchor_spec_is_refused(spec):
    with pytest.raises(PatternError) as e:
        parse_anchors(spec)
    assert "--anchors" in str(e.value)
