"""The target folding motion: angles, strain, developability, contact, outputs."""
from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from stringfold.planner import load_pattern
from stringfold.planner.cli import main
from stringfold.planner.sim.collision import edge_face_intersections
from stringfold.planner.motion.folding import FoldSettings, MotionStop, build_model, fold_motion
from stringfold.planner.mesh.meshing import mesh_pattern
from stringfold.planner.formats.motion_files import load_motion_npz

TRIFOLD = """<svg xmlns="http://www.w3.org/2000/svg" width="100mm" height="40mm" viewBox="0 0 100 40">
<rect x="0" y="0" width="100" height="40" fill="none" stroke="#000"/>
<line x1="40" y1="0" x2="40" y2="40" stroke="blue"/>
<line x1="60" y1="0" x2="60" y2="40" stroke="blue"/>
</svg>"""


def mesh_of(spec, length):
    return mesh_pattern(load_pattern(spec, epsilon=length), length)


def crease_edge_angles(motion, letter, pose=-1):
    mesh = motion.mesh
    ids = [c.id for c in mesh.pattern.creases if c.assignment.value == letter]
    on = np.isin(mesh.edge_crease, ids) & (mesh.edge_faces[:, 1] >= 0)
    return motion.fold_angle_deg[pose][on]


def penetrations(motion):
    m = motion.mesh
    return [len(edge_face_intersections(V, m.faces, m.edges)) for V in motion.vertices]


def test_straight_crease_reaches_90_and_halves_stay_planar():
    motion = fold_motion(mesh_of("builtin:straight-crease?angle=90", 8.0))
    v = crease_edge_angles(motion, "V")
    assert np.abs(v - 90).max() < 0.5
    panel = motion.mesh.edge_crease < 0
    assert np.nanmax(np.abs(motion.fold_angle_deg[-1][panel])) < 0.5
    assert all(p["max_rel_edge_change"] < 1e-3 for p in motion.metrics)
    assert motion.t[0] == 0 and motion.t[-1] == 1 and np.all(np.diff(motion.t) > 0)
    assert motion.stop_reason.startswith("reached") and motion.stop is MotionStop.TARGET_REACHED


def angle_defects(mesh, V):
    """2 pi minus the angle sum at interior vertices that are on no crease."""
    p = V[mesh.faces]
    total = np.zeros(len(V))
    for k in range(3):
        a = p[:, (k + 1) % 3] - p[:, k]
        b = p[:, (k + 2) % 3] - p[:, k]
        cos = np.einsum("ij,ij->i", a, b) / np.linalg.norm(a, axis=1) / np.linalg.norm(b, axis=1)
        total += np.bincount(mesh.faces[:, k], weights=np.arccos(np.clip(cos, -1, 1)), minlength=len(V))
    boundary = np.unique(mesh.edges[mesh.edge_faces[:, 1] < 0])
    interior = np.ones(len(V), bool)
    interior[boundary] = False
    interior &= mesh.vertex_crease < 0
    return np.abs(2 * np.pi - total[interior])


def test_curved_crease_folds_without_stretching_and_stays_developable():
    motion = fold_motion(mesh_of("builtin:curved-crease?angle=90", 6.0))
    assert max(p["max_rel_edge_change"] for p in motion.metrics) < 0.01
    assert motion.metrics[-1]["mean_abs_fold_angle_deg"] > 80
    flat = angle_defects(motion.mesh, motion.mesh.vertices)
    assert flat.max() < 1e-9
    defects = angle_defects(motion.mesh, motion.vertices[-1])
    assert np.median(defects) < 1e-3 and defects.max() < 1e-2  # radians


def test_curved_pleat_folds_flat_to_final_without_penetration():
    motion = fold_motion(mesh_of("builtin:curved-pleat", 8.0))
    assert penetrations(motion) == [0] * len(motion.vertices)
    assert motion.metrics[-1]["mean_abs_fold_angle_deg"] > 80
    # Mountains and valleys fold to opposite sides.
    assert (crease_edge_angles(motion, "M") < -45).all()
    assert (crease_edge_angles(motion, "V") > 45).all()


