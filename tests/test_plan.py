"""``stringfold plan`` and ``stringfold export``: the validated plan and its files."""
from __future__ import annotations

import base64
import copy
import dataclasses
import csv
import io
import json
from html.parser import HTMLParser

import jsonschema
import numpy as np
import pytest
import trimesh

from stringfold.planner import load_pattern
from stringfold.planner.cli import main
from stringfold.planner.errors import PatternError
from stringfold.planner.formats.plan_files import plan_schema, read_plan
from stringfold.planner.formats.plan_folder import save_plan
from stringfold.planner.plan.pipeline import PlanOptions, make_plan
from stringfold.planner.strings.planning import StringOptions
from stringfold.planner import hausdorff_rel

PLEAT = "builtin:curved-pleat?pleats=3"


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    """The built-in pleat planned end to end (about 30 s) and written to a folder."""
    pattern = load_pattern(PLEAT, epsilon=8.0)
    plan = make_plan(pattern, PlanOptions(), edge_length=8.0)
    out = tmp_path_factory.mktemp("plan")
    record, paths = save_plan(plan, out)
    return plan, record, out


@pytest.mark.slow
def test_builtin_plan_passes_validation(planned):
    plan, record, out = planned
    v = plan.solution.validation
    assert plan.validated and v.accepted
    # within 5% of the sheet diagonal at every matched time, from flat to folded
    assert len(v.hausdorff_rel) == len(plan.motion.t) and (v.hausdorff_rel <= 0.05).all()
    # it folds: the flat sheet is far from the final target
    assert hausdorff_rel(plan.mesh.vertices, v.simulated.vertices[-1], plan.pattern.diagonal) > 0.08
    sched = plan.solution.schedule
    assert sched.time_s[0] == 0 and (np.diff(sched.time_s) > 0).all()
    assert np.abs(sched.rates).max() == pytest.approx(plan.options.max_speed, rel=1e-6)
    # every thread reels in (its strings shorten) and starts at its flat length
    assert (sched.lengths[-1] < sched.lengths[0]).all()
    pv = plan.points.vertex
    flat = [np.linalg.norm(np.diff(plan.mesh.vertices[pv[lp.points]], axis=0), axis=1).sum()
            for lp in plan.solution.loops]
    assert sched.lengths[0] == pytest.approx(flat, abs=1e-6)


@pytest.mark.slow
def test_per_loop_schedule_beats_the_uniform_pull_that_needs_props(planned):
    plan, record, out = planned
    assert plan.uniform.props  # the paper's pull leaves strings too short: props
    assert plan.uniform_props is not None
    best = plan.solution.validation.hausdorff_rel_max
    assert best < plan.uniform.validation.hausdorff_rel_max
    assert best < plan.uniform_props.validation.hausdorff_rel_max
    assert not plan.solution.props  # per-loop threads need none
    comp = record.doc["comparisons"]
    assert comp["uniform"]["props"] and comp["uniform"]["props"][0]["loop"].startswith("L")


@pytest.mark.slow
def test_every_selected_string_is_in_exactly_one_thread(planned):
    plan, record, out = planned
    for res in plan.results:
        used = sorted(k for lp in res.loops for k in lp.strings)
        assert used == list(range(len(res.strings)))
        for lp in res.loops:  # a thread's points follow its strings
            for k, (a, b) in zip(lp.strings, zip(lp.points[:-1], lp.points[1:])):
                assert sorted(res.pairs[k].tolist()) == sorted([a, b])


