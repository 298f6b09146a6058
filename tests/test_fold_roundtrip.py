"""FOLD export and import give back the same pattern; a plan's and a motion's frames each
carry their own fold angles, in named sequences (target, simulated)."""
from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from stringfold.planner import load_pattern, save_pattern_fold
from stringfold.planner.formats.fold import measured_fold_angle_deg, motion_fold, plan_fold
from stringfold.planner.formats.plan_files import read_plan


@pytest.mark.parametrize("spec", ["builtin:curved-pleat", "origamisimulator/Curved_huffmanTower.svg",
                                  "fold/crane-cp-bmvfcj.fold", "origamisimulator/Bases_waterbombBase.svg"])
def test_round_trip(tmp_path, shared_patterns, spec):
    src = spec if spec.startswith("builtin:") else shared_patterns / spec
    p = load_pattern(src)
    out = tmp_path / "p.fold"
    save_pattern_fold(p, out)
    doc = json.loads(out.read_text())
    assert doc["file_spec"] == 1.2 and doc["frame_unit"] == "mm"
    assert all(k.startswith(("file_", "frame_", "vertices_", "edges_", "faces_", "stringfold:"))
               for k in doc)
    q = load_pattern(out)
    assert q.counts_by_assignment() == p.counts_by_assignment()
    assert np.allclose(q.vertices, p.vertices, atol=1e-8)
    assert np.array_equal(q.edges, p.edges)
    assert np.array_equal(q.edge_crease, p.edge_crease)
    for a, b in zip(p.creases, q.creases):
        assert a.assignment == b.assignment and a.closed == b.closed
        assert (a.fold_angle is None) == (b.fold_angle is None)
        if a.fold_angle is not None:
            assert b.fold_angle == pytest.approx(a.fold_angle)
        assert np.array_equal(a.vertices, b.vertices)
    assert q.area == pytest.approx(p.area, rel=1e-9)


# --- a plan's and a motion's frames: each its own fold angles, in named sequences ---------

PLAN = Path(__file__).parent / "data" / "plan_small"  # see tests/test_gltf_animation.py


def _v_fold(angle_deg: float, size: float = 100.0, cells: int = 4):
    """A square sheet (mm) folded along x = size/2: vertices (n, 3), faces, edges, crease."""
    g = np.linspace(0, size, cells + 1)
    X, Y = np.meshgrid(g, g)
    V = np.c_[X.ravel(), Y.ravel(), np.zeros(X.size)]
    faces = []
    for j in range(cells):
        for i in range(cells):
            a, b = j * (cells + 1) + i, j * (cells + 1) + i + 1
            c, d = a + cells + 1, b + cells + 1
            faces += [[a, b, d], [a, d, c]]
    F = np.array(faces)
    E = np.unique(np.sort(np.r_[F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]], axis=1), axis=0)
    right = V[:, 0] > size / 2
    dx = V[right, 0] - size / 2
    ang = np.radians(angle_deg)
    V[right, 0], V[right, 2] = size / 2 + dx * np.cos(ang), dx * np.sin(ang)
    crease = np.all(np.isclose(np.c_[X.ravel(), Y.ravel()][E][:, :, 0], size / 2), axis=1)
    return V, F, E, crease


@pytest.mark.parametrize("angle", [60.0, -120.0])
def test_measured_fold_angle_of_a_v_fold(angle):
    V, F, E, crease = _v_fold(angle)
    a = measured_fold_angle_deg(V, F, E)
    boundary = np.isnan(a)
    assert boundary.sum() == 16  # the 4 x 4 grid's outline
    assert np.allclose(a[crease & ~boundary], angle)  # valley (rising) positive
    assert np.allclose(a[~crease & ~boundary], 0.0, atol=1e-9)
    # reversing an edge's direction does not change its angle
    assert np.allclose(measured_fold_angle_deg(V, F, E[:, ::-1]), a, equal_nan=True)


