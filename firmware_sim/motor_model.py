"""The physics of one emulated servo: shaft, motor torque, heat, overload, hardware errors.

A :class:`MotorModel` holds what the control table does not: the physical shaft (encoder
counts since power-up, continuous over turns), the trajectory the servo's controller
follows (:class:`~firmware_sim.motion_profile.Trajectory`, planned from the profile
registers), the load a plant puts on the shaft, the winding temperature and the hardware
error conditions. :meth:`MotorModel.step` integrates them over a time step and
:meth:`MotorModel.refresh` writes the live registers (Present Position/Velocity/Current
or Load/PWM/Input Voltage/Temperature, the trajectories, Moving, Moving Status, Hardware
Error Status) into the servo's :class:`~firmware_sim.register_file.RegisterFile`.

Behaviour:

- Frames: the user frame (what Present Position reads) is the shaft with Drive Mode
  reverse, Homing Offset and the multi-turn base applied; the physical shaft (what a plant
  sees, :meth:`MotorModel.shaft_state`) is never moved by a reboot or a frame change.
- Load and overload: the motor gives at most ``Kt * min(Current Limit, stall current)``
  (Goal Current as well in current-based position mode; the XL430 has no current limit and
  gives its stall torque), scaled by the input voltage. A load above that stalls the shaft
  against it (the trajectory runs on, the shaft lags: Moving Status bit 3, following
  error): that is what a current limit is for, not a fault. Overload trips, as the
  e-Manual has it, on a load beyond the motor's maximum output (its stall torque at the
  input voltage) lasting :data:`OVERLOAD_TRIP_S` seconds continuously. The shaft is not
  back-driven (a high-ratio gearbox), also not with torque off.
- Heat: first order towards ambient + :data:`TEMPERATURE_RISE_AT_STALL_C` ``* (I /
  I_stall)^2`` with time constant :data:`THERMAL_TIME_CONSTANT_S`.
- Hardware errors: a detected condition (input voltage outside the voltage limits,
  temperature above Temperature Limit, overload) whose bit is in Shutdown (63) latches in
  Hardware Error Status (70), turns torque off and stays until the next power-up; a
  condition whose bit is not in the mask shows in (70) only while it lasts and does not cut
  torque. Latched bits (:meth:`MotorModel.latch`, also injected faults) last until reboot.
- Profiles: velocity-based (Drive Mode bit 2 = 0) trapezoids from the current trajectory
  state; Profile Velocity 0 means the Velocity Limit, Profile Acceleration 0 unbounded
  acceleration; Profile Velocity above the Velocity Limit is clamped. Time-based profiles
  (bit 2) are converted to the equivalent trapezoid when a goal is planned.
"""
from __future__ import annotations

import logging
import math

from .control_table import (
    ACCELERATION_UNIT_CPS2,
    COUNTS_PER_RAD,
    CURRENT_UNIT_A,
    POSITION_COUNTS_PER_REV,
    POSITION_MODES,
    VELOCITY_UNIT_CPS,
    VOLTAGE_UNIT_V,
    DriveMode,
    HardwareError,
    Item,
    MotorSpec,
    OperatingMode,
)
from .motion_profile import Trajectory
from .register_file import RegisterFile

log = logging.getLogger(__name__)

__all__ = [
    "AMBIENT_TEMPERATURE_C", "FOLLOWING_ERROR_COUNTS", "MotorModel", "OVERLOAD_TRIP_S",
    "SUPPLY_VOLTAGE_V", "TEMPERATURE_RISE_AT_STALL_C", "THERMAL_TIME_CONSTANT_S",
]

#: Seconds a load above the motor's capability must last before Overload trips.
OVERLOAD_TRIP_S = 1.0
#: Thermal model: first-order towards ambient + rise * (I / I_stall)^2 (deg C, s).
AMBIENT_TEMPERATURE_C = 25.0
TEMPERATURE_RISE_AT_STALL_C = 50.0
THERMAL_TIME_CONSTANT_S = 300.0
#: Supply voltage of the emulated bus (V).
SUPPLY_VOLTAGE_V = 12.0
#: Lag (counts) between trajectory and shaft that sets the following-error bit.
FOLLOWING_ERROR_COUNTS = 128
#: Present PWM at full drive (the PWM Limit's maximum, 885 = 100 %).
_PWM_FULL = 885
#: Present Load of the XL430 at stall torque (0.1 % units).
_LOAD_FULL = 1000

