"""The command line checks, runs and stops servos (in process and as subprocesses).

These run on the wall clock over a pty (marked ``realtime``), on purpose: ``rig check``,
``rig run`` and ``rig stop`` open a device path as an operator gives one, and the Ctrl-C
test needs a fold that takes real time. On a loaded machine a reply can miss the SDK's
window (the rig retries). A fold of a plan on the emulated winches, on the virtual clock,
is in tests/test_rig_lockstep.py.
"""
from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time

import dynamixel_sdk  # noqa: F401 (a required dependency: fail loudly without it)
import numpy as np
import pytest

from stringfold.firmware_sim.bus import SimBus
from stringfold.rig import MotorsBus, Reg
from stringfold.rig.__main__ import main as rig_main

BAUD = 1_000_000


@pytest.mark.realtime
def test_rig_check_prints_a_table_and_flags_a_faulty_servo(capsys):
    with SimBus.from_ids([1, 2], baud=BAUD, return_delay=0) as sim:
        assert rig_main(["check", "--port", sim.device_path, "--servos", "1,2", "--baud",
                         str(BAUD)]) == 0
        out = capsys.readouterr().out.splitlines()
        assert out[0].split()[:3] == ["servo", "model", "firmware"]
        assert out[1].split()[:2] == ["1", "XM430-W350"] and "none" in out[1]
        assert "12.0" in out[2] and "off" in out[2]
        with sim.lock:
            sim.servo(2).inject_hardware_error(0x20, sim.clock())
        assert rig_main(["check", "--port", sim.device_path, "--servos", "1-3", "--baud",
                         str(BAUD)]) == 4
        out = capsys.readouterr().out.splitlines()
        assert "0x20 overload" in out[2] and out[3].split()[:3] == ["3", "no", "reply"]


@pytest.mark.realtime
def test_rig_stop_turns_torque_off(capsys):
    with SimBus.from_ids([1, 2], baud=BAUD, return_delay=0) as sim:
        with sim.lock:
            for i in (1, 2):
                sim.servo(i).write(64, b"\x01", sim.clock())
        assert sim.servo(1).torque_on
        assert rig_main(["stop", "--port", sim.device_path, "--servos", "1,2,7", "--baud",
                         str(BAUD)]) == 4  # servo 7 does not answer
        assert not sim.servo(1).torque_on and not sim.servo(2).torque_on
        out = capsys.readouterr().out
        assert "servo 1: torque off" in out and "servo 7: NOT REACHED" in out


@pytest.mark.slow  # the plan fixture takes ~8 s
def test_rig_run_refuses_bad_input_with_exit_2(small_plan, tmp_path, capsys, monkeypatch):
    _, _, out = small_plan
    monkeypatch.chdir(tmp_path)  # where the default journal goes
    assert rig_main(["run", str(tmp_path), "--port", "/dev/null", "--yes"]) == 2
    assert "no plan.json" in capsys.readouterr().err
    cfg = tmp_path / "rig.json"
    cfg.write_text(json.dumps({"envelope": {"max_reel_mm": 10}}))
    assert rig_main(["run", str(out), "--port", "/dev/null", "--config", str(cfg), "--yes"]) == 2
    err = capsys.readouterr().err
    assert "leaves the safety envelope, nothing moved" in err and "max_reel_mm = 10" in err
    assert rig_main(["run", str(out), "--port", "/dev/null", "--servos", "1,2", "--yes"]) == 2
    assert "2 servo(s) for a schedule with 5 winch(es)" in capsys.readouterr().err
    cfg.write_text(json.dumps({"envelope": {"max_speed_mm_s": "fast"}}))
    assert rig_main(["run", str(out), "--config", str(cfg), "--yes"]) == 2
    assert "rig.json: envelope.max_speed_mm_s: 'fast'" in capsys.readouterr().err
    assert rig_main(["run", str(out), "--port", "/dev/no-adapter", "--yes"]) == 2
    assert "serial port /dev/no-adapter" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        rig_main(["run", "--help"])
    assert "envelope" in capsys.readouterr().out


