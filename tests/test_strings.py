"""String planning: modes, candidates, sparse selection, the strings command."""
from __future__ import annotations

import json

import numpy as np
import pytest

from stringfold.planner import load_pattern
from stringfold.planner.strings.modes import compute_modes, rigid_basis, vertex_masses
from stringfold.planner.strings.points import actuation_points
from stringfold.planner.strings.candidates import candidate_strings
from stringfold.planner.cli import main
from stringfold.planner.motion.folding import FoldSettings, crease_drive, default_pin_face, build_model, fold_motion
from stringfold.planner.mesh.meshing import mesh_pattern
from stringfold.planner.sim.primo import RigidState
from stringfold.planner.sim.solver import SparseSPDSolver
from stringfold.planner.strings.paper_relaxation import solve_paper
from stringfold.planner.strings.selection import SelectionProblem, solve_many, solve_ours
from stringfold.planner.plan.simulation import ThreadTerm
from stringfold.planner.sim.string_lengths import length_jacobians, vertex_velocity_matrix


@pytest.fixture(scope="module")
def pleat():
    """The built-in curved pleat, coarse, folded to 60 degrees."""
    p = load_pattern("builtin:curved-pleat?pleats=3", epsilon=10.0)
    mesh = mesh_pattern(p, 10.0)
    motion = fold_motion(mesh, FoldSettings(max_angle_deg=60, poses=21))
    points = actuation_points(mesh, "midpoints")
    cands = candidate_strings(points, mesh, motion.vertices, 0.05 * p.diagonal)
    kept = np.flatnonzero(cands.kept)
    va, vb = points.vertex[cands.a[kept]], points.vertex[cands.b[kept]]
    return mesh, motion, points, cands, va, vb


def _unit_modulo_rigid(X, P, mass):
    m3 = np.repeat(mass, 3)
    Q = rigid_basis(P, mass)
    X = X - Q @ (Q.T @ (m3 * X))
    return X / np.sqrt(np.sum(m3 * X * X))


def test_mode_matches_the_nonlinear_response_to_a_small_shortening():
    mesh = mesh_pattern(load_pattern("builtin:curved-crease?angle=50", epsilon=12.0), 12.0)
    s = FoldSettings()
    model, mean_edge = build_model(mesh, s)
    target, _, _ = crease_drive(mesh, model, s)
    model.alpha = target
    pin = default_pin_face(mesh)
    state = RigidState.identity(len(mesh.faces))
    for deg in range(1, 51):
        model.alpha = np.sign(target) * np.radians(deg)
        state = model.gauss_newton_step(state, pin).state
    for _ in range(200):  # an equilibrium to linearise at
        res = model.gauss_newton_step(state, pin)
        state = res.state
        if res.step < 1e-12:
            break
    # A string across the crease, from boundary vertex to boundary vertex.
    V0 = model.vertex_positions(state)
    xy = mesh.vertices[:, :2]
    a = int(np.argmin(np.linalg.norm(xy - [20, 75], axis=1)))
    b = int(np.argmin(np.linalg.norm(xy - [130, 75], axis=1)))
    # Linear mode: H^-1 J^T.
    H, _ = model.system(state)
    keep = np.ones(H.shape[0], bool)
    keep[6 * pin : 6 * pin + 6] = False
    Vm = vertex_velocity_matrix(model, state)
    length, J = length_jacobians(model, state, np.array([a]), np.array([b]), Vm)
    u = np.zeros(H.shape[0])
    u[keep] = SparseSPDSolver(H[keep][:, keep], model.dof_order(pin)).solve(-J[:, keep].toarray().ravel())
    mass = vertex_masses(mesh)
    mode = _unit_modulo_rigid(Vm @ u, V0, mass)
    # Nonlinear: shorten the string by 0.05% with a stiff length term, re-solve.
    delta = 5e-4 * length[0]
    term = ThreadTerm(model, [[(a, b)]], np.zeros(3), stiffness=1e3 * model.W[:, 0, 0].mean(),
                      cap=1e12)
    term.target = np.array([length[0] - delta])
    moved = state
    for _ in range(100):
        res = model.gauss_newton_step(moved, pin, (term,))
        moved = res.state
        if res.step < 1e-13:
            break
    assert term.lengths(moved)[0] < length[0] - 0.5 * delta
    fd = _unit_modulo_rigid((model.vertex_positions(moved) - V0).ravel(), V0, mass)
    cos = float(np.sum(np.repeat(mass, 3) * mode * fd))
    assert cos > 0.99, cos