#: The registers :class:`MotorModel` derives its parameters from (cached; recomputed when
#: one of them is stored: :meth:`RegisterFile.watch`).
PARAMETER_ITEMS = (
    Item.DRIVE_MODE, Item.HOMING_OFFSET, Item.VELOCITY_LIMIT, Item.CURRENT_LIMIT,
    Item.GOAL_CURRENT, Item.OPERATING_MODE, Item.MIN_VOLTAGE_LIMIT, Item.MAX_VOLTAGE_LIMIT,
    Item.TEMPERATURE_LIMIT, Item.SHUTDOWN, Item.TORQUE_ENABLE, Item.MOVING_THRESHOLD,
)

#: The live registers from Moving (122) to Present Temperature (146), stored at once.
_LIVE_BLOCK = (
    Item.MOVING, Item.MOVING_STATUS, Item.PRESENT_PWM, Item.PRESENT_CURRENT,
    Item.PRESENT_VELOCITY, Item.PRESENT_POSITION, Item.VELOCITY_TRAJECTORY,
    Item.POSITION_TRAJECTORY, Item.PRESENT_INPUT_VOLTAGE, Item.PRESENT_TEMPERATURE,
)

# Bits of Moving Status (123).
_IN_POSITION = 0x01
_PROFILE_ONGOING = 0x02
_FOLLOWING_ERROR = 0x08
_PROFILE_TYPE_SHIFT = 4


