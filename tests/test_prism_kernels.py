"""The compiled kernels (numba) against the numpy code they replace: the prism model's
energy, gradient, Gauss-Newton blocks and helical update, and the face pairs of the
contact queries. A motion that used them must be the motion the formulas define, so
they agree to rounding (and the pair search exactly)."""
from __future__ import annotations

import os

import numpy as np
import pytest

from stringfold.planner import load_pattern
from stringfold.planner.mesh.meshing import mesh_pattern
from stringfold.planner.sim import collision, jit, screws
from stringfold.planner.sim.primo import PrismModel, RigidState, helical_update

pytestmark = pytest.mark.skipif(bool(os.environ.get("STRINGFOLD_NO_NUMBA")),
                                reason="STRINGFOLD_NO_NUMBA: the numpy code runs alone")


def test_the_kernels_are_installed():
    """numba is a dependency: a motion without the kernels runs 5-10x slower."""
    assert jit.kernels("prism_kernels") is not None
    assert jit.kernels("collision_kernels") is not None


def _folded_model():
    m = mesh_pattern(load_pattern("builtin:curved-pleat", epsilon=6.0), 6.0)
    model = PrismModel(m.vertices, m.faces, m.edges, m.edge_faces,
                       height=0.1 * m.edge_lengths().mean(), bend=1.0, lam=0.1)
    rng = np.random.default_rng(7)
    model.alpha = rng.uniform(-1.5, 1.5, len(model.fi))
    u = 0.2 * rng.normal(size=(model.n_faces, 6))
    u[::5, :3] = 0.0  # pure translations: the first-order branch of the update
    return model, u


def _numpy(monkeypatch):
    monkeypatch.setattr(screws, "compiled", lambda: None)


def test_helical_update_matches_numpy(monkeypatch):
    model, u = _folded_model()
    start = helical_update(RigidState.identity(model.n_faces), u)
    fast = helical_update(start, -0.7 * u[::-1], 0.5)
    _numpy(monkeypatch)
    ref_start = helical_update(RigidState.identity(model.n_faces), u)
    ref = helical_update(ref_start, -0.7 * u[::-1], 0.5)
    np.testing.assert_allclose(start.R, ref_start.R, rtol=0, atol=1e-14)
    np.testing.assert_allclose(fast.R, ref.R, rtol=0, atol=1e-14)
    np.testing.assert_allclose(fast.t, ref.t, rtol=0, atol=1e-12 * np.abs(ref.t).max())
    # still rotations
    np.testing.assert_allclose(fast.R @ fast.R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), fast.R.shape),
                               atol=1e-12)


def test_energy_gradient_and_blocks_match_numpy(monkeypatch):
    model, u = _folded_model()
    state = helical_update(RigidState.identity(model.n_faces), u)
    vals, grad = model.system_values(state)
    energy = model.energy(RigidState(state.R.copy(), state.t.copy()))
    gradient = model.gradient(state)
    _numpy(monkeypatch)
    other = RigidState(state.R.copy(), state.t.copy())  # (no cached values)
    ref_vals, ref_grad = model.system_values(other)
    ref_energy = model.energy(RigidState(state.R.copy(), state.t.copy()))
    assert energy == pytest.approx(ref_energy, rel=1e-12)
    scale = np.abs(ref_vals).max()
    np.testing.assert_allclose(vals, ref_vals, rtol=0, atol=1e-13 * scale)
    np.testing.assert_allclose(grad, ref_grad, rtol=0, atol=1e-13 * np.abs(ref_grad).max())
    np.testing.assert_allclose(gradient, ref_grad, rtol=0, atol=1e-13 * np.abs(ref_grad).max())


def test_fold_angles_match_numpy(monkeypatch):
    model, u = _folded_model()
    state = helical_update(RigidState.identity(model.n_faces), 3.0 * u)  # beyond +-90 deg too
    fast = model.fold_angles(state)
    _numpy(monkeypatch)
    ref = model.fold_angles(state)
    assert np.abs(ref).max() > 2.0
    np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-13)


def _pair_set(i, j):
    assert np.all(i < j)
    pairs = set(zip(i.tolist(), j.tolist()))
    assert len(pairs) == len(i), "a pair found twice"
    return pairs


