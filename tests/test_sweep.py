"""``stringfold sweep``: spec expansion and errors, a sweep on a LocalCluster equal to the same
``stringfold plan`` runs, failures as rows, resuming after Ctrl-C and after a kill.

The plans are tiny (25 mm edges, 60 degrees, 5 poses, one solution per round, no
comparisons: a few seconds each). The tests that run Dask need the ``sweep`` extra
(``pip install ".[test,sweep]"``); without it they skip, saying so.
"""
from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from stringfold.planner.cli import main
from stringfold.planner.sweep.spec import SpecError, expand_builtin, load_spec, parse_spec

TINY = """
[options]
edge-length = 25
max-angle = 60
motion-poses = 5
no-compare = true
solutions = 1
"""

needs_dask = pytest.mark.skipif(
    __import__("importlib").util.find_spec("distributed") is None,
    reason="dask.distributed not installed (pip install '.[sweep]')")


def write_spec(folder: Path, text: str, name: str = "spec.toml") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_text(text)
    return path


def rows(out: Path) -> list[dict]:
    db = sqlite3.connect(f"file:{out / 'sweep.sqlite'}?mode=ro", uri=True)
    db.row_factory = sqlite3.Row
    try:
        return [dict(r) for r in db.execute("SELECT * FROM tasks ORDER BY spec_order")]
    finally:
        db.close()


def without_timing(obj):
    """A plan.json document without its wall-clock fields."""
    if isinstance(obj, dict):
        return {k: without_timing(v) for k, v in obj.items() if k != "seconds"}
    if isinstance(obj, list):
        return [without_timing(v) for v in obj]
    return obj


def no_cluster(monkeypatch):
    """Make starting a cluster fail: a run that needs none must not try."""
    from stringfold.planner.sweep import runner

    def refuse(*a, **k):
        raise AssertionError("a cluster was started with nothing to run")

    monkeypatch.setattr(runner, "_connect", refuse)


# ----------------------------------------------------------------------------- spec

def test_builtin_ranges_and_lists():
    assert expand_builtin("builtin:curved-pleat?pleats=2..4") == [
        "builtin:curved-pleat?pleats=2", "builtin:curved-pleat?pleats=3",
        "builtin:curved-pleat?pleats=4"]
    assert expand_builtin("builtin:curved-pleat?pleats=2,5&amplitude=0.05..0.1:0.025") == [
        f"builtin:curved-pleat?pleats={p}&amplitude={a}"
        for p in (2, 5) for a in ("0.05", "0.075", "0.1")]
    assert expand_builtin("builtin:straight-crease") == ["builtin:straight-crease"]
    with pytest.raises(ValueError, match="range"):
        expand_builtin("builtin:curved-pleat?pleats=4..2")


def test_spec_expands_patterns_cases_and_grid_relative_to_the_spec(tmp_path, write_svg):
    svg = write_svg('<path d="M 50 0 L 50 100" stroke="#00f" fill="none"/>', name="a.svg")
    shared = tmp_path / "shared"
    shared.mkdir()
    svg.rename(shared / "a.svg")
    (shared / "b.svg").write_bytes((shared / "a.svg").read_bytes().replace(b"50", b"40"))
    spec_path = write_spec(tmp_path / "specs", """
patterns = ["builtin:curved-pleat?pleats=2..3", "../shared/*.svg"]
[options]
edge_length = 12
[grid]
omega = [0.01, 0.003]
symmetry = [true, false]
[[cases]]
threads = "per-string"
[[cases]]
threads = "loops"
winches = 2
""")
    spec = load_spec(spec_path)
    assert len(spec.tasks) == 4 * 2 * 2 * 2
    patterns = sorted({t.pattern for t in spec.tasks})
    assert patterns == sorted(["builtin:curved-pleat?pleats=2", "builtin:curved-pleat?pleats=3",
                               str((shared / "a.svg").resolve()), str((shared / "b.svg").resolve())])
    assert len({t.key for t in spec.tasks}) == len(spec.tasks)
    assert len({t.folder for t in spec.tasks}) == len(spec.tasks)
    t = next(t for t in spec.tasks if t.options.get("threads") == "loops"
             and t.options["omega"] == 0.003 and t.options["symmetry"])
    assert t.options["edge-length"] == 12 and t.options["winches"] == 2
    assert set(t.argv) >= {"--edge-length", "12", "--threads", "loops", "--winches", "2",
                           "--omega", "0.003", "--symmetry", "--jobs", "1"}
    no_sym = next(x for x in spec.tasks if not x.options["symmetry"])
    assert "--symmetry" not in no_sym.argv


