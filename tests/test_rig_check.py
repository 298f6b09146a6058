"""The rig's per-cycle check without a bus: each fault an operator can meet, named by servo.

Two homed winches (servos 4 and 7, 10 mm spools, home 2048 ticks); the check sees what a
cycle's Sync Read of the monitor block returned, what it remembered, and the command.
"""
from __future__ import annotations

import numpy as np
import pytest

from stringfold.rig import CommError, CycleCheck, Fault, RunStopped, Winch
from stringfold.rig.cycle_check import Command, CycleRead
from stringfold.rig.monitor import MONITOR_BLOCK, MONITOR_SIZE, Monitor, unpack_monitor

HOME = 2048
TICKS_PER_MM = 4096 / (2 * np.pi * 10)


def _winches():
    return [Winch(4, 0, home_ticks=HOME), Winch(7, 1, home_ticks=HOME)]


def _check(**kw):
    return CycleCheck(_winches(), [True, False], **kw)  # servo 7 reports load, not current


def _mon(mm=0.0, *, torque=1, hw=0, watchdog=50, current=10, position=None):
    pos = HOME + round(mm * TICKS_PER_MM) if position is None else position
    return Monitor(torque, hw, watchdog, current, pos)


def _fine(mm=(0.0, 0.0)):
    return CycleRead({4: _mon(mm[0]), 7: _mon(mm[1])})


def _cmd(mm=(0.0, 0.0), t=0.05):
    return Command(np.array(mm, dtype=float), t)


def test_all_fine_measures_in_mm_and_ma_and_remembers_the_command():
    check = _check()
    v = check.check(_fine((1.0, 2.0)), check.start(), _cmd((1.2, 2.2)))
    assert v.ok and v.fault is None and v.servo_ids == () and v.message == ""
    np.testing.assert_allclose(v.present_mm, [1.0, 2.0], atol=1 / TICKS_PER_MM)
    assert v.current_ma[0] == pytest.approx(10 * 2.69) and np.isnan(v.current_ma[1])
    np.testing.assert_allclose(v.watch.command_mm, [1.2, 2.2])
    assert v.watch.comm_failures == 0 and v.watch.over_since == (None, None)
    assert v.watch.positions[4] == HOME + round(TICKS_PER_MM)


def test_a_hardware_alert_names_the_servo_and_the_error_bits():
    check = _check()
    read = CycleRead({4: _mon(), 7: _mon(hw=0x24)}, alerted=(7,))
    v = check.check(read, check.start(), _cmd())
    assert v.fault is Fault.HARDWARE_ERROR and v.servo_ids == (7,)
    assert v.message.startswith("servo 7: hardware error overheating, overload (0x24)")
    assert "torque cut" in v.message and "reboot the servo" in v.message
    assert np.isnan(v.present_mm).all()  # nothing of a faulted cycle is taken
    err = v.error()
    assert isinstance(err, RunStopped) and err.servo_ids == [7] and err.reason == v.message


def test_hardware_error_bits_in_the_monitor_block_stop_the_run_too():
    check = _check()
    v = check.check(CycleRead({4: _mon(hw=0x20), 7: _mon()}), check.start(), _cmd())
    assert v.fault is Fault.HARDWARE_ERROR and v.servo_ids == (4,)
    assert "servo 4: hardware error overload (0x20)" in v.message


def test_an_expired_watchdog_names_the_servo_and_the_time():
    check = _check(watchdog_s=1.0)
    v = check.check(CycleRead({4: _mon(), 7: _mon(watchdog=-1)}), check.start(), _cmd())
    assert v.fault is Fault.WATCHDOG and v.servo_ids == (7,)
    assert v.message.startswith("servo 7: its bus watchdog expired (no instruction for 1 s")
    assert v.present_mm[0] == pytest.approx(0.0) and np.isnan(v.present_mm[1])


def test_a_jump_of_a_turn_is_a_reboot_that_asks_for_re_homing():
    check = _check()
    read = CycleRead({4: _mon(position=HOME - 4096 + 30), 7: _mon()})
    v = check.check(read, check.start(), _cmd())
    assert v.fault is Fault.REBOOT and v.servo_ids == (4,)
    assert "servo 4: present position jumped by -4066 ticks (-0.99 turns)" in v.message
    assert "re-home the winches" in v.message


def test_torque_found_off_is_a_reboot_within_a_turn():
    check = _check()
    v = check.check(CycleRead({4: _mon(), 7: _mon(torque=0)}), check.start(), _cmd())
    assert v.fault is Fault.TORQUE_OFF and v.servo_ids == (7,)
    assert v.message.startswith("servo 7: torque found off during the run")


def test_a_tracking_error_stops_only_after_its_grace_time():
    check = _check(tracking_tolerance_mm=2.0, tracking_grace_s=0.3)
    watch = check.start()
    # commanded 5 mm each cycle; servo 7 stays at 0 (a snag), servo 4 follows
    t_over = None
    for k in range(1, 12):
        t = 0.05 * k
        v = check.check(_fine((5.0 if k > 1 else 0.0, 0.0)), watch, _cmd((5.0, 5.0), t))
        if t_over is None and v.watch.over_since[1] is not None:
            t_over = t
        if not v.ok:
            break
        watch = v.watch
    assert t_over == pytest.approx(0.10)  # the first cycle against a 5 mm command
    assert v.fault is Fault.TRACKING_ERROR and v.servo_ids == (7,)
    assert t - t_over > 0.3 and t - t_over < 0.3 + 0.051
    assert v.message.startswith("servo 7 (winch 2): 5.00 mm off its command for ")
    assert "tolerance 2 mm" in v.message and "a snag" in v.message
    # back within the tolerance: the clock restarts
    back = check.check(_fine((5.0, 4.0)), watch, _cmd((5.0, 5.0), t))
    assert back.ok and back.watch.over_since == (None, None)


def test_a_lost_servo_stops_after_max_comm_failures_and_the_others_stay_watched():
    check = _check(max_comm_failures=2)
    lost = CommError([7], "sync read of address 224 (9 B)", 3, "[TxRxResult] There is no "
                     "status packet!")
    watch = check.start()
    for n in (1, 2):
        v = check.check(CycleRead({4: _mon(0.5)}, comm_error=lost), watch, _cmd((0.5, 0.5)))
        assert v.ok and v.watch.comm_failures == n
        assert v.present_mm[0] == pytest.approx(0.5, abs=0.02) and np.isnan(v.present_mm[1])
        watch = v.watch
    v = check.check(CycleRead({4: _mon(0.5)}, comm_error=lost), watch, _cmd((0.5, 0.5)))
    assert v.fault is Fault.LOST_SERVO and v.servo_ids == (7,)
    assert v.message.startswith("servo(s) 7 did not answer in 3 consecutive cycles "
                                "(servo 7: sync read of address 224 (9 B) failed after 3 tries")
    assert v.error().__cause__ is lost
    # one good read resets the count
    assert check.check(_fine(), watch, _cmd()).watch.comm_failures == 0


def test_the_monitor_block_unpacks_signed_values_from_its_layout():
    assert MONITOR_SIZE == 9 and [reg.name for reg, _ in MONITOR_BLOCK][-1] == "PRESENT_POSITION"
    raw = bytes([1, 0x20, 0xFF]) + (-5).to_bytes(2, "little", signed=True) + \
        (-100).to_bytes(4, "little", signed=True)
    assert unpack_monitor(raw) == Monitor(1, 0x20, -1, -5, -100)
