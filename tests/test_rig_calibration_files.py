"""Calibrated winches: the spool and tension fits ``stringfold calibrate`` writes are read by
their JSON Schemas (the rig never imports calibration; the tests use it to write the files
as the CLI does), put on the winches, and a winch with thread build-up converts mm <->
ticks consistently both ways and reels the schedule's millimetres on the lockstep bus."""
from __future__ import annotations

import json
import math
from importlib import resources

import numpy as np
import pytest

from stringfold.calibration.spool import fit_spool
from stringfold.calibration.tension import fit_tension
from stringfold.firmware_sim.lockstep import LockstepBus
from stringfold.planner import EXIT_BAD_INPUT, write_json_atomic
from stringfold.planner.plan.schedules import Schedule
from stringfold.rig import FoldRunner, MotorsBus, SafetyEnvelope, Winch
from stringfold.rig.calibration_files import CalibrationFileError, load_calibration, schema
from stringfold.rig.registers import TICKS_PER_REV
from stringfold.rig.rig_config import RigConfig, load_config

R0, G = 10.0, 0.5  # a spool and a thick thread that builds up half a mm per turn


def _true_reel_mm(turns):
    theta = 2 * math.pi * np.asarray(turns, dtype=float)
    return R0 * theta + G * theta**2 / (4 * math.pi)


def _write_fits(folder, servo=1):
    """The files ``stringfold calibrate spool|tension -o FILE`` writes for ``servo``."""
    turns = [0.5, 1, 2, 4]
    spool = fit_spool(turns, _true_reel_mm(turns))
    write_json_atomic(folder / f"spool-{servo}.json", {"servo": servo, **spool.to_dict()})
    masses = [0.0, 0.1, 0.2, 0.4]
    currents = [0.02 + m * 9.80665 * 0.010 / 1.6 for m in masses]  # kt 1.6, i0 20 mA
    tension = fit_tension(masses, currents, 10.0)
    write_json_atomic(folder / f"tension-{servo}.json", {"servo": servo, **tension.to_dict()})


def test_the_fits_calibrate_writes_are_read_and_put_on_the_winches(tmp_path):
    cal = tmp_path / "calibration"
    cal.mkdir()
    _write_fits(cal, servo=2)
    (cal / "camera.json").write_text(json.dumps({"schema": "stringfold.camera/1", "K": []}))
    (tmp_path / "rig.json").write_text(json.dumps({"servos": [1, 2], "calibration": "calibration"}))
    winches = load_config(tmp_path / "rig.json").winches(2)
    plain, calibrated = winches
    assert (plain.spool_radius_mm, plain.growth_mm_per_turn) == (10.0, 0.0)  # no fit: as given
    assert calibrated.spool_radius_mm == pytest.approx(R0, abs=1e-6)
    assert calibrated.growth_mm_per_turn == pytest.approx(G, abs=1e-6)
    assert calibrated.kt_nm_per_a == pytest.approx(1.6, rel=1e-6)
    assert calibrated.holding_current_ma == pytest.approx(20.0, abs=1e-6)
    # the tension it reads is the weight's: 0.4 kg on the thread at 20 + 24.5 mA
    assert calibrated.tension_n_for(20.0 + 0.4 * 9.80665 * 10 / 1.6) == pytest.approx(
        0.4 * 9.80665, rel=1e-6)
    # the envelope speaks newtons with the calibrated kt and i0
    env = RigConfig(calibration=str(cal), servos=[2]).envelope_for([calibrated])
    assert env.tension_n_at(calibrated) <= env.max_tension_n
    assert env.current_limit_ma > plain.current_ma_for(env.max_tension_n)  # i0 on top


