"""Camera intrinsics: ChArUco calibration from rendered views, camera.json, board images."""
from __future__ import annotations

import json
import sys

import cv2
import numpy as np
import pytest

from stringfold.calibration.camera_model import CameraModel
from stringfold.calibration.charuco_calibration import (
    calibrate_charuco,
    charuco_board_image,
    detect_charuco,
    make_charuco_board,
    write_charuco_board_png,
)
from stringfold.calibration.errors import CalibrationError
from stringfold.calibration.images import load_images
from stringfold.calibration.synthetic_camera import look_at, render_board

TRUE = CameraModel([[800.0, 0, 322.0], [0, 805.0, 238.0], [0, 0, 1]],
                   [-0.12, 0.05, 0.001, -0.0005, 0.0], (640, 480))


def board_views(board, n, seed=1):
    """n seeded views of the board (7 x 5 squares of 30 mm) from 330-500 mm, tilted 10-40 deg."""
    rng = np.random.default_rng(seed)
    sx, sy = board.getChessboardSize()
    sq = board.getSquareLength()
    centre = np.array([sx * sq / 2, sy * sq / 2, 0.0])
    out = []
    for i in range(n):
        dist = rng.uniform(330, 500)
        th, ph = np.deg2rad(rng.uniform(10, 40)), rng.uniform(0, 2 * np.pi)
        eye = centre + dist * np.array([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph),
                                        -np.cos(th)])
        target = centre + np.array([rng.uniform(-30, 30), rng.uniform(-20, 20), 0])
        R, t = look_at(eye, target, up=(0, -1, 0))
        out.append(render_board(board, TRUE, R, t, noise_sigma=2.0, blur_sigma=0.7, seed=i))
    return out


@pytest.fixture(scope="module")
def board():
    return make_charuco_board(7, 5, 30.0, 22.0, "DICT_5X5_100")


@pytest.fixture(scope="module")
def views(board):
    return board_views(board, 12)


def test_calibration_recovers_known_intrinsics(board, views):
    result = calibrate_charuco(views, board)
    cam, rms, per_image = result
    assert cam.image_size == (640, 480)
    for got, want in ((cam.fx, TRUE.fx), (cam.fy, TRUE.fy), (cam.cx, TRUE.cx),
                      (cam.cy, TRUE.cy)):
        assert abs(got - want) / want < 0.01, (got, want)
    assert rms < 0.5
    assert per_image.shape == (12,) and np.all(np.isfinite(per_image))
    assert np.all(per_image < 0.5)
    assert result.used.all() and (result.corners_per_image >= 8).all()
    # inside the part of the image the views covered, the recovered lens maps points
    # where the true one does, within 2 px (cx, cy are each within a pixel; the far
    # corners, which no view covered, are extrapolated: see the coverage tests)
    pts = np.array([[x, y, 400.0] for x in (-100, 0, 100) for y in (-75, 0, 75)])
    assert np.abs(cam.project(pts) - TRUE.project(pts)).max() < 2.0
    json.dumps(result.to_dict())


