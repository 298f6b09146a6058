"""One emulated X-series servo: its registers, its motor and its instructions, on a clock.

:class:`Servo` composes the three trades of a servo and the firmware logic between them:

- :class:`~firmware_sim.register_file.RegisterFile` (:attr:`Servo.registers`): the
  control-table memory and the checks every write passes (Access, Data Length, Data
  Range, Data Limit errors; see :mod:`firmware_sim.register_file`);
- :class:`~firmware_sim.motor_model.MotorModel` (:attr:`Servo.motor_model`): the shaft,
  the trajectory it follows, load, heat, overload and hardware errors, and the live
  registers (see :mod:`firmware_sim.motor_model`);
- :func:`~firmware_sim.instructions.handle_packet`: the Protocol 2.0 instructions (see
  :mod:`firmware_sim.instructions`).

What stays here is what a stored value sets going and the operations the instructions
call: torque on/off, goals, operating-mode changes, the bus watchdog, Reg Write/Action,
Factory Reset, Reboot, the multi-turn Clear, and the hooks the faults use (unplug,
forced temperature and voltage, injected hardware errors).

A servo is a pure state machine driven by two calls, both made by the bus with its lock
held (a servo is not thread-safe by itself):

- :meth:`Servo.respond` handles one parsed instruction packet at time ``t`` and returns the
  :class:`~firmware_sim.instructions.Reply` to put on the wire (or None for silence);
- :meth:`Servo.advance` integrates the motion to time ``t``; the bus calls it before every
  transaction and its plant thread calls it periodically, so motion follows the clock,
  not the requests.

Behaviour choices (the e-manual is not explicit everywhere; these are documented so a
client can rely on them):

- A write with any error changes nothing. Writing Torque Enable = 1 while a shutdown is
  latched is accepted but leaves torque off. Torque on sets Goal Position to the present
  position (no jump); in velocity mode it ramps to Goal Velocity. A new profile takes
  effect with the next goal write. Changing Operating Mode resets the profile and sets
  Goal Current and Goal PWM to their limits.
- Bus watchdog (98, 20 ms units): with torque on, when no instruction packet reached this
  servo for that long, the servo stops where it is (goal position := present position;
  velocity mode decelerates to 0), (98) reads -1 and goal writes are Data Range errors
  until 0 is written to (98).
- Reboot and power-up (unplug/replug): RAM back to defaults, latched errors and a pending
  Reg Write cleared, torque off, and the multi-turn count lost: the present position comes
  back within one turn, at the same angle modulo 4096. The physical shaft (what a plant
  sees) does not move.
- Clear (multi-turn) fails with Result Fail while the servo moves.
"""
from __future__ import annotations

import logging
import math

from .control_table import (
    MOTORS,
    POSITION_MODES,
    RETURN_DELAY_UNIT_S,
    WATCHDOG_UNIT_S,
    Item,
    Model,
    OperatingMode,
)
from .instructions import Reply, handle_packet
from .motor_model import MotorModel
from .protocol import ErrorCode, FactoryResetOption, InstructionPacket, ServoError
from .register_file import PendingWrite, RegisterFile

log = logging.getLogger(__name__)