def test_pruning_counts_and_side(pleat):
    mesh, motion, points, cands, va, vb = pleat
    counts = cands.counts()
    assert counts["before_pruning"] == len(points) * (len(points) - 1) // 2
    assert 0 < counts["after_pruning"] < counts["before_pruning"]
    assert counts["side"] in ("front", "back")
    # Kept strings never pass through the sheet at the sampled poses.
    from stringfold.planner.strings.candidates import _segments_hit_faces

    tol = mesh.edge_lengths().mean()
    for V in motion.vertices[1:]:
        assert not _segments_hit_faces(V[va], V[vb], V, mesh.faces, va, vb, tol, tol).any()


def test_modes_from_one_factorisation_per_time(pleat):
    mesh, motion, points, cands, va, vb = pleat
    modes = compute_modes(mesh, motion, np.array([0.25, 0.5, 0.75]), va, vb)
    assert modes.G.shape == (3, len(va), len(va))
    assert np.allclose(np.einsum("jii->ji", modes.G)[:, modes.valid], 1.0)
    assert np.allclose(modes.c, 1.0)
    # Gram matrices are symmetric positive semi-definite.
    for G in modes.G:
        assert np.allclose(G, G.T) and np.linalg.eigvalsh(G).min() > -1e-9


def planted(pleat, pair=(0, 1), w=(0.7, 0.4)):
    mesh, motion, points, cands, va, vb = pleat
    modes = compute_modes(mesh, motion, np.array([0.3, 0.6]), va, vb, keep_fields=True)
    mass3 = np.repeat(vertex_masses(mesh), 3)
    G, b, c = modes.G.copy(), np.zeros_like(modes.bvec), np.zeros(2)
    for j, X in enumerate(modes.fields):
        target = w[0] * X[:, pair[0]] + w[1] * X[:, pair[1]]
        b[j] = X.T @ (mass3 * target)
        c[j] = target @ (mass3 * target)
    return SelectionProblem(G, b, c, omega=0.01)


def test_planted_pair_is_recovered_exactly(pleat):
    problem = planted(pleat)
    sol = solve_ours(problem)
    assert sol.groups == [0, 1]
    assert np.allclose(sol.weights, [[0.7, 0.4], [0.7, 0.4]], atol=1e-6)
    assert sol.residual_per_time.max() < 1e-9
    assert sol.gap < 1e-6  # supports of two strings are enumerated exactly


def test_weights_are_never_negative_and_ours_never_worse_than_paper(pleat):
    mesh, motion, points, cands, va, vb = pleat
    modes = compute_modes(mesh, motion, np.array([0.25, 0.5, 0.75]), va, vb)
    for omega in (0.05, 0.1, 0.3):
        ours = solve_ours(SelectionProblem(modes.G, modes.bvec, modes.c, omega))
        paper = solve_paper(SelectionProblem(modes.G, modes.bvec, modes.c, omega))
        assert (ours.weights >= 0).all() and (paper.weights >= 0).all()
        assert ours.objective <= paper.objective + 1e-9
        assert ours.lower_bound <= ours.objective + 1e-12


def test_successive_solutions_are_disjoint(pleat):
    mesh, motion, points, cands, va, vb = pleat
    modes = compute_modes(mesh, motion, np.array([0.25, 0.5, 0.75]), va, vb)
    sols = solve_many(SelectionProblem(modes.G, modes.bvec, modes.c, 0.1), 3)
    assert len(sols) >= 2
    seen: set[int] = set()
    for s in sols:
        assert not (set(s.strings.tolist()) & seen)
        seen |= set(s.strings.tolist())


def test_warm_started_nnls_finds_the_same_minimiser():
    """The selection warm-starts every refit from a support one group smaller; the answer
    must be the cold start's (the KKT conditions hold at both)."""
    from stringfold.planner.strings.selection import nnls_gram

    rng = np.random.default_rng(3)
    for _ in range(50):
        n = int(rng.integers(2, 12))
        A = rng.normal(size=(20, n))
        G, b = A.T @ A, A.T @ rng.normal(size=20)
        cold = nnls_gram(G, b)
        parent = nnls_gram(G[:-1, :-1], b[:-1])
        warm = nnls_gram(G, b, x0=np.r_[parent, 0.0])
        assert np.allclose(warm, cold, atol=1e-9) and (warm >= 0).all()
        w = b - G @ warm  # KKT: no gain on the zero entries, none left on the positive ones
        assert (w[warm == 0] <= 1e-8).all() and np.allclose(w[warm > 0], 0, atol=1e-8)