def test_task_key_is_pattern_bytes_options_and_defaults(tmp_path):
    a = parse_spec('patterns = ["builtin:straight-crease"]\n[grid]\nomega = [0.01]\n',
                   tmp_path / "a.toml").tasks[0]
    b = parse_spec('patterns = ["builtin:straight-crease"]\n[grid]\nthreads = ["per-string"]\n',
                   tmp_path / "b.toml").tasks[0]
    c = parse_spec('patterns = ["builtin:straight-crease"]\n[grid]\nomega = [0.02]\n',
                   tmp_path / "c.toml").tasks[0]
    assert a.key == b.key  # the plan defaults: omega 0.01, per-string threads
    assert a.key != c.key
    (tmp_path / "p.svg").write_text('<svg xmlns="http://www.w3.org/2000/svg"/>')
    (tmp_path / "q.svg").write_text('<svg xmlns="http://www.w3.org/2000/svg"/>')
    spec = parse_spec('patterns = ["p.svg", "q.svg"]\n', tmp_path / "d.toml")
    assert len(spec.tasks) == 1 and spec.duplicates == 1  # the same bytes: one plan


def test_a_new_plan_option_at_its_default_changes_no_task_key(tmp_path, monkeypatch):
    from stringfold.planner.sweep import keys, spec as spec_module

    text = 'patterns = ["builtin:straight-crease"]\n[grid]\nomega = [0.01, 0.02]\n'
    before = [t.key for t in parse_spec(text, tmp_path / "s.toml").tasks]
    parser = spec_module._plan_parser.__wrapped__()  # `stringfold plan` with one more option
    parser.add_argument("--new-knob", type=float, default=1.5)
    monkeypatch.setattr(spec_module, "_plan_parser", lambda: parser)
    monkeypatch.setattr(keys, "_default_options",
                        lambda: vars(spec_module.plan_namespace("builtin:straight-crease", [])))
    assert [t.key for t in parse_spec(text, tmp_path / "s.toml").tasks] == before
    assert [t.key for t in parse_spec(text + "[options]\nnew-knob = 1.5\n",
                                      tmp_path / "s.toml").tasks] == before
    other = [t.key for t in parse_spec(text + "[options]\nnew-knob = 2.5\n",
                                       tmp_path / "s.toml").tasks]
    assert not set(other) & set(before)


@pytest.mark.parametrize("generation", [0, 1])  # before the import-limit options; with them
def test_a_store_of_earlier_task_keys_keeps_its_finished_tasks(tmp_path, monkeypatch, capsys,
                                                               generation):
    import dataclasses

    from stringfold.planner.sweep.store import SweepStore

    spec_path = write_spec(tmp_path, 'patterns = ["builtin:straight-crease"]\n'
                                     "[grid]\nomega = [0.01, 0.02]\n")
    tasks = load_spec(spec_path).tasks
    out = tmp_path / "sweep"
    with SweepStore(out) as store:  # the store an earlier stringfold left: its keys, done
        old = [dataclasses.replace(t, key=t.legacy_keys[generation],
                                   folder=f"plans/old-{t.legacy_keys[generation][:12]}")
               for t in tasks]
        store.sync(old)
        for t in old:
            store.record(t, {"ok": True, "files": {"plan.json": b"{}"}, "seconds": 1.0,
                             "figures": {"validated": True, "strings": 3}})
    no_cluster(monkeypatch)
    assert main(["sweep", str(spec_path), "-o", str(out)]) == 0
    assert "2 done, 0 failed, 0 to run" in capsys.readouterr().out
    got = rows(out)
    assert [r["key"] for r in got] == [t.key for t in tasks]  # the rows, under the new keys
    assert [r["folder"] for r in got] == [t.folder for t in old]
    assert all(r["status"] == "done" and r["strings"] == 3 for r in got)


