"""Actuation points beyond the creases (panels, boundary) and the candidate caps."""
from __future__ import annotations

import numpy as np
import pytest

from stringfold.planner import load_pattern
from stringfold.planner.errors import PatternError
from stringfold.planner.mesh.meshing import mesh_pattern
from stringfold.planner.strings.candidates import candidate_strings
from stringfold.planner.strings.points import actuation_points, parse_sampling_spec
from stringfold.planner.strings.sheet_points import boundary_distance, crease_distance


@pytest.fixture(scope="module")
def mesh():
    return mesh_pattern(load_pattern("builtin:curved-pleat", epsilon=8.0), 8.0)


def test_panel_points_keep_the_hole_margin_from_creases_and_edge(mesh):
    pts = actuation_points(mesh, "midpoints,panels:20,margin:6")
    panel = np.array([k == "panel" for k in pts.kind])
    assert panel.sum() >= 10
    xy = pts.position[panel]
    assert crease_distance(mesh, xy).min() >= 6 - 1e-9
    assert boundary_distance(mesh, xy).min() >= 6 - 1e-9
    assert (pts.crease[panel] == -1).all()
    # the crease points are all still there
    crease_only = actuation_points(mesh, "midpoints")
    assert set(crease_only.vertex) <= set(pts.vertex)
    # spread: no two panel points closer than half the spacing
    d = np.linalg.norm(xy[:, None] - xy[None], axis=2) + np.eye(len(xy)) * 1e9
    assert d.min() > 10


def test_boundary_points_lie_on_the_edge_away_from_crease_points(mesh):
    pts = actuation_points(mesh, "midpoints,boundary:25,margin:5")
    on = np.array([k == "boundary" for k in pts.kind])
    assert on.sum() >= 8
    assert boundary_distance(mesh, pts.position[on]).max() < 1e-6
    others = pts.position[~on]
    gap = np.linalg.norm(pts.position[on][:, None] - others[None], axis=2).min()
    assert gap >= 5 - 1e-9


@pytest.mark.parametrize("spec", ["midpoints,panel:20", "midpoints,panels:0", "midpoints,panels:x",
                                  "midpoints,panels:10,panels:20", "sideways,panels:10"])
def test_bad_sampling_spec_names_the_part(spec):
    with pytest.raises(PatternError) as e:
        parse_sampling_spec(spec)
    assert "--sampling" in str(e.value)


def test_candidate_caps_count_each_rule_and_keep_the_most_shortened(mesh):
    pts = actuation_points(mesh, "midpoints,panels:20")
    # a synthetic motion: the sheet's right half lifts (a fold along x = centre)
    V0 = mesh.vertices
    cx = V0[:, 0].mean()
    poses = []
    for a in np.radians([0, 30, 60]):
        V = V0.copy()
        right = V0[:, 0] > cx
        r = V0[right, 0] - cx
        V[right, 0] = cx + r * np.cos(a)
        V[right, 2] = r * np.sin(a)
        poses.append(V)
    poses = np.array(poses)
    free = candidate_strings(pts, mesh, poses, 10.0, "front", max_length=np.inf)
    capped = candidate_strings(pts, mesh, poses, 10.0, "front", max_length=120.0, max_count=20)
    c = capped.counts()
    assert c["after_pruning"] == 20 and capped.kept.sum() == 20
    assert c["too_long"] > 0 and c["over_cap"] > 0
    assert (c["before_pruning"] == c["after_pruning"] + c["too_short"] + c["too_long"]
            + c["wrong_side"] + c["cuts_sheet"] + c["over_cap"])
    kept = np.flatnonzero(capped.kept)
    cut = np.flatnonzero(capped.over_cap)

    def shortening(idx):
        flat = np.linalg.norm(pts.position[capped.a[idx]] - pts.position[capped.b[idx]], axis=1)
        fin = np.linalg.norm(poses[-1][pts.vertex[capped.a[idx]]] - poses[-1][pts.vertex[capped.b[idx]]], axis=1)
        return 1 - fin / flat

    assert shortening(kept).min() >= shortening(cut).max() - 1e-12
    assert free.kept.sum() > capped.kept.sum()


