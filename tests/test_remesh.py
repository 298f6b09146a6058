"""Adaptive remeshing (paper section 6.3): curvature of a pose, sizing field, the remeshed
sheet, and ``--remesh`` on ``fold``."""
from __future__ import annotations

import json

import numpy as np
import pytest

from stringfold.planner import load_pattern
from stringfold.planner.cli import main
from stringfold.planner.errors import PatternError
from stringfold.planner.mesh.meshing import mesh_pattern
from stringfold.planner.mesh.remesh import (RemeshSettings, curvature_tensors, remesh_pattern,
                                            sizing_from_pose)
from stringfold.planner.mesh.adaptive import make_record, remesh_from_record, remeshed_motion
from stringfold.planner.motion.folding import FoldSettings

R = 30.0  # mm, radius the right half is rolled to


def rolled(mesh, radius=R):
    """A pose of the straight-crease sheet (150 x 100 mm, crease at x = 75): left half
    flat, right half rolled about an axis along y (rulings along y, curvature along x)."""
    x, y = mesh.vertices[:, 0], mesh.vertices[:, 1]
    s = np.maximum(x - 75.0, 0.0)
    V = np.column_stack([np.where(x > 75, 75 + radius * np.sin(s / radius), x), y,
                         radius * (1 - np.cos(s / radius))])
    return V


@pytest.fixture(scope="module")
def sheet():
    pattern = load_pattern("builtin:straight-crease", epsilon=6.0)
    return pattern, mesh_pattern(pattern, 6.0)


def test_curvature_of_a_rolled_half_is_one_over_r_across_the_rulings(sheet):
    _, mesh = sheet
    S = curvature_tensors(mesh, rolled(mesh), smoothing=0)
    k, vec = np.linalg.eigh(S)
    x = mesh.vertices[:, 0]
    inside = (x > 90) & (x < 140) & (mesh.vertices[:, 1] > 10) & (mesh.vertices[:, 1] < 90)
    big = np.abs(k).argmax(axis=1)
    kmax = np.abs(k)[np.arange(len(k)), big]
    assert np.median(kmax[inside]) == pytest.approx(1 / R, rel=0.1)
    d = vec[np.arange(len(k)), :, big]
    assert np.median(np.abs(d[inside, 0])) > 0.95  # curvature across x, rulings along y
    assert np.abs(k[x < 60]).max() < 1e-9  # the flat half


def test_remeshed_sheet_is_fine_where_curved_coarse_where_flat_and_keeps_creases(sheet):
    pattern, mesh = sheet
    sizing = sizing_from_pose(mesh, rolled(mesh), RemeshSettings(angle_deg=8.0, crease_edge=0,
                                                                 max_edge=12.0))
    # 8 degrees on R = 30 mm: 4.2 mm across the rulings; 12 mm (the clamp) where flat.
    assert np.median(sizing.iso[mesh.vertices[:, 0] > 100]) == pytest.approx(
        np.radians(8.0) * R, rel=0.1)
    assert sizing.iso[mesh.vertices[:, 0] < 30].min() == pytest.approx(12.0)
    new = remesh_pattern(pattern, sizing, mesh.min_angle_deg, mesh.edge_length)
    # A uniform mesh of about the same face count.
    uniform = mesh_pattern(pattern, 6.0 * np.sqrt(len(mesh.faces) / len(new.faces)))
    assert abs(len(uniform.faces) - len(new.faces)) < 0.15 * len(new.faces)

    def faces_right(m):
        c = m.vertices[m.faces, 0].mean(axis=1)
        return (c > 80).sum(), (c < 70).sum()

    r_new, l_new = faces_right(new)
    r_uni, l_uni = faces_right(uniform)
    assert r_new > 1.5 * r_uni and l_new < 0.6 * l_uni
    # Every crease (and the boundary) is mesh edges, as long as the pattern's.
    lengths = new.edge_lengths()
    for c in pattern.creases:
        assert lengths[new.edge_crease == c.id].sum() == pytest.approx(
            pattern.crease_lengths()[c.id], rel=1e-9)
    s = new.summary()
    assert s["min_angle_deg"] >= mesh.min_angle_deg - 1e-6
    assert new.area == pytest.approx(mesh.area, rel=1e-9)


def test_anisotropic_remesh_stretches_triangles_along_the_rulings(sheet):
    pattern, mesh = sheet
    iso_s, ani_s = (sizing_from_pose(mesh, rolled(mesh), RemeshSettings(
        angle_deg=8.0, crease_edge=0, max_edge=12.0, anisotropic=a)) for a in (False, True))
    iso = remesh_pattern(pattern, iso_s, mesh.min_angle_deg, mesh.edge_length)
    ani = remesh_pattern(pattern, ani_s, mesh.min_angle_deg, mesh.edge_length, anisotropic=True)
    assert len(ani.faces) < 0.6 * len(iso.faces)
    # On the rolled half the edges across the rulings (along x) are short, those along
    # them (y) long; the metric length of every edge is at most the split threshold.
    d = ani.vertices[ani.edges[:, 1], :2] - ani.vertices[ani.edges[:, 0], :2]
    mid = 0.5 * (ani.vertices[ani.edges[:, 0], 0] + ani.vertices[ani.edges[:, 1], 0])
    right = mid > 85
    assert np.median(np.abs(d[right, 0])) < 0.6 * np.median(np.abs(d[right, 1]))
    Q = ani_s.metric_at(0.5 * (ani.vertices[ani.edges[:, 0], :2] + ani.vertices[ani.edges[:, 1], :2]))
    assert np.sqrt(np.einsum("ki,kij,kj->k", d, Q, d)).max() <= 1.5 + 1e-9
    lengths = ani.edge_lengths()
    for c in pattern.creases:
        assert lengths[ani.edge_crease == c.id].sum() == pytest.approx(
            pattern.crease_lengths()[c.id], rel=1e-9)
    assert ani.area == pytest.approx(mesh.area, rel=1e-9) and (ani.face_areas > 0).all()


