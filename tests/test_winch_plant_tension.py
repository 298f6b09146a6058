"""The winch plant's threads load the emulated servos as a real rig would (issue 12): Present
Current follows thread tension (kt of the XM430), a broken thread drops its servo to the
no-load current, a slack thread pulls nothing until its winch has reeled the slack in.

All on the lockstep bus (virtual clock), driven with dynamixel_sdk as a rig would."""
from __future__ import annotations

import argparse
import math

import dynamixel_sdk as sdk
import numpy as np
import pytest

from stringfold.firmware_sim.commands import add_arguments, run_sim_bus
from stringfold.firmware_sim.control_table import CURRENT_UNIT_A, MOTORS, Model
from stringfold.firmware_sim.faults import FaultSchedule
from stringfold.firmware_sim.lockstep import LockstepBus
from stringfold.firmware_sim.winch_plant import WinchSettings, dry_run_summary, plant_from_plan
from stringfold.planner import InputError

BAUD = 1_000_000
KT = MOTORS[Model.XM430_W350].torque_constant_nm_per_a  # N m/A at the output shaft
PRESENT_POSITION, GOAL_POSITION, PRESENT_CURRENT = 132, 116, 126


class Rig:
    """Winches on the lockstep bus in extended position mode, goals in mm of thread."""

    def __init__(self, bus, ids, radius_mm):
        self.bus, self.ids, self.r = bus, ids, radius_mm
        self.port = bus.port_handler()
        assert self.port.openPort() and self.port.setBaudRate(BAUD)
        self.ph = sdk.PacketHandler(2.0)
        for sid in ids:
            self.ph.write1ByteTxRx(self.port, sid, 11, 4)  # extended position (torque off)
            self.ph.write1ByteTxRx(self.port, sid, 64, 1)  # torque on
        bus.clock.sleep(0.3)  # the plant notes where every shaft starts
        self.home = {sid: self._signed(self.ph.read4ByteTxRx(self.port, sid, PRESENT_POSITION)[0], 32)
                     for sid in ids}

    @staticmethod
    def _signed(value, bits):
        return value - (1 << bits) if value >= 1 << (bits - 1) else value

    def reel(self, reel_mm, settle_s=1.0):
        """Every winch to ``reel_mm`` (scalar or per winch) from home, then wait."""
        reel = np.broadcast_to(np.asarray(reel_mm, dtype=float), (len(self.ids),))
        ticks_per_mm = 4096 / (2 * math.pi * self.r)
        group = sdk.GroupSyncWrite(self.port, self.ph, GOAL_POSITION, 4)
        for sid, mm in zip(self.ids, reel):
            goal = (self.home[sid] + round(mm * ticks_per_mm)) & 0xFFFFFFFF
            group.addParam(sid, list(goal.to_bytes(4, "little")))
        assert group.txPacket() == sdk.COMM_SUCCESS
        self.bus.clock.sleep(settle_s)

    def current_units(self):
        """Present Current of every winch (2.69 mA units, signed)."""
        return np.array([self._signed(self.ph.read2ByteTxRx(self.port, sid, PRESENT_CURRENT)[0], 16)
                         for sid in self.ids])


def _expected_units(tension_n, radius_mm):
    """What an XM430 reads holding ``tension_n`` on a spool: tension x radius / kt."""
    return np.asarray(tension_n) * radius_mm / 1000.0 / KT / CURRENT_UNIT_A


@pytest.mark.parametrize("radius_mm", [10.0, 1.0])
def test_present_current_is_the_tension_torque_over_kt(small_plan, radius_mm):
    """A snag holds the sheet; reeling in stretches the threads: the servos read the
    current that tension x radius takes at the XM430's kt, step by step, whatever the spool
    (a 1 mm spool reads a hundredth of a 10 mm spool's current at the same reel beyond it)."""
    _, record, folder = small_plan
    ids = list(range(1, len(record.doc["schedule"]["loops"]) + 1))
    plant = plant_from_plan(folder, ids, WinchSettings(spool_radius_mm=radius_mm, period_s=0.1))
    snag = FaultSchedule.from_dict({"events": [{"type": "snag", "servo": ids[0], "at_s": 0.0}]})
    with LockstepBus.from_ids(ids, baud=BAUD, plant=plant, faults=snag) as bus:
        rig = Rig(bus, ids, radius_mm)
        seen = []
        for reel in (0.5, 1.0, 2.0):
            rig.reel(reel)
            tension = plant.snapshot()["tension_n"]
            current = rig.current_units()
            seen.append(current)
            # reeling in against the thread: current against the load, in kt's proportion
            np.testing.assert_allclose(current, _expected_units(tension, radius_mm), atol=1.0)
    seen = np.array(seen)
    assert (np.diff(seen, axis=0) > 0).all()  # more stretch, more current
    if radius_mm == 10.0:
        assert seen[-1].min() > 100  # about 75 N on a 10 mm spool: 0.42 A
    assert (plant.snapshot()["tension_n"] < 200).all()  # N: a stretched thread, not kN