def test_a_winch_with_build_up_converts_mm_and_ticks_both_ways():
    w = Winch(1, 0, R0, growth_mm_per_turn=G, home_ticks=1000)
    rev = Winch(2, 1, R0, reel_in_positive=False, growth_mm_per_turn=G, home_ticks=-50)
    for x in (w, rev):
        for ticks in range(-20000, 60000, 997):  # paid out a little, reeled in many turns
            t = x.home_ticks + x.sense * ticks
            assert x.ticks_for(x.reel_for(t)) == t
        for mm in np.linspace(-5, 400, 401):
            assert abs(x.reel_for(x.ticks_for(mm)) - mm) <= 0.5 / x.ticks_per_mm_at(mm) + 1e-9
    # the calibration's own model: whole turns reel what the fit says
    for turns in (1, 3.5, 8):
        assert w.reel_for(1000 + turns * TICKS_PER_REV) == pytest.approx(_true_reel_mm(turns))
        assert w.turns_for(float(_true_reel_mm(turns))) == pytest.approx(turns)
    assert w.radius_mm_at(float(_true_reel_mm(4))) == pytest.approx(R0 + 4 * G)


def test_a_calibrated_winch_reels_the_schedule_in_mm_of_thread_on_the_lockstep_bus(tmp_path):
    _write_fits(tmp_path)
    (cal_winch,) = load_calibration(tmp_path).apply([Winch(1, 0)])
    t = np.linspace(0, 1, 5)
    sched = Schedule("per-loop", t, t * 6.0, (300 - 60.0 * t)[:, None], np.array([0]))
    with LockstepBus.from_ids([1], baud=1_000_000, return_delay=0) as sim, \
            MotorsBus(sim.port_handler(), [1], baud=1_000_000, time_source=sim.clock) as bus:
        runner = FoldRunner(bus, [cal_winch], SafetyEnvelope(max_reel_mm=80, max_speed_mm_s=15))
        runner.prepare()
        runner.home()
        start = sim.servo(1).shaft_state()[0]
        log = runner.run(sched)
        turns = (sim.servo(1).shaft_state()[0] - start) / (2 * math.pi)
    assert log.completed
    # 60 mm of thread on the building-up spool (a bare 10 mm spool would reel 61.4 mm)
    assert float(_true_reel_mm(turns)) == pytest.approx(60.0, abs=0.15)
    assert log.present_mm[-1, 0] == pytest.approx(60.0, abs=0.15)


def test_a_bad_calibration_file_is_refused_naming_the_file_and_the_field(tmp_path):
    bad = tmp_path / "spool-1.json"
    bad.write_text(json.dumps({"servo": 1, "radius_mm": -3, "growth_mm_per_turn": 0}))
    with pytest.raises(CalibrationFileError, match=r"spool-1\.json: radius_mm: not a "
                                                   r"stringfold\.spool-fit/1 file") as exc:
        load_calibration(tmp_path)
    assert exc.value.exit_code == EXIT_BAD_INPUT
    bad.write_text(json.dumps({"servo": 1, "radius_mm": 8}))
    with pytest.raises(CalibrationFileError, match="'growth_mm_per_turn' is a required property"):
        load_calibration(bad)
    bad.write_text('{"servo": 1,\n "kt_nm_per_a": }')
    with pytest.raises(CalibrationFileError, match=r"spool-1\.json:2: malformed JSON"):
        load_calibration(tmp_path)
    bad.unlink()
    _write_fits(tmp_path)
    (tmp_path / "spool-again.json").write_text((tmp_path / "spool-1.json").read_text())
    with pytest.raises(CalibrationFileError, match="a second spool fit of servo 1"):
        load_calibration(tmp_path)
    with pytest.raises(CalibrationFileError, match="no spool or tension fit found"):
        load_calibration(_empty(tmp_path))
    with pytest.raises(CalibrationFileError, match="no such calibration folder or file"):
        load_calibration(tmp_path / "missing")


def _empty(tmp_path):
    d = tmp_path / "empty"
    d.mkdir()
    (d / "camera.json").write_text(json.dumps({"schema": "stringfold.camera/1"}))
    return d


def test_the_schemas_ship_with_the_package():
    for kind, key in (("spool", "growth_mm_per_turn"), ("tension", "kt_nm_per_a")):
        doc = schema(kind)
        assert doc["$id"] == f"stringfold.{kind}-fit/1" and key in doc["required"]
        assert resources.files("stringfold.rig").joinpath(f"schemas/{kind}.json").is_file()
