"""The PriMo prism model: derivatives, rigid updates, angle-driven folding."""
from __future__ import annotations

import numpy as np
import pytest

from stringfold.planner import load_pattern
from stringfold.planner.mesh.meshing import mesh_pattern
from stringfold.planner.sim.primo import PrismModel, RigidState, helical_update


def model_for(spec, edge_length, h_rel=0.25):
    p = load_pattern(spec, epsilon=edge_length)
    m = mesh_pattern(p, edge_length)
    model = PrismModel(m.vertices, m.faces, m.edges, m.edge_faces,
                       height=h_rel * m.edge_lengths().mean())
    crease = m.edge_crease[model.edge_index]
    sign = np.zeros(len(crease))
    for c in p.creases:
        sign[crease == c.id] = {"V": 1.0, "M": -1.0}.get(c.assignment.value, 0.0)
    return p, m, model, sign


def test_helical_update_is_the_exact_screw_motion():
    rng = np.random.default_rng(0)
    u = rng.normal(size=(5, 6))
    st = helical_update(RigidState.identity(5), u)
    # Rotation by |c| about c: R c = c and the angle is |c|.
    c = u[:, :3]
    assert np.allclose(np.einsum("kij,kj->ki", st.R, c), c)
    ang = np.arccos((np.trace(st.R, axis1=1, axis2=2) - 1) / 2)
    assert np.allclose(ang, np.minimum(np.linalg.norm(c, axis=1), 2 * np.pi - np.linalg.norm(c, axis=1)))
    # Small steps follow the velocity field cbar + c x x to first order.
    x = rng.normal(size=(5, 3))
    small = helical_update(RigidState.identity(5), 1e-6 * u)
    v = (small.apply(np.arange(5), x) - x) / 1e-6
    assert np.allclose(v, u[:, 3:] + np.cross(c, x), atol=1e-5)


def test_gradient_matches_finite_differences():
    p, m, model, sign = model_for("builtin:curved-crease", 15.0)
    rng = np.random.default_rng(1)
    model.alpha = 0.4 * sign
    st = helical_update(RigidState.identity(len(m.faces)), 0.05 * rng.normal(size=(len(m.faces), 6)))
    _, g = model.system(st)
    u = rng.normal(size=(len(m.faces), 6))
    for h in (1e-4, 1e-5):
        fd = (model.energy(helical_update(st, h * u)) - model.energy(helical_update(st, -h * u))) / (2 * h)
        assert fd == pytest.approx(g @ u.ravel(), rel=1e-4)


def fold(model, sign, degrees, pin=0):
    st = RigidState.identity(model.n_faces)
    for deg in range(1, degrees + 1):
        model.alpha = np.radians(deg) * sign
        st = model.gauss_newton_step(st, pin).state
    for _ in range(30):  # converge at the final drive
        res = model.gauss_newton_step(st, pin)
        st = res.state
        if res.step < 1e-9:
            break
    return st


@pytest.mark.parametrize("letter, up", [("V", True), ("M", False)])
def test_straight_crease_folds_to_90_degrees(letter, up):
    spec = "builtin:straight-crease?width=100&height=60"
    p, m, model, sign = model_for(spec, 10.0)
    if letter == "M":
        sign = -sign
    st = fold(model, sign, 90)
    angles = np.degrees(model.fold_angles(st))
    on = sign != 0
    assert np.abs(np.abs(angles[on]) - 90).max() < 0.5
    assert np.sign(angles[on]).tolist() == [1.0 if letter == "V" else -1.0] * on.sum()
    assert np.abs(angles[~on]).max() < 0.5  # both halves stay planar
    V = model.vertex_positions(st)
    rest = m.edge_lengths()
    now = np.linalg.norm(V[m.edges[:, 1]] - V[m.edges[:, 0]], axis=1)
    assert np.abs(now / rest - 1).max() < 1e-3
    # Valley: both halves rise towards the operator (+z) from the crease; mountain: fall.
    crease_v = np.unique(m.edges[m.edge_crease == next(c.id for c in p.creases if c.assignment.value == "V")])
    rel = V[:, 2] - V[crease_v, 2].mean()
    far = np.abs(m.vertices[:, 0] - 50) > 20
    # (the half with the pinned face stays in its plane, up to rounding: 1e-14 either way)
    sign_up = 1.0 if up else -1.0
    assert (sign_up * rel[far] > -1e-9).all() and (sign_up * rel[far]).max() > 10


def test_result_does_not_depend_on_the_pinned_face():
    p, m, model, sign = model_for("builtin:curved-crease?width=80&height=80", 10.0)
    a = model.vertex_positions(fold(model, sign, 40, pin=0))
    b = model.vertex_positions(fold(model, sign, 40, pin=model.n_faces - 1))
    # Best rigid fit of b onto a (Kabsch).
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    U, _, Vt = np.linalg.svd((b - cb).T @ (a - ca))
    D = np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))])
    R = (U @ D @ Vt).T
    fitted = (b - cb) @ R.T + ca
    assert np.abs(fitted - a).max() < 1e-4 * 80