def test_pinned_face_does_not_change_the_motion():
    mesh = mesh_of("builtin:curved-crease?angle=60", 10.0)
    a = fold_motion(mesh, FoldSettings(pin_face=0, poses=3)).vertices[-1]
    b = fold_motion(mesh, FoldSettings(pin_face=len(mesh.faces) - 1, poses=3)).vertices[-1]
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    U, _, Vt = np.linalg.svd((b - cb).T @ (a - ca))
    D = np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))])
    fitted = (b - cb) @ (U @ D @ Vt) + ca
    assert np.abs(fitted - a).max() < 0.05  # mm on a 150 mm sheet: the solver tolerance


def test_contact_locks_a_trifold_instead_of_passing_through(tmp_path):
    path = tmp_path / "trifold.svg"
    path.write_text(TRIFOLD)
    mesh = mesh_of(path, 5.0)
    free = fold_motion(mesh, FoldSettings(contact=False, poses=5))
    assert max(penetrations(free)) > 0  # without contact handling the flaps cross
    motion = fold_motion(mesh, FoldSettings(poses=5))
    assert motion.stop_reason.startswith("locked by contact") and motion.stop.by_contact
    assert penetrations(motion) == [0] * len(motion.vertices)
    assert motion.metrics[-1]["min_clearance_mm"] > 0
    assert 60 < motion.metrics[-1]["mean_abs_fold_angle_deg"] < 170


@pytest.mark.slow
def test_contact_keeps_wavy_pleats_from_penetrating(shared_patterns):
    mesh = mesh_of(shared_patterns / "origamisimulator" / "Curved_wavy_pleats.svg", 7.0)
    assert max(penetrations(fold_motion(mesh, FoldSettings(contact=False, poses=11)))) > 0
    assert max(penetrations(fold_motion(mesh, FoldSettings(poses=11)))) == 0


def test_precreasing_weakens_creases():
    mesh = mesh_of("builtin:straight-crease", 10.0)
    full, _ = build_model(mesh, FoldSettings())
    weak, _ = build_model(mesh, FoldSettings(crease_height=0.5))
    on = mesh.edge_crease[full.edge_index] >= 0
    on &= np.array([mesh.pattern.creases[c].assignment.folds if c >= 0 else False
                    for c in mesh.edge_crease[full.edge_index]])
    assert np.allclose(weak.h[on], 0.5 * full.h[on]) and np.allclose(weak.h[~on], full.h[~on])
    # On a curved crease the crease's pull is balanced by the panels' bending: a weaker
    # crease lags behind its drive.
    curved = mesh_of("builtin:curved-crease?angle=60", 10.0)
    a = fold_motion(curved, FoldSettings(poses=2)).metrics[-1]
    b = fold_motion(curved, FoldSettings(crease_height=0.5, poses=2)).metrics[-1]
    assert b["mean_abs_fold_angle_deg"] < a["mean_abs_fold_angle_deg"] - 1


def test_fold_cli_writes_documented_files(tmp_path):
    out = tmp_path / "m"
    assert main(["fold", "builtin:straight-crease", "-o", str(out), "--poses", "5",
                 "--max-angle", "45", "--edge-length", "10"]) == 0
    doc = json.loads((out / "motion.json").read_text())
    assert {"poses", "faces", "vertices", "seconds", "stop_reason"} <= set(doc)
    assert len(doc["poses"]) == 5
    for p in doc["poses"]:
        assert {"t", "max_rel_edge_change", "mean_abs_fold_angle_deg", "min_clearance_mm"} <= set(p)
    assert "drive cap of 45" in doc["stop_reason"] and doc["stop"] == MotionStop.DRIVE_CAP.value
    arrays = load_motion_npz(out / "motion.npz")
    n, f = len(arrays["rest_vertices"]), len(arrays["faces"])
    assert arrays["vertices"].shape == (5, n, 3)
    assert arrays["face_rotation"].shape == (5, f, 3, 3)
    assert arrays["fold_angle_deg"].shape == (5, len(arrays["edges"]))
    assert np.allclose(arrays["t"], [p["t"] for p in doc["poses"]])
    scene = trimesh.load(out / "motion.glb")
    assert len(scene.geometry) == 1  # one mesh, its morph targets the poses
    fold = json.loads((out / "motion.fold").read_text())
    assert len(fold["file_frames"]) == 5 and fold["frame_unit"] == "mm"
    assert all(fr["frame_classes"] == ["foldedForm", "stringfold:target"] for fr in fold["file_frames"])
    assert load_pattern(out / "motion.fold").counts_by_assignment()["V"] == 1