@pytest.mark.parametrize("text, where, words", [
    ('patterns = ["builtin:straight-crease"]\n[grid]\nomega = [0.01]\nthresh = [5]\n',
     ":4:", ["[grid] thresh", "not a `stringfold plan` option", "threshold"]),
    ('patterns = ["builtin:straight-crease"]\n[grid]\nthreads = ["loops", "nope"]\n',
     ":3:", ["[grid] threads", "invalid choice"]),
    ('patterns = ["builtin:straight-crease"]\n\n[options]\nthreshold = -1\n',
     ":4:", ["[options] threshold", "must be positive"]),
    ('patterns = ["builtin:straight-crease"]\n[options]\njobs = 2\n',
     ":3:", ["jobs", "not allowed"]),
    ('patterns = ["builtin:straight-crease"]\n[options]\nsymmetry = 1\n',
     ":3:", ["symmetry", "flag"]),
    ('patterns = ["builtin:straight-crease"]\n[options]\nhole-margin = -1\n',
     ":3:", ["[options] hole-margin", "--hole-margin must be >= 0"]),
    ('patterns = ["builtin:straight-crease"]\n[grid]\nmax-elements = [100, 0]\n',
     ":3:", ["[grid] max-elements", "max_elements must be a positive integer"]),
    ('patterns = ["nowhere/*.svg"]\n', ":1:", ["matches no file"]),
    ('patterns = ["builtin:curved-pleat?pleats=x"]\n', ":1:", ["not a number"]),
    ('patterns = ["builtin:straight-crease"]\nextra = 1\n', ":2:", ["extra", "unknown key"]),
    ('patterns = ["builtin:straight-crease"]\n[grid\n', "", ["invalid TOML", "line 2"]),
    ('[grid]\nomega = [0.01]\n', "", ["no 'patterns'"]),
    ('patterns = ["builtin:straight-crease"]\n[grid]\nomega = []\n', ":3:", ["empty list"]),
])
def test_bad_spec_exits_2_naming_file_line_and_key(tmp_path, capsys, text, where, words):
    spec = write_spec(tmp_path, text)
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"{spec}{where}" in err
    for w in words:
        assert w in err
    assert not out.exists()  # nothing written for a bad spec
    with pytest.raises(SpecError):
        load_spec(spec)


# ----------------------------------------------------------------------------- runs

