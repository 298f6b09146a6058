"""Sheet materials (issue 12 item 8): bending stiffness from E and t, the presets, forces in
newtons that scale with the material while shapes do not, and plan.json's material and
peak tension per thread (schema-valid; an older plan.json without them still loads)."""
from __future__ import annotations

import json
import shutil
from dataclasses import replace

import jsonschema
import numpy as np
import pytest

from stringfold.planner import (
    DEFAULT_MATERIAL,
    MATERIALS,
    InputError,
    PatternError,
    PlanOptions,
    SimSettings,
    StringDrivenSheet,
    get_material,
    read_plan,
)
from stringfold.planner.formats.plan_files import plan_schema


def test_bending_stiffness_and_presets():
    paper = get_material("paper-160gsm")
    # D = E t^3 / (12 (1 - nu^2)): 4 GPa, 0.2 mm, 0.3 -> 2.93 N mm
    assert paper.bending_stiffness_n_mm == pytest.approx(4000 * 0.2**3 / (12 * 0.91))
    assert get_material(None) is MATERIALS[DEFAULT_MATERIAL] is paper
    assert {"paper-80gsm", "paper-160gsm", "paper-300gsm", "aluminium-0.1mm",
            "aluminium-0.3mm"} <= set(MATERIALS)
    d = [MATERIALS[n].bending_stiffness_n_mm for n in ("paper-80gsm", "paper-160gsm",
                                                        "paper-300gsm")]
    assert d == sorted(d)  # heavier paper is stiffer (t^3)
    assert MATERIALS["aluminium-0.3mm"].bending_stiffness_n_mm > 50 * paper.bending_stiffness_n_mm
    with pytest.raises(InputError, match="unknown material 'balsa'.*paper-160gsm"):
        get_material("balsa")
    with pytest.raises(PatternError, match="--material"):
        PlanOptions(sim=SimSettings(material="balsa")).check("x.svg")


def test_plan_material_option_reaches_the_simulation():
    from stringfold.planner.cli import build_parser
    from stringfold.planner.commands.plan_commands import plan_options_from_args

    parser = build_parser()
    args = parser.parse_args(["plan", "p.svg", "-o", "out", "--material", "Aluminium-0.3mm"])
    assert plan_options_from_args(args).sim.material == "aluminium-0.3mm"
    args = parser.parse_args(["plan", "p.svg", "-o", "out"])
    assert plan_options_from_args(args).sim.material == DEFAULT_MATERIAL
    with pytest.raises(SystemExit):  # argparse: exit 2, the choices named
        parser.parse_args(["plan", "p.svg", "-o", "out", "--material", "balsa"])


def test_the_material_scales_tension_not_shape(small_plan):
    """Same schedule rows on paper and on aluminium: the same sheet, vertex for vertex,
    and every tension in the ratio of the bending stiffnesses."""
    _, record, _ = small_plan
    mesh = record.rebuild_mesh()
    sim = SimSettings(**record.doc["options"]["sim"])
    rows = np.array(record.doc["schedule"]["length_mm"])[:8]
    sheets = [StringDrivenSheet(mesh, record.thread_segments(), record.doc["anchor_mm"],
                                replace(sim, material=name))
              for name in ("paper-160gsm", "aluminium-0.3mm")]
    for row in rows:
        for sheet in sheets:
            sheet.pull(row)
    paper, alu = sheets
    np.testing.assert_array_equal(paper.vertices, alu.vertices)
    ratio = (MATERIALS["aluminium-0.3mm"].bending_stiffness_n_mm
             / MATERIALS["paper-160gsm"].bending_stiffness_n_mm)
    assert paper.tension_n().max() > 0.1
    np.testing.assert_allclose(alu.tension_n(), ratio * paper.tension_n(), rtol=1e-9)


def test_plan_json_states_the_material_and_peak_tension_in_newtons(small_plan):
    plan, record, folder = small_plan
    doc = json.loads((folder / "plan.json").read_text())
    jsonschema.Draft202012Validator(plan_schema()).validate(doc)
    assert doc["material"]["name"] == "paper-160gsm" == doc["options"]["sim"]["material"]
    assert doc["material"]["bending_stiffness_n_mm"] == pytest.approx(2.930403)
    assert doc["units"]["tension"] == "N"
    s = doc["schedule"]
    peak = s["peak_tension_n"]
    assert len(peak) == len(s["loops"]) and len(s["tension_n"]) == len(s["time_s"])
    # a 100 mm square of 160 gsm paper: the threads pull with newtons, not hundredths
    # (nor hundreds)
    assert min(peak) >= 0 and 0.5 < max(peak) < 50
    assert peak == pytest.approx(np.max(s["tension_n"], axis=0).tolist())
    assert record.peak_tension_n == peak and record.material.name == "paper-160gsm"
    np.testing.assert_allclose(plan.tension_n.max(axis=0), peak, atol=1e-4)


def test_an_older_plan_json_without_material_still_loads(small_plan, tmp_path):
    """plan.json from before materials: read as the default material, no tensions; the
    winch plant still builds from it (and pulls in newtons of the default)."""
    from stringfold.firmware_sim.winch_plant import plant_from_plan

    _, _, folder = small_plan
    old = tmp_path / "old"
    shutil.copytree(folder, old)
    doc = json.loads((old / "plan.json").read_text())
    for key in ("material",):
        doc.pop(key)
    doc["units"].pop("tension")
    doc["options"]["sim"].pop("material")
    doc["schedule"].pop("tension_n")
    doc["schedule"].pop("peak_tension_n")
    (old / "plan.json").write_text(json.dumps(doc))
    record = read_plan(old)
    assert record.material.name == DEFAULT_MATERIAL and record.peak_tension_n is None
    plant = plant_from_plan(old, [1, 2])
    assert plant.sheet.material.name == DEFAULT_MATERIAL