def test_selection_is_the_same_on_a_slow_host(pleat, monkeypatch):
    """The search and its certificate count work, not seconds: a host where every clock
    read is 5 s later (a machine busy with other work) gets the same strings and bound."""
    import stringfold.planner.strings.selection as selection

    mesh, motion, points, cands, va, vb = pleat
    modes = compute_modes(mesh, motion, np.array([0.25, 0.5, 0.75]), va, vb)

    def solve():
        return solve_many(SelectionProblem(modes.G, modes.bvec, modes.c, 0.02), 3)

    quick = solve()
    clock = iter(range(0, 10**9, 5))
    monkeypatch.setattr(selection.time, "perf_counter", lambda: float(next(clock)))
    slow = solve()
    assert [s.groups for s in slow] == [s.groups for s in quick]
    assert [s.lower_bound for s in slow] == [s.lower_bound for s in quick]


def test_strings_command_writes_json_and_svg(tmp_path):
    out = tmp_path / "s"
    code = main(["strings", "builtin:curved-pleat?pleats=3", "-o", str(out), "--edge-length", "10",
                 "--max-angle", "60", "--solutions", "2"])
    assert code == 0
    doc = json.loads((out / "strings.json").read_text())
    assert doc["schema"] == "stringfold.strings/1"
    assert doc["candidates"]["before_pruning"] >= doc["candidates"]["after_pruning"] > 0
    assert 1 <= len(doc["solutions"]) <= 2
    names = [s["name"] for sol in doc["solutions"] for s in sol["strings"]]
    assert names[:3] == ["a", "b", "c"][: len(names[:3])] and len(set(names)) == len(names)
    for sol in doc["solutions"]:
        assert {"strings", "objective", "gap", "seconds", "solver"} <= set(sol)
        for s in sol["strings"]:
            assert len(s["u"]) == 2 and len(s["v"]) == 2 and min(s["weights"]) >= 0
    svg = (out / "strings.svg").read_text()
    assert svg.lstrip().startswith("<?xml") and "<svg" in svg


def test_symmetry_detection():
    from stringfold.planner.strings.symmetry import detect_symmetries

    names = {s.name for s in detect_symmetries(load_pattern("builtin:curved-pleat"))}
    assert names == {"rotation 180"}  # like Mitani's wavy pleats: no mirror
    straight = {s.name for s in detect_symmetries(load_pattern("builtin:straight-crease"))}
    assert straight == {"rotation 180", "mirror horizontal axis", "mirror vertical axis"}
    curved = {s.name for s in detect_symmetries(load_pattern("builtin:curved-crease"))}
    assert curved == {"mirror horizontal axis"}


def test_wavy_pleats_have_the_half_turn(shared_patterns):
    from stringfold.planner.strings.symmetry import detect_symmetries

    p = load_pattern(shared_patterns / "origamisimulator" / "Curved_wavy_pleats.svg")
    assert {s.name for s in detect_symmetries(p)} == {"rotation 180"}


def test_symmetric_pattern_gives_a_symmetric_solution(pleat):
    from stringfold.planner.strings.symmetry import detect_symmetries, string_groups

    mesh, motion, points, cands, va, vb = pleat
    kept = np.flatnonzero(cands.kept)
    pairs = np.stack([cands.a[kept], cands.b[kept]], axis=1)
    syms = detect_symmetries(mesh.pattern)
    assert syms
    tol = 0.005 * mesh.pattern.diagonal
    groups = string_groups(syms, points.position, pairs, tol)
    assert sorted(np.concatenate(groups).tolist()) == list(range(len(pairs)))
    assert any(len(g) > 1 for g in groups)
    modes = compute_modes(mesh, motion, np.array([0.25, 0.5, 0.75]), va, vb)
    sol = solve_ours(SelectionProblem(modes.G, modes.bvec, modes.c, 0.1, groups))
    chosen = {tuple(sorted(pairs[i])) for i in sol.strings}
    assert chosen
    from scipy.spatial import cKDTree

    for sym in syms:
        _, image = cKDTree(points.position).query(sym.apply(points.position))
        mapped = {tuple(sorted((int(image[a]), int(image[b])))) for a, b in chosen}
        # every image that is a candidate at all is chosen too
        candidates = {tuple(sorted(p)) for p in pairs.tolist()}
        assert (mapped & candidates) <= chosen
