"""Tracking verdicts that say why, on rendered photos of the small plan's sheet: a flat sheet
held against the half-folded plan deviates by position (not only by tilt), the verdict
names the check and the markers and where the sheet fits, and a camera file made for
another image size is a setup error (exit 2), not a deviation."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys

import cv2
import numpy as np
import pytest

from stringfold.calibration.camera_model import CameraModel
from stringfold.calibration.errors import CalibrationError
from stringfold.calibration.marker_placement import layout_for_plan
from stringfold.calibration.sheet_tracking import SheetTracker
from stringfold.calibration.synthetic_camera import look_at, render_sheet

CAMERA = CameraModel([[1500.0, 0, 642.0], [0, 1500.0, 478.0], [0, 0, 1]],
                     [-0.08, 0.03, 0.0, 0.0, 0.0], (1280, 960))


def _stringfold(*args):
    exe = shutil.which("stringfold")
    cmd = [exe] if exe else [sys.executable, "-m", "stringfold"]
    return subprocess.run(cmd + list(args), capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def flat_photo(small_plan, tmp_path_factory):
    """camera.json, markers.json and a photo of the flat sheet (25 deg off its normal)."""
    _, record, folder = small_plan
    out = tmp_path_factory.mktemp("verdicts")
    layout = layout_for_plan(record)
    layout.save(out / "markers.json")
    CAMERA.save(out / "camera.json")
    rest = np.asarray(record.arrays["rest_vertices"], dtype=float)
    centre = rest.mean(axis=0)
    d = np.array([0.0, -np.sin(np.deg2rad(25)), np.cos(np.deg2rad(25))])
    R, t = look_at(centre + 500 * d, centre)
    image = render_sheet(rest, record.arrays["faces"], layout, CAMERA, R, t, noise_sigma=2.0,
                         blur_sigma=0.7, seed=1)
    cv2.imwrite(str(out / "flat.png"), image)
    return {"dir": out, "image": image, "layout": layout, "record": record, "folder": folder}


def test_flat_sheet_against_the_half_folded_pose_deviates_by_position(flat_photo):
    tracker = SheetTracker(CAMERA, flat_photo["layout"], flat_photo["record"])
    obs = tracker.observe(flat_photo["image"])
    here = tracker.match(obs)
    assert here.t_est < 0.05 and not here.deviation  # flat: it is at the start
    half = tracker.compare_to(0.5, obs)
    # a fixed 3% of the diagonal would not see it (the residual is about 1.5%) ...
    assert half.max_rel < 0.03
    # ... the threshold from the plan's own motion around t = 0.5 does
    assert half.by_position and half.position_threshold_rel < half.max_rel
    assert half.position_threshold_rel >= 0.005
    assert len(half.ids_position) > 0 and set(half.ids_position) <= set(half.ids_matched)
    assert half.by_tilt and len(half.ids_tilt) > 0 and half.deviation
    # the right pose stays within its threshold
    assert not tracker.compare_to(here.t_est, obs).deviation
    doc = half.to_dict()
    json.dumps(doc)
    assert doc["by_position"] and doc["ids_position"] == half.ids_position.tolist()


def test_calibrate_track_names_check_markers_and_fitted_t(flat_photo):
    d = flat_photo["dir"]
    args = [str(flat_photo["folder"]), str(d / "flat.png"), "--camera", str(d / "camera.json"),
            "--markers", str(d / "markers.json")]
    r = _stringfold("calibrate", "track", *args, "--t", "0.5", "-o", str(d / "track.json"))
    assert r.returncode == 3, r.stderr
    line = r.stdout.strip()
    assert "DEVIATES from the plan at t = 0.500 (asked; it fits best at t = 0.0" in line
    assert "by position (max" in line and "by tilt (markers tilted" in line
    doc = json.loads((d / "track.json").read_text())
    marker = str(doc["ids_position"][0])
    assert f"markers {marker}" in line or f"marker {marker}" in line
    assert doc["t_fitted"] < 0.05 and doc["t_est"] == 0.5


def test_camera_file_of_another_image_size_is_a_setup_error(flat_photo, tmp_path):
    small = CameraModel(CAMERA.K / 2 + np.diag([0, 0, 0.5]), CAMERA.dist, (640, 480))
    small.save(tmp_path / "camera.json")
    tracker = SheetTracker(small, flat_photo["layout"], flat_photo["record"])
    with pytest.raises(CalibrationError, match=r"image is 1280 x 960 px but the camera file "
                                               r"is for 640 x 480 px"):
        tracker.observe(flat_photo["image"])
    d = flat_photo["dir"]
    r = _stringfold("calibrate", "track", str(flat_photo["folder"]), str(d / "flat.png"),
                    "--camera", str(tmp_path / "camera.json"), "--markers",
                    str(d / "markers.json"), "--t", "0")
    assert r.returncode == 2 and "DEVIATES" not in r.stdout
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "640 x 480" in lines[0] and "Traceback" not in r.stderr
