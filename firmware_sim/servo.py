"""One emulated X-series servo: its control table, its instructions and its motion.

A :class:`Servo` is a pure state machine driven by two calls, both made by the bus with
its lock held (a servo is not thread-safe by itself):

- :meth:`Servo.respond` handles one parsed instruction packet at time ``t`` and returns the
  :class:`Reply` to put on the wire (or None for silence);
- :meth:`Servo.advance` integrates the motion to time ``t``; the bus calls it before every
  transaction and its plant thread calls it periodically, so motion follows the clock,
  not the requests.

Behaviour choices (the e-manual is not explicit everywhere; these are documented so a
client can rely on them):

- Errors, in this precedence: a write that touches an undefined or read-only address, or
  EEPROM (0-63) while Torque Enable is 1, is an **Access** error; a write that covers an
  item only partly is a **Data Length** error (so is an instruction with too few
  parameters); a value outside the register's static range (control table min/max, the
  Operating Mode values of the model, Drive Mode bits, a goal while the bus watchdog has
  fired) is a **Data Range** error; a value beyond a limit held in another register (Goal
  Position outside Min/Max Position Limit in position mode 3, Goal Velocity beyond Velocity
  Limit, Goal Current beyond Current Limit, Goal PWM beyond PWM Limit) is a **Data Limit**
  error. A write with any error changes nothing. Reads of reserved bytes inside the table
  return 0; a read past the end of the table is an Access error.
- Hardware errors: a detected condition (input voltage outside the voltage limits,
  temperature above Temperature Limit, overload) whose bit is in Shutdown (63) latches in
  Hardware Error Status (70), turns torque off and stays until Reboot; a condition whose
  bit is not in the mask shows in (70) only while it lasts and does not cut torque.
  Injected faults (:meth:`Servo.inject_hardware_error`) latch until reboot. Every status
  packet carries the Alert bit while (70) is non-zero. Writing Torque Enable = 1 while a
  shutdown is latched is accepted but leaves torque off.
- Overload: the motor can give at most ``Kt * min(Current Limit, stall current)``
  (Goal Current as well in current-based position mode; the XL430 has no current limit
  and gives its stall torque). A load above that stalls the shaft against it (the
  trajectory runs on, the shaft lags: Moving Status bit 3, following error); if the excess
  lasts :data:`OVERLOAD_TRIP_S` seconds continuously, Overload trips. The shaft is not
  back-driven (a high-ratio gearbox), also not with torque off.
- Profiles: velocity-based (Drive Mode bit 2 = 0) trapezoids from the current trajectory
  state; Profile Velocity 0 means the Velocity Limit, Profile Acceleration 0 means
  unbounded acceleration; Profile Velocity above the Velocity Limit is clamped. Time-based
  profiles (bit 2) are converted to the equivalent trapezoid when a goal is written. A new
  profile takes effect with the next goal write.
- Bus watchdog (98, 20 ms units): with torque on, when no instruction packet reached this
  servo for that long, the servo stops where it is (goal position := present position;
  velocity mode decelerates to 0), (98) reads -1 and goal writes are Data Range errors
  until 0 is written to (98).
- Status Return Level: whether an instruction gets a status is decided when it arrives,
  so the write that changes (68) is answered per the old level.
- Reboot and power-up (unplug/replug): RAM back to defaults, latched errors cleared,
  torque off, and the multi-turn count lost: the present position comes back within one
  turn, at the same angle modulo 4096. The physical shaft (what a plant sees) does not
  move.
"""
from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass


from .control_table import (
    ACCELERATION_UNIT_RPM2,
    CONTROL_TABLES,
    CURRENT_UNIT_A,
    INDIRECT_COUNT_PER_BLOCK,
    INDIRECT_TARGET_RANGE,
    MOTORS,
    OPERATING_MODES,
    POSITION_COUNTS_PER_REV,
    TABLE_SIZE,
    VELOCITY_UNIT_RPM,
    VOLTAGE_UNIT_V,
    Access,
    DriveMode,
    Entry,
    HardwareError,
    Item,
    Model,
    OperatingMode,
    indirect_address_of,
    indirect_data_of,
    indirect_index_of_address,
    indirect_index_of_data,
)
from .motion_profile import Trajectory
from .protocol import (
    ALERT_BIT,
    BROADCAST_ID,
    CLEAR_MULTI_TURN_KEY,
    READS,
    ErrorCode,
    FastSegment,
    Instruction,
    InstructionPacket,
)

log = logging.getLogger(__name__)