@needs_dask
def test_sweep_on_a_local_cluster_equals_the_plan_runs(tmp_path, monkeypatch, capsys):
    spec_path = write_spec(tmp_path, 'patterns = ["builtin:straight-crease", '
                                     '"builtin:curved-crease"]\n' + TINY
                           + "[grid]\nomega = [0.01, 0.003]\n")
    out = tmp_path / "sweep"
    assert main(["sweep", str(spec_path), "-o", str(out), "--workers", "2"]) == 0
    printed = capsys.readouterr().out
    assert "local cluster, 2 workers" in printed and "dashboard http" in printed
    got = rows(out)
    assert len(got) == 4 and {r["status"] for r in got} == {"done"}
    spec = load_spec(spec_path)
    assert [r["key"] for r in got] == [t.key for t in spec.tasks]
    folders = [p for p in (out / "plans").iterdir()]
    assert sorted(p.name for p in folders) == sorted(Path(t.folder).name for t in spec.tasks)
    for t, row in zip(spec.tasks, got):
        mine = out / t.folder
        ref = tmp_path / "ref" / Path(t.folder).name
        assert main(t.command(ref)[1:]) == 0  # the same `stringfold plan` run
        assert sorted(p.name for p in mine.iterdir()) == sorted(p.name for p in ref.iterdir())
        a, b = (json.loads((d / "plan.json").read_text()) for d in (mine, ref))
        assert without_timing(a) == without_timing(b)
        for name in ("plan.npz", "schedule.csv", "plan.fold", "target.glb", "simulated.glb"):
            assert (mine / name).read_bytes() == (ref / name).read_bytes(), name
        sol = a["solutions"][a["chosen"]]
        assert row["validated"] == int(a["validated"])
        assert row["hausdorff_rel_max"] == pytest.approx(sol["validation"]["hausdorff_rel_max"])
        assert row["strings"] == len(sol["strings"]) and row["threads"] == len(sol["loops"])
        assert row["winches"] == a["winches"]["chosen"]
        assert row["seconds"] > 0 and row["error"] is None and row["attempts"] == 1
        assert json.loads(row["command"])[:2] == ["stringfold", "plan"]
    page = (out / "sweep.html").read_text()
    assert "<svg" in page and "sortable" in page and page.count("<tr class=\"done\">") == 4
    assert "http" not in page.replace("http://www.w3.org/2000/svg", "")  # self-contained

    no_cluster(monkeypatch)  # done: a rerun skips everything and starts no cluster
    assert main(["sweep", str(spec_path), "-o", str(out)]) == 0
    assert "nothing to run" in capsys.readouterr().out
    assert [r["finished"] for r in rows(out)] == [r["finished"] for r in got]


@needs_dask
def test_failing_tasks_are_rows_and_retried_only_when_asked(tmp_path, monkeypatch, capsys):
    (tmp_path / "broken.svg").write_text("<svg this is not xml")
    spec_path = write_spec(tmp_path, 'patterns = ["broken.svg", "builtin:straight-crease"]\n'
                           + TINY + "rounds = 1\n")
    out = tmp_path / "sweep"
    assert main(["sweep", str(spec_path), "-o", str(out), "--workers", "1"]) == 0
    got = rows(out)
    assert [r["status"] for r in got] == ["failed", "failed"]
    assert "broken.svg" in got[0]["error"]
    assert "no round selected any string" in got[1]["error"]  # a plan that raises
    assert all(r["traceback"] and r["attempts"] == 1 for r in got)
    assert not (out / "plans").exists() or not any((out / "plans").iterdir())
    assert "failed:" in capsys.readouterr().err
    with monkeypatch.context() as m:
        no_cluster(m)
        assert main(["sweep", str(spec_path), "-o", str(out)]) == 0
        assert "2 failed, 0 to run" in capsys.readouterr().out
    assert main(["sweep", str(spec_path), "-o", str(out), "--workers", "1",
                 "--retry-failed"]) == 0
    assert [(r["status"], r["attempts"]) for r in rows(out)] == [("failed", 2), ("failed", 2)]


def _sweep_process(spec: Path, out: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "stringfold", "sweep", str(spec), "-o", str(out),
                             "--workers", "1"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)