@pytest.mark.parametrize("case", ["sheet", "flat", "big faces", "coincident", "one"])
def test_overlapping_pairs_match_the_kd_trees(monkeypatch, case):
    rng = np.random.default_rng(11)
    n = {"one": 1, "coincident": 40}.get(case, 3000)
    centre = rng.uniform(0.0, 80.0, (n, 3))
    radius = rng.uniform(0.4, 1.6, n)
    margin = 0.3
    if case == "sheet":
        centre[:, 2] = 5.0 * np.sin(centre[:, 0] / 6.0)
    elif case == "flat":
        centre[:, 2] = 0.0
        margin = 0.0
    elif case == "big faces":  # a few faces 30x the others (grid cells sized by the rest)
        radius[:7] = 35.0
    elif case == "coincident":  # zero-size faces on top of each other meet
        centre[20:] = centre[:20]
        radius[:] = 0.0
        margin = 0.0
    fast = collision.overlapping_faces(centre, radius, margin)
    monkeypatch.setattr(collision, "kernels", lambda name: None)
    ref = collision.overlapping_faces(centre, radius, margin)
    assert _pair_set(*fast) == _pair_set(*ref)
    if case == "coincident":
        assert len(fast[0]) == 20
    if case in ("sheet", "big faces"):
        assert len(fast[0]) > n  # (a search that found nothing would pass too)


def test_penetration_verdicts_match_numpy(monkeypatch):
    """Pair by pair: every candidate pair of a noisy pleated sheet, alone, gets the same
    verdict from the kernel as from face_pair_crossings (with and without the fan
    certificate); the poses do have crossings."""
    from stringfold.planner.sim.fans import FanCertificate

    mesh = mesh_pattern(load_pattern("builtin:curved-pleat", epsilon=8.0), 8.0)
    compiled = jit.kernels("collision_kernels")
    rng = np.random.default_rng(5)
    ids = collision.coincident_ids(mesh.vertices, 1e-9)
    fid = ids[mesh.faces]
    fans = FanCertificate(mesh.faces, len(mesh.vertices), ids)
    crossing = 0
    for noise in (0.0, 1.0, 3.0):
        V = mesh.vertices.copy()
        V[:, 2] = 6.0 * np.sin(V[:, 0] / 7.0)
        V += noise * rng.normal(size=V.shape)
        p, centre, radius = collision.face_geometry(V, mesh.faces)
        planes = collision.face_planes(p)
        fa, fb = collision.overlapping_faces(centre, radius)
        for certified in (None, fans.flat(V, planes[0])):
            hit = collision.face_pair_crossings(V, mesh.faces, p, fa, fb, ids, planes, certified)
            assert compiled.any_crossing(V, mesh.faces, fid, p, *planes, fa, fb, certified) == bool(len(hit[2]))
            # pair by pair: a few hundred of them, and every pair with a crossing
            crossed = np.zeros(len(fa), bool)
            for k in np.unique(np.r_[rng.choice(len(fa), 300), np.flatnonzero(
                    np.isin(fa, hit[2]) | np.isin(fb, hit[2]))]):
                one = collision.face_pair_crossings(V, mesh.faces, p, fa[k:k + 1], fb[k:k + 1], ids,
                                                    planes, certified)
                got = compiled.any_crossing(V, mesh.faces, fid, p, *planes, fa[k:k + 1], fb[k:k + 1],
                                            certified)
                assert got == bool(len(one[2])), (noise, k)
                crossed[k] = got
            crossing += int(crossed.sum())
    assert crossing > 0


@pytest.mark.parametrize("fold_over", [False, True])
def test_vertex_face_pairs_match_the_kd_trees(monkeypatch, fold_over):
    """The barrier's (vertex, face) pairs from the grid are the k-d trees' pairs, with the
    same distances, on a pleated sheet and on one folded over onto itself."""
    mesh = mesh_pattern(load_pattern("builtin:curved-pleat", epsilon=6.0), 6.0)
    rng = np.random.default_rng(2)
    V = mesh.vertices.copy()
    x = V[:, 0]
    if fold_over:  # the far half 1.5 mm above the near one
        xm = 0.5 * (x.min() + x.max())
        over = x > xm
        V[over, 0] = 2 * xm - x[over]
        V[over, 2] = 1.5 * np.minimum(1.0, (x[over] - xm) / 4.0)
    else:
        V[:, 2] = 6.0 * np.sin(x / 7.0)
    V += 0.05 * rng.normal(size=V.shape)
    radius, exclude = 3.0, 12.0
    got = collision.vertex_face_pairs(V, mesh.faces, mesh.vertices, radius, exclude)
    monkeypatch.setattr(collision, "kernels", lambda name: None)
    ref = collision.vertex_face_pairs(V, mesh.faces, mesh.vertices, radius, exclude)
    key = lambda r: sorted(zip(r[0].tolist(), r[1].tolist(), np.round(r[2], 12).tolist()))  # noqa: E731
    assert key(got) == key(ref)
    assert (len(ref[0]) > 5) == fold_over
