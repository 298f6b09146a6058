"""The plant contract: what the emulated servos' shafts act against.

A plant turns shaft motion into load torque. :class:`firmware_sim.bus.SimBus` runs it on
its own thread and the wall clock, beside the serial server, so the bus answers in wire
time however slow a plant step is; :class:`firmware_sim.lockstep.LockstepBus` runs it
in line on its virtual clock, at ``k * period_s`` exactly (a slow step takes no virtual
time). Both do the exchange of :class:`firmware_sim.bus_core.BusCore`.

Contract
--------
Every ``period_s`` seconds of bus time (wall time on SimBus, virtual on LockstepBus) the bus

1. takes the bus lock, advances every servo to the current time ``t`` and copies each
   servo's shaft state, then releases the lock;
2. calls ``plant.load_torque(servo_id, shaft_angle_rad, shaft_velocity_rad_s, t)`` once per
   servo (lock *not* held) and
3. calls ``plant.step(t)`` once (lock not held; may be slow: the bus keeps answering);
4. takes the lock again and hands each servo the torque it got in step 2.

Units and signs: ``t`` is seconds since the bus started (monotonic); the shaft angle is the
physical output-shaft angle in radians, continuous over turns and unaffected by reboots,
Drive Mode reverse or Homing Offset (0 where the encoder counted 0 at power-up, positive in
the direction of increasing raw encoder count); the velocity is in rad/s in the same sense;
the returned torque is in N·m that the load applies *to the shaft*, positive in the
positive-angle sense. A winch whose thread pulls the spool towards unreeling returns a torque
of sign opposite to reeling in.

In its own process (:class:`firmware_sim.plant_process.ProcessPlant`, ``SimBus(...,
plant_process=True)``, what ``stringfold sim-bus --plan`` does for the CPU-heavy winch
plant) the same calls run in a forked child, in the same order; the bus hands over the
states without waiting and uses the torques of the child's latest answer (those of an
earlier period when the child is late). The no-load and constant-load plants below are
cheap and stay in process.

``load_torque`` must be quick (return what the last ``step`` solved, at most
interpolated); ``step`` does the expensive work. Both are called from one thread only
(SimBus's plant thread, or the lockstep client's), so a plant needs no locking of its own against the bus. ``faults`` is set by the bus
to its :class:`firmware_sim.faults.FaultSchedule` (or None): a plant asks it
``faults.plant_faults(servo_id, t)`` for the :class:`firmware_sim.faults.PlantFault`
conditions active now (a broken thread, a snag) and implements their effect.

The servo side (:mod:`firmware_sim.motor_model`): the load torque sets Present Current
(``torque / Kt``, Kt from :data:`firmware_sim.control_table.MOTORS`; no load reads 0 mA, the
model has no friction current; a plant in physical units, as the winch plant's threads in
newtons of the sheet's material, so gives a real servo's current), a servo cannot drive
against a load above the torque its current limit allows (it stalls and lags its
trajectory), and a sustained excess trips Overload (see
:data:`firmware_sim.motor_model.OVERLOAD_TRIP_S`).
"""
from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # pragma: no cover
    from .faults import FaultSchedule

log = logging.getLogger(__name__)


class Plant:
    """Base class of plants (see the module docstring for the contract).

    Attributes
    ----------
    period_s : float
        Bus-time interval between plant updates (s; default 5 ms).
    faults : FaultSchedule or None
        The bus's fault schedule, set by the bus before the plant thread starts.
    """

    period_s: float = 0.005

    def __init__(self) -> None:
        self.faults: FaultSchedule | None = None

    def load_torque(self, servo_id: int, shaft_angle_rad: float,
                    shaft_velocity_rad_s: float, t: float) -> float:
        """Load torque on servo ``servo_id``'s shaft in N·m (positive: positive-angle sense).

        Parameters
        ----------
        servo_id : int
            ID the servo had when the bus was built (stable even if the ID register is
            rewritten later).
        shaft_angle_rad : float
            Physical shaft angle, continuous over turns.
        shaft_velocity_rad_s : float
            Shaft angular velocity.
        t : float
            Plant time in seconds since the bus started.
        """
        raise NotImplementedError

    def step(self, t: float) -> None:
        """Advance the plant's own state to time ``t`` (seconds); may be slow."""

    def close(self) -> None:
        """Release resources when the bus stops."""


class NoLoadPlant(Plant):
    """A shaft with nothing attached: zero torque always (pure bus tests)."""

    def load_torque(self, servo_id: int, shaft_angle_rad: float,
                    shaft_velocity_rad_s: float, t: float) -> float:
        return 0.0


class ConstantLoadPlant(Plant):
    """A constant torque per servo, e.g. a hanging weight on a spool.

    Honours the :attr:`~firmware_sim.faults.PlantFault.BROKEN_THREAD` fault (torque drops
    to zero); a snag has no meaning for a constant load and is ignored.

    Parameters
    ----------
    torques_nm : mapping of int to float
        Torque on each servo's shaft in N·m (servos not named: zero).
    """

    def __init__(self, torques_nm: Mapping[int, float]) -> None:
        super().__init__()
        self.torques_nm = dict(torques_nm)

    def load_torque(self, servo_id: int, shaft_angle_rad: float,
                    shaft_velocity_rad_s: float, t: float) -> float:
        if self.faults is not None:
            from .faults import PlantFault
            if PlantFault.BROKEN_THREAD in self.faults.plant_faults(servo_id, t):
                return 0.0
        return float(self.torques_nm.get(servo_id, 0.0))
