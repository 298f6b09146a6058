"""Markers on the sheet, the synthetic camera and tracking the sheet against its plan."""
from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import cv2
import numpy as np
import pytest
import shapely

from stringfold.calibration.aruco_dictionaries import marker_bits
from stringfold.calibration.camera_model import CameraModel
from stringfold.calibration.errors import CalibrationError, TrackingError
from stringfold.calibration.marker_layout import MarkerLayout, marker_points
from stringfold.calibration.marker_placement import (
    layout_for_plan,
    make_marker_layout,
    panel_regions,
)
from stringfold.calibration.sheet_tracking import SheetTracker
from stringfold.planner import load_pattern, mesh_pattern, rigid_fit
from stringfold.calibration.synthetic_camera import (
    look_at,
    marker_image_corners,
    paint_over_markers,
    render_sheet,
)

CAMERA = CameraModel([[1500.0, 0, 642.0], [0, 1500.0, 478.0], [0, 0, 1]],
                     [-0.08, 0.03, 0.0, 0.0, 0.0], (1280, 960))
SPEC = "builtin:curved-pleat?pleats=3"


@pytest.fixture(scope="module")
def mesh():
    """The pleated sheet's mesh (150 x 150 mm, 4 panels) with FOLD assignments per edge."""
    pattern = load_pattern(SPEC, epsilon=12.0)
    m = mesh_pattern(pattern, 12.0)
    kinds = np.array([c.assignment.value for c in pattern.creases])
    assignment = np.where(m.edge_crease >= 0, kinds[np.maximum(m.edge_crease, 0)], "F")
    return m.vertices, m.faces, m.edges, assignment


@pytest.fixture(scope="module")
def layout(mesh):
    v, f, e, a = mesh
    return make_marker_layout(v, f, e, a, marker_mm=16.0, margin_mm=3.0, gap_mm=8.0,
                              source=SPEC)


# --------------------------------------------------------------------------- layout


def test_layout_markers_on_sheet_apart_and_off_creases(mesh, layout):
    v, f, e, a = mesh
    labels = panel_regions(f, e, a)
    assert labels.max() + 1 == 4  # three pleat creases: four panels
    assert len(layout) >= 16
    assert set(layout.regions.tolist()) == {0, 1, 2, 3}  # every panel has a marker
    sheet = shapely.union_all(shapely.polygons(v[:, :2][f]))
    squares = [shapely.box(*(c - 8.0), *(c + 8.0)) for c in layout.centres]
    creases = shapely.MultiLineString([v[i, :2] for i in e[np.isin(a, ["M", "V"])]])
    for k, sq in enumerate(squares):
        assert sheet.buffer(-3.0 + 1e-6).contains(sq), k
        assert sq.distance(creases) >= 3.0 - 1e-6, k
        for j in range(k):
            assert sq.distance(squares[j]) >= 8.0 - 1e-6, (k, j)
        # the marker's face holds its centre and belongs to the marker's region
        tri = shapely.Polygon(v[f[layout.faces[k]], :2])
        assert tri.buffer(1e-9).contains(shapely.Point(layout.centres[k]))
        assert labels[layout.faces[k]] == layout.regions[k]
    # deterministic
    again = make_marker_layout(v, f, e, a, marker_mm=16.0, margin_mm=3.0, gap_mm=8.0)
    assert np.array_equal(again.centres, layout.centres)


def test_layout_count_and_too_large_markers(mesh):
    v, f, e, a = mesh
    assert len(make_marker_layout(v, f, e, a, count=5)) == 5
    with pytest.raises(CalibrationError, match="no 60 mm marker fits"):
        make_marker_layout(v, f, e, a, marker_mm=60.0)


