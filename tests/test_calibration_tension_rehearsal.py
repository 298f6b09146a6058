"""``stringfold calibrate tension|spool`` rehearsed on ``stringfold sim-bus``, as an operator
would: a hanging mass (``--load hanging:GRAMS``, changed on sim-bus's stdin at each prompt),
the free shaft, end of input and Ctrl-C at a prompt."""
from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys

import dynamixel_sdk  # noqa: F401  (required: the rig's bus)
import pytest

from stringfold.calibration.errors import CalibrationError
from stringfold.calibration.spool import fit_spool
from stringfold.calibration.tension import fit_tension
from stringfold.firmware_sim.control_table import MOTORS, Model
from stringfold.firmware_sim.hanging_load import (
    HangingMassPlant,
    parse_hanging_load,
    parse_mass_line,
    serve_mass_changes,
)
from stringfold.rig.motors_bus import MotorsBus
from stringfold.rig.registers import Reg

BAUD = "1000000"
PROMPT_END = b"press Enter "


def _stringfold():
    exe = shutil.which("stringfold")
    return [exe] if exe else [sys.executable, "-m", "stringfold"]


class SimBusProcess:
    """``stringfold sim-bus --servos 1`` in a subprocess; ``hang(grams)`` types on its stdin."""

    def __init__(self, *extra):
        self.proc = subprocess.Popen(
            _stringfold() + ["sim-bus", "--servos", "1", "--baud", BAUD, "--return-delay", "0",
                             *extra],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            bufsize=1)
        self.device = self.proc.stdout.readline().strip()
        assert self.device.startswith("/dev/"), self.proc.stderr.read()
        if extra:
            assert "hanging servo 1 0 g" in self._line_with("sim-bus: hanging")

    def _line_with(self, text: str) -> str:
        """The next line of sim-bus's stderr that holds ``text`` (skipping log lines)."""
        while True:
            line = self.proc.stderr.readline()
            if not line or text in line:
                return line

    def hang(self, grams: float) -> str:
        self.proc.stdin.write(f"{grams:g}\n")
        self.proc.stdin.flush()
        return self._line_with("sim-bus: hanging")

    def torque_enable(self) -> int:
        bus = MotorsBus(self.device, [1], baud=int(BAUD)).connect()
        try:
            return bus.read(Reg.TORQUE_ENABLE, 1, num_retry=3)
        finally:
            bus.disconnect()

    def stop(self) -> None:
        self.proc.send_signal(signal.SIGTERM)
        self.proc.communicate(timeout=30)


@pytest.fixture(scope="module")
def loaded_bus():
    bus = SimBusProcess("--load", "hanging:0", "--spool-radius", "10")
    yield bus
    bus.stop()


def _calibrate(device, what, *args, **kw):
    return subprocess.Popen(_stringfold() + ["calibrate", what, "--port", device, "--servo", "1",
                                             "--baud", BAUD, *args],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, bufsize=0, **kw)


def _read_prompt(proc) -> str:
    buf = b""
    while not buf.endswith(PROMPT_END):
        c = proc.stdout.read(1)
        if not c:
            break
        buf += c
    return buf.decode()


def _one_error_line(stderr: str) -> str:
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert "Traceback" not in stderr and len(lines) == 1, stderr
    return lines[0]


def test_tension_calibration_on_the_hanging_mass_recovers_the_emulators_kt(loaded_bus,
                                                                            tmp_path):
    masses = [0.0, 0.2, 0.5, 1.0]
    out = tmp_path / "tension.json"
    cal = _calibrate(loaded_bus.device, "tension", "--radius", "10", "--masses",
                     ",".join(f"{m:g}" for m in masses), "-o", str(out))
    for m in masses:
        assert f"hang {m:g} kg" in _read_prompt(cal)
        assert f"hanging servo 1 {1000 * m:g} g" in loaded_bus.hang(1000 * m)
        cal.stdin.write(b"\n")
    stdout, stderr = cal.communicate(timeout=60)
    assert cal.returncode == 0, stderr
    doc = json.loads(out.read_text())
    kt = MOTORS[Model.XM430_W350].torque_constant_nm_per_a
    # within Present Current's 2.69 mA unit (55 mA at 1 kg on 10 mm)
    assert doc["kt_nm_per_a"] == pytest.approx(kt, rel=0.05)
    assert abs(doc["i0_a"]) < 0.003
    assert loaded_bus.torque_enable() == 0
    loaded_bus.hang(0)


