"""The rig configuration file ``rig.json``.

Format (every field optional except that a port must come from the file or ``--port``;
lists given per winch are in winch order, winch k driving the schedule's winch index k,
i.e. thread ``L{k+1}`` of a per-loop plan)::

    {
      "port": "/dev/ttyUSB0",            // serial device of the U2D2 / adapter
      "baud": 57600,                     // the servos' Baud Rate, bit/s
      "servos": [1, 2, 3],               // servo ID of winch 1, 2, 3 ... (default 1..n)
      "spool_radius_mm": 10.0,           // one number for all winches, or a list per winch
      "reel_in_positive": true,          // increasing ticks reel in: one bool or a list
      "control_hz": 100,                 // control loop rate (Hz; warned at prepare above
                                         //   what the wire allows at this baud)
      "calibration": "calibration/",     // spool and tension fits (rig.calibration_files;
                                         //   relative to this file's folder)
      "envelope": {                      // see rig.envelope.SafetyEnvelope
        "max_reel_mm": 200.0, "max_payout_mm": 5.0,
        "max_speed_mm_s": 10.0,
        "max_tension_n": 15.0,           //   thread tension the current limit may make (N)
        "current_limit_ma": 83.4,        //   leave out: derived from max_tension_n
        "min_spool_radius_mm": 3.0, "max_spool_radius_mm": 60.0,
        "max_spool_turns": 20.0},        //   turns of max_reel_mm a spool must hold
      "monitor": {                       // fault detection of the run
        "tracking_tolerance_mm": 3.0,    //   present vs commanded thread ...
        "tracking_grace_s": 0.5,         //   ... for longer than this: a snag or stall
        "max_comm_failures": 5,          //   consecutive failed cycles before stopping
        "num_retry": 2,                  //   retries of each read in a cycle
        "watchdog_s": 1.0},              //   servos' Bus Watchdog during a run (0: off)
      "slack": {                         // slack take-up before time 0 (rig.slack)
        "max_mm": 30.0, "speed_mm_s": 2.0, "taut_tension_n": 0.3,
        "current_ma": 8.1, "lag_mm": 1.0, "back_off_mm": 0.5}
    }

:data:`RIG_CONFIG_SCHEMA` is the JSON Schema of it; :func:`load_config` validates a file
with ``jsonschema`` and names the file and the field in its errors.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from .calibration_files import WinchCalibration, load_calibration
from .envelope import SafetyEnvelope
from .errors import RigInputError
from .registers import BAUD_VALUES, FACTORY_BAUD
from .slack import SlackSettings
from .winch import Winch

__all__ = ["RIG_CONFIG_SCHEMA", "RigConfig", "RigConfigError", "config_from_dict", "load_config"]

_POS = {"type": "number", "exclusiveMinimum": 0}

RIG_CONFIG_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "stringfold rig configuration (rig.json)",
    "type": "object",
    "additionalProperties": False,
    "properties": {
        "port": {"type": "string", "minLength": 1},
        "baud": {"enum": sorted(BAUD_VALUES.values())},
        "servos": {"type": "array", "minItems": 1, "uniqueItems": True,
                   "items": {"type": "integer", "minimum": 0, "maximum": 252}},
        "spool_radius_mm": {"oneOf": [_POS, {"type": "array", "minItems": 1, "items": _POS}]},
        "reel_in_positive": {"oneOf": [{"type": "boolean"},
                                       {"type": "array", "minItems": 1,
                                        "items": {"type": "boolean"}}]},
        "control_hz": {"type": "number", "exclusiveMinimum": 0, "maximum": 1000},
        "envelope": {"type": "object", "additionalProperties": False, "properties": {
            "max_reel_mm": _POS,
            "max_payout_mm": {"type": "number", "minimum": 0},
            "max_speed_mm_s": _POS,
            "current_limit_ma": _POS,
            "max_tension_n": _POS,
            "min_spool_radius_mm": _POS,
            "max_spool_radius_mm": _POS,
            "max_spool_turns": _POS}},
        "calibration": {"type": "string", "minLength": 1},
        "slack": {"type": "object", "additionalProperties": False, "properties": {
            "max_mm": _POS,
            "speed_mm_s": _POS,
            "taut_tension_n": _POS,
            "current_ma": _POS,
            "lag_mm": _POS,
            "back_off_mm": _POS,
            "let_go_s": _POS,
            "confirm_cycles": {"type": "integer", "minimum": 1}}},
        "monitor": {"type": "object", "additionalProperties": False, "properties": {
            "tracking_tolerance_mm": _POS,
            "tracking_grace_s": {"type": "number", "minimum": 0},
            "max_comm_failures": {"type": "integer", "minimum": 1},
            "watchdog_s": {"oneOf": [{"const": 0},
                                     {"type": "number", "minimum": 0.02, "maximum": 2.54}]},
            "num_retry": {"type": "integer", "minimum": 0, "maximum": 10}}},
    },
}


class RigConfigError(RigInputError):
    """A bad rig.json: names the file and the field."""

    def __init__(self, source: str, field_path: str, why: str) -> None:
        self.source = source
        self.field = field_path
        super().__init__(f"{source}: {field_path or '(top level)'}: {why}")


@dataclass
class RigConfig:
    """What ``rig.json`` holds, with defaults.

    Attributes
    ----------
    port : str or None
    baud : int
    servos : list of int or None
        Servo ID per winch (None: 1..n for n winches).
    spool_radius_mm : float or list of float
    reel_in_positive : bool or list of bool
    control_hz : float
    envelope : SafetyEnvelope
    tracking_tolerance_mm, tracking_grace_s : float
    max_comm_failures, num_retry : int
    watchdog_s : float
    calibration : str or None
        Folder (or file) of spool and tension fits applied by :meth:`winches`.
    slack : SlackSettings
        The slack take-up's settings (:func:`~rig.slack.take_up_slack`).
    """

    port: str | None = None
    baud: int = FACTORY_BAUD
    servos: list[int] | None = None
    spool_radius_mm: float | list[float] = 10.0
    reel_in_positive: bool | list[bool] = True
    control_hz: float = 100.0
    envelope: SafetyEnvelope = field(default_factory=SafetyEnvelope)
    tracking_tolerance_mm: float = 3.0
    tracking_grace_s: float = 0.5
    max_comm_failures: int = 5
    num_retry: int = 2
    watchdog_s: float = 1.0
    source: str = "<defaults>"
    calibration: str | None = None
    slack: SlackSettings = field(default_factory=SlackSettings)

    def with_overrides(self, **kw) -> RigConfig:
        """A copy with the non-None keyword values replaced (command-line options)."""
        return replace(self, **{k: v for k, v in kw.items() if v is not None})

    def winches(self, n: int) -> list[Winch]:
        """The ``n`` winches of a schedule with ``n`` winch indices, with the spool and
        tension fits of :attr:`calibration` when one is given.

        Raises
        ------
        RigConfigError
            A per-winch list of the wrong length.
        CalibrationFileError
            A calibration file that cannot be read or is off its schema.
        """
        servos = self.servos if self.servos is not None else list(range(1, n + 1))

        def per_winch(name, value):
            if isinstance(value, list):
                if len(value) != n:
                    raise RigConfigError(self.source, name, f"{len(value)} values for {n} winches")
                return value
            return [value] * n

        if len(servos) != n:
            raise RigConfigError(self.source, "servos", f"{len(servos)} servo(s) for a schedule "
                                 f"with {n} winch(es): give one servo ID per winch")
        radii = per_winch("spool_radius_mm", self.spool_radius_mm)
        senses = per_winch("reel_in_positive", self.reel_in_positive)
        winches = [Winch(int(s), k, float(r), bool(d)) for k, (s, r, d) in
                   enumerate(zip(servos, radii, senses))]
        cal = self.winch_calibration()
        return cal.apply(winches) if cal is not None else winches

    def winch_calibration(self) -> WinchCalibration | None:
        """The fits in :attr:`calibration` (None when there is none)."""
        return load_calibration(self.calibration) if self.calibration else None

    def envelope_for(self, winches) -> SafetyEnvelope:
        """:meth:`SafetyEnvelope.check_geometry` of the envelope for ``winches``: the
        envelope to run with (current limit derived when none was given).

        Raises
        ------
        GeometryError
            A spool, turn count or current limit the envelope refuses (exit code 2).
        """
        return self.envelope.check_geometry(winches)


def _field_path(err) -> str:
    parts = []
    for p in err.absolute_path:
        parts.append(f"[{p}]" if isinstance(p, int) else ("." if parts else "") + str(p))
    return "".join(parts)


def config_from_dict(data: Any, source: str = "<rig config>",
                     base_dir: str | Path | None = None) -> RigConfig:
    """Validate ``data`` against :data:`RIG_CONFIG_SCHEMA` and build a :class:`RigConfig`.

    A relative ``"calibration"`` is taken from ``base_dir`` (default: the folder of
    ``source`` when that names a file).

    Raises
    ------
    RigConfigError
        Naming ``source`` and the first failing field.
    """
    import jsonschema

    validator = jsonschema.Draft202012Validator(RIG_CONFIG_SCHEMA)
    errors = sorted(validator.iter_errors(data), key=lambda e: (list(e.absolute_path), e.message))
    if errors:
        e = errors[0]
        raise RigConfigError(source, _field_path(e), e.message)
    env = SafetyEnvelope(**data.get("envelope", {}))
    mon = data.get("monitor", {})
    kw = {k: data[k] for k in ("port", "baud", "servos", "spool_radius_mm", "reel_in_positive",
                               "control_hz", "calibration") if k in data}
    if "calibration" in kw:
        base = Path(base_dir) if base_dir is not None else \
            (Path(source).parent if Path(source).is_file() else None)
        if base is not None:
            kw["calibration"] = str(base / kw["calibration"])
    return RigConfig(envelope=env, source=source, slack=SlackSettings(**data.get("slack", {})),
                     **kw, **mon)


def load_config(path: str | Path) -> RigConfig:
    """Read and validate a ``rig.json``.

    Raises
    ------
    RigConfigError
        A missing file, bad JSON (with the line) or a bad field.
    """
    path = Path(path)
    try:
        text = path.read_text("utf-8")
    except OSError as exc:
        raise RigConfigError(str(path), "", f"cannot read it: {exc.strerror or exc}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise RigConfigError(f"{path}:{exc.lineno}", "", f"malformed JSON: {exc.msg}") from None
    return config_from_dict(data, str(path), path.parent)
