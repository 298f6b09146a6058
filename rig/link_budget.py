"""What one control cycle costs on the wire, and which read the bus can use.

- :func:`choose_read_kind`: Fast Sync Read (0x8A: one reply packet for all servos) when
  every servo is an XM430 / XL430 with firmware v45 or later
  (:data:`FAST_SYNC_MIN_FIRMWARE`), else the plain Sync Read (one reply per servo) for
  the whole bus; says which, and why, in the log;
- :func:`cycle_wire_time_s`: the wire time of one cycle, the Sync Write of the goals, the
  read's request and its reply (or replies), at 10 bits per byte, plus the servos' Return
  Delay Time: the floor under the control period, whatever the host does;
- :class:`LinkBudget`: both for a bus, with the rate check;
- :func:`set_up_link`: what :meth:`FoldRunner.prepare` does about the link (Return Delay
  Time to 0, the read kind from the firmware, the budget and the rate check), as a
  :class:`LinkSetup` whose notes go into the run log.

The packet sizes are Protocol 2.0's (``rig`` keeps its own facts, see
``/work/shared/reference/dynamixel.md``): an instruction packet is 10 bytes besides its
parameters, a status packet 11; byte stuffing is not counted (rare in these packets).
"""
from __future__ import annotations

import logging
from collections.abc import Mapping
from collections.abc import Sequence
from dataclasses import dataclass, field

from .bus_groups import FAST_HEADER_BYTES, FAST_SEGMENT_OVERHEAD, ReadKind
from .monitor import MONITOR_SIZE
from .registers import MODEL_NAMES, Model, Reg
from .servo_setup import zero_return_delay

log = logging.getLogger(__name__)

__all__ = ["BITS_PER_BYTE", "FAST_SYNC_MIN_FIRMWARE", "LinkBudget", "LinkSetup",
           "choose_read_kind", "cycle_bytes", "cycle_wire_time_s", "set_up_link"]

#: Bits on the wire per byte (start, 8 data, stop).
BITS_PER_BYTE = 10
#: The first firmware of each model with Fast Sync Read.
FAST_SYNC_MIN_FIRMWARE: Mapping[int, int] = {Model.XM430_W350: 45, Model.XL430_W250: 45}
#: Instruction packet bytes besides its parameters (header 4, ID, length 2, instruction,
#: CRC 2), and status packet bytes besides its parameters (the same and the error byte).
INSTRUCTION_OVERHEAD = 10
STATUS_OVERHEAD = 11
#: Sync Read / Sync Write parameters before the per-servo part: address (2), length (2).
SYNC_PARAM_HEAD = 4


def choose_read_kind(models: Mapping[int, int], firmware: Mapping[int, int]) -> ReadKind:
    """The read the whole bus uses: Fast Sync Read only if every servo has it.

    Parameters
    ----------
    models, firmware : mapping
        Servo ID -> model number, servo ID -> Firmware Version (6).
    """
    lacking = []
    for sid, model in models.items():
        need = FAST_SYNC_MIN_FIRMWARE.get(model)
        name = MODEL_NAMES.get(model, f"model {model}")
        if need is None:
            lacking.append(f"servo {sid} ({name}: not known to have it)")
        elif firmware.get(sid, 0) < need:
            lacking.append(f"servo {sid} ({name} firmware v{firmware.get(sid, 0)} < v{need})")
    if lacking:
        log.warning("monitor read: plain Sync Read (0x82) for the whole bus, one reply per "
                    "servo: no Fast Sync Read on %s", ", ".join(lacking))
        return ReadKind.SYNC
    log.info("monitor read: Fast Sync Read (0x8A), one reply for servos %s (firmware %s)",
             sorted(models), {sid: firmware[sid] for sid in sorted(models)})
    return ReadKind.FAST_SYNC


def cycle_bytes(n_servos: int, read_size: int, write_size: int, kind: ReadKind
                ) -> tuple[int, int, int]:
    """Bytes of one cycle: (Sync Write of goals, read request, reply or replies)."""
    n = int(n_servos)
    write = INSTRUCTION_OVERHEAD + SYNC_PARAM_HEAD + n * (1 + write_size)
    request = INSTRUCTION_OVERHEAD + SYNC_PARAM_HEAD + n
    if kind is ReadKind.FAST_SYNC:
        reply = FAST_HEADER_BYTES + n * (read_size + FAST_SEGMENT_OVERHEAD)
    else:
        reply = n * (STATUS_OVERHEAD + read_size)
    return write, request, reply


def cycle_wire_time_s(n_servos: int, baud: int, read_size: int, write_size: int,
                      kind: ReadKind, return_delay_us: float = 0.0) -> float:
    """Wire time of one cycle (s): its bytes x 10 / baud, plus one Return Delay Time (us)
    per reply packet (one for a Fast Sync Read, one per servo for a Sync Read)."""
    total = sum(cycle_bytes(n_servos, read_size, write_size, kind))
    replies = 1 if kind is ReadKind.FAST_SYNC else int(n_servos)
    return total * BITS_PER_BYTE / float(baud) + replies * return_delay_us * 1e-6