def test_tension_calibration_on_the_free_shaft_says_why_and_how(tmp_path):
    bus = SimBusProcess()
    try:
        cal = _calibrate(bus.device, "tension", "--radius", "10", "-o",
                         str(tmp_path / "t.json"))
        _, stderr = cal.communicate(b"\n\n\n\n", timeout=60)
        torque = bus.torque_enable()
    finally:
        bus.stop()
    assert cal.returncode == 2
    line = _one_error_line(stderr.decode())
    assert "current stayed at 0.0 mA" in line and "servo 1" in line
    assert "--load hanging" in line and "torque-off" in line
    assert "DLASCL" not in stderr.decode() and "SVD" not in stderr.decode()
    assert torque == 0 and not (tmp_path / "t.json").exists()


@pytest.mark.parametrize("what, args, answers", [
    ("tension", ["--radius", "10"], b"\n"),
    ("spool", ["--turns", "0.05,0.1"], b"3\n"),
])
def test_end_of_input_at_a_prompt_exits_2_torque_off(loaded_bus, tmp_path, what, args,
                                                      answers):
    out = tmp_path / "out.json"
    cal = _calibrate(loaded_bus.device, what, *args, "-o", str(out))
    _, stderr = cal.communicate(answers, timeout=60)
    assert cal.returncode == 2
    errors = [s for s in stderr.decode().splitlines() if "error" in s]
    assert "Traceback" not in stderr.decode() and len(errors) == 1, stderr
    assert "end of input at a prompt" in errors[0] and "torque-off" in errors[0]
    assert loaded_bus.torque_enable() == 0 and not out.exists()


def test_ctrl_c_at_a_prompt_exits_130_torque_off(loaded_bus, tmp_path):
    cal = _calibrate(loaded_bus.device, "tension", "--radius", "10", "-o",
                     str(tmp_path / "t.json"))
    assert "hang 0 kg" in _read_prompt(cal)
    cal.send_signal(signal.SIGINT)
    _, stderr = cal.communicate(timeout=60)
    assert cal.returncode == 130
    line = _one_error_line(stderr.decode())
    assert "interrupted" in line and "torque-off" in line
    assert loaded_bus.torque_enable() == 0


# --------------------------------------------------------------------------- units


def test_flat_current_is_refused_without_a_numerical_error():
    with pytest.raises(CalibrationError, match=r"current stayed at 2\.7 mA from 0 to 0\.5 kg"):
        fit_tension([0, 0.1, 0.2, 0.5], [0.00269] * 4, 10.0)


def test_reeled_lengths_that_do_not_grow_are_refused():
    with pytest.raises(CalibrationError, match=r"do not grow .*1 turn: 30 mm, 2 turns: 30 mm"):
        fit_spool([1, 2], [30.0, 30.0])


def test_hanging_load_syntax_and_torque():
    assert parse_hanging_load("hanging:200", [1, 2]) == {1: 200.0, 2: 200.0}
    assert parse_hanging_load("hanging:2=50", [1, 2]) == {1: 0.0, 2: 50.0}
    for bad, why in (("weight:3", "expected hanging"), ("hanging:-1", "0 g or more"),
                     ("hanging:3=1", "not on this bus"), ("hanging:x", "expected grams")):
        with pytest.raises(ValueError, match=why):
            parse_hanging_load(bad, [1, 2])
    assert parse_mass_line(" 1=20 ", [1]) == {1: 20.0}
    plant = HangingMassPlant({1: 1000.0}, 10.0)
    assert plant.load_torque(1, 0.0, 0.0, 0.0) == pytest.approx(-9.80665 * 0.01)
    assert plant.load_torque(2, 0.0, 0.0, 0.0) == 0.0
    serve_mass_changes(plant, [1], ["500\n", "oops\n"]).join(5)
    assert plant.load_torque(1, 0.0, 0.0, 0.0) == pytest.approx(-9.80665 * 0.005)


def test_sim_bus_load_options_checked_and_documented(tmp_path):
    r = subprocess.run(_stringfold() + ["sim-bus", "--servos", "1", "--load", "hanging:abc"],
                       capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert r.returncode == 2 and "expected grams" in r.stderr
    r = subprocess.run(_stringfold() + ["sim-bus", "--servos", "1", "--load", "hanging:5",
                                        "--plan", str(tmp_path)],
                       capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert r.returncode == 2 and "--load and --plan exclude each other" in r.stderr
    r = subprocess.run(_stringfold() + ["sim-bus", "--help"], capture_output=True, text=True,
                       timeout=60)
    text = " ".join(r.stdout.split())
    assert "--load hanging:GRAMS" in text and "Present Current = g * mass * radius / Kt" in text
    assert "calibrate tension" in text
