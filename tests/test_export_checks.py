"""``schedule.csv`` reads as a table of named threads, and ``stringfold export`` refuses a
plan that says something no winch can do, naming the field, before it writes anything.

The plan is ``tests/data/plan_small`` (see ``tests/test_gltf_animation.py``).
"""
from __future__ import annotations

import csv
import io
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from stringfold.planner.cli import main
from stringfold.planner.formats.schedule_csv import TIE_ALLOWANCE_MM, schedule_csv

PLAN = Path(__file__).parent / "data" / "plan_small"


def _rows(text: str) -> list[dict]:
    """The CSV's rows as dicts, read by pandas when it is installed, else by csv."""
    try:
        import pandas as pd
    except ImportError:
        return list(csv.DictReader(io.StringIO(text)))
    return pd.read_csv(io.StringIO(text)).to_dict("records")


def test_schedule_csv_names_its_threads_and_their_cut_lengths(tmp_path):
    out = tmp_path / "out"
    assert main(["export", str(PLAN), "--format", "csv", "-o", str(out)]) == 0
    text = (out / "schedule.csv").read_text()
    assert text.splitlines()[0] == "time_s,loop,length_mm,rate_mm_s,cut_length_mm"
    rows = _rows(text)
    doc = json.loads((PLAN / "plan.json").read_text())
    s, sol = doc["schedule"], doc["solutions"][doc["chosen"]]
    assert len(rows) == len(s["time_s"]) * len(s["loops"])
    assert [r["loop"] for r in rows[:len(s["loops"])]] == s["loops"] == \
        [lp["name"] for lp in sol["loops"]]  # L1, L2, ... as in plan.json and the report
    for q, lp in enumerate(sol["loops"]):
        mine = [r for r in rows if r["loop"] == lp["name"]]
        assert [float(r["length_mm"]) for r in mine] == pytest.approx(
            [row[q] for row in s["length_mm"]], abs=1e-4)
        assert [float(r["cut_length_mm"]) for r in mine] == pytest.approx(
            [lp["thread_path_mm"] + TIE_ALLOWANCE_MM] * len(mine), abs=0.05)
    # the pulled length shortens; the thread to cut is longer than any pulled length
    assert all(float(r["cut_length_mm"]) > float(r["length_mm"]) for r in rows)


def test_schedule_csv_without_a_plan_names_threads_l1_and_up():
    rows = list(csv.reader(io.StringIO(schedule_csv([0.0, 1.0], np.ones((2, 3)),
                                                    np.zeros((2, 3))).decode())))
    assert rows[0] == ["time_s", "loop", "length_mm", "rate_mm_s"]
    assert [r[1] for r in rows[1:4]] == ["L1", "L2", "L3"]




@pytest.mark.parametrize("damage, field", [
    (lambda d: d["schedule"]["length_mm"][3].__setitem__(0, -30.0),
     "schedule/length_mm/3/0 (L1 at"),
    (lambda d: d["schedule"]["time_s"].__setitem__(4, d["schedule"]["time_s"][3]),
     "schedule/time_s/4"),  # two rows at one instant (a decreasing time: read_plan's schema)
    (lambda d: d["schedule"]["rate_mm_s"][5].__setitem__(1, 3.0), "schedule/rate_mm_s/5/1"),
    (lambda d: d["solutions"][d["chosen"]]["loops"][0].update(thread_path_mm=-1.0),
     "solutions/0/loops/0/thread_path_mm"),
    (lambda d: d["schedule"]["loops"].__setitem__(0, "L9"), "schedule/loops/0"),
])
def test_export_refuses_a_plan_that_makes_no_sense_and_writes_nothing(tmp_path, capsys,
                                                                      damage, field):
    plan = tmp_path / "plan"
    shutil.copytree(PLAN, plan)
    doc = json.loads((plan / "plan.json").read_text())
    damage(doc)
    (plan / "plan.json").write_text(json.dumps(doc))
    out = tmp_path / "out"
    code = main(["export", str(plan), "--format", "csv", "--format", "glb", "--format", "json",
                 "-o", str(out)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert f"field {field}" in err and "plan.json" in err
    assert not out.exists() or not any(out.iterdir())


def test_a_negative_length_is_said_in_millimetres(tmp_path, capsys):
    plan = tmp_path / "plan"
    shutil.copytree(PLAN, plan)
    doc = json.loads((plan / "plan.json").read_text())
    doc["schedule"]["length_mm"][-1][2] = -30.0
    (plan / "plan.json").write_text(json.dumps(doc))
    assert main(["export", str(plan), "--format", "csv", "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "-30 mm; it must not be negative" in err and "L3 at" in err