__all__ = ["Servo"]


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

    Attributes
    ----------
    plant_id : int
        The initial ID: what the plant and the fault schedule call this servo, even after
        a client rewrites the ID register.
    online : bool
        False while unplugged (silent, unpowered).
    """

    def __init__(self, servo_id: int, model: Model = Model.XM430_W350, *,
                 baud_rate: int | None = None, return_delay: int | None = None,
                 t: float = 0.0, initial_position: int = 2048) -> None:
        self._stale_t: float | None = None  # live registers not yet written for this time
        self.model = model
        self.motor = MOTORS[model]
        self.plant_id = servo_id
        self.registers = RegisterFile(model)
        self.table = self.registers.table
        self.mem = self.registers.mem
        self.set(Item.ID, servo_id)
        if baud_rate is not None:
            self.set(Item.BAUD_RATE, baud_rate)
        if return_delay is not None:
            self.set(Item.RETURN_DELAY_TIME, return_delay)
        self.motor_model = MotorModel(self.registers, self.motor, initial_position)
        self._t = t
        self._registered: list[PendingWrite] | None = None
        self._last_packet_t = t
        self.online = True
        self._power_up(t)

    # ------------------------------------------------------------------ registers

    def has(self, item: Item) -> bool:
        """Whether this model has ``item``."""
        return self.registers.has(item)

    def get(self, item: Item) -> int:
        """Value of a register (signed where the register is)."""
        if self._stale_t is not None:
            self._write_live()
        return self.registers.get(item)

    def set(self, item: Item, value: int) -> None:
        """Store a register value with no checks (internal state and tests)."""
        if self._stale_t is not None:
            self._write_live()
        self.registers.set(item, value)

    @property
    def servo_id(self) -> int:
        return self.registers.get(Item.ID)

    @property
    def baud_value(self) -> int:
        return self.registers.get(Item.BAUD_RATE)

    @property
    def return_delay_s(self) -> float:
        return self.registers.get(Item.RETURN_DELAY_TIME) * RETURN_DELAY_UNIT_S

    @property
    def torque_on(self) -> bool:
        return bool(self.registers.get(Item.TORQUE_ENABLE))

    @property
    def hardware_error_status(self) -> int:
        return self.motor_model.hardware_error_status

    def read_bytes(self, address: int, length: int) -> bytes:
        """Control-table bytes as a Read returns them (indirect data resolved).

        Raises
        ------
        ServoError
            Access error past the end of the table, Data Length error for length 0.
        """
        if self._stale_t is not None:
            self._write_live()
        return self.registers.read(address, length)

    # ------------------------------------------------------------------ the shaft

    def present_position_counts(self) -> float:
        """Present position (counts, user frame) as a float."""
        return self.motor_model.present_position_counts()

    def shaft_state(self) -> tuple[float, float]:
        """Physical shaft angle (rad, continuous) and velocity (rad/s) for the plant."""
        return self.motor_model.shaft_state()

    def set_load_torque(self, torque_nm: float) -> None:
        """Load torque on the shaft (N·m, positive in the positive physical sense)."""
        self.motor_model.set_load_torque(torque_nm)  # the live values show it after a step

    # ------------------------------------------------------------------ clock

    def restart_clock(self, t: float = 0.0) -> None:
        """Put the servo's clock (and its watchdog's last packet) at ``t`` s.

        The bus does on start, so its clock and the servos' count from the same moment.
        """
        self._t = t
        self._last_packet_t = t

    def touch(self, t: float) -> None:
        """An instruction packet for this servo arrived at ``t`` (feeds the bus watchdog)."""
        self._last_packet_t = t

    def advance(self, t: float) -> None:
        """Integrate motion, current, temperature, errors and the watchdog up to ``t`` s."""
        if not self.online:
            self._t = max(self._t, t)
            return
        dt = t - self._t
        if dt < 0:
            return
        self.motor_model.step(t, dt)
        self._check_watchdog(t)
        self._t = t
        self._refresh(t)

    def watchdog_deadline(self) -> float:
        """When the bus watchdog expires if no packet comes (s; inf when it is not armed).

        It has expired once the time since the last packet exceeds Bus Watchdog x 20 ms,
        so bringing the servo to a moment after this deadline trips it.
        """
        wd = self.registers.get(Item.BUS_WATCHDOG)
        if not self.online or wd <= 0 or not self.torque_on:
            return math.inf
        return self._last_packet_t + wd * WATCHDOG_UNIT_S

    def _check_watchdog(self, t: float) -> None:
        wd = self.registers.get(Item.BUS_WATCHDOG)
        if wd > 0 and self.torque_on and t - self._last_packet_t > wd * WATCHDOG_UNIT_S:
            log.info("servo %d: bus watchdog expired", self.servo_id)
            self.registers.set(Item.BUS_WATCHDOG, -1)
            if self.registers.get(Item.OPERATING_MODE) == OperatingMode.VELOCITY:
                self.registers.set(Item.GOAL_VELOCITY, 0)
                self.motor_model.plan_goal_velocity(t)
            else:
                self.motor_model.hold(t)
                self._goal_to_present()

    def _refresh(self, t: float) -> None:
        """The live values at ``t`` are due in the control table.

        They are written when something next reads the table (:meth:`get`, :meth:`set`,
        :meth:`read_bytes`), not now: a servo is brought forward several times per
        transaction and read at most once. Every change of the state they show is followed
        by a ``_refresh`` or preceded by :meth:`_write_live`, so what a read sees is what
        writing them at once would have left.
        """
        self._stale_t = t

    def _write_live(self) -> None:
        """Write the live values due since the last :meth:`_refresh` into the table."""
        t, self._stale_t = self._stale_t, None
        regs = self.registers
        self.motor_model.refresh(t)
        regs.set(Item.REGISTERED_INSTRUCTION, int(self._registered is not None))
        regs.set(Item.REALTIME_TICK, int(t * 1000) % 32768)

    # The servo's own reads and writes below go to ``self.registers`` directly: they touch
    # configuration and goals, never the live values, and a ``_refresh`` follows them.

    def _goal_to_present(self) -> None:
        self.registers.set(Item.GOAL_POSITION, round(self.present_position_counts()))

    def _power_up(self, t: float) -> None:
        """RAM defaults, errors cleared, torque off, multi-turn count lost."""
        self.registers.reset_ram()
        self.motor_model.power_up()
        self._registered = None
        self._last_packet_t = t
        self._t = max(self._t, t)
        self._goal_to_present()
        self._refresh(t)

    # ------------------------------------------------------------------ writes

    def write(self, address: int, data: bytes, t: float) -> None:
        """Write as a Write instruction does (all or nothing).

        Raises
        ------
        ServoError
            With the error number the servo answers.
        """
        self.advance(t)
        self._apply(self.registers.check_write(address, bytes(data)), t)
        self._refresh(t)

    def register_write(self, address: int, data: bytes, t: float) -> None:
        """Check a write now and keep it for the next Action (Reg Write).

        Raises
        ------
        ServoError
            With the error number the servo answers; nothing is kept.
        """
        self._registered = self.registers.check_write(address, bytes(data))
        self._refresh(t)

    def action(self, t: float) -> None:
        """Carry out the write kept by Reg Write.

        Raises
        ------
        ServoError
            Instruction error when no write is kept.
        """
        if self._registered is None:
            raise ServoError(ErrorCode.INSTRUCTION, "action without reg write")
        writes, self._registered = self._registered, None
        self._apply(writes, t)
        self._refresh(t)

    def _apply(self, writes: list[PendingWrite], t: float) -> None:
        for w in writes:
            if w.item is None:
                self.registers.store(w)
                continue
            before = self.registers.get(w.item)
            self.registers.store(w)
            self._side_effect(w.item, before, w.value, t)

    def _side_effect(self, item: Item, before: int, value: int, t: float) -> None:
        motor = self.motor_model
        mode = self.registers.get(Item.OPERATING_MODE)
        if item is Item.TORQUE_ENABLE:
            if value and motor.shutdown_latched:
                self.registers.set(Item.TORQUE_ENABLE, 0)  # shut down: only a reboot brings torque back
            elif value and not before:
                self._last_packet_t = t
                motor.hold(t)
                if mode == OperatingMode.VELOCITY:
                    motor.plan_goal_velocity(t)
                else:
                    self._goal_to_present()
            elif not value:
                motor.stop()
        elif item is Item.GOAL_POSITION:
            if self.torque_on and mode in POSITION_MODES:
                motor.plan_goal_position(t)
        elif item is Item.GOAL_VELOCITY:
            if self.torque_on and mode == OperatingMode.VELOCITY:
                motor.plan_goal_velocity(t)
        elif item is Item.OPERATING_MODE and value != before:
            self.registers.set(Item.PROFILE_VELOCITY, 0)
            self.registers.set(Item.PROFILE_ACCELERATION, 0)
            self.registers.reset_goal_limits()
        elif item is Item.BUS_WATCHDOG:
            self._last_packet_t = t

    # ------------------------------------------------------------------ instructions

    def respond(self, packet: InstructionPacket, t: float) -> Reply | None:
        """Handle one instruction packet heard on the bus at time ``t`` (s).

        Returns
        -------
        Reply or None
            What to send (None: this servo stays silent).
        """
        return handle_packet(self, packet, t)

    def factory_reset(self, option: FactoryResetOption, t: float) -> None:
        """Factory values (keeping ID, or ID and baud rate, per ``option``), then power up."""
        log.info("servo %d: factory reset 0x%02x", self.servo_id, option)
        self.registers.load_factory_defaults(
            keep_id=option in (FactoryResetOption.KEEP_ID, FactoryResetOption.KEEP_ID_AND_BAUD),
            keep_baud=option is FactoryResetOption.KEEP_ID_AND_BAUD)
        self._power_up(t)

    def reboot(self, t: float) -> None:
        """Power up again (RAM defaults, errors cleared, torque off)."""
        log.info("servo %d: reboot", self.servo_id)
        self._power_up(t)

    def clear_multi_turn(self, t: float) -> None:
        """Present Position back within one turn (Clear instruction); the goal follows.

        Raises
        ------
        ServoError
            Result Fail while the servo moves.
        """
        if self.get(Item.MOVING):
            raise ServoError(ErrorCode.RESULT_FAIL, "clear while moving")
        self.motor_model.lose_multi_turn_count()
        self._goal_to_present()
        if self.torque_on:
            self.motor_model.hold(t)
        self._refresh(t)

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
            self._write_live_now()
            self.motor_model.stop()

    def force_temperature(self, celsius: float | None) -> None:
        """Override the thermal model (deg C; None: back to the model)."""
        self._write_live_now()
        self.motor_model.force_temperature(celsius)

    def force_input_voltage(self, volts: float | None) -> None:
        """Override the supply voltage the servo sees (V; None: the nominal supply)."""
        self._write_live_now()
        self.motor_model.force_input_voltage(volts)

    def _write_live_now(self) -> None:
        """Write live values still due before a change that no ``_refresh`` follows."""
        if self._stale_t is not None:
            self._write_live()

    def input_voltage(self) -> float:
        """The supply voltage the servo sees (V)."""
        return self.motor_model.input_voltage()

    def inject_hardware_error(self, bits: int, t: float) -> None:
        """Latch hardware error ``bits`` as if detected at ``t`` (until reboot)."""
        self.advance(t)
        self.motor_model.latch(bits)
        self._refresh(t)
