"""rig without hardware: registers, winch arithmetic, the envelope, rig.json, the run log."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from stringfold.planner.plan.schedules import Schedule, per_loop_schedule, shared_winch_schedule
from stringfold.rig import EnvelopeError, RigConfigError, SafetyEnvelope, Winch, load_config
from stringfold.rig.registers import (
    Reg,
    decode,
    encode,
    hardware_error_names,
    has_register,
    status_error_names,
)
from stringfold.rig.rig_config import RIG_CONFIG_SCHEMA, RigConfig, config_from_dict
from stringfold.rig.run_log import RunLog
from stringfold.rig.winch import winch_reels


def _sched(reel_mm, duration=4.0, rows=9, rigged=100.0):
    """Per-loop schedule reeling in ``reel_mm`` (q,) linearly over ``duration``."""
    t = np.linspace(0, 1, rows)
    reel = np.asarray(reel_mm, dtype=float)
    L = rigged - t[:, None] * reel[None, :]
    return Schedule("per-loop", t, t * duration, L, np.arange(len(reel)))


def test_registers_are_the_x_series_table():
    assert Reg.GOAL_POSITION.value == (116, 4) and Reg.PRESENT_POSITION.value == (132, 4)
    assert Reg.HARDWARE_ERROR_STATUS.address == 70 and Reg.CURRENT_LIMIT.size == 2
    assert decode(Reg.PRESENT_POSITION, 0xFFFFFFFF) == -1
    assert decode(Reg.PRESENT_CURRENT, 0x8000) == -32768
    assert decode(Reg.PROFILE_VELOCITY, 0xFFFFFFFF) == 0xFFFFFFFF  # unsigned stays unsigned
    assert encode(Reg.GOAL_POSITION, -4096) == (1 << 32) - 4096
    with pytest.raises(ValueError, match="TORQUE_ENABLE"):
        encode(Reg.TORQUE_ENABLE, 256)
    assert hardware_error_names(0x24) == ["overheating", "overload"]
    assert status_error_names(0x87) == ["access", "alert"]
    assert not has_register(1060, Reg.CURRENT_LIMIT) and has_register(1020, Reg.GOAL_CURRENT)


def test_winch_converts_mm_and_ticks_from_home():
    w = Winch(3, 0, spool_radius_mm=10.0)
    w.home_ticks = 5000
    assert w.ticks_per_mm == pytest.approx(4096 / (2 * math.pi * 10))
    assert w.ticks_for(2 * math.pi * 10) == 5000 + 4096  # one turn reels one circumference
    assert w.reel_for(5000 + 4096) == pytest.approx(2 * math.pi * 10)
    rev = Winch(4, 1, spool_radius_mm=5.0, reel_in_positive=False, home_ticks=0)
    assert rev.ticks_for(1.0) == -round(4096 / (2 * math.pi * 5))
    assert rev.reel_for(rev.ticks_for(7.0)) == pytest.approx(7.0, abs=1 / rev.ticks_per_mm)
    with pytest.raises(ValueError, match="servo 3: spool radius"):
        Winch(3, 0, spool_radius_mm=0)
    with pytest.raises(ValueError, match="not homed"):
        Winch(1, 0).ticks_for(1.0)


def test_shared_winch_follows_the_common_length_of_its_loops():
    t = np.linspace(0, 1, 5)
    target = 100 - np.column_stack([10 * t, 11 * t, 2 * t ** 3])  # two profiles
    s = shared_winch_schedule(t, target, 2, duration=4.0)
    assert sorted(s.winch.tolist()) == [0, 0, 1]
    winches = [Winch(10 + g, g) for g in range(2)]
    reel = winch_reels(s, winches)
    for q in range(3):
        g = s.winch[q]
        np.testing.assert_allclose(reel[:, g], s.lengths[0, q] - s.lengths[:, q])
    bad = Schedule("shared-winch", t, t * 4, target, np.array([0, 0, 1]))  # loops disagree
    with pytest.raises(ValueError, match="L1, L2 share winch 1"):
        winch_reels(bad, winches)
    with pytest.raises(ValueError, match="no servo drives winch 2"):
        winch_reels(s, winches[:1])


def test_envelope_refuses_travel_and_speed_naming_loop_row_and_limit():
    env = SafetyEnvelope(max_reel_mm=20, max_payout_mm=1, max_speed_mm_s=5)
    winches = [Winch(1, 0), Winch(2, 1)]
    ok = env.check(_sched([10, 15]), winches)  # 15 mm in 4 s: 3.75 mm/s
    assert ok.shape == (9, 2) and ok[-1, 1] == pytest.approx(15)
    with pytest.raises(EnvelopeError, match=r"L2 \(servo 2\), row 7 .*max_reel_mm = 20") as ei:
        env.check(_sched([10, 24]), winches)
    assert ei.value.loop.startswith("L2") and ei.value.row == 7
    with pytest.raises(EnvelopeError, match=r"L1 \(servo 1\), row 2 .*paying out 1\.250 mm.*"
                                            "max_payout_mm"):
        env.check(_sched([-5, 0]), winches)
    with pytest.raises(EnvelopeError, match=r"L2.*row 1 \(t = 0\.375 s\).*max_speed_mm_s = 5"):
        env.check(_sched([1, 19], duration=3.0), winches)  # 6.3 mm/s
    # the same schedule at half speed fits; twice as fast does not
    env.check(_sched([1, 19], duration=3.0), winches, speed_scale=0.5)
    with pytest.raises(EnvelopeError, match="speed scale 2"):
        env.check(_sched([10, 15]), winches, speed_scale=2.0)
    w = Winch(1, 0, home_ticks=0)
    env.check_command(w, 20.0, 1.0)
    with pytest.raises(EnvelopeError, match="winch 1 \\(servo 1\\).*reel in 20.5"):
        env.check_command(w, 20.5, 1.0)
    env.check_command(w, 5.0, 1.0, previous_mm=4.8, dt_s=0.05)  # 4 mm/s
    with pytest.raises(EnvelopeError, match="a command step at 6.000 mm/s is beyond max_speed"):
        env.check_command(w, 5.0, 1.0, previous_mm=4.7, dt_s=0.05)
    with pytest.raises(ValueError, match="max_speed_mm_s must be a positive"):
        SafetyEnvelope(max_speed_mm_s=0)


def test_the_planners_schedule_fits_the_default_envelope():
    t = np.linspace(0, 1, 11)
    s = per_loop_schedule(t, 100 - np.outer(t, [5.0, 15.0]), max_speed=5.0)
    SafetyEnvelope().check(s, [Winch(1, 0), Winch(2, 1)])


def test_rig_json_defaults_and_errors_name_file_and_field(tmp_path):
    p = tmp_path / "rig.json"
    p.write_text(json.dumps({"port": "/dev/ttyUSB0", "servos": [4, 5], "spool_radius_mm": [8, 12],
                             "envelope": {"max_reel_mm": 50},
                             "monitor": {"tracking_grace_s": 1.0}}))
    cfg = load_config(p)
    assert cfg.port == "/dev/ttyUSB0" and cfg.baud == 57600 and cfg.control_hz == 100  # 20 before issue 11
    assert cfg.envelope.max_reel_mm == 50 and cfg.envelope.max_speed_mm_s == 10
    assert cfg.tracking_grace_s == 1.0 and cfg.max_comm_failures == 5 and cfg.watchdog_s == 1.0
    ws = cfg.winches(2)
    assert [(w.servo_id, w.loop_index, w.spool_radius_mm) for w in ws] == [(4, 0, 8), (5, 1, 12)]
    with pytest.raises(RigConfigError, match="servos: 2 servo"):
        cfg.winches(3)
    assert [w.servo_id for w in RigConfig().winches(3)] == [1, 2, 3]
    p.write_text(json.dumps({"envelope": {"max_speed_mm_s": -1}}))
    with pytest.raises(RigConfigError, match=r"rig\.json: envelope\.max_speed_mm_s: -1"):
        load_config(p)
    p.write_text(json.dumps({"servos": [1, "two"]}))
    with pytest.raises(RigConfigError, match=r"rig\.json: servos\[1\]"):
        load_config(p)
    p.write_text(json.dumps({"spool": 3}))
    with pytest.raises(RigConfigError, match="rig.json: .*'spool' was unexpected"):
        load_config(p)
    p.write_text('{"port": ')
    with pytest.raises(RigConfigError, match=r"rig\.json:1: .*malformed JSON"):
        load_config(p)
    with pytest.raises(RigConfigError, match="missing.json: .*cannot read"):
        load_config(tmp_path / "missing.json")
    assert RIG_CONFIG_SCHEMA["properties"]["envelope"]["additionalProperties"] is False
    assert config_from_dict({}).port is None


def test_run_log_csv_has_units_and_the_stop_reason():
    rl = RunLog([1, 2], np.array([0.0, 0.05]), np.array([[0, 0], [0.1, 0.2]]),
                np.array([[0, 0], [0.05, np.nan]]), np.array([[0, 0], [2.69, np.nan]]),
                "completed", True)
    lines = rl.to_csv().splitlines()
    assert lines[0] == ("time_s,s1_commanded_mm,s1_present_mm,s1_current_ma,s2_commanded_mm,"
                        "s2_present_mm,s2_current_ma")
    assert lines[2] == "0.0500,0.1000,0.0500,2.7,0.2000,,"
    assert lines[-1] == "# stop_reason: completed"
    np.testing.assert_allclose(rl.max_tracking_error_mm, [0.05, 0.0])


def test_rig_never_imports_the_emulator():
    """firmware_sim is the tests' hardware, an independent witness: rig must not use it."""
    import subprocess
    import sys

    code = ("import sys, rig, rig.commands, rig.__main__, rig.fold_runner, rig.cycle_check, rig.servo_setup, rig.rig_config; "
            "bad = sorted(m for m in sys.modules if m.split('.')[0] == 'firmware_sim'); "
            "print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=False)
    assert r.returncode == 0, r.stdout + r.stderr


def test_register_rig_plugs_into_a_stringfold_style_parser():
    import argparse

    from stringfold.rig.commands import cmd_check, cmd_run, cmd_stop, register_rig

    top = argparse.ArgumentParser(prog="stringfold")
    register_rig(top.add_subparsers(dest="command"))
    a = top.parse_args(["rig", "check", "--port", "/dev/ttyUSB0", "--servos", "1-3"])
    assert a.func is cmd_check and a.servos == [1, 2, 3] and a.baud is None
    a = top.parse_args(["rig", "run", "plan", "--speed-scale", "0.5", "--yes"])
    assert a.func is cmd_run and a.speed_scale == 0.5 and a.port is None
    assert top.parse_args(["rig", "stop", "--port", "p", "--servos", "4"]).func is cmd_stop
    with pytest.raises(SystemExit):
        top.parse_args(["rig", "run", "plan", "--speed-scale", "-1"])
    with pytest.raises(SystemExit):
        top.parse_args(["rig", "check", "--port", "p", "--servos", "1,1"])
