"""The winch plant: emulated spools reeling a plan's threads fold the simulated sheet."""
from __future__ import annotations

import dynamixel_sdk as sdk
import numpy as np
import pytest

from stringfold.firmware_sim.faults import FaultSchedule
from stringfold.firmware_sim.winch_plant import WinchSettings, plant_from_plan, shaft_angle_for
from stringfold.planner import PatternError, hausdorff_rel


def _reel(plant, record, rows=None, t0=0.0, dt=0.1, angle0=None):
    """Turn every winch along the plan's schedule, stepping the plant at each row."""
    L = np.array(record.doc["schedule"]["length_mm"])
    s = plant.settings
    ids = sorted(plant.thread_of, key=lambda sid: plant.thread_of[sid][0])
    angle0 = angle0 or {sid: 0.3 * sid for sid in ids}  # arbitrary start angles
    torques = []
    for i in (range(len(L)) if rows is None else rows):
        t = t0 + i * dt
        row = []
        for sid in ids:
            k = plant.thread_of[sid][0]  # the spool reels all its threads by one length
            theta = angle0[sid] + shaft_angle_for(L[0, k] - L[i, k], s)
            row.append(plant.load_torque(sid, theta, 0.0, t))
        torques.append(row)
        plant.step(t)
    return np.array(torques)


@pytest.mark.slow
def test_winches_reeling_the_schedule_fold_the_sheet_into_the_target(small_plan):
    plan, record, out = small_plan
    q = len(plan.solution.loops)
    plant = plant_from_plan(out, list(range(1, q + 1)), WinchSettings(iterations=2))
    before = plant.snapshot()["vertices"]
    torques = _reel(plant, record)
    snap = plant.snapshot()
    target = plan.motion.vertices[-1]
    diag = plan.pattern.diagonal
    assert hausdorff_rel(target, snap["vertices"], diag) < 0.05  # as the plan's validation
    assert hausdorff_rel(target, before, diag) > 0.08  # and it did fold
    L = np.array(record.doc["schedule"]["length_mm"])
    assert snap["reeled_mm"] == pytest.approx(L[0] - L[-1], abs=1e-9)
    # the threads pull: tension against reeling in, within what the thread model allows
    assert (torques[-1] <= 0).all() and (torques[-1] < 0).any()
    # in newtons of the plan's material (160 gsm paper): a few N, not 0.01 N nor kN
    assert 0.2 < snap["tension_n"].max() < 30