@pytest.mark.slow
@pytest.mark.realtime
def test_rig_run_yes_end_to_end_against_a_sim_bus_process(small_plan, tmp_path):
    """``python -m stringfold.rig run PLAN --yes`` against ``stringfold sim-bus --plan`` in its own
    process: exit 0, the log, and the dry run reports the sheet folded into the target."""
    _, record, out = small_plan
    ids = list(range(1, record.schedule.lengths.shape[1] + 1))
    exe = shutil.which("stringfold")
    cmd = [exe] if exe else [sys.executable, "-m", "stringfold"]
    rec = tmp_path / "dry.json"
    sim = subprocess.Popen(cmd + ["sim-bus", "--servos", ",".join(map(str, ids)), "--baud",
                                  str(BAUD), "--return-delay", "0", "--plan", str(out),
                                  "--record", str(rec)],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        device = sim.stdout.readline().strip()
        assert device.startswith("/dev/"), sim.stderr.read()
        log_path = tmp_path / "run.csv"
        run = subprocess.run([sys.executable, "-m", "stringfold.rig", "run", str(out), "--port", device,
                              "--baud", str(BAUD), "--log", str(log_path), "--yes",
                              "--journal", str(tmp_path / "runs.sqlite")],
                             capture_output=True, text=True, timeout=120, check=False)
    finally:
        sim.send_signal(signal.SIGTERM)
        _, sim_err = sim.communicate(timeout=60)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "winch 5: servo 5 <- L5: reel in 15.24 mm" in run.stdout
    assert "done: run 1" in run.stdout and "holding the final lengths" in run.stdout
    lines = log_path.read_text().splitlines()
    assert lines[0].startswith("time_s,s1_commanded_mm,s1_present_mm,s1_current_ma")
    assert lines[-1] == "# stop_reason: completed"
    summary = json.loads(rec.read_text())
    assert summary["hausdorff_rel_to_final_target"] < 0.05, sim_err
    assert [w["reeled_mm"] for w in summary["winches"]] == pytest.approx(
        summary["schedule_reel_mm"], abs=0.2)


@pytest.mark.slow
@pytest.mark.realtime
def test_ctrl_c_stops_rig_run_and_leaves_the_servos_torque_off(small_plan, capsys, tmp_path):
    """SIGINT to ``python -m stringfold.rig run`` mid-fold: exit 130, then ``rig check`` on the same
    bus finds every servo torque-off."""
    _, record, out = small_plan
    ids = list(range(1, record.schedule.lengths.shape[1] + 1))
    servos = ",".join(map(str, ids))
    sim = subprocess.Popen([sys.executable, "-m", "stringfold.firmware_sim", "--servos", servos, "--baud",
                            str(BAUD), "--return-delay", "0"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        device = sim.stdout.readline().strip()
        assert device.startswith("/dev/"), sim.stderr.read()
        # A child of a shell's background job inherits SIGINT ignored (and Python then keeps
        # it ignored): give it the default disposition, as in an operator's terminal.
        run = subprocess.Popen([sys.executable, "-m", "stringfold.rig", "run", str(out), "--port", device,
                                "--baud", str(BAUD), "--yes", "--journal",
                                str(tmp_path / "runs.sqlite")],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        time.sleep(2.5)  # the fold takes 4.9 s
        run.send_signal(signal.SIGINT)
        stdout, stderr = run.communicate(timeout=60)
        assert run.returncode == 130, stdout + stderr
        assert "interrupted" in stderr
        capsys.readouterr()
        rig_main(["check", "--port", device, "--servos", servos, "--baud", str(BAUD),
                  "--journal", str(tmp_path / "runs.sqlite")])
        table = capsys.readouterr().out.splitlines()[1:]
        with MotorsBus(device, ids, baud=BAUD) as bus:
            present = bus.sync_read(Reg.PRESENT_POSITION, num_retry=3)
            goal = bus.sync_read(Reg.GOAL_POSITION, num_retry=3)
    finally:
        sim.send_signal(signal.SIGTERM)
        sim.communicate(timeout=60)
    assert len(table) == len(ids)
    assert all(row.split()[4] == "off" for row in table), table
    assert goal == present  # held where they were
    reel = (present[5] - 2048) / (4096 / (2 * np.pi * 10))  # L5 reels 15.2 mm in 4.9 s
    assert 0.5 < reel < 14.5, "stopped part way through the fold"
