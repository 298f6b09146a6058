"""Pose fitting and plan matching on observations made from known geometry (no images),
and how ``stringfold calibrate`` ends on errors. Fast: no rendering, no plan solve."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from stringfold.calibration.camera_model import CameraModel
from stringfold.calibration.errors import TrackingError
from stringfold.calibration.marker_detection import Observation, unit_normals
from stringfold.calibration.marker_layout import marker_points
from stringfold.calibration.marker_placement import make_marker_layout
from stringfold.calibration.pose_fitting import fit_pose, viewing_rays
from stringfold.calibration.sheet_tracking import SheetTracker
from stringfold.planner.cli import main

CAMERA = CameraModel([[1200.0, 0, 640.0], [0, 1200.0, 480.0], [0, 0, 1]],
                     [-0.05, 0.01, 0.0, 0.0, 0.0], (1280, 960))
# plan frame to camera frame: the sheet about 450 mm in front, turned 20 degrees
R_CAM = Rotation.from_euler("xyz", [160.0, 10.0, 5.0], degrees=True).as_matrix()
T_CAM = np.array([-70.0, 60.0, 450.0])


def observe(centres, corners, ids, R=R_CAM, t=T_CAM):
    """The Observation a perfect detector makes of markers at these plan points (mm)."""
    ccam = corners @ R.T + t
    n = unit_normals(ccam)
    return Observation(np.asarray(ids), CAMERA.project(ccam.reshape(-1, 3)).reshape(-1, 4, 2),
                       ccam, centres @ R.T + t, np.zeros(len(ids)), CAMERA.image_size, [],
                       normals_cam=np.stack([n, n], axis=1))


@pytest.fixture(scope="module")
def folding_square():
    """A 150 mm square folding along its diagonal (0, 90 degrees at t = 0, 1) as a plan
    record, and its marker layout."""
    rest = np.array([[0.0, 0, 0], [150, 0, 0], [150, 150, 0], [0, 150, 0]])
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    edges = np.array([[0, 1], [1, 2], [2, 3], [3, 0], [0, 2]])
    layout = make_marker_layout(rest, faces, edges, np.array(["B", "B", "B", "B", "V"]))
    axis = (rest[2] - rest[0]) / np.linalg.norm(rest[2] - rest[0])
    ts = np.linspace(0.0, 1.0, 5)
    poses = []
    for t in ts:
        V = rest.copy()
        V[3] = Rotation.from_rotvec(np.deg2rad(90 * t) * axis).apply(rest[3])
        poses.append(V)
    record = SimpleNamespace(arrays={"faces": faces, "rest_vertices": rest, "target_t": ts,
                                     "target_vertices": np.array(poses)})
    return record, layout


@pytest.mark.parametrize("fit", ["reprojection", "kabsch"])
def test_fit_pose_recovers_the_camera_pose(folding_square, fit):
    record, layout = folding_square
    centres, corners = marker_points(record.arrays["target_vertices"][2], record.arrays["faces"],
                                     layout)
    obs = observe(centres, corners, layout.ids)
    R, t, res, _ = fit_pose(centres, corners, obs, CAMERA, viewing_rays(obs.corners_px, CAMERA),
                            fit)
    assert np.abs(R - R_CAM).max() < 1e-6 and np.linalg.norm(t - T_CAM) < 1e-4
    assert res.max() < 1e-4


def test_a_displaced_marker_keeps_its_residual_under_the_robust_fit(folding_square):
    record, layout = folding_square
    centres, corners = marker_points(record.arrays["target_vertices"][2], record.arrays["faces"],
                                     layout)
    obs = observe(centres, corners, layout.ids)
    moved = corners.copy()
    moved[0] += [6.0, -4.0, 0.0]  # one marker 7 mm off its plan, across the view
    obs_moved = observe(centres, moved, layout.ids)
    obs_moved.centres_cam = obs.centres_cam  # its own (depth) estimate did not see it
    _, _, res, _ = fit_pose(centres, corners, obs_moved, CAMERA,
                            viewing_rays(obs_moved.corners_px, CAMERA), robust_px=1.0)
    assert res[0] > 5.0 and np.delete(res, 0).max() < 0.5


def test_tracker_finds_the_fold_progress_and_refuses_too_few_markers(folding_square):
    record, layout = folding_square
    tracker = SheetTracker(CAMERA, layout, record, min_markers=3)
    centres, corners = tracker.points_at(0.6)
    obs = observe(centres, corners, layout.ids)
    res = tracker.match(obs)
    assert abs(res.t_est - 0.6) < 0.02 and not res.deviation and res.max_mm < 0.1
    assert np.abs(res.R - R_CAM).max() < 1e-3
    assert tracker.compare_to(0.0, obs).deviation  # the schedule says flat: it is not
    # three markers (the fewest a rigid fit takes) are enough, two are not
    three = [0, 1, len(layout) - 1]  # on both halves of the crease, not on one line
    assert tracker.match(observe(centres[three], corners[three], layout.ids[three])).matched == 3
    with pytest.raises(TrackingError, match=r"only 2 of the sheet's \d+ markers seen"):
        tracker.match(observe(centres[:2], corners[:2], layout.ids[:2]))


def test_calibrate_errors_end_in_one_line_and_exit_code_2(tmp_path, capsys):
    # a stringfold error (a plan folder without a plan) passes to the CLI as it is
    assert main(["calibrate", "markers", str(tmp_path)]) == 2
    assert "no plan.json" in capsys.readouterr().err
    # a file that cannot be written (an OSError) is translated, with its message
    assert main(["calibrate", "board", "-o", str(tmp_path / "no" / "board.png")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("stringfold calibrate board: error:") and "board.png" in err
    assert len(err.strip().splitlines()) == 1  # no traceback