def _wait_for_done(proc: subprocess.Popen, out: Path, n: int, limit: float = 600.0) -> None:
    """Until the store has ``n`` done rows (the process must still run): an event, not a
    timing; ``limit`` only stops a broken test from hanging."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < limit:
        if proc.poll() is not None:
            raise AssertionError(f"the sweep ended early: {proc.communicate()}")
        if (out / "sweep.sqlite").exists():
            try:
                if sum(r["status"] == "done" for r in rows(out)) >= n:
                    return
            except sqlite3.OperationalError:  # the table is being created
                pass
        time.sleep(0.2)
    raise AssertionError(f"no {n} done rows in {limit} s")


@needs_dask
@pytest.mark.slow
def test_interrupted_and_killed_sweep_resumes_without_redoing_tasks(tmp_path):
    spec = write_spec(tmp_path, 'patterns = ["builtin:straight-crease"]\n' + TINY
                      + "[grid]\nomega = [0.01, 0.02, 0.04]\n")
    out = tmp_path / "sweep"

    proc = _sweep_process(spec, out)  # Ctrl-C after the first plan
    _wait_for_done(proc, out, 1)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err
    assert "sweep interrupted" in err
    first = rows(out)
    assert {r["status"] for r in first} <= {"done", "pending"}  # no task left "running"
    done1 = {r["key"]: r for r in first if r["status"] == "done"}
    assert 1 <= len(done1) < 3
    assert (out / "sweep.html").is_file()

    proc = _sweep_process(spec, out)  # killed outright after one more
    _wait_for_done(proc, out, len(done1) + 1)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=60)
    second = {r["key"]: r for r in rows(out)}
    for key, r in done1.items():
        assert second[key] == r  # untouched
    done2 = {k: r for k, r in second.items() if r["status"] == "done"}
    mtimes = {k: (out / r["folder"] / "plan.json").stat().st_mtime_ns for k, r in done2.items()}

    assert main(["sweep", str(spec), "-o", str(out), "--workers", "1"]) == 0
    final = {r["key"]: r for r in rows(out)}
    assert {r["status"] for r in final.values()} == {"done"}
    for key, r in done2.items():
        assert final[key]["finished"] == r["finished"]
        assert final[key]["attempts"] == r["attempts"]  # not submitted again
        assert (out / r["folder"] / "plan.json").stat().st_mtime_ns == mtimes[key]
    plans = sorted(p.name for p in (out / "plans").iterdir())
    assert plans == sorted(Path(r["folder"]).name for r in final.values())  # no partial folder
    assert all((out / r["folder"] / "plan.json").is_file() for r in final.values())


def test_a_sweep_task_records_the_hole_margin_and_import_limits_as_plan_does(tmp_path,
                                                                              monkeypatch):
    """The ``inputs`` a task hands the planner (plan.json's ``inputs``, to which the planner
    adds the mesh's) are those of the same ``stringfold plan`` run: stopped there, since
    the whole plan of a task equal to a plan run is the local-cluster test's."""
    from stringfold.planner import PatternError
    from stringfold.planner.plan import pipeline
    from stringfold.planner.sweep.task import run_plan_task

    seen = []

    def stop(pattern, options, **kw):
        seen.append(kw["inputs"])
        raise PatternError("stopped before planning", pattern.source)

    monkeypatch.setattr(pipeline, "make_plan", stop)
    spec = parse_spec('patterns = ["builtin:curved-crease"]\n' + TINY
                      + "hole-margin = 3\nmax-segments = 600000\n", tmp_path / "s.toml")
    t = spec.tasks[0]
    res = run_plan_task(t.key, t.pattern, list(t.argv))
    assert "stopped before planning" in res["error"]
    assert main(t.command(tmp_path / "ref")[1:]) == 2
    task_inputs, plan_inputs = seen
    assert task_inputs == plan_inputs
    assert task_inputs["hole_margin_mm"] == 3
    assert task_inputs["import_limits"] == {"max_elements": 20_000, "max_segments": 600_000,
                                            "max_segment_pairs": 500_000}


def test_a_task_result_names_the_planner_code_it_ran():
    from stringfold.planner.sweep.task import code_fingerprint, run_plan_task

    res = run_plan_task("k" * 64, "builtin:no-such-pattern", ["--jobs", "1"])
    assert not res["ok"] and "no-such-pattern" in res["error"]
    assert res["code"] == code_fingerprint() and len(res["code"]) == 16
