"""``stringfold track run``: the closed loop from the command line, on the emulated rig.

A video file is rendered by the synthetic camera of the emulated sheet as an open-loop run
folds it (a frame every 0.1 s of the lockstep bus's virtual clock, FFV1: lossless). Then
the command's code path (:func:`calibration.track_commands.track_run`, its arguments parsed
as the CLI parses them) runs the plan on a fresh lockstep bus, reading one frame of the
video per 0.1 s of virtual time: the same however busy the machine is. A video of a sheet
that stays flat (it does not follow) and one of a crumpled sheet (it deviates) stop the
run, with the reason and the exit code.
"""
from __future__ import annotations

import argparse
import json
import sqlite3

import dynamixel_sdk  # noqa: F401  (required: the rig's bus)
import numpy as np
import pytest

from stringfold.calibration.camera_model import CameraModel
from stringfold.calibration.marker_placement import layout_for_plan
from stringfold.calibration.synthetic_camera import look_at, render_sheet
from stringfold.calibration.track_commands import add_track_run_arguments, track_run
from stringfold.firmware_sim.lockstep import LockstepBus
from stringfold.firmware_sim.plant import ConstantLoadPlant
from stringfold.firmware_sim.winch_plant import WinchSettings, plant_from_plan
from stringfold.planner import EXIT_BAD_INPUT, EXIT_FAULT, EXIT_VERDICT, StringfoldError
from stringfold.rig import FoldRunner, MotorsBus, SafetyEnvelope, Winch

cv2 = pytest.importorskip("cv2")

BAUD = 1_000_000
PERIOD_S = 0.1
#: the emulated sheet steps every 50 ms of bus time (20 ms by default): the sheet is what
#: costs here, and the camera sees it every 100 ms
PLANT = WinchSettings(period_s=0.05)
CAMERA = CameraModel([[900.0, 0, 320.0], [0, 900.0, 240.0], [0, 0, 1]], [0.0] * 5, (640, 480))


class _Recorder:
    """A run sink rendering the emulated sheet every PERIOD_S of the run's clock."""

    def __init__(self, render, plant):
        self.render, self.plant, self.frames, self.next_s = render, plant, [], 0.0

    def cycle(self, row) -> None:
        if row.time_s >= self.next_s - 1e-9:
            self.frames.append(self.render(self.plant.snapshot()["vertices"]))
            self.next_s += PERIOD_S

    def event(self, kind, detail="", cycle=None) -> None:
        pass


def _write_video(path, frames) -> str:
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), 1 / PERIOD_S, (640, 480),
                        False)
    assert w.isOpened()
    for f in frames:
        w.write(f)
    w.release()
    return str(path)


@pytest.fixture(scope="module")
def rehearsal(small_plan, tmp_path_factory):
    """The calibration folder and the videos: folding (and its first 0.8 s), flat,
    crumpled."""
    plan, record, folder = small_plan
    out = tmp_path_factory.mktemp("track_run")
    cal = out / "cal"
    cal.mkdir()
    CAMERA.save(cal / "camera.json")
    layout = layout_for_plan(record)
    layout.save(cal / "markers.json")
    centre = record.arrays["rest_vertices"].mean(axis=0)
    R, t = look_at(centre + [0.0, -200.0, 420.0], centre)
    faces = record.arrays["faces"]

    def render(vertices):
        return render_sheet(vertices, faces, layout, CAMERA, R, t, supersample=1,
                            noise_sigma=1.0, seed=0)

    sched = record.schedule
    ids = list(range(1, sched.lengths.shape[1] + 1))
    plant = plant_from_plan(folder, ids, PLANT)
    rec = _Recorder(render, plant)
    with LockstepBus.from_ids(ids, baud=BAUD, return_delay=0, plant=plant) as sim, \
            MotorsBus(sim.port_handler(), ids, baud=BAUD, time_source=sim.clock) as bus:
        runner = FoldRunner(bus, [Winch(i, k) for k, i in enumerate(ids)],
                            SafetyEnvelope(max_reel_mm=30, max_speed_mm_s=6))
        runner.prepare()
        runner.home()
        runner.run(sched, sinks=[rec], hold_at_end=True)
        sim.clock.sleep(PERIOD_S)
        rec.frames += [render(plant.snapshot()["vertices"])] * 10  # then the held sheet
    rest = np.asarray(record.arrays["rest_vertices"], dtype=float)
    r2 = ((rest[:, :2] - rest[:, :2].mean(axis=0)) ** 2).sum(axis=1)
    crumpled = rest + np.c_[np.zeros((len(rest), 2)), 25.0 * np.exp(-r2 / 800.0)]  # a bulge
    return {"cal": cal, "folding": _write_video(out / "folding.mkv", rec.frames),
            "short": _write_video(out / "short.mkv", rec.frames[:8]),
            "flat": _write_video(out / "flat.mkv", [render(rest)] * 60),
            "crumpled": _write_video(out / "crumpled.mkv", [render(crumpled)] * 20),
            "frames": len(rec.frames), "final": plant.snapshot()["vertices"]}