class MotorModel:
    """Shaft, trajectory, load, heat and hardware errors of one servo.

    Parameters
    ----------
    registers : RegisterFile
        The servo's control table (read for limits and profiles, written by
        :meth:`refresh` and by a shutdown).
    spec : MotorSpec
        The motor's datasheet figures.
    initial_position : float
        Shaft at power-up (encoder counts, within one turn).

    Attributes
    ----------
    shaft_counts : float
        Physical shaft (encoder counts since power-up, continuous).
    shaft_velocity_cps : float
        Its velocity (counts/s).
    trajectory : Trajectory or None
        What the controller follows (user-frame counts); None with torque off.
    """

    def __init__(self, registers: RegisterFile, spec: MotorSpec,
                 initial_position: float) -> None:
        self.registers = registers
        self.spec = spec
        self.shaft_counts = float(initial_position)
        self.shaft_velocity_cps = 0.0
        self.trajectory: Trajectory | None = None
        self._turn_base = 0.0
        self._load_nm = 0.0
        self._motor_nm = 0.0
        self._overload_s = 0.0
        self._temperature_c = AMBIENT_TEMPERATURE_C
        self._forced_temperature_c: float | None = None
        self._forced_voltage_v: float | None = None
        self._latched = 0
        self._live_errors = 0
        self._has_current_limit = registers.has(Item.CURRENT_LIMIT)
        self._no_load_cps = spec.no_load_speed_rpm / 60.0 * POSITION_COUNTS_PER_REV
        registers.watch(PARAMETER_ITEMS)
        self._live_block = registers.block(_LIVE_BLOCK)
        self._version = -1
        self._load_parameters()

    # ------------------------------------------------------------------ parameters

    def _load_parameters(self) -> None:
        """What :meth:`step` and :meth:`refresh` need of the control table, derived once
        per change of :data:`PARAMETER_ITEMS` (they run several times per transaction)."""
        regs = self.registers
        get = regs.get
        self._version = regs.watched_version
        self._sign_value = -1.0 if get(Item.DRIVE_MODE) & DriveMode.REVERSE else 1.0
        self._offset = get(Item.HOMING_OFFSET)
        self._vlim_cps = get(Item.VELOCITY_LIMIT) * VELOCITY_UNIT_CPS
        self._mode_value = get(Item.OPERATING_MODE)
        limit_a = None
        if self._has_current_limit:
            limit_a = get(Item.CURRENT_LIMIT) * CURRENT_UNIT_A
            if self._mode_value == OperatingMode.CURRENT_BASED_POSITION:
                limit_a = min(limit_a, abs(get(Item.GOAL_CURRENT)) * CURRENT_UNIT_A)
        self._limit_a = limit_a
        self._volts_ok = (get(Item.MIN_VOLTAGE_LIMIT) * VOLTAGE_UNIT_V,
                          get(Item.MAX_VOLTAGE_LIMIT) * VOLTAGE_UNIT_V)
        self._temperature_limit = get(Item.TEMPERATURE_LIMIT)
        self._shutdown_mask = get(Item.SHUTDOWN)
        self._torque = bool(get(Item.TORQUE_ENABLE))
        self._moving_threshold = get(Item.MOVING_THRESHOLD)

    def _fresh(self) -> None:
        if self._version != self.registers.watched_version:
            self._load_parameters()

    # ------------------------------------------------------------------ state

    @property
    def torque_on(self) -> bool:
        self._fresh()
        return self._torque

    @property
    def hardware_error_status(self) -> int:
        """Hardware Error Status (70): latched bits and conditions present now."""
        return self._latched | self._live_errors

    @property
    def shutdown_latched(self) -> bool:
        """Whether a latched error is in Shutdown (63): torque stays off until reboot."""
        return bool(self._latched & self.registers.get(Item.SHUTDOWN))

    def power_up(self) -> None:
        """Errors cleared, motion stopped, the multi-turn count lost (the shaft stays)."""
        self._latched = 0
        self._live_errors = 0
        self._overload_s = 0.0
        self.stop()
        self.lose_multi_turn_count()

    def lose_multi_turn_count(self) -> None:
        """Present Position back within one turn, at the same angle modulo 4096."""
        self._turn_base = math.floor(
            self.shaft_counts / POSITION_COUNTS_PER_REV) * POSITION_COUNTS_PER_REV

    def stop(self) -> None:
        """Drop the trajectory and stop the shaft (torque off, unplugged, shut down)."""
        self.trajectory = None
        self.shaft_velocity_cps = 0.0

    # ------------------------------------------------------------------ frames

    def _sign(self) -> float:
        self._fresh()
        return self._sign_value

    def _to_user(self, m: float) -> float:
        self._fresh()
        return self._sign_value * (m - self._turn_base) + self._offset

    def _to_phys(self, u: float) -> float:
        self._fresh()
        return self._sign_value * (u - self._offset) + self._turn_base

    def present_position_counts(self) -> float:
        """Present position (counts, user frame) as a float."""
        return self._to_user(self.shaft_counts)

    def shaft_state(self) -> tuple[float, float]:
        """Physical shaft angle (rad, continuous) and velocity (rad/s) for the plant."""
        return self.shaft_counts / COUNTS_PER_RAD, self.shaft_velocity_cps / COUNTS_PER_RAD

    # ------------------------------------------------------------------ outside world

    def set_load_torque(self, torque_nm: float) -> None:
        """Load torque on the shaft (N·m, positive in the positive physical sense)."""
        self._load_nm = float(torque_nm)

    def force_temperature(self, celsius: float | None) -> None:
        """Override the thermal model (deg C; None: back to the model)."""
        self._forced_temperature_c = celsius

    def force_input_voltage(self, volts: float | None) -> None:
        """Override the supply voltage the servo sees (V; None: the nominal supply)."""
        self._forced_voltage_v = volts

    def input_voltage(self) -> float:
        """The supply voltage the servo sees (V)."""
        return SUPPLY_VOLTAGE_V if self._forced_voltage_v is None else self._forced_voltage_v

    def latch(self, bits: int) -> None:
        """Latch hardware error ``bits`` (until power-up); shut down if one is in Shutdown."""
        self._latched |= bits
        if bits & self.registers.get(Item.SHUTDOWN):
            self._shutdown(bits)

    def _shutdown(self, bits: int) -> None:
        if self.torque_on:
            log.info("servo %d: hardware error 0x%02x, torque off",
                     self.registers.get(Item.ID), bits)
        self.registers.set(Item.TORQUE_ENABLE, 0)
        self.stop()

    # ------------------------------------------------------------------ trajectories

    def _mode(self) -> int:
        self._fresh()
        return self._mode_value

    def _velocity_limit_cps(self) -> float:
        self._fresh()
        return self._vlim_cps

    def _profile(self, distance: float) -> tuple[float, float]:
        """(vmax counts/s, amax counts/s^2) for a move of ``distance`` counts."""
        regs = self.registers
        vlim = self._velocity_limit_cps()
        pv, pa = regs.get(Item.PROFILE_VELOCITY), regs.get(Item.PROFILE_ACCELERATION)
        if regs.get(Item.DRIVE_MODE) & DriveMode.TIME_BASED_PROFILE and pv > 0:
            total, acc = pv / 1000.0, min(pa, pv // 2) / 1000.0
            if acc > 0:
                v = abs(distance) / max(total - acc, 1e-6)
                return min(v, vlim), v / acc
            return min(abs(distance) / total, vlim), math.inf
        vmax = vlim if pv == 0 else min(pv * VELOCITY_UNIT_CPS, vlim)
        amax = math.inf if pa == 0 else pa * ACCELERATION_UNIT_CPS2
        return vmax, amax

    def trajectory_state(self, t: float) -> tuple[float, float]:
        """Where the controller wants the shaft at ``t``: (counts, counts/s), user frame."""
        if self.trajectory is None:
            return self.present_position_counts(), 0.0
        return self.trajectory.at(t)

    def plan_goal_position(self, t: float) -> None:
        """A profile from the trajectory's state at ``t`` to Goal Position."""
        p, v = self.trajectory_state(t)
        goal = float(self.registers.get(Item.GOAL_POSITION))
        vmax, amax = self._profile(goal - p)
        self.trajectory = Trajectory.to_position(t, p, v, goal, vmax, amax)

    def plan_goal_velocity(self, t: float) -> None:
        """A ramp from the trajectory's state at ``t`` to Goal Velocity."""
        p, v = self.trajectory_state(t)
        vg = self.registers.get(Item.GOAL_VELOCITY) * VELOCITY_UNIT_CPS
        _, amax = self._profile(0.0)
        self.trajectory = Trajectory.to_velocity(t, p, v, vg, amax)

    def hold(self, t: float) -> None:
        """Hold the present position from ``t`` on."""
        self.trajectory = Trajectory(t, self.present_position_counts())

    # ------------------------------------------------------------------ physics

    def _max_torque_nm(self, volts: float) -> float:
        spec = self.spec
        self._fresh()
        if self._limit_a is None:
            return spec.stall_torque_nm * volts / spec.nominal_voltage_v
        stall_a = spec.stall_current_a * volts / spec.nominal_voltage_v
        return spec.torque_constant_nm_per_a * min(self._limit_a, stall_a)

    def step(self, t: float, dt: float) -> None:
        """Integrate shaft, motor torque, heat and error conditions over ``dt`` s to ``t``.

        A condition in Shutdown (63) that was not latched yet latches and cuts torque.
        """
        volts = self.input_voltage()
        cap = self._max_torque_nm(volts)
        load = self._load_nm
        overloaded = abs(load) > cap  # stalled at the current limit
        spec = self.spec
        beyond_output = abs(load) > spec.stall_torque_nm * volts / spec.nominal_voltage_v
        motor_nm = 0.0
        if self._torque and self.trajectory is not None:  # _max_torque_nm made them fresh
            target_u, target_v = self.trajectory.at(t)
            sign = self._sign_value
            target_m = sign * (target_u - self._offset) + self._turn_base
            dm = target_m - self.shaft_counts
            if overloaded and dm * load < 0:
                step = 0.0  # stalled: cannot turn against the load
            else:
                vcap = max(self._no_load_cps, self._vlim_cps, abs(target_v)) * 1.05
                lim = vcap * dt
                step = max(-lim, min(lim, dm))
            self.shaft_counts += step
            if step == dm:
                self.shaft_counts = target_m
                self.shaft_velocity_cps = sign * target_v
            else:
                self.shaft_velocity_cps = step / dt if dt > 0 else 0.0
            motor_nm = -load if not overloaded else math.copysign(cap, -load)
            if beyond_output:
                self._overload_s += dt
            else:
                self._overload_s = 0.0
        else:
            self.shaft_velocity_cps = 0.0
            self._overload_s = 0.0
        self._heat(abs(motor_nm) / self.spec.torque_constant_nm_per_a, dt)
        self._motor_nm = motor_nm
        self._detect_errors(volts)

    def _heat(self, current_a: float, dt: float) -> None:
        if self._forced_temperature_c is not None:
            self._temperature_c = self._forced_temperature_c
        elif dt > 0:
            target = AMBIENT_TEMPERATURE_C + TEMPERATURE_RISE_AT_STALL_C * (
                current_a / self.spec.stall_current_a) ** 2
            self._temperature_c += (target - self._temperature_c) * (
                1.0 - math.exp(-dt / THERMAL_TIME_CONSTANT_S))

    def _detect_errors(self, volts: float) -> None:
        self._fresh()
        live = 0
        lo, hi = self._volts_ok
        if not lo <= volts <= hi:
            live |= HardwareError.INPUT_VOLTAGE
        if self._temperature_c > self._temperature_limit:
            live |= HardwareError.OVERHEATING
        if self._overload_s >= OVERLOAD_TRIP_S:
            live |= HardwareError.OVERLOAD
        trip = live & self._shutdown_mask
        if trip & ~self._latched:
            self._latched |= trip
            self._shutdown(trip)
            self._fresh()  # torque went off
        self._live_errors = live & ~self._shutdown_mask

    # ------------------------------------------------------------------ live registers

    def refresh(self, t: float) -> None:
        """Write the live values at ``t`` into the control table."""
        spec = self.spec
        self._fresh()
        torque = self._torque
        sign = self._sign_value
        pos = sign * (self.shaft_counts - self._turn_base) + self._offset
        vel_u = sign * self.shaft_velocity_cps
        present_position = round(pos)
        present_velocity = round(vel_u / VELOCITY_UNIT_CPS)
        motor_nm = self._motor_nm * sign
        if self._has_current_limit:
            present_current = round(motor_nm / spec.torque_constant_nm_per_a / CURRENT_UNIT_A)
        else:  # Present Load
            present_current = max(-_LOAD_FULL, min(_LOAD_FULL, round(
                _LOAD_FULL * motor_nm / spec.stall_torque_nm)))
        present_pwm = max(-_PWM_FULL, min(_PWM_FULL, round(
            _PWM_FULL * vel_u / self._no_load_cps)))
        trajectory = self.trajectory
        if not torque or trajectory is None:
            tp, tv = pos, 0.0
        else:
            tp, tv = trajectory.at(t)
        ongoing = bool(torque and trajectory is not None and trajectory.ongoing(t))
        lag = abs(tp - pos)
        threshold = self._moving_threshold
        moving = ongoing or lag > 0.5 or abs(present_velocity) > threshold
        status = 0
        if torque and self._mode_value in POSITION_MODES and \
                abs(self.registers.get(Item.GOAL_POSITION) - pos) <= threshold:
            status |= _IN_POSITION
        if ongoing:
            status |= _PROFILE_ONGOING
        if torque and lag > FOLLOWING_ERROR_COUNTS:
            status |= _FOLLOWING_ERROR
        if trajectory is not None:
            status |= (trajectory.profile_type & 0x3) << _PROFILE_TYPE_SHIFT
        self.registers.set_block(self._live_block, (
            int(bool(moving and torque)), status, present_pwm, present_current,
            present_velocity, present_position, round(tv / VELOCITY_UNIT_CPS), round(tp),
            round(self.input_voltage() / VOLTAGE_UNIT_V),
            max(0, min(255, round(self._temperature_c)))))
        self.registers.set(Item.HARDWARE_ERROR_STATUS, self.hardware_error_status)