def test_a_fold_draws_current_and_a_broken_thread_drops_to_no_load(small_plan):
    """Along the plan's schedule the paper sheet's (160 gsm) taut threads load their
    servos with a few N; the thread that pulls hardest in the plan breaks 60% of the way
    and leaves its servo at the no-load current (0 mA) from then on, while others still
    pull."""
    _, record, folder = small_plan
    sched = record.schedule
    ids = list(range(1, sched.lengths.shape[1] + 1))
    k = int(np.argmax(record.peak_tension_n))
    plant = plant_from_plan(folder, ids, WinchSettings(period_s=0.1))
    assert plant.sheet.material.name == "paper-160gsm"
    duration = float(sched.time_s[-1])
    break_s = 0.8 + 0.6 * duration  # bus time: after the start (0.3 s) and a 0.5 s hold
    broken = FaultSchedule.from_dict({"events": [{"type": "broken_thread", "servo": ids[k],
                                                  "at_s": break_s}]})
    reel = sched.lengths[0] - sched.lengths
    with LockstepBus.from_ids(ids, baud=BAUD, plant=plant, faults=broken) as bus:
        rig = Rig(bus, ids, 10.0)
        t0, held = bus.clock.now(), 0.0
        before = None
        for row, ts in zip(reel, sched.time_s):
            bus.clock.sleep(max(0.0, t0 + held + ts - bus.clock.now()))
            rig.reel(row, settle_s=0.0)
            if before is None and ts >= 0.4 * duration:  # hold a moment: the sheet settles
                bus.clock.sleep(0.5)
                held = 0.5
                before = (rig.current_units(), plant.snapshot()["tension_n"])
                assert bus.clock.now() < break_s
        bus.clock.sleep(1.0)
        after, snap = rig.current_units(), plant.snapshot()
    assert bus.clock.now() > break_s + 0.5  # the break happened during the fold
    current, tension = before
    assert 0.2 < tension[k] < 30 and current[k] > 0  # N: paper, and the servo feels it
    np.testing.assert_allclose(current, _expected_units(tension, 10.0), atol=1.0)
    assert snap["slack"][k] and snap["tension_n"][k] == 0 and after[k] == 0  # no load
    assert np.delete(after, k).max() > 0  # the others pull on


def test_a_slack_thread_pulls_nothing_until_its_slack_is_reeled_in(small_plan):
    """Threads rigged 3 mm slack: 2 mm in, no tension and no current; 3.5 mm in (against a
    snag, so the thread stretches at once) tension and current; the dry-run record counts
    the reel from the schedule's time 0, after the 3 mm taken up, and says so."""
    _, record, folder = small_plan
    ids = list(range(1, len(record.doc["schedule"]["loops"]) + 1))
    plant = plant_from_plan(folder, ids, WinchSettings(period_s=0.1, slack_mm=3.0))
    snag = FaultSchedule.from_dict({"events": [{"type": "snag", "servo": ids[0], "at_s": 0.0}]})
    with LockstepBus.from_ids(ids, baud=BAUD, plant=plant, faults=snag) as bus:
        rig = Rig(bus, ids, 10.0)
        rig.reel(2.0)
        slack_current, slack_snap = rig.current_units(), plant.snapshot()
        rig.reel(3.5)
        taut_current, taut_snap = rig.current_units(), plant.snapshot()
    assert (slack_snap["tension_n"] == 0).all() and (slack_current == 0).all()
    assert (taut_snap["tension_n"] > 10).all() and (taut_current > 10).all()
    summary = dry_run_summary(plant)
    for w in summary["winches"]:
        assert w["slack_mm"] == 3.0 and w["slack_taken_up_mm"] == pytest.approx(3.0)
        assert w["reeled_mm"] == pytest.approx(0.5, abs=0.02)  # from time 0, after the slack
    assert set(summary) >= {"winches", "schedule_reel_mm", "material"}


@pytest.mark.parametrize("argv, message", [
    (["--servos", "1", "--slack-mm", "2"], "need --plan"),
    (["--servos", "1", "--plan", "DIR", "--slack-mm", "-1"], "--slack-mm must be 0 or more"),
    (["--servos", "1", "--plan", "DIR", "--material", "balsa"], "unknown material"),
])
def test_sim_bus_refuses_bad_slack_and_material(small_plan, argv, message):
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args([str(small_plan[2]) if a == "DIR" else a for a in argv])
    with pytest.raises(InputError, match=message):
        run_sim_bus(args)
