"""Loops and the string-driven sheet (issue 5, first part)."""
from __future__ import annotations

import numpy as np
import pytest

from stringfold.planner import load_pattern
from stringfold.planner.plan.loops import loop_lengths, place_anchor, trace_loops
from stringfold.planner.mesh.meshing import mesh_pattern
from stringfold.planner import hausdorff_rel
from stringfold.planner.plan.simulation import SimSettings, ThreadTerm, sim_model, simulate
from stringfold.planner.sim.primo import RigidState
from stringfold.planner.sim.terms import EnergyTerm


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_loops_use_every_string_exactly_once(seed):
    pairs = np.array([[0, 1], [1, 2], [2, 0], [2, 3], [3, 4], [1, 4], [5, 6]])
    loops = trace_loops(pairs, seed=seed)
    used = sorted(k for lp in loops for k in lp.strings)
    assert used == list(range(len(pairs)))
    for lp in loops:  # consecutive points are joined by the loop's strings, in order
        for (p, q), k in zip(zip(lp.points, lp.points[1:]), lp.strings):
            assert sorted((p, q)) == sorted(pairs[k].tolist())
    assert trace_loops(pairs, seed=seed)[0].points == loops[0].points  # seeded


def test_loop_length_counts_anchor_legs_of_open_loops():
    pairs = np.array([[0, 1], [1, 2]])
    (lp,) = trace_loops(pairs)
    V = np.array([[0, 0, 0], [3, 0, 0], [3, 4, 0]], float)
    anchor = np.array([0, 0, 10.0])
    expected = 3 + 4 + np.linalg.norm(V[lp.points[0]] - anchor) + np.linalg.norm(V[lp.points[-1]] - anchor)
    assert loop_lengths([lp], np.arange(3), V, anchor)[0] == pytest.approx(expected)
    top = place_anchor(V, np.tile([0, 0, 1.0], (3, 1)), 10.0)
    assert top[2] == pytest.approx(5.0)


@pytest.fixture(scope="module")
def sheet():
    mesh = mesh_pattern(load_pattern("builtin:straight-crease?width=100&height=60", epsilon=10.0), 10.0)
    return mesh


def _vertex_near(mesh, xy):
    return int(np.argmin(np.linalg.norm(mesh.vertices[:, :2] - xy, axis=1)))


def test_threads_pull_only_in_tension_and_props_only_push(sheet):
    model, _ = sim_model(sheet, SimSettings())
    a, b = _vertex_near(sheet, [10, 30]), _vertex_near(sheet, [90, 30])
    st = RigidState.identity(len(sheet.faces))
    pull = ThreadTerm(model, [[(a, b)]], np.zeros(3), 10.0, 1.0)
    L = pull.lengths(st)[0]
    pull.target = np.array([L + 5])  # slack: no force
    lin = pull.linearise(st)
    assert isinstance(pull, EnergyTerm)
    assert pull.energy(st) == 0 and not lin.grad.any() and lin.low_rank[0].shape[0] == 0
    pull.target = np.array([L - 5])  # taut: pulls, capped beyond 1 mm of excess
    assert pull.energy(st) == pytest.approx(10.0 * (1 + 2 * 1 * 4))
    prop = ThreadTerm(model, [[(a, b)]], np.zeros(3), 10.0, 1.0, "compression")
    prop.target = np.array([L - 5])
    assert prop.energy(st) == 0
    prop.target = np.array([L + 0.5])
    assert prop.energy(st) == pytest.approx(10.0 * 0.25)


def test_a_string_across_the_crease_folds_the_precreased_sheet(sheet):
    """Shortening one string across the crease folds the sheet the crease's way."""
    a, b = _vertex_near(sheet, [10, 30]), _vertex_near(sheet, [90, 30])
    model, _ = sim_model(sheet, SimSettings())
    L0 = float(np.linalg.norm(sheet.vertices[a] - sheet.vertices[b]))
    ts = np.linspace(0.1, 1.0, 10)
    lengths = (L0 * (1 - 0.3 * ts))[:, None]  # to 70% of the flat length
    sim = simulate(sheet, [[(a, b)]], np.zeros(3), ts, lengths, SimSettings(contact=False))
    assert np.abs(sim.loop_lengths[:, 0] - lengths[:, 0]).max() < 0.02 * L0
    V = sim.vertices[-1]
    crease = sheet.edge_crease == next(c.id for c in sheet.pattern.creases if c.assignment.value == "V")
    cz = V[np.unique(sheet.edges[crease]), 2].mean()
    far = np.abs(sheet.vertices[:, 0] - 50) > 30
    assert (V[far, 2] > cz).all()  # a valley: both halves rise towards +z
    assert sim.max_rel_edge_change.max() < 0.01


def test_hausdorff_is_rigid_invariant_and_relative():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(200, 3))
    th = 0.7
    R = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]])
    assert hausdorff_rel(X, X @ R.T + [5, -2, 1], 10.0) < 1e-9
    Y = X.copy()
    Y[0] += [0, 0, 3.0]
    assert 0.1 < hausdorff_rel(X, Y, 10.0) < 0.3