def test_plan_fold_frames_carry_their_own_angles_in_two_sequences():
    record = read_plan(PLAN)
    z = record.arrays
    doc = json.loads(plan_fold(record))
    frames = doc["file_frames"]
    p, k, e = len(z["target_t"]), len(z["simulated_t"]), len(z["edges"])
    seq = doc["stringfold:sequences"]
    assert seq["target"]["frames"] == [1, p] and seq["simulated"]["frames"] == [p + 1, p + k]
    assert seq["simulated"]["key"] == "stringfold:time_s" and seq["simulated"]["unit"] == "s"
    target = [f for f in frames if "stringfold:target" in f["frame_classes"]]
    simulated = [f for f in frames if "stringfold:simulated" in f["frame_classes"]]
    assert len(target) == p and len(simulated) == k and len(frames) == p + k
    assert all(f["frame_classes"][0] == "foldedForm" and f["frame_parent"] == 0 for f in frames)
    assert [f["stringfold:sequence"] for f in frames] == ["target"] * p + ["simulated"] * k
    assert simulated[-1]["frame_title"].startswith(f"simulated schedule row {k} of {k}")
    assert [f["stringfold:index"] for f in simulated] == list(range(k))
    for i, f in enumerate(target):
        assert len(f["edges_foldAngle"]) == e
        np.testing.assert_allclose(f["edges_foldAngle"],
                                   np.nan_to_num(z["target_fold_angle_deg"][i]), atol=1e-4)
    faces, edges = np.array(doc["faces_vertices"]), np.array(doc["edges_vertices"])
    crease = np.array(doc["edges_assignment"]) == "V"
    for i, f in enumerate(simulated):
        # the angles of the frame's own (simulated) coordinates, as read back from the file
        own = measured_fold_angle_deg(np.array(f["vertices_coords"]), faces, edges)
        np.testing.assert_allclose(f["edges_foldAngle"], np.nan_to_num(own), atol=2e-3)
        assert f["stringfold:time_s"] == pytest.approx(z["simulated_time_s"][i])
    # the simulated sheet starts flat (its creases are not the target's 90 degrees) and
    # ends folded, valleys positive
    first = np.array(simulated[0]["edges_foldAngle"])
    last = np.array(simulated[-1]["edges_foldAngle"])
    assert np.abs(first).max() < 10
    assert np.median(last[crease]) > 30
    assert not np.allclose(last, target[-1]["edges_foldAngle"], atol=0.5)


def test_plan_fold_imports_as_its_crease_pattern(tmp_path):
    record = read_plan(PLAN)
    path = tmp_path / "plan.fold"
    path.write_bytes(plan_fold(record))
    pattern = load_pattern(path)
    counts = pattern.counts_by_assignment()
    assert counts.get("V", 0) + counts.get("M", 0) > 0


def test_motion_fold_frames_are_the_target_sequence():
    V, F, E, _ = _v_fold(45.0)
    rest = _v_fold(0.0)[0]
    mesh = SimpleNamespace(vertices=rest, faces=F, edges=E,
                           edge_crease=np.full(len(E), -1), edge_faces=np.zeros((len(E), 2), int),
                           pattern=SimpleNamespace(creases=[], source="v-fold"))
    angles = measured_fold_angle_deg(np.array([rest, V]), F, E)
    motion = SimpleNamespace(mesh=mesh, vertices=np.array([rest, V]), t=np.array([0.0, 1.0]),
                             drive_deg=np.array([0.0, 45.0]), fold_angle_deg=angles)
    doc = json.loads(motion_fold(motion))
    assert doc["stringfold:sequences"]["target"]["frames"] == [1, 2]
    f = doc["file_frames"][1]
    assert f["frame_classes"] == ["foldedForm", "stringfold:target"]
    assert f["frame_title"] == "target pose 2 of 2 (t = 1.0000)"
    assert max(f["edges_foldAngle"]) == pytest.approx(45.0)