def test_tension_only_fit_sees_a_target_that_needs_a_push():
    from stringfold.planner.plan.diagnosis import tension_only_fit

    rng = np.random.default_rng(0)
    X = rng.normal(size=(50, 4))  # four modes
    pull_target = X @ np.array([1.0, 0.5, 0.0, 0.2])
    push_target = X @ np.array([1.0, -2.0, 0.0, 0.0])  # needs a negative weight
    for target, needs in ((pull_target, False), (push_target, True)):
        G = (X.T @ X)[None]
        b = (X.T @ target)[None]
        c = np.array([target @ target])
        pull, free = tension_only_fit(G, b, c)
        assert free < 1e-9
        assert bool(pull > 0.05) is needs


def test_creases_folding_away_from_the_threads_are_named_with_the_other_side_to_try():
    from stringfold.planner.plan.diagnosis import Diagnosis, far_side_creases

    lagging = [{"crease": "C14", "assignment": "M", "target_deg": -88.0, "simulated_deg": 28.0},
               {"crease": "C13", "assignment": "V", "target_deg": 59.0, "simulated_deg": -7.0}]
    assert far_side_creases(lagging, "front") == ["C14"]
    assert far_side_creases(lagging, "back") == ["C13"]
    words = Diagnosis(1.0, 0.116, lagging, far_side_creases=["C14"], side="front").words()
    assert "C14 are mountains, which threads on the front side cannot span" in words


def test_unspanned_creases_are_the_ones_no_string_crosses(mesh):
    from stringfold.planner.plan.diagnosis import unspanned_creases

    pts = actuation_points(mesh, "midpoints,panels:20")
    panel = np.flatnonzero(np.array([k == "panel" for k in pts.kind]))
    folding = [c.id for c in mesh.pattern.creases if c.assignment.folds]
    # one string between the two panel points farthest apart in x crosses every pleat
    xs = pts.position[panel, 0]
    wide = np.array([[panel[xs.argmin()], panel[xs.argmax()]]])
    assert unspanned_creases(mesh, pts.position, wide, pts.vertex) == []
    # two nearby panel points in one panel span nothing
    d = np.linalg.norm(pts.position[panel][:, None] - pts.position[panel][None], axis=2)
    d[np.diag_indices_from(d)] = np.inf
    i, j = np.unravel_index(d.argmin(), d.shape)
    near = np.array([[panel[i], panel[j]]])
    assert sorted(unspanned_creases(mesh, pts.position, near, pts.vertex)) == sorted(folding)


def test_many_points_are_pruned_in_bounded_batches_and_pre_capped(mesh, monkeypatch):
    """Hundreds of points (a pattern of many creases): the pairs the motion shortens least
    are cut by the cap before the costly pruning, and the cut test runs in batches; the
    kept strings are the same as without batches."""
    import stringfold.planner.strings.candidates as cand

    pts = actuation_points(mesh, "midpoints,panels:12,boundary:10")
    V0 = mesh.vertices
    cx = V0[:, 0].mean()
    poses = []
    for ang in np.radians([0, 40]):
        V = V0.copy()
        right = V0[:, 0] > cx
        r = V0[right, 0] - cx
        V[right, 0] = cx + r * np.cos(ang)
        V[right, 2] = r * np.sin(ang)
        poses.append(V)
    poses = np.array(poses)
    whole = candidate_strings(pts, mesh, poses, 10.0, "front", max_count=30)
    monkeypatch.setattr(cand, "SAMPLES_PER_BATCH", 500)
    batched = candidate_strings(pts, mesh, poses, 10.0, "front", max_count=30)
    assert np.array_equal(whole.kept, batched.kept)
    c = whole.counts()
    live = c["before_pruning"] - c["too_short"] - c["too_long"]
    assert live > cand.PRE_CAP_FACTOR * 30  # the pre-cap acted
    # only PRE_CAP_FACTOR x the cap went through the side and cut tests
    assert c["wrong_side"] + c["cuts_sheet"] + c["after_pruning"] <= cand.PRE_CAP_FACTOR * 30
    assert c["over_cap"] >= live - cand.PRE_CAP_FACTOR * 30
    assert c["after_pruning"] == 30