def test_markers_follow_their_face_on_a_posed_sheet(mesh, layout):
    v, f, _, _ = mesh
    R, _ = np.linalg.qr(np.random.default_rng(0).normal(size=(3, 3)))
    posed = v @ R.T + [10.0, -5.0, 300.0]
    centres, corners = marker_points(posed, f, layout)
    flat_c, flat_k = marker_points(v, f, layout)
    assert np.allclose(flat_c[:, :2], layout.centres) and np.allclose(flat_k[..., :2],
                                                                      layout.corners())
    assert np.allclose(centres, flat_c @ R.T + [10.0, -5.0, 300.0])
    side = np.linalg.norm(corners[:, 1] - corners[:, 0], axis=1)
    assert np.allclose(side, 16.0)


def test_layout_json_round_trip_and_damage(tmp_path, layout):
    path = layout.save(tmp_path / "markers.json")
    back = MarkerLayout.load(path)
    assert np.array_equal(back.ids, layout.ids) and np.allclose(back.centres, layout.centres)
    assert np.array_equal(back.faces, layout.faces) and back.marker_mm == 16.0
    assert np.allclose(back.face_uv, layout.face_uv) and back.mesh_counts == layout.mesh_counts
    doc = json.loads(path.read_text())
    doc["markers"][2]["centre_mm"] = [1.0]
    path.write_text(json.dumps(doc))
    with pytest.raises(CalibrationError, match=r"markers.json: .*field markers/2/centre_mm"):
        MarkerLayout.load(path)
    doc["markers"][2]["centre_mm"] = [1.0, 2.0]
    doc["marker_mm"] = -1
    path.write_text(json.dumps(doc))
    with pytest.raises(CalibrationError, match=r"field marker_mm"):
        MarkerLayout.load(path)


def test_layout_svg_has_markers_at_their_mm_positions(tmp_path, layout):
    path = layout.write_layout_svg(tmp_path / "markers.svg")
    root = ET.parse(path).getroot()
    ns = {"s": "http://www.w3.org/2000/svg"}
    W, H = layout.sheet_size
    assert root.get("width") == f"{W:.4f}mm" and root.get("height") == f"{H:.4f}mm"
    assert [float(x) for x in root.get("viewBox").split()] == pytest.approx([0, 0, W, H])
    groups = root.findall("s:g[@class='aruco']", ns)
    assert len(groups) == len(layout)
    cell = 16.0 / 6
    for g in groups:
        k = layout.index_of()[int(g.get("data-id"))]
        rects = np.array([[float(r.get(a)) for a in ("x", "y", "width", "height")]
                          for r in g.findall("s:rect", ns)])
        x0, y0 = rects[:, 0].min(), rects[:, 1].min()
        x1, y1 = (rects[:, 0] + rects[:, 2]).max(), (rects[:, 1] + rects[:, 3]).max()
        # the black border spans the marker: its centre (SVG y down) and side in mm
        assert ((x0 + x1) / 2, H - (y0 + y1) / 2) == pytest.approx(tuple(layout.centres[k]),
                                                                   abs=2e-3)
        assert x1 - x0 == pytest.approx(16.0, abs=2e-3)
        # the cells drawn are the marker's bits
        bits = np.zeros((6, 6), bool)
        for x, y, _, _ in rects:
            bits[round((y - y0) / cell), round((x - x0) / cell)] = True
        assert np.array_equal(bits, marker_bits(layout.dictionary, int(g.get("data-id"))))


def test_rendered_flat_sheet_shows_markers_where_they_project(mesh, layout):
    v, f, _, _ = mesh
    R, t = look_at([75.0, -150.0, 480.0], [75.0, 75.0, 0.0])
    img = render_sheet(v, f, layout, CAMERA, R, t, noise_sigma=2.0, blur_sigma=0.6, seed=3)
    assert img.shape == (960, 1280) and img.dtype == np.uint8
    again = render_sheet(v, f, layout, CAMERA, R, t, noise_sigma=2.0, blur_sigma=0.6, seed=3)
    assert np.array_equal(img, again)
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_APRILTAG
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50),
                                  params)
    corners, ids, _ = det.detectMarkers(img)
    assert sorted(ids.ravel().tolist()) == sorted(layout.ids.tolist())
    want = marker_image_corners(v, f, layout, CAMERA, R, t)
    got = np.array(corners).reshape(-1, 4, 2) - 0.5  # AprilTag: pixel-corner coordinates
    err = np.linalg.norm(got - want[[layout.index_of()[i] for i in ids.ravel()]], axis=-1)
    assert np.median(err) < 0.3 and err.max() < 1.0