#: Seconds a load above the motor's capability must last before Overload trips.
OVERLOAD_TRIP_S = 1.0
#: Thermal model: first-order towards ambient + rise * (I / I_stall)^2.
AMBIENT_TEMPERATURE_C = 25.0
TEMPERATURE_RISE_AT_STALL_C = 50.0
THERMAL_TIME_CONSTANT_S = 300.0
#: Supply voltage of the emulated bus.
SUPPLY_VOLTAGE_V = 12.0
#: Lag (counts) between trajectory and shaft that sets the following-error bit.
FOLLOWING_ERROR_COUNTS = 128
WATCHDOG_UNIT_S = 0.020
RETURN_DELAY_UNIT_S = 2e-6

COUNTS_PER_RAD = POSITION_COUNTS_PER_REV / (2 * math.pi)
#: One Velocity unit (0.229 rpm) in counts per second.
VELOCITY_UNIT_CPS = VELOCITY_UNIT_RPM / 60.0 * POSITION_COUNTS_PER_REV
#: One Profile Acceleration unit (214.577 rev/min^2) in counts per second squared.
ACCELERATION_UNIT_CPS2 = ACCELERATION_UNIT_RPM2 / 3600.0 * POSITION_COUNTS_PER_REV

_POSITION_MODES = frozenset({OperatingMode.POSITION, OperatingMode.EXTENDED_POSITION,
                             OperatingMode.CURRENT_BASED_POSITION})
_GOALS = frozenset({Item.GOAL_PWM, Item.GOAL_CURRENT, Item.GOAL_VELOCITY, Item.GOAL_POSITION})
_DRIVE_MODE_BITS = 0x0D  # reverse, time-based profile, torque-on-by-goal-update


class ServoError(Exception):
    """An instruction failed with a Protocol 2.0 error number (answered in ERR)."""

    def __init__(self, code: ErrorCode, why: str = "") -> None:
        super().__init__(f"{code.name}: {why}" if why else code.name)
        self.code = code


@dataclass(frozen=True)
class Reply:
    """What one servo puts on the wire for one instruction.

    Attributes
    ----------
    servo_id : int
        ID the reply comes from (the ID before any reset the instruction caused).
    error : int
        ERR byte (error number | Alert bit).
    params : bytes
        Parameters of a status packet, or the data of a fast-read segment.
    fast : bool
        True for a segment of a Fast Sync/Bulk Read reply.
    return_delay_s : float
        The servo's Return Delay Time when it answered.
    """

    servo_id: int
    error: int
    params: bytes
    fast: bool = False
    return_delay_s: float = 0.0

    def segment(self) -> FastSegment:
        return FastSegment(self.servo_id, self.error, self.params)


# ----------------------------------------------------------------------------- servo

