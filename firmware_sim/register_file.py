"""The control-table memory of one emulated servo, and the checks every write passes.

A :class:`RegisterFile` holds the 662 bytes of a model's control table
(:data:`~firmware_sim.control_table.CONTROL_TABLES`), resolves Indirect Data to the
addresses their Indirect Address registers name, and checks a write before anything of it
is stored (:meth:`RegisterFile.check_write`), all or nothing. It knows nothing of motion
or time: what a stored value sets going (a goal, torque on) is the servo's business
(:mod:`firmware_sim.servo`).

Write errors, in this precedence:

- **Access**: the write touches an undefined or read-only address, or EEPROM (0-63) while
  Torque Enable is 1, or runs past the end of the table;
- **Data Length**: it covers an item (or an Indirect Address) only partly, or is empty;
- **Data Range**: a value outside the register's static range (control table min/max, the
  Operating Mode values of the model, Drive Mode bits, an Indirect Address outside
  64..661, a goal while the bus watchdog has fired, -1 written to Bus Watchdog);
- **Data Limit**: a value beyond a limit held in another register (Goal Position outside
  Min/Max Position Limit in position mode 3, Goal Velocity beyond Velocity Limit, Goal
  Current beyond Current Limit, Goal PWM beyond PWM Limit), with the limits as the same
  write leaves them.

Reads of reserved bytes inside the table return 0; a read past the end is an Access error.
"""
from __future__ import annotations

import logging
import struct
from collections.abc import Mapping, Sequence
from typing import NamedTuple

from .control_table import (
    CONTROL_TABLES,
    INDIRECT_COUNT_PER_BLOCK,
    INDIRECT_TARGET_RANGE,
    OPERATING_MODES,
    TABLE_SIZE,
    Access,
    DriveMode,
    Entry,
    Item,
    Model,
    OperatingMode,
    indirect_address_of,
    indirect_data_of,
    indirect_index_of_address,
    indirect_index_of_data,
)
from .protocol import ErrorCode, ServoError

log = logging.getLogger(__name__)

__all__ = ["DRIVE_MODE_BITS", "PendingWrite", "RegisterBlock", "RegisterFile"]

#: Drive Mode bits a client may set (any other bit is a Data Range error).
DRIVE_MODE_BITS = (DriveMode.REVERSE | DriveMode.TIME_BASED_PROFILE
                   | DriveMode.TORQUE_ON_BY_GOAL_UPDATE)
_GOALS = frozenset({Item.GOAL_PWM, Item.GOAL_CURRENT, Item.GOAL_VELOCITY, Item.GOAL_POSITION})
_INDIRECT_COUNT = 2 * INDIRECT_COUNT_PER_BLOCK


class PendingWrite(NamedTuple):
    """One checked piece of a write, ready to be stored.

    Attributes
    ----------
    address : int
        First byte it is stored at.
    size : int
        Bytes stored (1, 2 or 4).
    value : int
        The value (signed where the register is).
    item : Item or None
        The register; None for a cell outside the items: an Indirect Address (2 bytes) or
        an Indirect Data byte named by another Indirect Address (1 byte).
    """

    address: int
    size: int
    value: int
    item: Item | None = None


class RegisterBlock(NamedTuple):
    """Registers that lie back to back, stored together (:meth:`RegisterFile.set_block`)."""

    items: tuple[Item, ...]
    address: int
    layout: struct.Struct


_STRUCT_CODES = {(1, False): "B", (1, True): "b", (2, False): "H", (2, True): "h",
                 (4, False): "I", (4, True): "i"}