def frame_views(board, n, seed=3):
    """n seeded views with the board's centre anywhere over the frame (15-85% across and
    down), 280-420 mm away, tilted 30-55 deg: corners near every image corner."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    sx, sy = board.getChessboardSize()
    sq = board.getSquareLength()
    centre = np.array([sx * sq / 2, sy * sq / 2, 0.0])
    w, h = TRUE.image_size
    out = []
    for i in range(n):
        fu, fv = rng.uniform(0.15, 0.85, 2)
        dist = rng.uniform(280, 420)
        th, ph = np.deg2rad(rng.uniform(30, 55)), rng.uniform(0, 2 * np.pi)
        eye = centre + dist * np.array([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph),
                                        -np.cos(th)])
        R, t = look_at(eye, centre, up=(0, -1, 0))
        # turn the camera so that the board's centre is seen at (fu w, fv h)
        d = np.array([(fu * w - TRUE.cx) / TRUE.fx, (fv * h - TRUE.cy) / TRUE.fy, 1.0])
        d /= np.linalg.norm(d)
        axis = np.cross([0.0, 0.0, 1.0], d)
        turn = Rotation.from_rotvec(axis / np.linalg.norm(axis)
                                    * np.arcsin(np.linalg.norm(axis))).as_matrix()
        out.append(render_board(board, TRUE, turn @ R, turn @ t, noise_sigma=2.0,
                                blur_sigma=0.7, seed=100 + i))
    return out


def mapping_error_px(cam):
    """How far the fitted lens maps the true lens's rays over the whole frame (9 x 7 pixels,
    the image corners included), px."""
    w, h = TRUE.image_size
    px = np.array([[u, v] for u in np.linspace(0, w - 1, 9) for v in np.linspace(0, h - 1, 7)])
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)
    und = cv2.undistortPoints(px.reshape(-1, 1, 2), TRUE.K, TRUE.dist, criteria=crit)
    rays = np.c_[und.reshape(-1, 2), np.ones(len(px))] * 400.0
    return np.linalg.norm(cam.project(rays) - px, axis=1)


def test_centre_only_views_draw_the_coverage_warning(board, views, caplog):
    result = calibrate_charuco(views, board)
    assert result.coverage.reach < 0.7 and result.coverage.cells <= 0.5
    assert result.distortion == "k1,k2" and result.camera.dist[4] == 0.0  # k3 not fitted
    assert len(result.warnings) == 1 and "low coverage" in result.warnings[0]
    assert "low coverage" in caplog.text
    assert result.held_out and result.held_out_rms_px < 0.5
    # forced to fit k3 on them, it extrapolates far off at the image corners, and says so
    forced = calibrate_charuco(views, board, distortion="k1,k2,k3")
    assert mapping_error_px(forced.camera).max() > 10
    assert any("low coverage for distortion k1,k2,k3" in w for w in forced.warnings)
    assert mapping_error_px(result.camera).max() < mapping_error_px(forced.camera).max() / 3
    with pytest.raises(CalibrationError, match=r"low coverage.*--strict"):
        calibrate_charuco(views, board, strict=True)


def test_full_frame_views_give_intrinsics_and_corner_mapping(board):
    big = make_charuco_board(10, 7, 20.0, 15.0, "DICT_5X5_100")
    result = calibrate_charuco(frame_views(big, 20), big)
    cam = result.camera
    assert not result.warnings and result.coverage.cells == 1.0 and result.coverage.reach > 0.7
    assert cam.fx == pytest.approx(TRUE.fx, rel=1e-3) and cam.fy == pytest.approx(TRUE.fy,
                                                                                 rel=1e-3)
    # the principal point to a pixel: 0.1% of it (0.3 px) is below what the rendered
    # corners hold (0.1 px RMS even without noise)
    assert abs(cam.cx - TRUE.cx) < 1.0 and abs(cam.cy - TRUE.cy) < 1.0
    assert mapping_error_px(cam).max() < 2.0
    assert len(result.held_out) == 4 and result.held_out_rms_px < 0.3


def test_dropped_views_are_listed_with_why(board, views):
    blurred = cv2.GaussianBlur(views[0], (0, 0), 8.0)
    result = calibrate_charuco(list(views[:6]) + [blurred], board,
                               names=[f"v{i}" for i in range(6)] + ["blurred.png"])
    assert result.dropped == [("blurred.png", result.dropped[0][1])]
    assert "no board corners found" in result.dropped[0][1] or "fewer than" in \
        result.dropped[0][1]
    doc = result.to_dict()
    assert doc["dropped"][0]["image"] == "blurred.png" and doc["coverage"]["cells"] > 0


def test_calibrate_camera_cli_lists_views_and_warns(board, views, tmp_path):
    import subprocess

    paths = []
    for i, v in enumerate(views):
        paths.append(tmp_path / f"view{i:02d}.png")
        cv2.imwrite(str(paths[-1]), v)
    cv2.imwrite(str(tmp_path / "blurred.png"), cv2.GaussianBlur(views[0], (0, 0), 8.0))
    files = [str(p) for p in paths] + [str(tmp_path / "blurred.png")]
    cmd = [sys.executable, "-m", "stringfold", "calibrate", "camera", *files,
           "-o", str(tmp_path / "camera.json")]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "low coverage" in r.stderr and "Add views with the board near every image corner" \
        in r.stderr
    assert "blurred.png: dropped:" in r.stdout and "held-out check:" in r.stdout
    assert all(f"view{i:02d}.png: " in r.stdout for i in range(len(views)))
    assert "distortion k1,k2 (k3 fixed at 0" in r.stdout
    quality = json.loads((tmp_path / "camera.json").read_text())["quality"]
    assert quality["distortion"] == "k1,k2" and "low coverage" in quality["warnings"][0]
    assert quality["coverage"]["reach"] < 0.7 and quality["dropped"][0]["image"].endswith(
        "blurred.png")
    assert CameraModel.load(tmp_path / "camera.json").quality == quality
    r = subprocess.run(cmd + ["--strict"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "low coverage" in r.stderr and "Traceback" not in r.stderr


def test_too_few_views_refused(board, views):
    with pytest.raises(CalibrationError, match=r"only 3 usable views .*need 5"):
        calibrate_charuco(views[:3], board)


def test_views_without_the_board_refused_with_counts(board, views):
    blank = [np.full((480, 640), 128, np.uint8)] * 5
    with pytest.raises(CalibrationError, match=r"only 1 usable views.*blank 0: 0"):
        calibrate_charuco(views[:1] + blank, board,
                          names=["v0"] + [f"blank {i}" for i in range(5)])


def test_images_of_different_sizes_refused(board, views):
    small = cv2.resize(views[1], (320, 240))
    with pytest.raises(CalibrationError, match=r"b.png: image is 320 x 240 px"):
        calibrate_charuco([views[0], small], board, names=["a.png", "b.png"])


def test_load_images_names_unreadable_file(tmp_path):
    bad = tmp_path / "nope.png"
    bad.write_text("not an image")
    with pytest.raises(CalibrationError, match="nope.png"):
        load_images([bad])


def test_camera_json_round_trip(tmp_path):
    path = TRUE.save(tmp_path / "camera.json")
    doc = json.loads(path.read_text())
    assert doc["schema"] == "stringfold.camera/1" and doc["units"]["K"] == "px"
    back = CameraModel.load(path)
    assert np.array_equal(back.K, TRUE.K) and np.array_equal(back.dist, TRUE.dist)
    assert back.image_size == TRUE.image_size


@pytest.mark.parametrize("damage, field", [
    (lambda d: d["K"][1].pop(), "field K/1"),
    (lambda d: d.pop("dist"), "'dist' is a required property"),
    (lambda d: d.__setitem__("image_size", [640, "480"]), "field image_size/1"),
    (lambda d: d["K"][2].__setitem__(2, 2.0), "field K: last row"),
    (lambda d: d["K"][0].__setitem__(0, -5.0), "field K: focal"),
    (lambda d: d.__setitem__("dist", [0.1, 0.2, 0.3]), "field dist: 3 coefficients"),
    (lambda d: d.__setitem__("schema", "stringfold.plan/1"), "field schema"),
])
def test_damaged_camera_file_names_file_and_field(tmp_path, damage, field):
    doc = TRUE.to_dict()
    damage(doc)
    path = tmp_path / "cam.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(CalibrationError) as err:
        CameraModel.load(path)
    assert str(path) in str(err.value) and field in str(err.value)


def test_malformed_camera_json_names_line(tmp_path):
    path = tmp_path / "cam.json"
    path.write_text('{\n"schema": "stringfold.camera/1",\n"K": [1, 2,,]\n}')
    with pytest.raises(CalibrationError, match=r"cam.json:3: malformed JSON"):
        CameraModel.load(path)


def test_board_png_prints_at_scale_and_is_detected(tmp_path, board):
    from PIL import Image

    info = write_charuco_board_png(tmp_path / "board.png", board, dpi=150, margin_mm=10)
    img = Image.open(tmp_path / "board.png")
    assert tuple(round(v) for v in img.info["dpi"]) == (150, 150)
    # 7 x 30 mm + 2 x 10 mm = 230 mm wide, 170 mm high at 150 dpi
    assert img.size == (round(230 / 25.4 * 150), round(170 / 25.4 * 150))
    assert info["size_mm"] == pytest.approx([230, 170], abs=0.2)
    assert info["square_mm"] == 30.0 and info["marker_mm"] == 22.0
    corners, ids = detect_charuco(np.asarray(img), board)
    assert len(ids) == 6 * 4
    # the first inner corner is one square and the margin in from the page corner
    px_per_mm = 150 / 25.4
    first = corners[list(ids).index(0)]
    assert first == pytest.approx([(10 + 30) * px_per_mm - 0.5] * 2, abs=1.0)
    assert charuco_board_image(board, 150, 10).shape == (img.size[1], img.size[0])


def test_board_arguments_checked():
    with pytest.raises(CalibrationError, match="smaller than square_mm"):
        make_charuco_board(5, 5, 20.0, 20.0)
    with pytest.raises(CalibrationError, match="has 50 markers; a 11 x 10 board needs 55"):
        make_charuco_board(11, 10, 20.0, 15.0, "DICT_4X4_50")
    with pytest.raises(CalibrationError, match="unknown ArUco dictionary"):
        make_charuco_board(5, 5, 20.0, 15.0, "DICT_9X9_1")