class Servo:
    """One emulated servo.

    Parameters
    ----------
    servo_id : int
        Initial ID (written to the ID register; 0..252).
    model : Model
        Which control table and motor.
    baud_rate : int, optional
        Initial Baud Rate register value (0..7); default the model's (1: 57600).
    return_delay : int, optional
        Initial Return Delay Time (2 us units); default the model's (250).
    t : float
        Time of power-up (seconds on the bus clock).
    initial_position : int
        Present position at power-up (counts, within one turn).
    """

    def __init__(self, servo_id: int, model: Model = Model.XM430_W350, *,
                 baud_rate: int | None = None, return_delay: int | None = None,
                 t: float = 0.0, initial_position: int = 2048) -> None:
        self.model = model
        self.table = CONTROL_TABLES[model]
        self.motor = MOTORS[model]
        self.plant_id = servo_id
        self._owner: list[tuple[Item, Entry] | None] = [None] * TABLE_SIZE
        for item, entry in self.table.items():
            for a in range(entry.address, entry.address + entry.size):
                self._owner[a] = (item, entry)
        self.mem = bytearray(TABLE_SIZE)
        self._factory_defaults(keep_id=False, keep_baud=False)
        self.set(Item.ID, servo_id)
        if baud_rate is not None:
            self.set(Item.BAUD_RATE, baud_rate)
        if return_delay is not None:
            self.set(Item.RETURN_DELAY_TIME, return_delay)
        # physical state
        self._t = t
        self._m = float(initial_position)  # physical shaft, encoder counts since power-up
        self._m_vel = 0.0
        self._turn_base = 0.0
        self._traj: Trajectory | None = None
        self._load_nm = 0.0
        self._overload_s = 0.0
        self._temperature = AMBIENT_TEMPERATURE_C
        self._forced_temperature: float | None = None
        self._forced_voltage: float | None = None
        self._latched = 0
        self._live_errors = 0
        self._registered: list[tuple[Item | tuple[str, int], int]] | None = None
        self._last_packet_t = t
        self._reply_allowed = True
        self.online = True
        self._power_up(t)
        self._dispatch: dict[int, Callable[[InstructionPacket, float], Reply | None]] = {
            Instruction.PING: self._ping,
            Instruction.READ: self._read_instruction,
            Instruction.WRITE: self._write_instruction,
            Instruction.REG_WRITE: self._reg_write,
            Instruction.ACTION: self._action,
            Instruction.FACTORY_RESET: self._factory_reset,
            Instruction.REBOOT: self._reboot,
            Instruction.CLEAR: self._clear,
            Instruction.SYNC_READ: self._sync_read,
            Instruction.FAST_SYNC_READ: self._sync_read,
            Instruction.SYNC_WRITE: self._sync_write,
            Instruction.BULK_READ: self._bulk_read,
            Instruction.FAST_BULK_READ: self._bulk_read,
            Instruction.BULK_WRITE: self._bulk_write,
        }

    # ------------------------------------------------------------------ registers

    def has(self, item: Item) -> bool:
        """Whether this model has ``item``."""
        return item in self.table

    def get(self, item: Item) -> int:
        """Value of a register (signed where the register is)."""
        e = self.table[item]
        return int.from_bytes(self.mem[e.address:e.address + e.size], "little", signed=e.signed)

    def set(self, item: Item, value: int) -> None:
        """Store a register value with no checks (internal state and tests)."""
        e = self.table.get(item)
        if e is None:
            return
        self.mem[e.address:e.address + e.size] = (int(value) & ((1 << (8 * e.size)) - 1)).to_bytes(
            e.size, "little")

    @property
    def servo_id(self) -> int:
        return self.mem[self.table[Item.ID].address]

    @property
    def baud_value(self) -> int:
        return self.mem[self.table[Item.BAUD_RATE].address]

    @property
    def return_delay_s(self) -> float:
        return self.mem[self.table[Item.RETURN_DELAY_TIME].address] * RETURN_DELAY_UNIT_S

    @property
    def torque_on(self) -> bool:
        return bool(self.mem[self.table[Item.TORQUE_ENABLE].address])

    @property
    def hardware_error_status(self) -> int:
        return self._latched | self._live_errors

    def _factory_defaults(self, keep_id: bool, keep_baud: bool) -> None:
        keep = {}
        if keep_id:
            keep[Item.ID] = self.get(Item.ID)
        if keep_baud:
            keep[Item.BAUD_RATE] = self.get(Item.BAUD_RATE)
        for item, e in self.table.items():
            self.set(item, e.default)
        for k in range(1, 2 * INDIRECT_COUNT_PER_BLOCK + 1):
            a = indirect_address_of(k)
            self.mem[a:a + 2] = indirect_data_of(k).to_bytes(2, "little")
            self.mem[indirect_data_of(k)] = 0
        for item, v in keep.items():
            self.set(item, v)

    def _reset_ram(self) -> None:
        for item, e in self.table.items():
            if not e.eeprom:
                self.set(item, e.default)
        for k in range(1, 2 * INDIRECT_COUNT_PER_BLOCK + 1):
            self.mem[indirect_data_of(k)] = 0
        if self.has(Item.GOAL_CURRENT):
            self.set(Item.GOAL_CURRENT, self.get(Item.CURRENT_LIMIT))
        self.set(Item.GOAL_PWM, self.get(Item.PWM_LIMIT))

    def _power_up(self, t: float) -> None:
        """RAM defaults, errors cleared, torque off, multi-turn count lost."""
        self._reset_ram()
        self._latched = 0
        self._live_errors = 0
        self._overload_s = 0.0
        self._registered = None
        self._traj = None
        self._m_vel = 0.0
        self._turn_base = math.floor(self._m / POSITION_COUNTS_PER_REV) * POSITION_COUNTS_PER_REV
        self._last_packet_t = t
        self._t = max(self._t, t)
        self.set(Item.GOAL_POSITION, round(self.present_position_counts()))
        self._refresh(t)

    # ------------------------------------------------------------------ frames

    def _sign(self) -> float:
        return -1.0 if self.get(Item.DRIVE_MODE) & DriveMode.REVERSE else 1.0

    def _to_user(self, m: float) -> float:
        return self._sign() * (m - self._turn_base) + self.get(Item.HOMING_OFFSET)

    def _to_phys(self, u: float) -> float:
        return self._sign() * (u - self.get(Item.HOMING_OFFSET)) + self._turn_base

    def present_position_counts(self) -> float:
        """Present position (counts, user frame) as a float."""
        return self._to_user(self._m)

    def shaft_state(self) -> tuple[float, float]:
        """Physical shaft angle (rad, continuous) and velocity (rad/s) for the plant."""
        return self._m / COUNTS_PER_RAD, self._m_vel / COUNTS_PER_RAD

    def set_load_torque(self, torque_nm: float) -> None:
        """Load torque on the shaft (N·m, positive in the positive physical sense)."""
        self._load_nm = float(torque_nm)

    # ------------------------------------------------------------------ faults

    def set_online(self, online: bool, t: float) -> None:
        """Unplug (silent, unpowered) or plug back (powers up as after a reboot)."""
        if online == self.online:
            return
        self.advance(t)
        self.online = online
        if online:
            log.info("servo %d powered up again", self.servo_id)
            self._power_up(t)
        else:
            log.info("servo %d unplugged", self.servo_id)
            self._traj = None
            self._m_vel = 0.0

    def force_temperature(self, celsius: float | None) -> None:
        """Override the thermal model (None: back to the model)."""
        self._forced_temperature = celsius

    def force_input_voltage(self, volts: float | None) -> None:
        """Override the supply voltage the servo sees (None: the nominal supply)."""
        self._forced_voltage = volts

    def inject_hardware_error(self, bits: int, t: float) -> None:
        """Latch hardware error ``bits`` as if detected at ``t`` (until reboot)."""
        self.advance(t)
        self._latched |= bits
        if bits & self.get(Item.SHUTDOWN):
            self._shutdown(t, bits)
        self._refresh(t)

    def _shutdown(self, t: float, bits: int) -> None:
        if self.torque_on:
            log.info("servo %d: hardware error 0x%02x, torque off", self.servo_id, bits)
        self.set(Item.TORQUE_ENABLE, 0)
        self._traj = None
        self._m_vel = 0.0

    # ------------------------------------------------------------------ motion

    def _mode(self) -> int:
        return self.get(Item.OPERATING_MODE)

    def _velocity_limit_cps(self) -> float:
        return self.get(Item.VELOCITY_LIMIT) * VELOCITY_UNIT_CPS

    def _profile(self, distance: float) -> tuple[float, float]:
        """(vmax counts/s, amax counts/s^2) for a move of ``distance`` counts."""
        vlim = self._velocity_limit_cps()
        pv, pa = self.get(Item.PROFILE_VELOCITY), self.get(Item.PROFILE_ACCELERATION)
        if self.get(Item.DRIVE_MODE) & DriveMode.TIME_BASED_PROFILE and pv > 0:
            total, acc = pv / 1000.0, min(pa, pv // 2) / 1000.0
            if acc > 0:
                v = abs(distance) / max(total - acc, 1e-6)
                return min(v, vlim), v / acc
            return min(abs(distance) / total, vlim), math.inf
        vmax = vlim if pv == 0 else min(pv * VELOCITY_UNIT_CPS, vlim)
        amax = math.inf if pa == 0 else pa * ACCELERATION_UNIT_CPS2
        return vmax, amax

    def _trajectory_state(self, t: float) -> tuple[float, float]:
        if self._traj is None:
            return self.present_position_counts(), 0.0
        return self._traj.at(t)

    def _plan_goal_position(self, t: float) -> None:
        p, v = self._trajectory_state(t)
        goal = float(self.get(Item.GOAL_POSITION))
        vmax, amax = self._profile(goal - p)
        self._traj = Trajectory.to_position(t, p, v, goal, vmax, amax)

    def _plan_goal_velocity(self, t: float) -> None:
        p, v = self._trajectory_state(t)
        vg = self.get(Item.GOAL_VELOCITY) * VELOCITY_UNIT_CPS
        _, amax = self._profile(0.0)
        self._traj = Trajectory.to_velocity(t, p, v, vg, amax)

    def _hold(self, t: float) -> None:
        self._traj = Trajectory(t, self.present_position_counts())

    def _max_torque_nm(self, volts: float) -> float:
        stall_a = self.motor.stall_current_a * volts / self.motor.nominal_voltage_v
        if not self.has(Item.CURRENT_LIMIT):
            return self.motor.stall_torque_nm * volts / self.motor.nominal_voltage_v
        limit_a = self.get(Item.CURRENT_LIMIT) * CURRENT_UNIT_A
        if self._mode() == OperatingMode.CURRENT_BASED_POSITION:
            limit_a = min(limit_a, abs(self.get(Item.GOAL_CURRENT)) * CURRENT_UNIT_A)
        return self.motor.torque_constant_nm_per_a * min(limit_a, stall_a)

    def input_voltage(self) -> float:
        return SUPPLY_VOLTAGE_V if self._forced_voltage is None else self._forced_voltage

    def advance(self, t: float) -> None:
        """Integrate motion, current, temperature, errors and the watchdog up to ``t``."""
        if not self.online:
            self._t = max(self._t, t)
            return
        dt = t - self._t
        if dt < 0:
            return
        volts = self.input_voltage()
        cap = self._max_torque_nm(volts)
        load = self._load_nm
        overloaded = abs(load) > cap
        motor_nm = 0.0
        if self.torque_on and self._traj is not None:
            target_u, target_v = self._traj.at(t)
            target_m = self._to_phys(target_u)
            dm = target_m - self._m
            if overloaded and dm * load < 0:
                step = 0.0  # stalled: cannot turn against the load
            else:
                vcap = max(self.motor.no_load_speed_rpm / 60.0 * POSITION_COUNTS_PER_REV,
                           self._velocity_limit_cps(), abs(target_v)) * 1.05
                lim = vcap * dt
                step = max(-lim, min(lim, dm))
            self._m += step
            if step == dm:
                self._m = target_m
                self._m_vel = self._sign() * target_v
            else:
                self._m_vel = step / dt if dt > 0 else 0.0
            motor_nm = -load if not overloaded else math.copysign(cap, -load)
            if overloaded:
                self._overload_s += dt
            else:
                self._overload_s = 0.0
        else:
            self._m_vel = 0.0
            self._overload_s = 0.0
        # temperature
        current_a = abs(motor_nm) / self.motor.torque_constant_nm_per_a
        if self._forced_temperature is not None:
            self._temperature = self._forced_temperature
        elif dt > 0:
            target = AMBIENT_TEMPERATURE_C + TEMPERATURE_RISE_AT_STALL_C * (
                current_a / self.motor.stall_current_a) ** 2
            self._temperature += (target - self._temperature) * (
                1.0 - math.exp(-dt / THERMAL_TIME_CONSTANT_S))
        self._motor_nm = motor_nm
        # hardware error conditions
        live = 0
        if not (self.get(Item.MIN_VOLTAGE_LIMIT) * VOLTAGE_UNIT_V <= volts
                <= self.get(Item.MAX_VOLTAGE_LIMIT) * VOLTAGE_UNIT_V):
            live |= HardwareError.INPUT_VOLTAGE
        if self._temperature > self.get(Item.TEMPERATURE_LIMIT):
            live |= HardwareError.OVERHEATING
        if self._overload_s >= OVERLOAD_TRIP_S:
            live |= HardwareError.OVERLOAD
        trip = live & self.get(Item.SHUTDOWN)
        if trip & ~self._latched:
            self._latched |= trip
            self._shutdown(t, trip)
        self._live_errors = live & ~self.get(Item.SHUTDOWN)
        # bus watchdog
        wd = self.get(Item.BUS_WATCHDOG)
        if wd > 0 and self.torque_on and t - self._last_packet_t > wd * WATCHDOG_UNIT_S:
            log.info("servo %d: bus watchdog expired", self.servo_id)
            self.set(Item.BUS_WATCHDOG, -1)
            if self._mode() == OperatingMode.VELOCITY:
                self.set(Item.GOAL_VELOCITY, 0)
                self._plan_goal_velocity(t)
            else:
                self._hold(t)
                self.set(Item.GOAL_POSITION, round(self.present_position_counts()))
        self._t = t
        self._refresh(t)

    def _refresh(self, t: float) -> None:
        """Write the live values into the control table."""
        pos = self.present_position_counts()
        vel_u = self._sign() * self._m_vel
        self.set(Item.PRESENT_POSITION, round(pos))
        self.set(Item.PRESENT_VELOCITY, round(vel_u / VELOCITY_UNIT_CPS))
        motor_nm = getattr(self, "_motor_nm", 0.0) * self._sign()
        if self.has(Item.CURRENT_LIMIT):
            amps = motor_nm / self.motor.torque_constant_nm_per_a
            self.set(Item.PRESENT_CURRENT, round(amps / CURRENT_UNIT_A))
        else:
            self.set(Item.PRESENT_CURRENT,
                     max(-1000, min(1000, round(1000 * motor_nm / self.motor.stall_torque_nm))))
        self.set(Item.PRESENT_PWM, max(-885, min(885, round(
            885 * vel_u / (self.motor.no_load_speed_rpm / 60 * POSITION_COUNTS_PER_REV)))))
        tp, tv = self._trajectory_state(t) if self.torque_on else (pos, 0.0)
        self.set(Item.POSITION_TRAJECTORY, round(tp))
        self.set(Item.VELOCITY_TRAJECTORY, round(tv / VELOCITY_UNIT_CPS))
        ongoing = bool(self.torque_on and self._traj is not None and self._traj.ongoing(t))
        lag = abs(tp - pos)
        moving = ongoing or lag > 0.5 or abs(self.get(Item.PRESENT_VELOCITY)) > self.get(
            Item.MOVING_THRESHOLD)
        self.set(Item.MOVING, int(bool(moving and self.torque_on)))
        status = 0
        if self.torque_on and self._mode() in _POSITION_MODES and \
                abs(self.get(Item.GOAL_POSITION) - pos) <= self.get(Item.MOVING_THRESHOLD):
            status |= 0x01
        if ongoing:
            status |= 0x02
        if self.torque_on and lag > FOLLOWING_ERROR_COUNTS:
            status |= 0x08
        if self._traj is not None:
            status |= (self._traj.profile_type & 0x3) << 4
        self.set(Item.MOVING_STATUS, status)
        self.set(Item.PRESENT_INPUT_VOLTAGE, round(self.input_voltage() / VOLTAGE_UNIT_V))
        self.set(Item.PRESENT_TEMPERATURE, max(0, min(255, round(self._temperature))))
        self.set(Item.HARDWARE_ERROR_STATUS, self.hardware_error_status)
        self.set(Item.REGISTERED_INSTRUCTION, int(self._registered is not None))
        self.set(Item.REALTIME_TICK, int(t * 1000) % 32768)

    # ------------------------------------------------------------------ memory access

    def read_bytes(self, address: int, length: int) -> bytes:
        """Control-table bytes as a Read returns them (indirect data resolved).

        Raises
        ------
        ServoError
            Access error past the end of the table, Data Length error for length 0.
        """
        if length <= 0:
            raise ServoError(ErrorCode.DATA_LENGTH, "read of 0 bytes")
        if address + length > TABLE_SIZE:
            raise ServoError(ErrorCode.ACCESS, f"read of {address}+{length} past the table")
        out = bytearray(self.mem[address:address + length])
        for i in range(length):
            k = indirect_index_of_data(address + i)
            if k is not None:
                a = indirect_address_of(k)
                target = int.from_bytes(self.mem[a:a + 2], "little")
                out[i] = self.mem[target] if 0 <= target < TABLE_SIZE else 0
        return bytes(out)

    def _validate_write(self, address: int, data: bytes) -> list[tuple[Item | tuple[str, int], int]]:
        """Check a write; return ``[(item or indirect-address address, value)]`` to apply."""
        if not data:
            raise ServoError(ErrorCode.DATA_LENGTH, "write of 0 bytes")
        if address + len(data) > TABLE_SIZE:
            raise ServoError(ErrorCode.ACCESS, f"write of {address}+{len(data)} past the table")
        # resolve indirect data to the addresses they name
        targets = []
        for i, b in enumerate(data):
            a = address + i
            k = indirect_index_of_data(a)
            if k is not None:
                ia = indirect_address_of(k)
                a = int.from_bytes(self.mem[ia:ia + 2], "little")
            targets.append((a, b))
        # group into runs of consecutive addresses
        runs: list[list[tuple[int, int]]] = []
        for a, b in targets:
            if runs and runs[-1][-1][0] == a - 1:
                runs[-1].append((a, b))
            else:
                runs.append([(a, b)])
        writes: list[tuple[Item | tuple[str, int], int]] = []
        torque = self.torque_on
        for run in runs:
            i = 0
            while i < len(run):
                a = run[i][0]
                if indirect_index_of_data(a) is not None:
                    # an indirect address naming indirect data: a plain byte cell
                    writes.append((("byte", a), run[i][1]))
                    i += 1
                    continue
                if indirect_index_of_address(a) is not None:
                    if i + 1 >= len(run):
                        raise ServoError(ErrorCode.DATA_LENGTH, f"half of indirect address {a}")
                    value = run[i][1] | (run[i + 1][1] << 8)
                    lo, hi = INDIRECT_TARGET_RANGE
                    if not lo <= value <= hi:
                        raise ServoError(ErrorCode.DATA_RANGE, f"indirect address {value}")
                    writes.append((("word", a), value))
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
                raw_v = bytes(b for _, b in run[i:i + e.size])
                writes.append((item, int.from_bytes(raw_v, "little", signed=e.signed)))
                i += e.size
        new = {k: v for k, v in writes if isinstance(k, Item)}
        for item, value in new.items():
            self._check_value(item, value, new)
        return writes

    def _check_value(self, item: Item, value: int, new: dict) -> None:
        e = self.table[item]

        def cur(it: Item) -> int:
            return new.get(it, self.get(it))

        if not e.min <= value <= e.max:
            raise ServoError(ErrorCode.DATA_RANGE, f"{item.name} = {value} outside "
                             f"{e.min}..{e.max}")
        if item is Item.OPERATING_MODE and value not in OPERATING_MODES[self.model]:
            raise ServoError(ErrorCode.DATA_RANGE, f"operating mode {value} not on this model")
        if item is Item.DRIVE_MODE and value & ~_DRIVE_MODE_BITS:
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

    def _apply_writes(self, writes: list[tuple[Item | tuple[str, int], int]], t: float) -> None:
        for key, value in writes:
            if not isinstance(key, Item):
                kind, a = key
                if kind == "byte":
                    self.mem[a] = value
                else:
                    self.mem[a:a + 2] = value.to_bytes(2, "little")
                continue
            before = self.get(key)
            self.set(key, value)
            self._side_effect(key, before, value, t)

    def _side_effect(self, item: Item, before: int, value: int, t: float) -> None:
        mode = self._mode()
        if item is Item.TORQUE_ENABLE:
            if value and self._latched & self.get(Item.SHUTDOWN):
                self.set(Item.TORQUE_ENABLE, 0)  # shut down: only a reboot brings torque back
            elif value and not before:
                self._last_packet_t = t
                self._hold(t)
                if mode == OperatingMode.VELOCITY:
                    self._plan_goal_velocity(t)
                else:
                    self.set(Item.GOAL_POSITION, round(self.present_position_counts()))
            elif not value:
                self._traj = None
                self._m_vel = 0.0
        elif item is Item.GOAL_POSITION:
            if self.torque_on and mode in _POSITION_MODES:
                self._plan_goal_position(t)
        elif item is Item.GOAL_VELOCITY:
            if self.torque_on and mode == OperatingMode.VELOCITY:
                self._plan_goal_velocity(t)
        elif item is Item.OPERATING_MODE and value != before:
            self.set(Item.PROFILE_VELOCITY, 0)
            self.set(Item.PROFILE_ACCELERATION, 0)
            if self.has(Item.GOAL_CURRENT):
                self.set(Item.GOAL_CURRENT, self.get(Item.CURRENT_LIMIT))
            self.set(Item.GOAL_PWM, self.get(Item.PWM_LIMIT))
        elif item is Item.BUS_WATCHDOG:
            self._last_packet_t = t

    def write(self, address: int, data: bytes, t: float) -> None:
        """Write as a Write instruction does (all or nothing).

        Raises
        ------
        ServoError
            With the error number the servo answers.
        """
        self.advance(t)
        self._apply_writes(self._validate_write(address, bytes(data)), t)
        self._refresh(t)

    # ------------------------------------------------------------------ instructions

    def respond(self, packet: InstructionPacket, t: float) -> Reply | None:
        """Handle one instruction packet heard on the bus at time ``t``.

        Returns
        -------
        Reply or None
            What to send (None: this servo stays silent).
        """
        if not self.online:
            return None
        my_id = self.servo_id
        unicast = packet.servo_id == my_id
        if not packet.crc_ok:
            if unicast and self._may_reply(packet.instruction):
                return self._reply(ErrorCode.CRC, b"")
            return None
        if not unicast and packet.servo_id != BROADCAST_ID:
            return None
        self.advance(t)
        handler = self._dispatch.get(packet.instruction)
        if handler is None:
            if unicast and self._may_reply(packet.instruction):
                return self._reply(ErrorCode.INSTRUCTION, b"")
            return None
        # whether this instruction gets a status is decided on receipt, so a write of
        # Status Return Level itself is answered per the level it arrived under
        self._reply_allowed = self._may_reply(packet.instruction)
        try:
            reply = handler(packet, t)
        except ServoError as exc:
            log.debug("servo %d: %s", my_id, exc)
            if not unicast or not self._reply_allowed:
                return None
            return self._reply(exc.code, b"", servo_id=my_id)
        return reply

    def _may_reply(self, instruction: int) -> bool:
        level = self.get(Item.STATUS_RETURN_LEVEL)
        if instruction == Instruction.PING:
            return True
        if instruction in READS:
            return level >= 1
        return level >= 2

    def _reply(self, error: int, params: bytes, *, fast: bool = False,
               servo_id: int | None = None) -> Reply:
        err = int(error) | (ALERT_BIT if self.hardware_error_status else 0)
        return Reply(self.servo_id if servo_id is None else servo_id, err, bytes(params), fast,
                     self.return_delay_s)

    def _touch(self, t: float) -> None:
        self._last_packet_t = t

    def _status_after(self, packet: InstructionPacket, params: bytes = b"",
                      servo_id: int | None = None) -> Reply | None:
        """The status of a unicast instruction, per Status Return Level."""
        if packet.is_broadcast or not self._reply_allowed:
            return None
        return self._reply(ErrorCode.NONE, params, servo_id=servo_id)

    def _ping(self, packet: InstructionPacket, t: float) -> Reply:
        self._touch(t)
        model = self.get(Item.MODEL_NUMBER)
        return self._reply(ErrorCode.NONE, bytes((model & 0xFF, model >> 8,
                                                  self.get(Item.FIRMWARE_VERSION))))

    def _read_instruction(self, packet: InstructionPacket, t: float) -> Reply | None:
        if packet.is_broadcast:
            return None
        self._touch(t)
        p = packet.params
        if len(p) != 4:
            raise ServoError(ErrorCode.DATA_LENGTH, "read needs address and length")
        data = self.read_bytes(p[0] | p[1] << 8, p[2] | p[3] << 8)
        return self._status_after(packet, data)

    def _write_instruction(self, packet: InstructionPacket, t: float) -> Reply | None:
        self._touch(t)
        p = packet.params
        if len(p) < 3:
            raise ServoError(ErrorCode.DATA_LENGTH, "write needs address and data")
        self.write(p[0] | p[1] << 8, p[2:], t)
        return self._status_after(packet)

    def _reg_write(self, packet: InstructionPacket, t: float) -> Reply | None:
        self._touch(t)
        p = packet.params
        if len(p) < 3:
            raise ServoError(ErrorCode.DATA_LENGTH, "reg write needs address and data")
        self._registered = self._validate_write(p[0] | p[1] << 8, p[2:])
        self._refresh(t)
        return self._status_after(packet)

    def _action(self, packet: InstructionPacket, t: float) -> Reply | None:
        self._touch(t)
        if self._registered is None:
            raise ServoError(ErrorCode.INSTRUCTION, "action without reg write")
        writes, self._registered = self._registered, None
        self._apply_writes(writes, t)
        self._refresh(t)
        return self._status_after(packet)

    def _factory_reset(self, packet: InstructionPacket, t: float) -> Reply | None:
        self._touch(t)
        if len(packet.params) != 1:
            raise ServoError(ErrorCode.DATA_LENGTH, "factory reset takes one option")
        option = packet.params[0]
        if option not in (0xFF, 0x01, 0x02):
            raise ServoError(ErrorCode.DATA_RANGE, f"factory reset option 0x{option:02x}")
        if packet.is_broadcast and option == 0xFF:
            return None  # the e-manual: a broadcast reset-all is not executed
        reply = self._status_after(packet)
        log.info("servo %d: factory reset 0x%02x", self.servo_id, option)
        self._factory_defaults(keep_id=option in (0x01, 0x02), keep_baud=option == 0x02)
        self._power_up(t)
        return reply

    def _reboot(self, packet: InstructionPacket, t: float) -> Reply | None:
        reply = self._status_after(packet)  # the reply goes out first (it keeps the Alert)
        log.info("servo %d: reboot", self.servo_id)
        self._power_up(t)
        return reply

    def _clear(self, packet: InstructionPacket, t: float) -> Reply | None:
        self._touch(t)
        if len(packet.params) != len(CLEAR_MULTI_TURN_KEY):
            raise ServoError(ErrorCode.DATA_LENGTH, "clear takes 5 parameters")
        if packet.params != CLEAR_MULTI_TURN_KEY:
            raise ServoError(ErrorCode.DATA_RANGE, "unknown clear option")
        if self.get(Item.MOVING):
            raise ServoError(ErrorCode.RESULT_FAIL, "clear while moving")
        self._turn_base = math.floor(self._m / POSITION_COUNTS_PER_REV) * POSITION_COUNTS_PER_REV
        self.set(Item.GOAL_POSITION, round(self.present_position_counts()))
        if self.torque_on:
            self._hold(t)
        self._refresh(t)
        return self._status_after(packet)

    def _sync_read(self, packet: InstructionPacket, t: float) -> Reply | None:
        p = packet.params
        if len(p) < 5:
            return None
        ids = p[4:]
        if self.servo_id not in ids:
            return None
        self._touch(t)
        address, length = p[0] | p[1] << 8, p[2] | p[3] << 8
        return self._read_reply(packet, address, length)

    def _read_reply(self, packet: InstructionPacket, address: int, length: int) -> Reply | None:
        if not self._reply_allowed:
            return None
        fast = packet.instruction in (Instruction.FAST_SYNC_READ, Instruction.FAST_BULK_READ)
        try:
            data = self.read_bytes(address, length)
            return self._reply(ErrorCode.NONE, data, fast=fast)
        except ServoError as exc:
            # a fast segment keeps its length so the combined packet stays parseable
            return self._reply(exc.code, bytes(max(0, length)) if fast else b"", fast=fast)

    def _sync_write(self, packet: InstructionPacket, t: float) -> None:
        p = packet.params
        if len(p) < 4:
            return
        address, length = p[0] | p[1] << 8, p[2] | p[3] << 8
        block = 1 + length
        body = p[4:]
        if length == 0 or len(body) % block:
            return
        for i in range(0, len(body), block):
            if body[i] == self.servo_id:
                self._touch(t)
                self.write(address, body[i + 1:i + block], t)
                break
        return

    def _bulk_read(self, packet: InstructionPacket, t: float) -> Reply | None:
        p = packet.params
        for i in range(0, len(p) - 4, 5):
            if p[i] == self.servo_id:
                self._touch(t)
                return self._read_reply(packet, p[i + 1] | p[i + 2] << 8, p[i + 3] | p[i + 4] << 8)
        return None

    def _bulk_write(self, packet: InstructionPacket, t: float) -> None:
        p = packet.params
        i = 0
        while i + 5 <= len(p):
            sid, address, length = p[i], p[i + 1] | p[i + 2] << 8, p[i + 3] | p[i + 4] << 8
            data = p[i + 5:i + 5 + length]
            if sid == self.servo_id and len(data) == length:
                self._touch(t)
                self.write(address, data, t)
                break
            i += 5 + length