class RegisterFile:
    """The control-table memory of one servo of ``model``.

    Parameters
    ----------
    model : Model
        Which control table.

    Attributes
    ----------
    table : mapping of Item to Entry
        The model's control table.
    mem : bytearray, (662,)
        The raw bytes, little endian.
    """

    def __init__(self, model: Model) -> None:
        self.model = model
        self.table: Mapping[Item, Entry] = CONTROL_TABLES[model]
        self._owner: list[tuple[Item, Entry] | None] = [None] * TABLE_SIZE
        for item, entry in self.table.items():
            for a in range(entry.address, entry.address + entry.size):
                self._owner[a] = (item, entry)
        #: item -> (first address, end address, size, mask, sign bit or 0): what set needs,
        #: looked up once (it runs tens of times per servo per transaction)
        self._spans: dict[Item, tuple[int, int, int, int, int]] = {
            item: (e.address, e.address + e.size, e.size, (1 << (8 * e.size)) - 1,
                   1 << (8 * e.size - 1) if e.signed else 0)
            for item, e in self.table.items()}
        #: item -> its value as :meth:`get` returns it, kept by :meth:`set` (every store of
        #: an item goes through it; the raw cells written otherwise are indirect ones,
        #: never an item's)
        self._values: dict[Item, int] = {}
        #: bumped on every store of a watched item (:meth:`watch`)
        self.watched_version = 0
        self._watched: frozenset[Item] = frozenset()
        #: (address, length) of a read -> the addresses its bytes come from (indirect data
        #: resolved), or None when it covers no indirect data; dropped when an indirect
        #: address is written
        self._read_plans: dict[tuple[int, int], tuple[int, ...] | None] = {}
        self.mem = bytearray(TABLE_SIZE)
        self.load_factory_defaults()

    # ------------------------------------------------------------------ registers

    def has(self, item: Item) -> bool:
        """Whether this model has ``item``."""
        return item in self.table

    def get(self, item: Item) -> int:
        """Value of a register (signed where the register is).

        Raises
        ------
        KeyError
            The model lacks ``item``.
        """
        return self._values[item]

    def set(self, item: Item, value: int) -> None:
        """Store a register value with no checks (the servo's own state; tests).

        The value is taken modulo the register's width, as its bytes hold it. An item the
        model lacks is ignored.
        """
        span = self._spans.get(item)
        if span is None:
            return
        a, b, size, mask, sign = span
        raw = int(value) & mask
        self.mem[a:b] = raw.to_bytes(size, "little")
        self._values[item] = raw - (raw & sign) * 2 if sign else raw
        if item in self._watched:
            self.watched_version += 1

    def block(self, items: Sequence[Item]) -> RegisterBlock:
        """``items`` (back to back in the table, none of them watched) as one block.

        Raises
        ------
        ValueError
            They are not back to back, or one is watched.
        """
        entries = [self.table[i] for i in items]
        for a, b in zip(entries, entries[1:]):
            if a.address + a.size != b.address:
                raise ValueError(f"registers {items} are not back to back")
        if self._watched.intersection(items):
            raise ValueError("a block holds no watched register")
        return RegisterBlock(tuple(items), entries[0].address, struct.Struct(
            "<" + "".join(_STRUCT_CODES[e.size, e.signed] for e in entries)))

    def set_block(self, block: RegisterBlock, values: Sequence[int]) -> None:
        """:meth:`set` of every register of ``block`` (ints, in its order), in one store."""
        try:
            block.layout.pack_into(self.mem, block.address, *values)
        except struct.error:  # a value beyond its register's width: wrapped one by one
            for item, v in zip(block.items, values):
                self.set(item, v)
            return
        self._values.update(zip(block.items, values))

    def watch(self, items) -> None:
        """Count stores of ``items`` in :attr:`watched_version` (a reader of them caches
        what it derives and recomputes when the count moved)."""
        self._watched = frozenset(items)
        self.watched_version += 1

    def store(self, write: PendingWrite) -> None:
        """Store one checked piece of a write (see :meth:`check_write`)."""
        if write.item is not None:
            self.set(write.item, write.value)
        else:  # an indirect address (or an indirect data byte another one names)
            self.mem[write.address:write.address + write.size] = write.value.to_bytes(
                write.size, "little")
            self._read_plans.clear()

    # ------------------------------------------------------------------ defaults

    def load_factory_defaults(self, keep_id: bool = False, keep_baud: bool = False) -> None:
        """Every register to its factory value; Indirect Address k to Indirect Data k.

        Parameters
        ----------
        keep_id, keep_baud : bool
            Keep ID (7) / Baud Rate (8) as they are (Factory Reset options 0x01, 0x02).
        """
        keep = {}
        if keep_id:
            keep[Item.ID] = self.get(Item.ID)
        if keep_baud:
            keep[Item.BAUD_RATE] = self.get(Item.BAUD_RATE)
        for item, e in self.table.items():
            self.set(item, e.default)
        for k in range(1, _INDIRECT_COUNT + 1):
            a = indirect_address_of(k)
            self.mem[a:a + 2] = indirect_data_of(k).to_bytes(2, "little")
            self.mem[indirect_data_of(k)] = 0
        self._read_plans.clear()
        for item, v in keep.items():
            self.set(item, v)

    def reset_ram(self) -> None:
        """RAM (64 and up) to power-up values; goal current and PWM to their limits."""
        for item, e in self.table.items():
            if not e.eeprom:
                self.set(item, e.default)
        for k in range(1, _INDIRECT_COUNT + 1):
            self.mem[indirect_data_of(k)] = 0
        self.reset_goal_limits()

    def reset_goal_limits(self) -> None:
        """Goal Current := Current Limit and Goal PWM := PWM Limit (power-up, mode change)."""
        if self.has(Item.GOAL_CURRENT):
            self.set(Item.GOAL_CURRENT, self.get(Item.CURRENT_LIMIT))
        self.set(Item.GOAL_PWM, self.get(Item.PWM_LIMIT))

    # ------------------------------------------------------------------ access

    def read(self, address: int, length: int) -> bytes:
        """Control-table bytes as a Read returns them (indirect data resolved).

        Parameters
        ----------
        address : int
            First address.
        length : int
            Number of bytes.

        Returns
        -------
        bytes, (length,)

        Raises
        ------
        ServoError
            Access error past the end of the table, Data Length error for length 0.
        """
        if length <= 0:
            raise ServoError(ErrorCode.DATA_LENGTH, "read of 0 bytes")
        if address + length > TABLE_SIZE:
            raise ServoError(ErrorCode.ACCESS, f"read of {address}+{length} past the table")
        key = (address, length)
        try:
            plan = self._read_plans[key]
        except KeyError:
            plan = self._read_plans[key] = self._read_plan(address, length)
        mem = self.mem
        if plan is None:
            return bytes(mem[address:address + length])
        return bytes([mem[a] for a in plan])

    def _read_plan(self, address: int, length: int) -> tuple[int, ...] | None:
        """Where each byte of a read comes from (indirect data resolved; None: no indirect
        data in it, the bytes as they lie). Every target an indirect address may hold
        (:data:`INDIRECT_TARGET_RANGE`, checked on write) lies in the table."""
        sources = []
        indirect = False
        for i in range(length):
            k = indirect_index_of_data(address + i)
            if k is None:
                sources.append(address + i)
            else:
                indirect = True
                sources.append(self._indirect_target(k))
        return tuple(sources) if indirect else None

    def check_write(self, address: int, data: bytes) -> list[PendingWrite]:
        """Check a write of ``data`` at ``address``; nothing is stored.

        Returns
        -------
        list of PendingWrite
            What to store, in address order of the data (indirect data resolved).

        Raises
        ------
        ServoError
            With the error number the servo answers (see the module docstring).
        """
        if not data:
            raise ServoError(ErrorCode.DATA_LENGTH, "write of 0 bytes")
        if address + len(data) > TABLE_SIZE:
            raise ServoError(ErrorCode.ACCESS, f"write of {address}+{len(data)} past the table")
        writes: list[PendingWrite] = []
        for run in self._runs(address, data):
            writes.extend(self._check_run(run))
        new = {w.item: w.value for w in writes if w.item is not None}
        for item, value in new.items():
            self._check_value(item, value, new)
        return writes

    # ------------------------------------------------------------------ write checks

    def _indirect_target(self, k: int) -> int:
        a = indirect_address_of(k)
        return int.from_bytes(self.mem[a:a + 2], "little")

    def _runs(self, address: int, data: bytes) -> list[list[tuple[int, int]]]:
        """``(address, byte)`` pairs, indirect data resolved, in runs of consecutive addresses."""
        runs: list[list[tuple[int, int]]] = []
        for i, b in enumerate(data):
            a = address + i
            k = indirect_index_of_data(a)
            if k is not None:
                a = self._indirect_target(k)
            if runs and runs[-1][-1][0] == a - 1:
                runs[-1].append((a, b))
            else:
                runs.append([(a, b)])
        return runs

    def _check_run(self, run: Sequence[tuple[int, int]]) -> list[PendingWrite]:
        writes = []
        torque = bool(self.get(Item.TORQUE_ENABLE))
        i = 0
        while i < len(run):
            a = run[i][0]
            if indirect_index_of_data(a) is not None:
                # an indirect address naming indirect data: a plain byte cell
                writes.append(PendingWrite(a, 1, run[i][1]))
                i += 1
                continue
            if indirect_index_of_address(a) is not None:
                if i + 1 >= len(run):
                    raise ServoError(ErrorCode.DATA_LENGTH, f"half of indirect address {a}")
                value = run[i][1] | (run[i + 1][1] << 8)
                lo, hi = INDIRECT_TARGET_RANGE
                if not lo <= value <= hi:
                    raise ServoError(ErrorCode.DATA_RANGE, f"indirect address {value}")
                writes.append(PendingWrite(a, 2, value))
                i += 2
                continue
            if indirect_index_of_address(a - 1) is not None:
                raise ServoError(ErrorCode.DATA_LENGTH, f"half of indirect address {a - 1}")
            owner = self._owner[a] if 0 <= a < TABLE_SIZE else None
            if owner is None:
                raise ServoError(ErrorCode.ACCESS, f"address {a} is not defined")
            item, e = owner
            if e.access is not Access.RW:
                raise ServoError(ErrorCode.ACCESS, f"{item.name} is read-only")
            if e.eeprom and torque:
                raise ServoError(ErrorCode.ACCESS, f"{item.name} is EEPROM and torque is on")
            if a != e.address or i + e.size > len(run):
                raise ServoError(ErrorCode.DATA_LENGTH, f"partial write of {item.name}")
            raw = bytes(b for _, b in run[i:i + e.size])
            writes.append(PendingWrite(e.address, e.size,
                                       int.from_bytes(raw, "little", signed=e.signed), item))
            i += e.size
        return writes

    def _check_value(self, item: Item, value: int, new: Mapping[Item, int]) -> None:
        e = self.table[item]

        def cur(it: Item) -> int:
            return new.get(it, self.get(it))

        if not e.min <= value <= e.max:
            raise ServoError(ErrorCode.DATA_RANGE, f"{item.name} = {value} outside "
                             f"{e.min}..{e.max}")
        if item is Item.OPERATING_MODE and value not in OPERATING_MODES[self.model]:
            raise ServoError(ErrorCode.DATA_RANGE, f"operating mode {value} not on this model")
        if item is Item.DRIVE_MODE and value & ~DRIVE_MODE_BITS:
            raise ServoError(ErrorCode.DATA_RANGE, f"drive mode bits 0x{value:02x}")
        if item is Item.BUS_WATCHDOG and value < 0:
            raise ServoError(ErrorCode.DATA_RANGE, "bus watchdog -1 is set by the servo only")
        if item in _GOALS and self.get(Item.BUS_WATCHDOG) == -1:
            raise ServoError(ErrorCode.DATA_RANGE, "bus watchdog error: goals are read-only")
        if item is Item.GOAL_POSITION and cur(Item.OPERATING_MODE) == OperatingMode.POSITION:
            lo, hi = cur(Item.MIN_POSITION_LIMIT), cur(Item.MAX_POSITION_LIMIT)
            if not lo <= value <= hi:
                raise ServoError(ErrorCode.DATA_LIMIT, f"goal position {value} outside {lo}..{hi}")
        if item is Item.GOAL_VELOCITY and abs(value) > cur(Item.VELOCITY_LIMIT):
            raise ServoError(ErrorCode.DATA_LIMIT, f"goal velocity {value} beyond the limit")
        if item is Item.GOAL_CURRENT and abs(value) > cur(Item.CURRENT_LIMIT):
            raise ServoError(ErrorCode.DATA_LIMIT, f"goal current {value} beyond the limit")
        if item is Item.GOAL_PWM and abs(value) > cur(Item.PWM_LIMIT):
            raise ServoError(ErrorCode.DATA_LIMIT, f"goal PWM {value} beyond the limit")