@pytest.mark.slow
def test_plan_json_validates_and_loads_back_into_the_same_plan(planned):
    plan, record, out = planned
    doc = json.loads((out / "plan.json").read_text())
    jsonschema.Draft202012Validator(plan_schema()).validate(doc)
    assert doc["schema"] == "stringfold.plan/1" and doc["units"]["length"] == "mm"
    back = read_plan(out)
    assert back.document() == doc == record.doc  # what was written is what the plan said
    s, orig = back.schedule, plan.solution.schedule
    assert s.kind == orig.kind and s.kind in ("per-loop", "shared-winch")
    np.testing.assert_allclose(s.time_s, orig.time_s, atol=1e-4)
    np.testing.assert_allclose(s.lengths, orig.lengths, atol=1e-4)
    np.testing.assert_array_equal(s.winch, orig.winch)
    assert [(lp.points, lp.strings, lp.closed) for lp in back.loops] == \
        [(lp.points, lp.strings, lp.closed) for lp in plan.solution.loops]
    mesh = back.rebuild_mesh()  # the sheet, for the emulated winches
    np.testing.assert_array_equal(mesh.faces, plan.mesh.faces)
    ids = {h["id"] for h in back.holes}
    assert ids == {p for lp in plan.solution.loops for p in lp.points}
    np.testing.assert_allclose(back.arrays["simulated_vertices"],
                               plan.solution.validation.simulated.vertices)
    sol = doc["solutions"][doc["chosen"]]
    assert sol["validation"]["hausdorff_rel_max"] == pytest.approx(
        plan.solution.validation.hausdorff_rel_max, abs=1e-6)
    assert set(doc["seconds"]) >= {"mesh", "motion", "modes", "selection", "validation"}


@pytest.mark.slow
@pytest.mark.parametrize("damage, field", [
    (lambda d: d.pop("schedule"), "schedule"),
    (lambda d: d["schedule"]["length_mm"].pop(), "schedule/length_mm"),
    (lambda d: d["solutions"][0]["validation"].update(hausdorff_rel_max="big"),
     "solutions/0/validation/hausdorff_rel_max"),
    (lambda d: d.update(chosen=99), "chosen"),
])
def test_a_damaged_plan_json_is_refused_naming_the_field(planned, tmp_path, damage, field):
    plan, record, out = planned
    doc = copy.deepcopy(record.doc)
    damage(doc)
    (tmp_path / "plan.json").write_text(json.dumps(doc))
    with pytest.raises(PatternError) as e:
        read_plan(tmp_path)
    assert field in str(e.value) and "plan.json" in str(e.value)


@pytest.mark.slow
def test_schedule_csv_matches_the_plan(planned):
    plan, record, out = planned
    rows = list(csv.DictReader(io.StringIO((out / "schedule.csv").read_text())))
    assert list(rows[0]) == ["time_s", "loop", "length_mm", "rate_mm_s", "cut_length_mm"]
    sched = plan.solution.schedule
    assert len(rows) == sched.lengths.size
    last = [r for r in rows if float(r["time_s"]) == pytest.approx(sched.time_s[-1], abs=1e-4)]
    assert [float(r["length_mm"]) for r in last] == pytest.approx(sched.lengths[-1], abs=1e-3)
    assert {r["loop"] for r in rows} == {f"L{q}" for q in range(1, len(plan.solution.loops) + 1)}
    # every row, time-major: lengths and rates as the schedule has them
    assert [float(r["length_mm"]) for r in rows] == pytest.approx(sched.lengths.ravel(), abs=1e-3)
    assert [float(r["rate_mm_s"]) for r in rows] == pytest.approx(sched.rates.ravel(), abs=1e-3)
    assert [float(r["time_s"]) for r in rows] == pytest.approx(
        np.repeat(sched.time_s, sched.lengths.shape[1]), abs=1e-3)


@pytest.mark.slow
def test_export_writes_the_same_files_again(planned, tmp_path):
    plan, record, out = planned
    again = tmp_path / "again"
    assert main(["export", str(out), "--format", "csv", "--format", "json", "--format", "fold",
                 "-o", str(again)]) == 0
    for name in ("schedule.csv", "plan.json", "plan.fold"):
        assert (again / name).read_bytes() == (out / name).read_bytes(), name


@pytest.mark.slow
def test_plan_fold_and_glb_hold_every_pose(planned):
    plan, record, out = planned
    fold = json.loads((out / "plan.fold").read_text())
    assert fold["frame_unit"] == "mm" and fold["stringfold:loops"] == record.solution["loops"]
    kinds = [f["stringfold:kind"] for f in fold["file_frames"]]
    assert kinds.count("target") == len(plan.motion.t)
    assert kinds.count("simulated") == len(plan.solution.schedule.t)
    assert len(fold["stringfold:holes"]) == len(record.holes)
    scene = trimesh.load(out / "simulated.glb")
    assert len(scene.geometry) == 1  # one mesh, the poses are its morph targets (metres)
    np.testing.assert_allclose(scene.geometry["simulated"].vertices,
                               plan.solution.validation.simulated.vertices[0] * 1e-3, atol=1e-6)


