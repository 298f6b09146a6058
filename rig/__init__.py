"""Drive one Dynamixel winch per thread of a plan over a serial bus (Protocol 2.0), safely.

Modules (flat, each one job):

- :mod:`rig.registers`: the X-series control-table facts the rig uses (its own data);
- :mod:`rig.errors`: the rig's exceptions (in stringfold's error family, with exit codes);
- :mod:`rig.motors_bus`: :class:`MotorsBus` over dynamixel_sdk, one lock, one error policy;
- :mod:`rig.winch`: :class:`Winch`, millimetres of thread <-> encoder ticks from home;
- :mod:`rig.envelope`: :class:`SafetyEnvelope`, travel, speed and current limits;
- :mod:`rig.rig_config`: the ``rig.json`` file (JSON Schema, defaults);
- :mod:`rig.monitor`: the monitor block (its register layout, mapping, unpacking, read);
- :mod:`rig.servo_setup`: servo setup for a run (mode, limits, watchdog, homing) and the
  safe stop;
- :mod:`rig.cycle_check`: the pure per-cycle fault check, ``CycleCheck.check(monitor,
  previous, command) -> Verdict``;
- :mod:`rig.run_log`: the run record, :class:`RunLog` and its CSV (also written as the run
  goes), :class:`~rig.run_log.CycleRow` and the run's sinks;
- :mod:`rig.journal`: the run journal, SQLite (:class:`Journal`: every run and every
  control cycle, committed as the run goes; its table layout in the module's docstring);
- :mod:`rig.resume`: continuing a run the journal says did not finish (reconcile the
  servos with the journal, turn recovery, the ramp back onto the schedule);
- :mod:`rig.end_hold`: the end of a completed run: hold the final lengths, release them;
- :mod:`rig.time_source`: the one source of time a run reads and waits on
  (:class:`TimeSource`: ``now()``, ``sleep(seconds)``; :data:`WALL_CLOCK` by default, a
  virtual clock on the lockstep emulated bus) and a run's clocks (:class:`RunClock`);
- :mod:`rig.fold_runner`: :class:`FoldRunner` (prepare, home, run, safe stop), the control
  loop;
- :mod:`rig.commands`: ``stringfold rig check|run|resume|release|stop`` (also ``python -m
  stringfold.rig``), with :mod:`rig.run_command` (``run``) and :mod:`rig.run_session`
  (what ``run`` and ``resume`` share: the journaled fold, the refusal of an open run);
- :mod:`rig.runs_commands`: ``stringfold runs list|show|export`` (the journal);
- :mod:`rig.demo`: ``stringfold demo``, the one place besides the tests where the rig
  meets the emulator (a rehearsal of the fold on emulated winches).

Usage::

    from stringfold.planner import read_plan
    from stringfold.rig import FoldRunner, MotorsBus, SafetyEnvelope, Winch

    schedule = read_plan("plan-dir").schedule
    winches = [Winch(servo_id=k + 1, loop_index=k) for k in range(schedule.winch.max() + 1)]
    with MotorsBus("/dev/ttyUSB0", [w.servo_id for w in winches], baud=57600) as bus:
        runner = FoldRunner(bus, winches, SafetyEnvelope(max_reel_mm=50))
        runner.prepare()
        runner.home()                 # threads rigged at the flat sheet
        log = runner.run(schedule)    # ends torque-off, or raises RunStopped
        # runner.run(schedule, hold_at_end=True, sinks=[journal_writer]): what 'rig run' does

On an emulated bus with a virtual clock the same code runs without a pty and without
waiting, the same however busy the machine is::

    from stringfold.firmware_sim.lockstep import LockstepBus   # tests and the demo only

    with LockstepBus.from_ids(ids, baud=1_000_000) as sim:
        bus = MotorsBus(sim.port_handler(), ids, baud=1_000_000, time_source=sim.clock)
        runner = FoldRunner(bus.connect(), winches, envelope)   # runs on the bus's clock

The rig uses the planner only through its public API (``from stringfold.planner import
NAME``); it never imports ``firmware_sim`` outside the demo (the tests use it as the
hardware), nor ``calibration``.
"""
from .cycle_check import CycleCheck, Fault, Verdict
from .envelope import GeometryError, SafetyEnvelope
from .errors import (
    CommError,
    EnvelopeError,
    HardwareAlert,
    OpenRunError,
    PortError,
    PortLostError,
    ResumeRefused,
    RigError,
    RigInputError,
    RunStopped,
    ServoStatusError,
)
from .fold_runner import FoldRunner
from .journal import Journal
from .motors_bus import MotorsBus
from .registers import Model, OperatingMode, Reg
from .rig_config import RigConfig, RigConfigError, load_config
from .run_log import RunLog
from .time_source import WALL_CLOCK, TimeSource
from .winch import Winch

__all__ = [
    "CommError",
    "CycleCheck",
    "EnvelopeError",
    "Fault",
    "FoldRunner",
    "GeometryError",
    "HardwareAlert",
    "Journal",
    "Model",
    "MotorsBus",
    "OpenRunError",
    "OperatingMode",
    "PortError",
    "PortLostError",
    "Reg",
    "ResumeRefused",
    "RigConfig",
    "RigConfigError",
    "RigError",
    "RigInputError",
    "RunLog",
    "RunStopped",
    "SafetyEnvelope",
    "ServoStatusError",
    "TimeSource",
    "Verdict",
    "WALL_CLOCK",
    "Winch",
    "load_config",
]