# --------------------------------------------------------------------------- tracking


@pytest.fixture(scope="module")
def plan(small_plan):
    """The session's small plan (conftest), as its record."""
    return small_plan[1]


@pytest.fixture(scope="module")
def tracker(plan):
    return SheetTracker(CAMERA, layout_for_plan(plan), plan)


def view(V, F, distance=500.0, tilt_deg=25.0):
    """Camera `distance` mm from the pose's centre, tilted from the sheet's mean normal."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    n = np.cross(b - a, c - a).sum(0)
    n /= np.linalg.norm(n)
    side = np.cross(n, [1.0, 0, 0])
    side /= np.linalg.norm(side)
    d = np.cos(np.deg2rad(tilt_deg)) * n + np.sin(np.deg2rad(tilt_deg)) * side
    return look_at(V.mean(0) + distance * d, V.mean(0), up=-np.cross(d, [1.0, 0, 0]))


def pose(plan, t):
    z = plan.arrays
    i = int(np.argmin(np.abs(z["target_t"] - t)))
    assert abs(z["target_t"][i] - t) < 1e-9
    return z["target_vertices"][i]


def shoot(tracker, V, seed, **kw):
    R, t = view(V, tracker.faces, **kw)
    img = render_sheet(V, tracker.faces, tracker.layout, CAMERA, R, t, noise_sigma=2.0,
                       blur_sigma=0.7, seed=seed)
    return img, R, t


def rotate_end_panel(plan, V, deg):
    """The pose with the last panel (largest x) turned by `deg` about its crease's ends."""
    from scipy.spatial.transform import Rotation

    z = plan.arrays
    F = z["faces"]
    lab = panel_regions(F, z["edges"], z["edge_assignment"])
    rest = z["rest_vertices"]
    end = int(np.argmax([rest[np.unique(F[lab == r]), 0].mean() for r in range(lab.max() + 1)]))
    mine = np.unique(F[lab == end])
    shared = np.intersect1d(mine, np.unique(F[lab != end]))
    S = V[shared]
    o, e = S[np.argmin(rest[shared, 1])], S[np.argmax(rest[shared, 1])]
    rot = Rotation.from_rotvec(np.deg2rad(deg) * (e - o) / np.linalg.norm(e - o)).as_matrix()
    out = V.copy()
    move = np.setdiff1d(mine, shared)
    out[move] = (V[move] - o) @ rot.T + o
    return out


@pytest.mark.slow
@pytest.mark.parametrize("t_true", [0.3, 0.6, 1.0])
def test_tracks_target_poses(tracker, plan, t_true):
    V = pose(plan, t_true)
    img, R, t = shoot(tracker, V, seed=int(t_true * 10))
    obs = tracker.observe(img)
    # sub-pixel corners; a marker on a panel the final pose bends (curved folding) fits its
    # flat square a little worse (1.15 px seen at t = 1 since the motion's polish changed)
    assert len(obs) >= 15 and np.median(obs.reprojection_px) < 0.2
    assert obs.reprojection_px.max() < 1.5
    # per-marker poses put the centres near the truth (single-marker depth: a few mm)
    true_c, _ = marker_points(V, tracker.faces, tracker.layout)
    rows = [tracker.layout.index_of()[i] for i in obs.ids]
    err = np.linalg.norm(obs.centres_cam - (true_c[rows] @ R.T + t), axis=1)
    assert np.median(err) < 15.0
    res = tracker.match(obs)
    assert abs(res.t_est - t_true) < 0.05
    assert res.rms_rel < 0.01 and res.max_rel < 0.01 and not res.deviation
    assert res.matched == len(obs) and len(res.ids_missing) == len(tracker.layout) - len(obs)
    # the fitted plan-to-camera motion is the camera's pose
    assert np.abs(res.R - R).max() < 0.01 and np.linalg.norm(res.t - t) < 3.0
    assert res.pose_rms_mm.shape == tracker.pose_t.shape
    json.dumps(res.to_dict()), json.dumps(obs.to_dict())
    # closed loop: where the schedule says it is now, and where it is not
    now = tracker.compare_to(t_true, obs)
    assert now.mode == "compare" and now.rms_rel < 0.01 and not now.deviation
    far = tracker.compare_to(0.0 if t_true > 0.5 else 1.0, obs)
    assert far.rms_mm > 5 * now.rms_mm


