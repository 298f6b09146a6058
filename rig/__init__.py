"""Drive one Dynamixel winch per thread of a plan over a serial bus (Protocol 2.0), safely.

Modules (flat, by feature):

- :mod:`rig.registers`: the X-series control-table facts the rig uses (its own data);
- :mod:`rig.motors_bus`: :class:`MotorsBus` over dynamixel_sdk, one lock, one error policy;
- :mod:`rig.winch`: :class:`Winch`, millimetres of thread <-> encoder ticks from home;
- :mod:`rig.envelope`: :class:`SafetyEnvelope`, travel, speed and current limits;
- :mod:`rig.rig_config`: the ``rig.json`` file (JSON Schema, defaults);
- :mod:`rig.fold_runner`: :class:`FoldRunner` (prepare, home, run, safe stop), :class:`RunLog`;
- :mod:`rig.commands`: ``stringfold rig check|run|stop`` (also ``python -m stringfold.rig``);
- :mod:`rig.demo`: ``stringfold demo``, the one place besides the tests where the rig
  meets the emulator (a rehearsal of the fold on emulated winches).

Usage::

    from stringfold.planner.formats.plan_files import read_plan
    from . import FoldRunner, MotorsBus, SafetyEnvelope, Winch

    schedule = read_plan("plan-dir").schedule
    winches = [Winch(servo_id=k + 1, loop_index=k) for k in range(schedule.winch.max() + 1)]
    with MotorsBus("/dev/ttyUSB0", [w.servo_id for w in winches], baud=57600) as bus:
        runner = FoldRunner(bus, winches, SafetyEnvelope(max_reel_mm=50))
        runner.prepare()
        runner.home()                 # threads rigged at the flat sheet
        log = runner.run(schedule)    # ends torque-off, or raises RunStopped

The rig uses the planner's schedule types; it never imports ``firmware_sim`` outside the
demo (the tests use it as the hardware).
"""
from .envelope import SafetyEnvelope
from .errors import (
    CommError,
    EnvelopeError,
    HardwareAlert,
    PortError,
    RigError,
    RigInputError,
    RunStopped,
    ServoStatusError,
)
from .fold_runner import FoldRunner, RunLog
from .motors_bus import MotorsBus
from .registers import Model, OperatingMode, Reg
from .rig_config import RigConfig, RigConfigError, load_config
from .winch import Winch

__all__ = [
    "CommError",
    "EnvelopeError",
    "FoldRunner",
    "HardwareAlert",
    "Model",
    "MotorsBus",
    "OperatingMode",
    "PortError",
    "Reg",
    "RigConfig",
    "RigConfigError",
    "RigError",
    "RigInputError",
    "RunLog",
    "RunStopped",
    "SafetyEnvelope",
    "ServoStatusError",
    "Winch",
    "load_config",
]