def _args(small_plan, rehearsal, video, journal, *extra):
    p = argparse.ArgumentParser()
    add_track_run_arguments(p)
    return p.parse_args([str(small_plan[2]), "--camera", rehearsal[video], "--calibration",
                         str(rehearsal["cal"]), "--port", "lockstep", "--baud", str(BAUD),
                         "--journal", str(journal), "--yes", *extra])


def _track(small_plan, rehearsal, video, tmp_path, *extra, sheet=True):
    """Run the command on a lockstep bus: (exit code or the error, journal rows, torque ...).

    ``sheet``: the emulated sheet on the threads, else a constant pull of 2 N on each (the
    camera sees the video either way: for a video of a sheet that does not follow, the
    sheet on the threads is not what the test is about, and costs most of its time)."""
    sched = small_plan[1].schedule
    ids = list(range(1, sched.lengths.shape[1] + 1))
    plant = (plant_from_plan(small_plan[2], ids, PLANT) if sheet else
             ConstantLoadPlant({i: 0.02 for i in ids}))
    journal = tmp_path / "runs.sqlite"
    out = tmp_path / "out.txt"
    with LockstepBus.from_ids(ids, baud=BAUD, return_delay=0, plant=plant) as sim:
        def open_bus(port, bus_ids, baud):
            assert port == "lockstep" and list(bus_ids) == ids and baud == BAUD
            return MotorsBus(sim.port_handler(), bus_ids, baud=baud, time_source=sim.clock)

        with out.open("w") as f:
            try:
                result = track_run(_args(small_plan, rehearsal, video, journal, *extra),
                                   open_bus=open_bus, out=f)
            except (StringfoldError, KeyboardInterrupt) as exc:
                result = exc
        torque = [sim.servo(i).torque_on for i in ids]
    db = sqlite3.connect(journal)
    db.row_factory = sqlite3.Row
    run = dict(db.execute("SELECT * FROM runs").fetchone())
    frames = [(r["cycle"], json.loads(r["detail"])) for r in db.execute(
        "SELECT cycle, detail FROM events WHERE kind = 'frame' ORDER BY rowid")]
    cycles = db.execute("SELECT COUNT(*) FROM cycles").fetchone()[0]
    reel_mm = np.array(db.execute("SELECT MAX(commanded_mm) FROM cycle_winches GROUP BY winch "
                                  "ORDER BY winch").fetchall(), dtype=float).ravel()
    db.close()
    snap = plant.snapshot() if sheet else None
    return result, run, frames, cycles, torque, out.read_text(), snap, reel_mm


@pytest.mark.slow
def test_a_video_of_the_sheet_folding_paces_the_run_to_the_end_and_it_holds(
        small_plan, rehearsal, tmp_path):
    from stringfold.planner import hausdorff_rel

    result, run, frames, cycles, torque, out, snap, _ = _track(small_plan, rehearsal,
                                                               "folding", tmp_path)
    assert result == 0, result
    assert run["outcome"] == "completed" and run["holding"] == 1 and all(torque)
    assert "holding the final lengths" in out and "rig release" in out
    doc = json.loads(run["rig_config"])["closed_loop"]
    assert doc["frame_period_s"] == pytest.approx(PERIOD_S)
    # one frame per 0.1 s of virtual time: every 10th control cycle, each one tracked
    n = len(frames)
    assert [f["frame"] for _, f in frames] == list(range(n))
    assert [c for c, _ in frames] == [10 * k for k in range(n)]
    assert n == pytest.approx(cycles / 10, abs=1)
    t_est = np.array([f["t_est"] for _, f in frames])
    assert all(f["error"] is None and not f["deviation"] for _, f in frames)
    assert t_est[0] < 0.1 and t_est[-1] > 0.9 and np.all(np.diff(t_est) > -0.03)
    assert max(abs(f["lag"]) for _, f in frames) < 0.1  # the sheet kept up: full speed
    assert all(f["rate"] == 1.0 for _, f in frames)
    diag = small_plan[0].pattern.diagonal
    assert hausdorff_rel(small_plan[0].motion.vertices[-1], snap["vertices"], diag) < 0.05