@dataclass(frozen=True)
class LinkBudget:
    """One bus's control cycle on the wire.

    Attributes
    ----------
    kind : ReadKind
        The monitor read.
    n_servos : int
    baud : int
        bit/s.
    bytes_per_cycle : int
        Sync Write + read request + reply bytes.
    wire_time_s : float
        Wire time of a cycle (s), Return Delay Time included.
    return_delay_us : float
        The servos' Return Delay Time (us, the largest).
    """

    kind: ReadKind
    n_servos: int
    baud: int
    bytes_per_cycle: int
    wire_time_s: float
    return_delay_us: float

    @classmethod
    def of(cls, kind: ReadKind, n_servos: int, baud: int, read_size: int, write_size: int,
           return_delay_us: float = 0.0) -> LinkBudget:
        """The budget of a cycle (see :func:`cycle_wire_time_s`)."""
        nbytes = sum(cycle_bytes(n_servos, read_size, write_size, kind))
        return cls(kind, int(n_servos), int(baud), nbytes,
                   cycle_wire_time_s(n_servos, baud, read_size, write_size, kind,
                                     return_delay_us), float(return_delay_us))

    @property
    def max_rate_hz(self) -> float:
        """The fastest control rate the wire allows (Hz; the host's time not counted)."""
        return 1.0 / self.wire_time_s

    def describe(self) -> str:
        """One line for the log and the run log."""
        return (f"{self.kind.value} of {self.n_servos} servo(s) at {self.baud} baud: "
                f"{self.bytes_per_cycle} B per cycle, wire time {self.wire_time_s * 1e3:.2f} ms "
                f"(return delay {self.return_delay_us:g} us): at most "
                f"{self.max_rate_hz:.0f} Hz")

    def check_rate(self, control_hz: float) -> str | None:
        """A warning (also logged) when ``control_hz`` exceeds what the wire allows."""
        if control_hz <= self.max_rate_hz:
            log.info("control %g Hz; %s", control_hz, self.describe())
            return None
        text = (f"control rate {control_hz:g} Hz exceeds what the wire allows: "
                f"{self.describe()}; every cycle will overrun: lower control_hz or raise the "
                "baud rate (servos' Baud Rate register and rig.json \"baud\")")
        log.warning("%s", text)
        return text


@dataclass
class LinkSetup:
    """How a run talks to its servos, decided at prepare.

    Attributes
    ----------
    kind : ReadKind
        The monitor read of every cycle.
    budget : LinkBudget
        The cycle's wire time.
    firmware : dict
        Servo ID -> Firmware Version (6).
    return_delay_before_us : dict
        Servo ID -> Return Delay Time (us) before it was set to 0.
    rate_warning : str or None
        Set when the control rate exceeds what the wire allows.
    notes : list of str
        Lines for the run log.
    """

    kind: ReadKind
    budget: LinkBudget
    firmware: dict[int, int]
    return_delay_before_us: dict[int, int]
    rate_warning: str | None = None
    notes: list[str] = field(default_factory=list)


def set_up_link(bus, ids: Sequence[int], models: Mapping[int, int], control_hz: float, *,
                num_retry: int = 0) -> LinkSetup:
    """Return Delay Time 0 on every servo (torque off), the read kind from their firmware,
    the cycle's wire time and the rate check (all logged; see :class:`LinkSetup`).

    Raises
    ------
    RigError
        A servo that does not answer or refuses the write.
    """
    before = {sid: zero_return_delay(bus, sid, num_retry=num_retry) for sid in ids}
    firmware = {sid: bus.read(Reg.FIRMWARE_VERSION, sid, num_retry=num_retry,
                              allow_alert=True) for sid in ids}
    kind = choose_read_kind({sid: models[sid] for sid in ids}, firmware)
    budget = LinkBudget.of(kind, len(ids), bus.baud, MONITOR_SIZE, Reg.GOAL_POSITION.size)
    warning = budget.check_rate(control_hz)
    changed = sorted(sid for sid, us in before.items() if us)
    log.info("Return Delay Time 0 on servos %s%s", list(ids),
             f" (set on {changed}, was {[before[s] for s in changed]} us)" if changed else "")
    notes = [f"link: {budget.describe()}",
             f"firmware: {firmware}",
             f"return_delay: 0 us on servos {list(ids)}" +
             (f" (was {', '.join(f'{s}: {before[s]} us' for s in changed)})" if changed else "")]
    latency = getattr(bus, "latency_timer_ms", None)
    if latency is not None:
        notes.append(f"usb_latency_timer: {latency} ms")
    if warning:
        notes.append(f"WARNING: {warning}")
    return LinkSetup(kind, budget, firmware, before, warning, notes)