@pytest.mark.slow
def test_kabsch_fit_of_centres(plan, tracker):
    """The plain Kabsch fit of marker centres works too, limited by single-marker depth."""
    k = SheetTracker(CAMERA, tracker.layout, plan, fit="kabsch")
    obs = k.observe(shoot(k, pose(plan, 0.6), seed=6)[0])
    res = k.match(obs)
    assert res.fit == "kabsch" and abs(res.t_est - 0.6) < 0.1 and res.rms_rel < 0.02
    R, t = rigid_fit(obs.centres_cam, obs.centres_cam @ res.R.T + res.t)
    r = np.linalg.norm(obs.centres_cam @ R.T + t - (obs.centres_cam @ res.R.T + res.t), axis=1)
    assert np.allclose(R, res.R) and r.max() < 1e-9


@pytest.mark.slow
@pytest.mark.parametrize("t_true", [0.6, 1.0])
def test_turned_panel_is_flagged(plan, tracker, t_true):
    V = rotate_end_panel(plan, pose(plan, t_true), 30.0)
    obs = tracker.observe(shoot(tracker, V, seed=11)[0])
    res = tracker.match(obs)
    assert res.deviation and res.max_rel > 0.03
    # the turned panel's markers carry the residual
    z = plan.arrays
    lab = panel_regions(z["faces"], z["edges"], z["edge_assignment"])
    end = lab[tracker.layout.faces[np.argmax(tracker.layout.centres[:, 0])]]
    on_end = np.isin(res.ids_matched, tracker.layout.ids[lab[tracker.layout.faces] == end])
    assert on_end[np.argmax(res.residuals_mm)]
    assert res.residuals_mm[on_end].mean() > 3 * res.residuals_mm[~on_end].mean()
    assert tracker.compare_to(t_true, obs).deviation


@pytest.mark.slow
def test_hidden_markers(plan, tracker):
    V = pose(plan, 0.6)
    img, R, t = shoot(tracker, V, seed=5)
    seen = tracker.observe(img).ids
    corners = marker_image_corners(V, tracker.faces, tracker.layout, CAMERA, R, t)
    idx = tracker.layout.index_of()
    keep5 = seen[::3][:5]
    hide = [idx[i] for i in seen if i not in keep5]
    obs = tracker.observe(paint_over_markers(img, corners[hide]))
    assert obs.ids.tolist() == sorted(keep5.tolist())
    res = tracker.match(obs)
    assert res.matched == 5 and abs(res.t_est - 0.6) < 0.05 and res.rms_rel < 0.01
    assert set(res.ids_missing.tolist()) == set(tracker.layout.ids.tolist()) - set(keep5)
    hide = [idx[i] for i in seen if i not in keep5[:3]]
    few = tracker.observe(paint_over_markers(img, corners[hide]))
    assert len(few) == 3
    with pytest.raises(TrackingError, match=r"only 3 of the sheet's \d+ markers seen .*at "
                                            r"least 4"):
        tracker.match(few)
    with pytest.raises(TrackingError, match="only 3"):
        tracker.compare_to(0.6, few)


@pytest.mark.slow
def test_layout_of_another_mesh_refused(plan, layout):
    moved = MarkerLayout(layout.ids, layout.centres, layout.faces, layout.face_uv + 1.0,
                         layout.marker_mm)
    with pytest.raises(CalibrationError, match="another mesh"):
        SheetTracker(CAMERA, moved, plan)
    with pytest.raises(CalibrationError, match="outside the plan"):
        SheetTracker(CAMERA, layout, plan).compare_to(1.5, None)