@pytest.mark.parametrize("anisotropic", [False, True])
def test_remesh_record_makes_the_same_sheet_again(sheet, anisotropic):
    pattern, mesh = sheet
    r = RemeshSettings(faces=600, crease_edge=0, max_edge=12.0, anisotropic=anisotropic)
    sizing = sizing_from_pose(mesh, rolled(mesh), r)
    new = remesh_pattern(pattern, sizing, mesh.min_angle_deg, mesh.edge_length,
                         anisotropic=anisotropic)
    record = make_record(mesh, new, sizing, r, {})
    doc = json.loads(json.dumps(record.summary(with_field=True)))
    again = remesh_from_record(pattern, mesh, doc)
    assert np.array_equal(again.faces, new.faces) and np.array_equal(again.vertices, new.vertices)
    if not anisotropic:
        assert 450 < len(new.faces) < 800  # the face budget, roughly
    with pytest.raises(PatternError):
        remesh_from_record(pattern, mesh_pattern(pattern, 8.0), doc)


def test_bad_remesh_settings_are_refused():
    with pytest.raises(PatternError, match="remesh-min-edge"):
        RemeshSettings(min_edge=5.0, max_edge=2.0).check("x")
    with pytest.raises(PatternError, match="remesh-crease-edge"):
        RemeshSettings(crease_edge=-1.0).check("x")
    with pytest.raises(PatternError, match="remesh-angle"):
        RemeshSettings(angle_deg=0.0).check("x")


def test_remeshed_motion_keeps_the_sheet_and_reaches_its_angles():
    pattern = load_pattern("builtin:curved-crease?angle=60", epsilon=15.0)
    pilot = mesh_pattern(pattern, 15.0)
    settings = FoldSettings(poses=3)
    mesh, motion, record, pilot_motion = remeshed_motion(
        pattern, pilot, settings, RemeshSettings(angle_deg=2.0, max_edge=15.0))
    assert record.faces_before == len(pilot.faces) < record.faces_after == len(mesh.faces)
    assert 7.5 - 1e-9 <= record.sizing_mm[0] < record.sizing_mm[1] <= 15.0 + 1e-9
    # The same absolute prism height as the pilot's.
    h_pilot = settings.height * pilot.edge_lengths().mean()
    assert motion.settings.height * mesh.edge_lengths().mean() == pytest.approx(h_pilot)
    for m in (motion, pilot_motion):
        assert max(p["max_rel_edge_change"] for p in m.metrics) <= 0.01
    assert motion.metrics[-1]["mean_abs_fold_angle_deg"] >= \
        pilot_motion.metrics[-1]["mean_abs_fold_angle_deg"] - 0.3


def test_fold_remesh_writes_remesh_json_and_strings_reuse_it(tmp_path, capsys):
    out, uniform = tmp_path / "m", tmp_path / "u"
    base = ["fold", "builtin:curved-crease?angle=30", "--edge-length", "12", "--poses", "3"]
    assert main(base + ["-o", str(uniform)]) == 0
    rc = main(base + ["--remesh", "--remesh-faces", "300", "--remesh-max-edge", "24",
                      "--remesh-pilot", str(uniform), "-o", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    doc = json.loads((out / "remesh.json").read_text())
    motion = json.loads((out / "motion.json").read_text())
    assert f"remeshed {doc['faces_before']} faces to {doc['faces_after']}" in text
    assert motion["faces"] == doc["faces_after"] != doc["faces_before"]
    assert doc["sizing_mm"][0] <= doc["sizing_mm"][1] and doc["anisotropic"] is False
    pilot = json.loads((uniform / "motion.json").read_text())  # reused, not folded again
    assert doc["pilot"]["seconds"] == pilot["seconds"] and pilot["faces"] == doc["faces_before"]
    # 'strings --motion' rebuilds the remeshed sheet from remesh.json (else: another mesh)
    pattern = load_pattern("builtin:curved-crease?angle=30", epsilon=12.0)
    again = remesh_from_record(pattern, mesh_pattern(pattern, 12.0), doc)
    assert len(again.faces) == motion["faces"]


def test_bad_remesh_options_fail_before_any_work(tmp_path):
    from stringfold.planner.plan.options import PlanOptions

    with pytest.raises(PatternError, match="remesh-angle"):
        PlanOptions(remesh=RemeshSettings(angle_deg=100.0)).check("x")
    out = tmp_path / "m"
    rc = main(["fold", "builtin:curved-crease", "--remesh", "--remesh-min-edge", "5",
               "--remesh-max-edge", "2", "-o", str(out)])
    assert rc == 2 and not out.exists()


def test_default_sizes_refine_the_creases_and_coarsen_nothing(sheet):
    pattern, mesh = sheet
    sizing = sizing_from_pose(mesh, rolled(mesh))
    on_crease = mesh.vertex_crease >= 0
    on_crease &= np.isin(mesh.vertex_crease, [c.id for c in pattern.creases if c.assignment.folds])
    assert sizing.iso.max() <= mesh.edge_length + 1e-12
    assert np.allclose(sizing.iso[on_crease], 0.5 * mesh.edge_length)
    new = remesh_pattern(pattern, sizing, mesh.min_angle_deg, mesh.edge_length)
    assert len(new.faces) > len(mesh.faces)
