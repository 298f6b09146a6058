"""The installed ``stringfold`` command, as a user runs it."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest
import trimesh

from stringfold.planner.cli import main

EXE = shutil.which("stringfold")


def run(*args, cwd=None):
    cmd = [EXE, *args] if EXE else [sys.executable, "-m", "stringfold", *args]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, timeout=120)


def test_inspect_json_wavy_pleats(shared_patterns):
    r = run("inspect", "--json", str(shared_patterns / "origamisimulator" / "Curved_wavy_pleats.svg"))
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["creases_by_assignment"]["M"] == 3 and s["creases_by_assignment"]["V"] == 2
    x0, y0, x1, y1 = s["sheet_bbox_mm"]
    assert x1 - x0 == pytest.approx(y1 - y0) and x1 > x0
    assert s["intersections"] == 10  # each pleat meets the boundary twice


def test_inspect_text(capsys):
    assert main(["inspect", "builtin:curved-pleat"]) == 0
    out = capsys.readouterr().out
    assert "M 3, V 2, B 4" in out and "150.00 x 150.00 mm" in out


def test_mesh_writes_ply(tmp_path):
    out = tmp_path / "m.ply"
    r = run("mesh", "builtin:curved-crease", "-o", str(out), "--edge-length", "5")
    assert r.returncode == 0, r.stderr
    tm = trimesh.load(out, process=False)
    assert len(tm.faces) > 100 and tm.area == pytest.approx(150 * 150, rel=1e-9)


def test_mesh_unknown_format_writes_nothing(tmp_path):
    r = run("mesh", "builtin:curved-crease", "-o", str(tmp_path / "m.stl"))
    assert r.returncode == 2 and "unknown mesh format" in r.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("args", [[], ["inspect"], ["mesh"], ["fold"], ["strings"], ["plan"], ["export"],
                                  ["sim-bus"], ["rig"], ["rig", "run"], ["calibrate"],
                                  ["calibrate", "track"], ["track", "run"], ["runs"],
                                  ["rig", "resume"], ["rig", "release"], ["demo"]])
def test_help_everywhere(args):
    r = run(*args, "--help")
    assert r.returncode == 0 and "usage: stringfold" in r.stdout
    assert len(r.stdout.splitlines()) > 5


@pytest.mark.slow
def test_demo_plans_folds_on_the_emulated_rig_and_reports(tmp_path):
    cmd = [EXE] if EXE else [sys.executable, "-m", "stringfold"]
    r = subprocess.run(cmd + ["demo", "-o", str(tmp_path / "d"), "--edge-length", "10"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    d = tmp_path / "d"
    report = json.loads((d / "report.json").read_text())
    assert report["pattern"]["creases_by_assignment"] == {"M": 3, "V": 2, "B": 4}
    assert report["mesh"]["faces"] > 300
    assert report["motion"]["poses"][-1]["mean_abs_fold_angle_deg"] > 80
    assert report["plan"]["validated"]
    plan = json.loads((d / "plan.json").read_text())
    winches = max(plan["schedule"]["winch"])
    assert winches == plan["winches"]["chosen"] <= len(plan["schedule"]["loops"])
    # the rehearsal: the rig software folded the emulated sheet into the target
    rehearsal = report["rehearsal"]
    assert len(rehearsal["servos"]) == winches  # one emulated servo per winch
    assert rehearsal["completed"] and rehearsal["hausdorff_rel_to_final_target"] < 0.05
    assert max(rehearsal["max_tracking_error_mm"]) < 2.0
    assert rehearsal["reeled_mm"] == pytest.approx(rehearsal["planned_reel_mm"], abs=0.2)
    for name in ("mesh.ply", "pattern.fold", "motion.npz", "motion.glb", "motion.fold",
                 "strings.json", "strings.svg", "plan.json", "schedule.csv", "plan.fold",
                 "target.glb", "simulated.glb", "rig_log.csv", "rehearsal.json", "rehearsal.glb"):
        assert (d / name).stat().st_size > 0, name
    page = (d / "report.html").read_text()
    assert page.count("data:image/png;base64,") == 7 and "Rehearsal on the emulated rig" in page
    assert "builtin:curved-pleat" in r.stdout and "rehearsal" in r.stdout


def test_strict_flag(write_svg):
    path = write_svg('<line x1="0" y1="0" x2="100" y2="100" stroke="orange"/>')
    r = run("inspect", str(path))
    assert r.returncode == 0 and "orange" in r.stdout
    r = run("inspect", "--strict", str(path))
    assert r.returncode == 2 and "orange" in r.stderr


def test_verbosity_flags_work_after_the_command_and_version_is_quick():
    from stringfold.planner.cli import hoist_global_flags

    assert hoist_global_flags(["plan", "P", "-o", "D", "-vv", "-q"]) == ["-vv", "-q", "plan", "P", "-o", "D"]
    assert hoist_global_flags(["inspect", "--", "-v"]) == ["inspect", "--", "-v"]
    r = run("inspect", "builtin:curved-crease", "-v")
    assert r.returncode == 0 and "INFO" in r.stderr
    r = run("inspect", "builtin:curved-crease", "-q")
    assert r.returncode == 0 and "INFO" not in r.stderr
    r = run("--version")
    assert r.returncode == 0 and r.stdout.startswith("stringfold ")


def test_import_limit_flags_refuse_with_the_count(write_svg):
    path = write_svg("".join(f'<line x1="{x}" y1="0" x2="{x}" y2="100" stroke="red"/>'
                             for x in (20, 40, 60)))
    r = run("inspect", str(path), "--max-elements", "3")
    assert r.returncode == 2 and "more than the limit of 3" in r.stderr
    assert "--max-elements N raises it" in r.stderr and r.stdout == ""
    r = run("inspect", str(path), "--max-segment-pairs", "0")
    assert r.returncode == 2 and "max_segment_pairs must be a positive integer" in r.stderr
    assert run("inspect", str(path), "--max-elements", "7").returncode == 0


def test_plan_records_its_import_limits_and_hole_margin(small_plan, tmp_path):
    from stringfold.planner.cli import build_parser
    from stringfold.planner.commands.pattern_commands import pattern_inputs
    from stringfold.planner.formats.plan_files import read_plan
    from stringfold.planner.patterns.limits import DEFAULT_LIMITS

    ns = build_parser("plan").parse_args(["plan", "builtin:curved-pleat", "-o", "x",
                                          "--max-segment-pairs", "1000", "--hole-margin", "4"])
    inputs = pattern_inputs(ns)
    assert inputs["import_limits"] == {"max_elements": DEFAULT_LIMITS.max_elements,
                                       "max_segments": DEFAULT_LIMITS.max_segments,
                                       "max_segment_pairs": 1000}
    assert ns.hole_margin == 4
    default = build_parser("plan").parse_args(["plan", "builtin:curved-pleat", "-o", "x"])
    assert "import_limits" not in pattern_inputs(default)  # as a sweep task records it
    # the report's near-edge flag follows --hole-margin; plan.json keeps it (schema-valid)
    _, record, folder = small_plan
    out = tmp_path / "again"
    r = run("export", str(folder), "--format", "json", "--format", "html", "-o", str(out),
            "--hole-margin", "1000")
    assert r.returncode == 0, r.stderr
    again = read_plan(out)
    assert again.doc["inputs"]["hole_margin_mm"] == 1000
    page = (out / "report.html").read_text()
    assert f"{len(record.holes)} hole(s) closer than 1000 mm" in page
    r = run("export", str(folder), "--format", "html", "-o", str(out), "--hole-margin", "-1")
    assert r.returncode == 2 and "--hole-margin" in r.stderr
