"""Fault injection for the emulated bus, from a seeded JSON scenario file.

Format (times in seconds since the bus started; ``servo`` is the ID the servo had when the
bus was built; optional fields may be left out)::

    {
      "seed": 7,                          // optional, default 0: every random draw is seeded
      "comms": [                          // optional: per-reply communication faults
        {"servos": "all",                 //   "all" or a list of IDs (default "all")
         "from_s": 0.0, "until_s": null,  //   active window (default: always)
         "drop_rate": 0.01,               //   probability a reply is not sent
         "corrupt_rate": 0.01,            //   probability one byte of a reply is altered
         "delay_rate": 0.1,               //   probability a reply is delayed ...
         "delay_ms": 5.0}                 //   ... by this much (on top of the wire time)
      ],
      "events": [                         // optional: timed faults of one servo
        {"type": "unplug", "servo": 2, "at_s": 5.0, "duration_s": 3.0},
        {"type": "overload", "servo": 1, "at_s": 10.0},
        {"type": "overheat", "servo": 1, "at_s": 12.0, "temperature_c": 85.0,
         "duration_s": 30.0},
        {"type": "input_voltage", "servo": 3, "at_s": 15.0, "voltage_v": 9.0,
         "duration_s": 2.0},
        {"type": "hardware_error", "servo": 1, "at_s": 1.0, "bits": 8},
        {"type": "broken_thread", "servo": 1, "at_s": 20.0},
        {"type": "snag", "servo": 2, "at_s": 22.0, "duration_s": 1.5}
      ]
    }

Event effects:

- ``unplug``: the servo is silent and unpowered for ``duration_s`` (absent: for good), then
  powers up as after a reboot (torque off, multi-turn count lost).
- ``overload`` / ``hardware_error``: the Overload bit (0x20) / the given Hardware Error
  Status ``bits`` are latched at ``at_s`` as if detected (torque cut if in Shutdown).
- ``overheat``: the servo's temperature reads ``temperature_c`` for ``duration_s``; the
  servo's own check then raises Overheating if that exceeds its Temperature Limit.
- ``input_voltage``: the servo sees ``voltage_v`` for ``duration_s``; the servo raises the
  Input Voltage error while that is outside its voltage limits.
- ``broken_thread`` / ``snag``: no effect on the servo itself; a plant reads them with
  :meth:`FaultSchedule.plant_faults` (:class:`PlantFault`) and implements them (a broken
  thread: tension to zero; a snag: the sheet blocked). They last ``duration_s`` (absent:
  for good). The winch plant (:mod:`firmware_sim.winch_plant`): a thread once broken stays
  broken and its servo draws its no-load current (0 mA in the motor model) from then on; a
  snag holds the sheet, so a winch that reels in stretches its thread and its current rises
  with the tension until it stalls at its current limit.

:data:`FAULTS_SCHEMA` is the same format as a JSON Schema. Errors name the file and the
field (``faults.json: events[2].at_s: ...``).
"""
from __future__ import annotations

import json
import logging
import math
import random
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Any

from stringfold.planner import InputError

from .control_table import HardwareError

log = logging.getLogger(__name__)


class PlantFault(str, Enum):
    """Fault conditions a plant implements (see :meth:`FaultSchedule.plant_faults`)."""

    BROKEN_THREAD = "broken_thread"
    SNAG = "snag"


class EventType(str, Enum):
    """Timed fault events."""

    UNPLUG = "unplug"
    OVERLOAD = "overload"
    OVERHEAT = "overheat"
    INPUT_VOLTAGE = "input_voltage"
    HARDWARE_ERROR = "hardware_error"
    BROKEN_THREAD = "broken_thread"
    SNAG = "snag"


_EVENT_FIELDS: Mapping[EventType, tuple[str, ...]] = {
    EventType.UNPLUG: (),
    EventType.OVERLOAD: (),
    EventType.OVERHEAT: ("temperature_c",),
    EventType.INPUT_VOLTAGE: ("voltage_v",),
    EventType.HARDWARE_ERROR: ("bits",),
    EventType.BROKEN_THREAD: (),
    EventType.SNAG: (),
}

FAULTS_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "firmware_sim fault scenario",
    "type": "object",
    "additionalProperties": False,
    "properties": {
        "seed": {"type": "integer"},
        "comms": {"type": "array", "items": {
            "type": "object", "additionalProperties": False,
            "properties": {
                "servos": {"oneOf": [{"const": "all"}, {"type": "array", "items": {
                    "type": "integer", "minimum": 0, "maximum": 252}}]},
                "from_s": {"type": "number", "minimum": 0},
                "until_s": {"type": ["number", "null"], "minimum": 0},
                "drop_rate": {"type": "number", "minimum": 0, "maximum": 1},
                "corrupt_rate": {"type": "number", "minimum": 0, "maximum": 1},
                "delay_rate": {"type": "number", "minimum": 0, "maximum": 1},
                "delay_ms": {"type": "number", "minimum": 0},
            }}},
        "events": {"type": "array", "items": {
            "type": "object", "additionalProperties": False,
            "required": ["type", "servo", "at_s"],
            "properties": {
                "type": {"enum": [e.value for e in EventType]},
                "servo": {"type": "integer", "minimum": 0, "maximum": 252},
                "at_s": {"type": "number", "minimum": 0},
                "duration_s": {"type": ["number", "null"], "exclusiveMinimum": 0},
                "temperature_c": {"type": "number"},
                "voltage_v": {"type": "number", "minimum": 0},
                "bits": {"type": "integer", "minimum": 1, "maximum": 255},
            }}},
    },
}