class _Images(HTMLParser):
    def __init__(self):
        super().__init__()
        self.src, self.links = [], []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            self.src.append(a.get("src", ""))
        for key in ("href", "src"):
            if key in a and a[key] and not a[key].startswith("data:"):
                self.links.append(a[key])


@pytest.mark.slow
def test_report_is_one_self_contained_page_with_every_figure(planned):
    plan, record, out = planned
    text = (out / "report.html").read_text()
    parser = _Images()
    parser.feed(text)
    assert len(parser.src) == 5 and not parser.links  # nothing to fetch
    for src in parser.src:
        head, data = src.split(",", 1)
        assert head == "data:image/png;base64"
        assert base64.b64decode(data)[:8] == b"\x89PNG\r\n\x1a\n"
    assert "<span class='ok'>validated</span>" in text and "Precrease the sheet" in text
    for hole in record.holes:  # rigging: every hole to punch, in mm
        assert f"actuation_points[{hole['id']}]" in text and f"{hole['u'][0]:.2f}" in text
    for lp in record.solution["loops"]:
        assert lp["name"] in text


@pytest.mark.slow
def test_same_input_same_plan_in_one_process_or_several():
    pattern = load_pattern(PLEAT, epsilon=12.0)
    o = PlanOptions(strings=StringOptions(omega=0.01, solutions=2), rounds=1, jobs=1)
    a = make_plan(pattern, o, edge_length=12.0, compare=False)
    b = make_plan(pattern, dataclasses.replace(o, jobs=2), edge_length=12.0, compare=False)
    assert len(a.results) == len(b.results) == 2
    for x, y in zip(a.results, b.results):
        assert x.pairs.tolist() == y.pairs.tolist()
        np.testing.assert_array_equal(x.validation.hausdorff_rel, y.validation.hausdorff_rel)
        np.testing.assert_array_equal(x.validation.simulated.vertices, y.validation.simulated.vertices)


def test_bad_plan_options_fail_before_any_work(tmp_path, capsys):
    out = tmp_path / "p"
    assert main(["plan", PLEAT, "-o", str(out), "--threshold", "-1"]) == 2
    assert main(["plan", PLEAT, "-o", str(out), "--rounds", "0"]) == 2
    assert main(["plan", PLEAT, "-o", str(out), "--anchor", "1,2"]) == 2
    err = capsys.readouterr().err
    assert "--threshold" in err and "--rounds" in err and "--anchor" in err
    assert not out.exists()


def test_export_of_a_folder_without_a_plan(tmp_path, capsys):
    assert main(["export", str(tmp_path), "--format", "csv"]) == 2
    assert "no plan.json" in capsys.readouterr().err
    (tmp_path / "plan.json").write_text('{"schema": "stringfold.plan/1",\n "x": ]')
    assert main(["export", str(tmp_path), "--format", "csv"]) == 2
    assert "plan.json:2" in capsys.readouterr().err