@pytest.mark.slow
def test_a_snag_stalls_the_sheet_and_a_broken_thread_goes_slack(small_plan):
    plan, record, out = small_plan
    q = len(plan.solution.loops)
    faults = FaultSchedule.from_dict({"events": [
        {"type": "snag", "servo": 1, "at_s": 0.0},
        {"type": "broken_thread", "servo": 2, "at_s": 0.0}]})
    plant = plant_from_plan(out, list(range(1, q + 1)))
    plant.faults = faults
    start = plant.snapshot()["vertices"]
    torques = _reel(plant, record)
    snap = plant.snapshot()
    np.testing.assert_allclose(snap["vertices"], start)  # blocked: the sheet does not move
    # reeling in against the blocked sheet stretches the thread: the load keeps rising
    # past the tension of a freely folding sheet, for every thread that shortens enough
    assert torques[-1, 0] < torques[len(torques) // 2, 0] < 0
    assert snap["tension_n"][0] > 3 * max(record.peak_tension_n)  # N, over a free fold's
    assert snap["slack"][1] and snap["tension_n"][1] == 0 and torques[-1, 1] == 0


@pytest.mark.slow
def test_fewer_winches_than_threads_leave_the_rest_slack(small_plan, caplog):
    plan, record, out = small_plan
    plant = plant_from_plan(out, [7])
    assert plant.thread_of == {7: [0]}
    assert plant.snapshot()["slack"][1:].all() and "stay slack" in caplog.text
    assert plant.load_torque(8, 1.0, 0.0, 0.0) == 0.0  # a servo without a thread: no load


def test_a_folder_without_a_plan_is_refused(tmp_path):
    with pytest.raises(PatternError, match="no plan.json"):
        plant_from_plan(tmp_path, [1])


def _drive_schedule(device, ids, thread_of, sched, ticks_per_mm):
    """dynamixel_sdk as a rig would: extended position mode, torque on, one sync write of
    goal positions per schedule row at its time. Returns the client's port and handler."""
    import time

    port = sdk.PortHandler(device)
    assert port.openPort() and port.setBaudRate(1_000_000)
    ph = sdk.PacketHandler(2.0)

    def txrx(fn, *args):  # a lost reply on a loaded machine is retried
        for _ in range(3):
            out = fn(port, *args)
            if out[-2] == sdk.COMM_SUCCESS:
                assert out[-1] == 0, ph.getRxPacketError(out[-1])
                return out[0] if len(out) == 3 else None
            time.sleep(0.05)
        raise AssertionError(ph.getTxRxResult(out[-2]))

    start = {}
    for sid in ids:
        txrx(ph.write1ByteTxRx, sid, 11, 4)  # extended position mode (torque is off)
        txrx(ph.write1ByteTxRx, sid, 64, 1)  # torque on
        value = txrx(ph.read4ByteTxRx, sid, 132)
        start[sid] = value - (1 << 32) if value >= 1 << 31 else value
    goal = sdk.GroupSyncWrite(port, ph, 116, 4)
    t0 = time.monotonic()
    for row, ts in zip(sched.lengths, sched.time_s):
        goal.clearParam()
        for sid in ids:
            k = thread_of[sid][0]
            g = start[sid] + round((sched.lengths[0, k] - row[k]) * ticks_per_mm)
            goal.addParam(sid, list((g & 0xFFFFFFFF).to_bytes(4, "little")))
        assert goal.txPacket() == sdk.COMM_SUCCESS
        time.sleep(max(0.0, t0 + ts - time.monotonic()))
    return port, ph, txrx


@pytest.mark.slow
@pytest.mark.realtime
def test_the_plan_schedule_sent_over_the_emulated_bus_folds_the_sheet(small_plan):
    """dynamixel_sdk drives one winch per thread on the emulated bus along the plan's
    schedule; the simulated sheet folds into the target and the load shows as current.

    Real time on purpose: the pty bus with its plant thread, paced by the wall clock, as an
    external program drives it (the lockstep twin is tests/test_rig_lockstep.py); the
    bound (5% of the diagonal) leaves a loaded host room."""
    import math
    import time

    from stringfold.firmware_sim.bus import SimBus

    plan, record, out = small_plan
    ids = list(range(1, len(plan.solution.loops) + 1))
    settings = WinchSettings()
    plant = plant_from_plan(out, ids, settings)
    sched = record.schedule
    ticks_per_mm = 4096 / (2 * math.pi * settings.spool_radius_mm)
    with SimBus.from_ids(ids, baud=1_000_000, return_delay=0, plant=plant) as bus:
        port, ph, txrx = _drive_schedule(bus.device_path, ids, plant.thread_of, sched, ticks_per_mm)
        steps_at_end = plant.snapshot()["steps"]
        while plant.snapshot()["steps"] < steps_at_end + 30:  # let the sheet settle
            time.sleep(0.05)
        current = txrx(ph.read2ByteTxRx, ids[0], 126)
        port.closePort()
    snap = plant.snapshot()
    reel = sched.lengths[0] - sched.lengths[-1]
    # every winch reeled its thread in, within a few encoder ticks (a loaded servo's
    # position loop settles a little short of its goal)
    assert snap["reeled_mm"] == pytest.approx(reel, abs=8 / ticks_per_mm)
    diag = plan.pattern.diagonal
    assert hausdorff_rel(plan.motion.vertices[-1], snap["vertices"], diag) < 0.05
    # a taut thread loads its servo: present current reads the tension's torque (signed)
    if snap["tension_n"][0] > 0.1:
        assert current != 0


@pytest.mark.slow
@pytest.mark.realtime
def test_sim_bus_cli_with_a_plan_is_a_dry_run_of_the_fold(small_plan, tmp_path):
    """``stringfold sim-bus --plan DIR --record FILE`` in its own process, driven over its
    pty: on SIGTERM it reports the sheet folded into the plan's target (real time on
    purpose: a process, its pty and a signal)."""
    import json
    import math
    import shutil
    import signal
    import subprocess
    import sys
    import time

    plan, record, out = small_plan
    ids = list(range(1, len(plan.solution.loops) + 1))
    exe = shutil.which("stringfold")
    cmd = [exe] if exe else [sys.executable, "-m", "stringfold"]
    rec = tmp_path / "dry.json"
    proc = subprocess.Popen(cmd + ["sim-bus", "--servos", ",".join(map(str, ids)), "--baud",
                                   "1000000", "--return-delay", "0", "--plan", str(out),
                                   "--record", str(rec)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        device = proc.stdout.readline().strip()
        assert device.startswith("/dev/"), proc.stderr.read()
        ticks_per_mm = 4096 / (2 * math.pi * 10.0)
        port, ph, txrx = _drive_schedule(device, ids, {sid: [k] for k, sid in enumerate(ids)},
                                         record.schedule, ticks_per_mm)
        time.sleep(2.0)  # the sheet settles
        port.closePort()
    finally:
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    summary = json.loads(rec.read_text())
    assert summary["hausdorff_rel_to_final_target"] < 0.05
    assert [w["reeled_mm"] for w in summary["winches"]] == pytest.approx(
        summary["schedule_reel_mm"], abs=8 / ticks_per_mm)
    assert "from the plan's final target" in err


def test_one_servo_reels_every_thread_of_its_winch_and_feels_their_tensions(small_plan):
    """A shared winch: one spool reels all its threads by the same length, and the
    servo's shaft carries the sum of their tensions."""
    from stringfold.firmware_sim.winch_plant import WinchPlant

    plan, record, out = small_plan
    base = plant_from_plan(out, [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12][: len(record.loops)])
    q = base.sheet.threads.n
    assert q >= 2
    plant = WinchPlant(base.sheet, [5], base.rigged, base.settings,
                       winch_of_thread=np.zeros(q, dtype=int))
    assert plant.thread_of == {5: list(range(q))}
    theta = shaft_angle_for(2.0, plant.settings)
    plant.load_torque(5, 0.0, 0.0, 0.0)  # the shaft's start
    plant.load_torque(5, theta, 0.0, 0.1)
    plant.step(0.1)
    snap = plant.snapshot()
    assert snap["reeled_total_mm"] == pytest.approx(np.full(q, 2.0))
    r = plant.settings.spool_radius_mm / 1000.0
    sense = 1.0 if plant.settings.reel_in_positive else -1.0
    assert plant.load_torque(5, theta, 0.0, 0.2) == pytest.approx(-sense * snap["tension_n"].sum() * r)
    assert snap["tension_n"].sum() > 0