@pytest.mark.slow
def test_a_sheet_that_does_not_follow_holds_then_stops_the_run(small_plan, rehearsal,
                                                               tmp_path):
    result, run, frames, cycles, torque, out, _, reel_mm = _track(
        small_plan, rehearsal, "flat", tmp_path, "--max-hold", "1.5", sheet=False)
    assert isinstance(result, StringfoldError) and result.exit_code == EXIT_FAULT
    assert "has not followed the schedule for 1.5 s" in str(result)
    assert run["outcome"] == "stopped" and "has not followed" in run["stop_reason"]
    assert not run["holding"] and not any(torque)  # the safe stop ran
    t_est = [f["t_est"] for _, f in frames]
    assert max(t_est) < 0.05  # the camera saw it flat all along ...
    lags = [f["lag"] for _, f in frames if f["lag"] is not None]
    assert max(lags) > 0.15 and frames[-2][1]["rate"] == 0.0  # ... lagging: held
    # held early: the winches reeled in only a fraction of the plan
    reel = small_plan[1].schedule.lengths[0] - small_plan[1].schedule.lengths[-1]
    assert (reel_mm < 0.5 * reel).all()


@pytest.mark.slow
def test_a_crumpled_sheet_deviates_and_stops_the_run_with_exit_3(small_plan, rehearsal,
                                                                 tmp_path):
    result, run, frames, cycles, torque, out, _, _ = _track(small_plan, rehearsal, "crumpled",
                                                            tmp_path, sheet=False)
    assert isinstance(result, StringfoldError) and result.exit_code == EXIT_VERDICT
    assert "off the plan in 3 frames in a row" in str(result)
    # the stop says which check found it, and the markers
    assert "by position (" in str(result) or "by tilt (" in str(result)
    assert "marker" in str(result).split(" by ", 1)[1]
    assert run["outcome"] == "stopped" and "off the plan" in run["stop_reason"]
    assert not any(torque)
    assert len(frames) == 3 and all(f["deviation"] and f["by"] for _, f in frames)


def test_the_cli_has_track_run_and_a_missing_camera_file_is_bad_input(small_plan, tmp_path,
                                                                     capsys):
    from stringfold.planner.cli import main

    with pytest.raises(SystemExit) as e:
        main(["track", "run", "--help"])
    assert e.value.code == 0
    text = capsys.readouterr().out
    for option in ("--camera", "--calibration", "--release-at-end", "--journal", "--max-hold"):
        assert option in text
    video = tmp_path / "v.mkv"
    _write_video(video, [np.zeros((480, 640), np.uint8)])
    journal = tmp_path / "j.sqlite"
    code = main(["track", "run", str(small_plan[2]), "--camera", str(video), "--calibration",
                 str(tmp_path), "--port", "/dev/null-port", "--yes", "--journal", str(journal)])
    err = capsys.readouterr().err
    assert code == EXIT_BAD_INPUT and "camera.json: missing" in err and "Traceback" not in err
    assert not journal.exists()  # nothing started
    with pytest.raises(StringfoldError, match="frames are 640 x 480 px, camera.json was "
                       "calibrated at 320 x 240") as e:
        CameraModel([[300.0, 0, 160.0], [0, 300.0, 120.0], [0, 0, 1]], [0.0] * 5,
                    (320, 240)).save(tmp_path / "camera.json")
        layout_for_plan(small_plan[1]).save(tmp_path / "markers.json")
        track_run(_args(small_plan, {"v": str(video), "cal": tmp_path}, "v", journal),
                  open_bus=lambda *a: pytest.fail("the bus was opened"))
    assert e.value.exit_code == EXIT_BAD_INPUT and not journal.exists()


@pytest.mark.slow
def test_ctrl_c_stops_the_winches_and_closes_the_journal(small_plan, rehearsal, tmp_path,
                                                         monkeypatch):
    from stringfold.calibration.track_run import VideoSource

    grab = VideoSource.grab

    def grab_then_ctrl_c(self):
        if self.frames == 5:
            raise KeyboardInterrupt
        return grab(self)

    monkeypatch.setattr(VideoSource, "grab", grab_then_ctrl_c)
    result, run, frames, cycles, torque, out, _, _ = _track(small_plan, rehearsal, "folding",
                                                            tmp_path, sheet=False)
    assert isinstance(result, KeyboardInterrupt)  # the CLI: exit 130
    assert run["outcome"] == "interrupted" and run["ended_utc"] and not run["holding"]
    assert not any(torque) and len(frames) == 5 and cycles == 50  # stopped in cycle 50


@pytest.mark.slow
def test_a_camera_that_loses_the_sheet_stops_the_run(small_plan, rehearsal, tmp_path):
    result, run, frames, cycles, torque, out, _, _ = _track(small_plan, rehearsal, "short",
                                                            tmp_path, "--stale", "1", sheet=False)
    assert isinstance(result, StringfoldError) and result.exit_code == EXIT_FAULT
    assert "the camera has not seen the sheet for 1 s" in str(result)
    assert "the end of the video after 8 frames" in str(result)
    assert run["outcome"] == "stopped" and not any(torque)
    assert [f["error"] is None for _, f in frames[:8]] == [True] * 8
    assert all("end of the video" in f["error"] for _, f in frames[8:])
