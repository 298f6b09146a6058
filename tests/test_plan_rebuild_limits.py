"""A plan imported with other import limits (``stringfold plan --max-segments N ...``, kept in
plan.json's ``inputs.import_limits``) rebuilds its sheet under those limits, so the emulated
winches (:mod:`firmware_sim.winch_plant`, ``PlanRecord.rebuild_mesh``) can run it.

The plan is ``tests/data/plan_small``; lowering the default limits below its pattern stands
in for a pattern that needs raised limits (one that does costs a large plan).
"""
from __future__ import annotations

import json
import shutil
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from stringfold.planner import PatternError, read_plan
from stringfold.planner.cli import main
from stringfold.planner.patterns import loading
from stringfold.planner.patterns.limits import DEFAULT_LIMITS, ImportLimits, LimitError

PLAN = Path(__file__).parent / "data" / "plan_small"


def _plan_with(tmp_path: Path, **inputs) -> Path:
    """A copy of the small plan whose plan.json's ``inputs`` has ``inputs`` added."""
    folder = tmp_path / "plan"
    shutil.copytree(PLAN, folder)
    doc = json.loads((folder / "plan.json").read_text())
    doc["inputs"].update(inputs)
    (folder / "plan.json").write_text(json.dumps(doc))
    return folder


@pytest.fixture
def low_default_limits(monkeypatch):
    """Default import limits the small plan's pattern is over (its segments)."""
    monkeypatch.setattr(loading, "DEFAULT_LIMITS", ImportLimits(max_segments=10))


def test_a_plan_made_with_raised_limits_rebuilds_its_sheet(tmp_path, low_default_limits):
    with pytest.raises(LimitError, match="--max-segments N raises it"):
        read_plan(PLAN).rebuild_mesh()  # the defaults refuse the pattern
    folder = _plan_with(tmp_path, import_limits=asdict(DEFAULT_LIMITS))  # as plan records them
    record = read_plan(folder)
    mesh = record.rebuild_mesh()
    assert np.array_equal(mesh.faces, record.arrays["faces"])
    # export writes such a plan, and the plan.json it writes again rebuilds too
    assert main(["export", str(folder), "--format", "json"]) == 0
    again = read_plan(folder)
    assert again.doc["inputs"]["import_limits"] == asdict(DEFAULT_LIMITS)
    assert again.rebuild_mesh().faces.shape == mesh.faces.shape


def test_import_limits_of_the_plan_bind_its_rebuild(tmp_path):
    low = _plan_with(tmp_path, import_limits={"max_segments": 10})  # the others: defaults
    with pytest.raises(LimitError, match="limit of 10"):
        read_plan(low).rebuild_mesh()
    shutil.rmtree(low)
    bad = _plan_with(tmp_path, import_limits={"max_elemnts": 100})
    with pytest.raises(PatternError, match="inputs/import_limits.*max_elemnts"):
        read_plan(bad).rebuild_mesh()