def test_fold_cli_bad_option_writes_nothing(tmp_path, capsys):
    out = tmp_path / "m"
    assert main(["fold", "builtin:straight-crease", "-o", str(out), "--max-angle", "270"]) == 2
    assert "--max-angle" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.slow
def test_wavy_pleats_at_default_resolution(shared_patterns, tmp_path):
    """The issue's bar: within 1% strain at every pose, no penetration, mean >= 90 deg
    unless contact stops it (timing is in benchmarks/)."""
    out = tmp_path / "w"
    src = shared_patterns / "origamisimulator" / "Curved_wavy_pleats.svg"
    assert main(["fold", str(src), "-o", str(out)]) == 0
    doc = json.loads((out / "motion.json").read_text())
    assert all(p["max_rel_edge_change"] <= 0.01 for p in doc["poses"])
    if not MotionStop(doc["stop"]).by_contact:
        assert doc["poses"][-1]["mean_abs_fold_angle_deg"] >= 90
    arrays = load_motion_npz(out / "motion.npz")
    assert all(len(edge_face_intersections(V, arrays["faces"], arrays["edges"])) == 0
               for V in arrays["vertices"])


def test_strain_limit_stops_the_motion_with_a_reason_and_poses_within_it(tmp_path):
    out = tmp_path / "s"
    assert main(["fold", "builtin:curved-pleat?pleats=3", "-o", str(out), "--edge-length", "10",
                 "--poses", "5", "--max-strain", "0.05"]) == 0
    doc = json.loads((out / "motion.json").read_text())
    assert doc["stop"] == MotionStop.STRAIN_LIMIT.value
    assert "beyond 0.05%" in doc["stop_reason"] and "creases C" in doc["stop_reason"]
    assert all(p["max_rel_edge_change"] <= 0.0005 for p in doc["poses"])
    assert (out / "motion.npz").exists() and (out / "motion.glb").exists()


def test_time_limit_ends_the_motion_cleanly():
    mesh = mesh_of("builtin:curved-crease?angle=90", 10.0)
    motion = fold_motion(mesh, FoldSettings(time_limit=0.0, poses=3))
    assert motion.stop is MotionStop.TIME_LIMIT and "time limit" in motion.stop_reason
    assert motion.steps >= 1 and motion.t[-1] == 1


def test_final_iterations_stop_on_converged_angles_and_positions():
    mesh = mesh_of("builtin:curved-crease?angle=60", 10.0)
    motion = fold_motion(mesh, FoldSettings(poses=3))
    assert motion.iterations < motion.steps + FoldSettings().final_iterations
    assert motion.factorisations == motion.iterations


def test_adaptive_steps_land_on_the_poses_and_follow_the_uniform_motion():
    mesh = mesh_of("builtin:curved-crease?angle=60", 10.0)
    fixed = fold_motion(mesh, FoldSettings(poses=5))
    adaptive = fold_motion(mesh, FoldSettings(poses=5, adaptive=True))
    assert np.allclose(adaptive.drive_deg, [0, 15, 30, 45, 60])
    assert adaptive.steps < fixed.steps
    a = [p["mean_abs_fold_angle_deg"] for p in adaptive.metrics]
    b = [p["mean_abs_fold_angle_deg"] for p in fixed.metrics]
    assert np.abs(np.array(a) - b).max() < 1.0
    assert adaptive.metrics[-1]["max_rel_edge_change"] < 0.01


def test_same_mesh_same_motion_bit_for_bit():
    mesh = mesh_of("builtin:curved-pleat?pleats=3", 10.0)
    a = fold_motion(mesh, FoldSettings(poses=3, max_angle_deg=40))
    b = fold_motion(mesh, FoldSettings(poses=3, max_angle_deg=40))
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.R, b.R)
    assert a.iterations == b.iterations and a.stop_reason == b.stop_reason
