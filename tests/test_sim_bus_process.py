"""The plant in its own process (issue 11): the bus's replies never wait on the plant.

:class:`~stringfold.firmware_sim.plant_process.ProcessPlant` runs a plant in a forked child
and exchanges shaft states and torques with it without blocking; ``stringfold sim-bus
--plan`` uses it. Its dry run folding the sheet over the pty is also
``tests/test_winch_plant.py::test_sim_bus_cli_with_a_plan_is_a_dry_run_of_the_fold``
(which now runs the plant in its own process).

The tests marked ``realtime`` run ``stringfold sim-bus`` as a process and talk to it over
its pty on the wall clock: what they check (a ``kill -9`` leaving no plant process behind,
SIGINT writing ``--record``, a fold driven in real time) is about processes, signals and
wall time, which the lockstep bus does not have.
"""
from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import dynamixel_sdk as sdk
import pytest

from stringfold.firmware_sim.plant import ConstantLoadPlant, Plant
from stringfold.firmware_sim.plant_process import PlantProcessError, ProcessPlant


def _children(pid: int) -> list[int]:
    """Process IDs whose parent is ``pid`` (psutil is not a dependency: /proc)."""
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if int(fields[1]) == pid:
            out.append(int(entry.name))
    return out


def _running(pid: int) -> bool:
    """``pid`` exists and is not a zombie."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _sim_bus(ids, plan_dir, *extra) -> tuple[subprocess.Popen, str]:
    exe = shutil.which("stringfold")
    cmd = [exe] if exe else [sys.executable, "-m", "stringfold"]
    proc = subprocess.Popen(cmd + ["sim-bus", "--servos", ",".join(map(str, ids)), "--baud",
                                   "1000000", "--return-delay", "0", "--plan", str(plan_dir),
                                   *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    device = proc.stdout.readline().strip()
    assert device.startswith("/dev/"), proc.stderr.read()
    return proc, device


def _ping(device: str, sid: int) -> None:
    port = sdk.PortHandler(device)
    assert port.openPort() and port.setBaudRate(1_000_000)
    try:
        ph = sdk.PacketHandler(2.0)
        for _ in range(3):
            if ph.ping(port, sid)[1] == sdk.COMM_SUCCESS:
                return
            time.sleep(0.05)
        raise AssertionError("the emulated servo did not answer")
    finally:
        port.closePort()


class SlowPlant(Plant):
    """A torque of ``0.01 * servo_id * steps`` N·m, each step taking ``step_s`` (s)."""

    period_s = 0.005

    def __init__(self, step_s: float) -> None:
        super().__init__()
        self.step_s = step_s
        self.steps = 0

    def load_torque(self, servo_id, shaft_angle_rad, shaft_velocity_rad_s, t):
        return 0.01 * servo_id * self.steps

    def step(self, t):
        time.sleep(self.step_s)
        self.steps += 1

    def snapshot(self):
        return {"steps": self.steps}


@pytest.mark.realtime
def test_a_process_plant_never_waits_on_a_slow_plant():
    """States go out and torques come back without blocking: a plant ten times slower
    than its period makes the bus skip periods (late), not wait.

    Real time on purpose (the proxy's point is wall-clock non-blocking). The bound is on
    the median exchange, a fifth of one 50 ms plant step, so a loaded host's stalls do
    not fail it; a proxy that waited would take a whole step nearly every time."""
    proxy = ProcessPlant(SlowPlant(step_s=0.05)).start()
    try:
        child = proxy.pid
        assert child != os.getpid() and _running(child)
        t0, took, torques = time.monotonic(), [], []
        while time.monotonic() - t0 < 1.0:
            t = time.monotonic() - t0
            tick = time.perf_counter()
            torques = [proxy.load_torque(sid, 0.0, 0.0, t) for sid in (1, 2)]
            proxy.step(t)
            took.append(time.perf_counter() - tick)
            time.sleep(proxy.period_s)
        assert sorted(took)[len(took) // 2] < 0.01  # not one of the plant's 50 ms steps
        assert proxy.late_steps > proxy.steps_sent > 5
        assert torques[1] == pytest.approx(2 * torques[0]) and torques[0] > 0
        steps = proxy.snapshot()["steps"]
        assert steps >= proxy.steps_sent - 1
    finally:
        proxy.close()
    assert not _running(child)
    assert proxy.snapshot()["steps"] >= steps  # the last one, kept after the end
    with pytest.raises(PlantProcessError):
        proxy.step(2.0)


@pytest.mark.realtime
def test_a_sim_bus_with_plant_process_loads_its_servos_from_the_child():
    """A constant load run in a child process reaches the servo (Present Current)."""
    from stringfold.firmware_sim.bus import SimBus

    bus = SimBus.from_ids([1], baud=1_000_000, return_delay=0, plant_process=True,
                          plant=ConstantLoadPlant({1: 0.5}))
    servo, seen = bus.servos[0], []
    apply = servo.set_load_torque
    servo.set_load_torque = lambda tau: (seen.append(tau), apply(tau))
    with bus:
        assert isinstance(bus.plant, ProcessPlant) and _running(bus.plant.pid)
        child = bus.plant.pid
        deadline = time.monotonic() + 5
        while 0.5 not in seen and time.monotonic() < deadline:
            time.sleep(0.02)
        assert seen[0] == 0.0 and seen[-1] == pytest.approx(0.5)  # zero until the child answers
        _ping(bus.device_path, 1)
    assert not _running(child)


@pytest.mark.slow
@pytest.mark.realtime
def test_kill_9_of_sim_bus_leaves_no_plant_process(small_plan):
    """A pulled adapter: the whole emulated bus ends at once, the plant's process too."""
    plan, record, out = small_plan
    ids = list(range(1, len(plan.solution.loops) + 1))
    proc, device = _sim_bus(ids, out)
    try:
        _ping(device, ids[0])
        children = _children(proc.pid)
        assert children, "sim-bus --plan runs its plant in a child process"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        deadline = time.monotonic() + 2.0
        while any(map(_running, children)) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert not any(map(_running, children)), f"plant process(es) {children} outlived sim-bus"
        assert not os.path.exists(device) or not _children(proc.pid)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.communicate(timeout=10)


@pytest.mark.slow
@pytest.mark.realtime
def test_sigint_still_writes_the_record_from_the_plant_process(small_plan, tmp_path):
    """Ctrl-C (SIGINT) of ``sim-bus --plan --record``: exit 0, the dry run written from the
    plant process's last snapshot, and the plant process ended."""
    plan, record, out = small_plan
    ids = list(range(1, len(plan.solution.loops) + 1))
    rec = tmp_path / "dry.json"
    proc, device = _sim_bus(ids, out, "--record", str(rec))
    try:
        _ping(device, ids[0])
        children = _children(proc.pid)
        time.sleep(1.0)  # a few plant steps
    finally:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    summary = json.loads(rec.read_text())
    assert summary["plant_steps"] > 5 and len(summary["winches"]) == len(ids)
    assert "from the plan's final target" in err
    assert children and not any(map(_running, children))


@pytest.mark.slow
@pytest.mark.realtime
def test_the_schedule_over_a_bus_with_the_plant_in_a_process_folds_the_sheet(small_plan):
    """In-process SimBus, plant in a child: the schedule sent over the pty folds the
    sheet, read back through the proxy's snapshot."""
    from test_winch_plant import _drive_schedule

    from stringfold.firmware_sim.bus import SimBus
    from stringfold.firmware_sim.winch_plant import WinchSettings, dry_run_summary, plant_from_plan

    plan, record, out = small_plan
    ids = list(range(1, len(plan.solution.loops) + 1))
    plant = plant_from_plan(out, ids, WinchSettings())
    ticks_per_mm = 4096 / (2 * math.pi * plant.settings.spool_radius_mm)
    with SimBus.from_ids(ids, baud=1_000_000, return_delay=0, plant=plant,
                         plant_process=True) as bus:
        port, _, _ = _drive_schedule(bus.device_path, ids, plant.thread_of, record.schedule,
                                     ticks_per_mm)
        steps = bus.plant.snapshot()["steps"]
        while bus.plant.snapshot()["steps"] < steps + 30:
            time.sleep(0.05)
        port.closePort()
    assert plant.steps == 0  # the local copy is the child's template: it did not step
    summary = dry_run_summary(bus.plant)
    assert summary["hausdorff_rel_to_final_target"] < 0.05
    assert [w["reeled_mm"] for w in summary["winches"]] == pytest.approx(
        summary["schedule_reel_mm"], abs=8 / ticks_per_mm)