def test_a_pattern_no_string_can_fold_is_refused_clearly(tmp_path, capsys):
    """One straight crease: every actuation point lies on it, so no string across it can
    help the fold; the plan says why and what to try, and writes nothing."""
    out = tmp_path / "p"
    assert main(["plan", "builtin:straight-crease", "--edge-length", "25", "--max-angle", "60",
                 "--motion-poses", "5", "--extra-points", "", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "builtin:straight-crease" in err and "error:" in err
    assert "selected any string" in err or "survives pruning" in err
    assert "--sampling" in err  # what to try
    assert not out.exists()


def test_points_beyond_the_creases_fold_what_crease_points_cannot(tmp_path, capsys):
    """The same straight crease with the default options: the later rounds add points on
    the panels and the boundary, and one string across the crease folds it."""
    out = tmp_path / "p"
    assert main(["plan", "builtin:straight-crease", "--edge-length", "25", "--max-angle", "60",
                 "--motion-poses", "5", "-o", str(out)]) == 0
    d = json.loads((out / "plan.json").read_text())
    assert d["validated"]
    sol = d["solutions"][d["chosen"]]
    kinds = {p["id"]: p["kind"] for p in d["actuation_points"]}
    used = {kinds[p] for s in sol["strings"] for p in s["points"]}
    assert used & {"panel", "boundary"}
    assert d["rounds"][sol["round"] - 1]["sampling"].startswith("midpoints,panels:")
    assert "round 2" in capsys.readouterr().out


@pytest.mark.slow
def test_the_plan_drives_the_fewest_winches_that_still_validate(planned):
    """``--winches auto`` (the default): every grouping tried is in plan.json with its
    Hausdorff; the chosen one validates, every smaller one tried did not, and it is the
    schedule (one winch per thread kept as the reference)."""
    plan, record, out = planned
    d = json.loads((out / "plan.json").read_text())
    w = d["winches"]
    q = len(d["schedule"]["loops"])
    assert w["asked"] == "auto" and w["threads"] == q
    rows = {r["winches"]: r for r in w["tried"]}
    assert rows[q]["validated"]  # one winch per thread validated first
    chosen = w["chosen"]
    assert rows[chosen]["validated"] and d["validated"]
    assert all(not r["validated"] for k, r in rows.items() if k < chosen)
    assert max(d["schedule"]["winch"]) == chosen
    assert d["schedule"]["winch"] == rows[chosen]["winch"]
    sol = d["solutions"][d["chosen"]]
    assert sol["validation"]["hausdorff_rel_max"] == pytest.approx(rows[chosen]["hausdorff_rel_max"])
    if chosen < q:
        assert d["schedule"]["kind"] == "shared-winch"
        assert d["schedule_per_thread"]["kind"] == "per-loop"
        # threads of one winch reel in by one length
        L = np.array(d["schedule"]["length_mm"])
        reel = L[0] - L
        for g in set(d["schedule"]["winch"]):
            cols = [k for k, x in enumerate(d["schedule"]["winch"]) if x == g]
            assert np.allclose(reel[:, cols], reel[:, cols[:1]], atol=1e-3)


def test_a_plan_that_misses_says_why_in_plan_json(tmp_path, capsys):
    """Not validated (a threshold no string meets): plan.json carries the diagnosis, the
    summary prints it, and the files are written all the same."""
    out = tmp_path / "p"
    assert main(["plan", "builtin:straight-crease", "--edge-length", "25", "--max-angle", "60",
                 "--motion-poses", "5", "--threshold", "0.5", "--rounds", "2", "-o", str(out)]) == 0
    d = json.loads((out / "plan.json").read_text())
    jsonschema.Draft202012Validator(plan_schema()).validate(d)
    assert not d["validated"]
    diag = d["diagnosis"]
    assert diag["words"] in capsys.readouterr().out
    assert diag["suggestions"] and "Try:" in diag["words"]
    assert isinstance(diag["needs_compression"], bool)
    assert "lower --omega" in diag["words"]
    assert "--anchors below" in diag["words"]  # the plan ran without anchor strings
    assert diag["target_stopped"] is None  # its target motion reached its drive


def test_plan_and_export_speak_json(tmp_path, capsys):
    out = tmp_path / "p"
    assert main(["plan", "builtin:straight-crease", "--edge-length", "25", "--max-angle", "60",
                 "--motion-poses", "5", "--json", "-o", str(out)]) == 0
    s = json.loads(capsys.readouterr().out)
    d = json.loads((out / "plan.json").read_text())
    assert s["validated"] == d["validated"] and s["winches"] == max(d["schedule"]["winch"])
    assert s["strings"] == len(d["solutions"][d["chosen"]]["strings"]) and "report.html" in s["files"]
    assert main(["export", str(out), "--format", "csv", "--json", "-o", str(tmp_path / "x")]) == 0
    e = json.loads(capsys.readouterr().out)
    assert [p.endswith("schedule.csv") for p in e["written"]] == [True]