class FaultFileError(InputError):
    """A fault scenario is malformed or unreadable; the message names the file and the field.

    An :class:`~stringfold.planner.errors.InputError` (exit code 2), so a ValueError.
    """


@dataclass(frozen=True)
class CommFault:
    """Per-reply faults for some servos during a window."""

    servos: frozenset[int] | None  # None: all
    from_s: float = 0.0
    until_s: float = math.inf
    drop_rate: float = 0.0
    corrupt_rate: float = 0.0
    delay_rate: float = 0.0
    delay_ms: float = 0.0

    def applies(self, servo_id: int, t: float) -> bool:
        return (self.servos is None or servo_id in self.servos) and self.from_s <= t < self.until_s


@dataclass(frozen=True)
class FaultEvent:
    """One timed fault of one servo."""

    type: EventType
    servo: int
    at_s: float
    duration_s: float = math.inf
    temperature_c: float | None = None
    voltage_v: float | None = None
    bits: int | None = None

    def active(self, t: float) -> bool:
        return self.at_s <= t < self.at_s + self.duration_s


@dataclass(frozen=True)
class ReplyFate:
    """What the faults do to one reply."""

    drop: bool = False
    corrupt: bool = False
    delay_s: float = 0.0


class FaultSchedule:
    """A seeded fault scenario, queried by the bus and the plant.

    Parameters
    ----------
    comms : iterable of CommFault
    events : iterable of FaultEvent
    seed : int
        Seed of the one random generator every draw comes from (so a run is repeatable
        for the same sequence of requests).
    """

    def __init__(self, comms: Iterable[CommFault] = (), events: Iterable[FaultEvent] = (),
                 seed: int = 0) -> None:
        self.comms = tuple(comms)
        self.events = tuple(sorted(events, key=lambda e: e.at_s))
        self.seed = seed
        self.rng = random.Random(seed)
        self._fired: set[int] = set()  # indices of one-shot events already applied
        self._state: dict[int, bool] = {}

    # ---------------------------------------------------------------- loading

    @classmethod
    def from_file(cls, path: str | Path) -> FaultSchedule:
        """Load a scenario file (see the module docstring)."""
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except OSError as exc:
            raise FaultFileError(f"{path}: cannot read: {exc.strerror or exc}") from exc
        except json.JSONDecodeError as exc:
            raise FaultFileError(f"{path}: not JSON: line {exc.lineno} column {exc.colno}: "
                                 f"{exc.msg}") from exc
        return cls.from_dict(data, source=str(path))

    @classmethod
    def from_dict(cls, data: Any, source: str = "<faults>") -> FaultSchedule:
        """Build from the parsed JSON of a scenario; errors name ``source`` and the field."""

        def fail(field: str, why: str) -> FaultFileError:
            return FaultFileError(f"{source}: {field}: {why}")

        def number(obj: Mapping, key: str, field: str, *, default: float | None = None,
                   lo: float | None = None, hi: float | None = None,
                   allow_null: bool = False) -> float | None:
            if key not in obj or (allow_null and obj[key] is None):
                if default is None and not allow_null:
                    raise fail(f"{field}.{key}", "required")
                return default
            v = obj[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise fail(f"{field}.{key}", f"expected a number, got {v!r}")
            if (lo is not None and v < lo) or (hi is not None and v > hi):
                raise fail(f"{field}.{key}", f"{v} outside {lo}..{hi}")
            return float(v)

        def integer(obj: Mapping, key: str, field: str, lo: int, hi: int) -> int:
            v = obj.get(key)
            if isinstance(v, bool) or not isinstance(v, int):
                raise fail(f"{field}.{key}", f"expected an integer, got {v!r}")
            if not lo <= v <= hi:
                raise fail(f"{field}.{key}", f"{v} outside {lo}..{hi}")
            return v

        def check_keys(obj: Any, allowed: Iterable[str], field: str) -> None:
            if not isinstance(obj, dict):
                raise fail(field, f"expected an object, got {type(obj).__name__}")
            extra = sorted(set(obj) - set(allowed))
            if extra:
                raise fail(field, f"unknown field(s) {', '.join(extra)}")

        check_keys(data, ("seed", "comms", "events"), "(top level)")
        seed = data.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int):
            raise fail("seed", f"expected an integer, got {seed!r}")
        def entries(key: str) -> Iterator[tuple[str, Mapping]]:
            """(field name, object) of each entry of the list ``key``, keys checked."""
            raw = data.get(key, [])
            if not isinstance(raw, list):
                raise fail(key, "expected a list")
            allowed = FAULTS_SCHEMA["properties"][key]["items"]["properties"]
            for i, obj in enumerate(raw):
                field = f"{key}[{i}]"
                check_keys(obj, allowed, field)
                yield field, obj

        comms = []
        for f, c in entries("comms"):
            servos = c.get("servos", "all")
            if servos == "all":
                ids = None
            elif isinstance(servos, list) and all(
                    isinstance(s, int) and not isinstance(s, bool) and 0 <= s <= 252
                    for s in servos):
                ids = frozenset(servos)
            else:
                raise fail(f"{f}.servos", f'expected "all" or a list of IDs 0..252, got {servos!r}')
            until = number(c, "until_s", f, lo=0, allow_null=True)
            comms.append(CommFault(
                ids, number(c, "from_s", f, default=0.0, lo=0),
                math.inf if until is None else until,
                number(c, "drop_rate", f, default=0.0, lo=0, hi=1),
                number(c, "corrupt_rate", f, default=0.0, lo=0, hi=1),
                number(c, "delay_rate", f, default=0.0, lo=0, hi=1),
                number(c, "delay_ms", f, default=0.0, lo=0)))
        events = []
        for f, e in entries("events"):
            try:
                kind = EventType(e.get("type"))
            except ValueError:
                raise fail(f"{f}.type", f"{e.get('type')!r} is not one of "
                           + ", ".join(t.value for t in EventType)) from None
            servo = integer(e, "servo", f, 0, 252)
            at = number(e, "at_s", f, lo=0)
            dur = number(e, "duration_s", f, lo=0, allow_null=True)
            if dur is not None and dur <= 0:
                raise fail(f"{f}.duration_s", "must be positive")
            extra = {}
            for key in _EVENT_FIELDS[kind]:
                if key == "bits":
                    extra[key] = integer(e, key, f, 1, 255)
                else:
                    extra[key] = number(e, key, f)
            for key in ("temperature_c", "voltage_v", "bits"):
                if key in e and key not in _EVENT_FIELDS[kind]:
                    raise fail(f"{f}.{key}", f"not a field of a {kind.value} event")
            events.append(FaultEvent(kind, servo, at, math.inf if dur is None else dur, **extra))
        return cls(comms, events, seed)

    # ---------------------------------------------------------------- queries

    def reply_fate(self, servo_id: int, t: float) -> ReplyFate:
        """Draw what happens to one reply of ``servo_id`` at time ``t``."""
        drop = corrupt = False
        delay = 0.0
        for c in self.comms:
            if not c.applies(servo_id, t):
                continue
            if c.drop_rate and self.rng.random() < c.drop_rate:
                drop = True
            if c.corrupt_rate and self.rng.random() < c.corrupt_rate:
                corrupt = True
            if c.delay_rate and self.rng.random() < c.delay_rate:
                delay += c.delay_ms / 1000.0
        return ReplyFate(drop, corrupt, delay)

    def corrupt(self, packet: bytes) -> bytes:
        """``packet`` with one byte after the header altered (seeded)."""
        if len(packet) <= 4:
            return packet
        out = bytearray(packet)
        i = self.rng.randrange(4, len(out))
        out[i] ^= self.rng.randrange(1, 256)
        return bytes(out)

    def plant_faults(self, servo_id: int, t: float) -> frozenset[PlantFault]:
        """Plant fault conditions active for ``servo_id`` at ``t``."""
        active = set()
        for e in self.events:
            if e.servo == servo_id and e.type in (EventType.BROKEN_THREAD, EventType.SNAG) \
                    and e.active(t):
                active.add(PlantFault(e.type.value))
        return frozenset(active)

    def apply(self, servos: Iterable[Any], t: float) -> None:
        """Bring the servos' fault state to time ``t`` (the bus calls it with its lock held).

        ``servos`` are :class:`firmware_sim.servo.Servo` objects, matched by ``plant_id``.
        One-shot events (overload, hardware_error) fire once; the others begin and end.
        """
        by_id = {s.plant_id: s for s in servos}
        for idx, e in enumerate(self.events):
            servo = by_id.get(e.servo)
            if servo is None:
                continue
            if e.type in (EventType.OVERLOAD, EventType.HARDWARE_ERROR):
                if idx not in self._fired and t >= e.at_s:
                    self._fired.add(idx)
                    bits = HardwareError.OVERLOAD if e.type is EventType.OVERLOAD else e.bits
                    log.info("fault: servo %d hardware error 0x%02x at %.3f s", e.servo, bits, t)
                    servo.inject_hardware_error(int(bits), t)
                continue
            now = e.active(t)
            if self._state.get(idx, False) == now:
                continue
            self._state[idx] = now
            log.info("fault: %s servo %d %s at %.3f s", e.type.value, e.servo,
                     "begins" if now else "ends", t)
            if e.type is EventType.UNPLUG:
                servo.set_online(not now, t)
            elif e.type is EventType.OVERHEAT:
                servo.force_temperature(e.temperature_c if now else None)
            elif e.type is EventType.INPUT_VOLTAGE:
                servo.force_input_voltage(e.voltage_v if now else None)
