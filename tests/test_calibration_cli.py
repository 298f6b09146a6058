"""``stringfold calibrate markers|track`` on a rendered photo of a plan's sheet."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys

import cv2
import numpy as np
import pytest

from stringfold.calibration.camera_model import CameraModel
from stringfold.calibration.marker_layout import MarkerLayout
from stringfold.calibration.synthetic_camera import look_at, render_sheet


def _stringfold(*args):
    exe = shutil.which("stringfold")
    cmd = [exe] if exe else [sys.executable, "-m", "stringfold"]
    return subprocess.run(cmd + list(args), capture_output=True, text=True, timeout=300)


@pytest.mark.slow
def test_track_a_photo_of_the_sheet_against_its_plan(small_plan, tmp_path):
    plan, record, folder = small_plan
    r = _stringfold("calibrate", "markers", str(folder), "-o", str(tmp_path / "markers.json"))
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "markers.svg").stat().st_size > 0
    camera = CameraModel([[1500.0, 0, 640.0], [0, 1500.0, 480.0], [0, 0, 1]], [0.0] * 5,
                         (1280, 960))
    camera.save(tmp_path / "camera.json")
    layout = MarkerLayout.load(tmp_path / "markers.json")
    z = record.arrays
    i = int(np.argmin(np.abs(z["target_t"] - 0.6)))
    V = z["target_vertices"][i]
    R, t = look_at(V.mean(0) + [0.0, -180.0, 460.0], V.mean(0))
    image = render_sheet(V, z["faces"], layout, camera, R, t, noise_sigma=2.0, seed=1)
    cv2.imwrite(str(tmp_path / "photo.png"), image)
    args = [str(folder), str(tmp_path / "photo.png"), "--camera", str(tmp_path / "camera.json"),
            "--markers", str(tmp_path / "markers.json")]
    r = _stringfold("calibrate", "track", *args, "-o", str(tmp_path / "track.json"))
    assert r.returncode == 0, r.stderr
    result = json.loads((tmp_path / "track.json").read_text())
    assert abs(result["t_est"] - z["target_t"][i]) < 0.05 and not result["deviation"]
    assert "follows the plan" in r.stdout
    # the schedule says the sheet should be flat by now: it is not, exit status 3
    r = _stringfold("calibrate", "track", *args, "--t", "0")
    assert r.returncode == 3 and "DEVIATES" in r.stdout


def test_track_refuses_a_damaged_camera_file(small_plan, tmp_path):
    plan, record, folder = small_plan
    (tmp_path / "camera.json").write_text('{"schema": "stringfold.camera/1", "K": [[1]]}')
    (tmp_path / "photo.png").write_bytes(b"")
    r = _stringfold("calibrate", "track", str(folder), str(tmp_path / "photo.png"),
                    "--camera", str(tmp_path / "camera.json"), "--markers", "none.json")
    assert r.returncode == 2 and "camera.json" in r.stderr
