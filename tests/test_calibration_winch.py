"""Spool and tension calibration run through the rig's bus on an emulated winch."""
from __future__ import annotations

import math

import dynamixel_sdk  # noqa: F401  (required: the rig's bus)
import pytest

from stringfold.calibration.tension import G
from stringfold.calibration.winch_calibration import calibrate_spool, calibrate_tension
from stringfold.firmware_sim.bus import SimBus
from stringfold.firmware_sim.control_table import MOTORS, Item, Model
from stringfold.firmware_sim.plant import ConstantLoadPlant, NoLoadPlant
from stringfold.rig.motors_bus import MotorsBus

BAUD = 1_000_000


def _rig(plant):
    sim = SimBus.from_ids([1], baud=BAUD, return_delay=0, plant=plant)
    sim.start()
    bus = MotorsBus(sim.device_path, [1], baud=BAUD).connect()
    return sim, bus


def test_spool_calibration_recovers_the_spool_the_thread_is_wound_on():
    sim, bus = _rig(NoLoadPlant())
    r_true, g_true = 9.5, 0.08
    theta0 = sim.servo(1).shaft_state()[0]

    def measure(turns):  # what the operator reads off a tape: the true spool's reel-in
        with sim.lock:
            theta = sim.servo(1).shaft_state()[0] - theta0
        return r_true * theta + g_true * theta**2 / (4 * math.pi)

    try:
        fit = calibrate_spool(bus, 1, [0.5, 1, 2, 3], measure, profile_velocity=0)
        torque = sim.servo(1).get(Item.TORQUE_ENABLE)
        mode = sim.servo(1).get(Item.OPERATING_MODE)
        goal_current = sim.servo(1).get(Item.GOAL_CURRENT)
    finally:
        bus.disconnect()
        sim.stop()
    assert fit.radius_mm == pytest.approx(r_true, rel=0.005)
    assert fit.growth_mm_per_turn == pytest.approx(g_true, abs=0.01)
    assert torque == 0  # left safe
    # reeled with its current bounded (a snag stalls the winch, it does not tear the thread)
    assert mode == 5 and goal_current == int(500 / 2.69)


def test_tension_calibration_finds_the_motor_torque_constant():
    plant = ConstantLoadPlant({1: 0.0})
    sim, bus = _rig(plant)
    radius = 10.0

    def hang(mass_kg):  # the weight pulls the thread off the spool: negative torque
        plant.torques_nm[1] = -mass_kg * G * radius / 1000

    try:
        fit = calibrate_tension(bus, 1, [0.0, 0.5, 1.0, 2.0, 4.0], radius, hang, settle_s=0.2)
        torque = sim.servo(1).get(Item.TORQUE_ENABLE)
    finally:
        bus.disconnect()
        sim.stop()
    kt = MOTORS[Model.XM430_W350].torque_constant_nm_per_a
    assert fit.kt_nm_per_a == pytest.approx(kt, rel=0.02)
    assert abs(fit.i0_a) < 0.01
    assert fit.tension_n(fit.current_for(10.0)) == pytest.approx(10.0)
    assert torque == 0


def test_an_interrupted_calibration_leaves_the_winch_torque_off():
    sim, bus = _rig(NoLoadPlant())

    def operator_gives_up(turns):
        raise KeyboardInterrupt

    try:
        with pytest.raises(KeyboardInterrupt):
            calibrate_spool(bus, 1, [1, 2], operator_gives_up, profile_velocity=200)
        torque = sim.servo(1).get(Item.TORQUE_ENABLE)
    finally:
        bus.disconnect()
        sim.stop()
    assert torque == 0


def test_a_spool_that_does_not_turn_ends_with_why_torque_off():
    from stringfold.firmware_sim.hanging_load import HangingMassPlant

    # 12 kg on a 10 mm spool: 1.18 N m, beyond the 0.89 N m the 500 mA limit allows
    sim, bus = _rig(HangingMassPlant({1: 12000.0}, 10.0))
    try:
        with pytest.raises(TimeoutError, match=r"servo 1 did not reach .* within 1 s .*"
                                               r"blocked .*torque-off"):
            calibrate_spool(bus, 1, [1, 2], lambda n: 1.0, profile_velocity=200,
                            timeout_s=1.0)
        torque = sim.servo(1).get(Item.TORQUE_ENABLE)
    finally:
        bus.disconnect()
        sim.stop()
    assert torque == 0


def _stringfold():
    import shutil
    import sys

    exe = shutil.which("stringfold")
    return [exe] if exe else [sys.executable, "-m", "stringfold"]


@pytest.mark.slow
def test_calibrate_spool_cli_asks_for_lengths_and_writes_the_fit(tmp_path):
    import json
    import signal
    import subprocess

    bus = subprocess.Popen(_stringfold() + ["sim-bus", "--servos", "1", "--baud", "1000000",
                                            "--return-delay", "0"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        device = bus.stdout.readline().strip()
        out = tmp_path / "spool.json"
        answers = "".join(f"{2 * math.pi * 10.0 * n:.4f}\n" for n in (0.5, 1, 2))
        r = subprocess.run(_stringfold() + ["calibrate", "spool", "--port", device, "--servo", "1",
                                            "--baud", "1000000", "--turns", "0.5,1,2",
                                            "-o", str(out)],
                           input=answers, capture_output=True, text=True, timeout=120)
    finally:
        bus.send_signal(signal.SIGTERM)
        bus.communicate(timeout=30)
    assert r.returncode == 0, r.stderr
    doc = json.loads(out.read_text())
    assert doc["radius_mm"] == pytest.approx(10.0, rel=1e-3) and doc["units"]["length"] == "mm"
    assert "radius 10.000 mm" in r.stdout


def test_calibrate_on_a_missing_port_says_so(tmp_path):
    import subprocess

    r = subprocess.run(_stringfold() + ["calibrate", "tension", "--port", str(tmp_path / "nope"),
                                        "--servo", "1", "--radius", "10"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "nope" in r.stderr and "cannot open" in r.stderr
