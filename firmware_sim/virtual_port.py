"""A ``dynamixel_sdk.PortHandler`` on the lockstep bus's virtual wire and clock.

:class:`VirtualPortHandler` overrides every method of ``dynamixel_sdk.PortHandler``
that touches the serial port or the time, so the SDK's own packet code (``txRxPacket``,
``rxPacket``, ``broadcastPing``, the group sync/bulk reads and writes) runs unchanged on
a :class:`~firmware_sim.lockstep.LockstepBus`:

- ``writePort`` hands the bytes to the bus at the port's line speed;
- ``readPort`` / ``getBytesAvailable`` return the reply bytes arrived by the virtual now,
  and when none has they move the clock forward (to the next byte, never past the packet
  timeout; to the timeout when nothing is coming), so the SDK's busy-poll loop makes
  progress without sleeping and its timeouts fall where they would on a real line;
- ``getCurrentTime`` (ms, as the SDK counts) reads the virtual clock, and the timeout
  methods are the SDK's formulas on it;
- ``setBaudRate`` / ``setupPort`` set the line speed (the SDK's list of speeds); a servo
  set to another speed stays silent.
"""
from __future__ import annotations

import logging
from typing import TYPE_CHECKING

from dynamixel_sdk import PortHandler
from dynamixel_sdk.port_handler import LATENCY_TIMER

if TYPE_CHECKING:  # pragma: no cover
    from .lockstep import LockstepBus

log = logging.getLogger(__name__)

__all__ = ["TIMEOUT_MARGIN_S", "VirtualPortHandler"]

#: How far past a packet timeout the clock is moved so the SDK sees it expired (s).
TIMEOUT_MARGIN_S = 1e-6


class VirtualPortHandler(PortHandler):
    """The client's end of a :class:`~firmware_sim.lockstep.LockstepBus`.

    Parameters
    ----------
    bus : LockstepBus
    port_name : str
        What ``getPortName`` answers (no device is opened).

    Notes
    -----
    As the SDK's own, times are in milliseconds: ``getCurrentTime`` is the bus clock's
    seconds x 1000, ``packet_timeout`` and ``packet_start_time`` are ms.
    """

    def __init__(self, bus: LockstepBus, port_name: str = "lockstep") -> None:
        super().__init__(port_name)
        self.bus = bus

    # ------------------------------------------------------------------ the port

    def openPort(self) -> bool:
        """Open at the current speed (the SDK's default, 1 Mbps, until set)."""
        return self.setBaudRate(self.baudrate)

    def closePort(self) -> None:
        """Close; bytes arrived meanwhile are dropped when it is opened again."""
        self.is_open = False

    def clearPort(self) -> None:
        """Drop the reply bytes arrived by now (later ones still come)."""
        self.bus.discard_arrived()

    def setBaudRate(self, baudrate: int) -> bool:
        """Set the line speed (bits/s); False for a speed the SDK does not know."""
        if self.getCFlagBaud(baudrate) <= 0:
            return False
        self.baudrate = baudrate
        return self.setupPort(baudrate)

    def getBaudRate(self) -> int:
        """The line speed (bits/s)."""
        return self.baudrate

    def setupPort(self, cflag_baud: int) -> bool:
        """Open the virtual line at :attr:`baudrate`, its input flushed."""
        self.is_open = True
        self.bus.discard_arrived()
        self.tx_time_per_byte = (1000.0 / self.baudrate) * 10.0
        return True

    # ------------------------------------------------------------------ bytes

    def getBytesAvailable(self) -> int:
        """Reply bytes arrived by now; if none, the clock first moves towards the next."""
        if not self.is_open:
            return 0
        n = self.bus.arrived()
        if n == 0:
            self.bus.wait_for_bytes(1, self.deadline_s())
            n = self.bus.arrived()
        return n

    def readPort(self, length: int) -> bytes:
        """Up to ``length`` reply bytes; if none has arrived, the clock first moves on."""
        if not self.is_open:
            return b""
        data = self.bus.take(length)
        if not data:
            self.bus.wait_for_bytes(length, self.deadline_s())
            data = self.bus.take(length)
        return data

    def writePort(self, packet) -> int:
        """Put ``packet`` (bytes or ints) on the line; the bytes taken (0 when closed)."""
        if not self.is_open:
            return 0
        return self.bus.send(bytes(packet), self.baudrate)

    # ------------------------------------------------------------------ time (ms)

    def setPacketTimeout(self, packet_length: int) -> None:
        """The SDK's timeout for a reply of ``packet_length`` bytes, from now."""
        self.packet_start_time = self.getCurrentTime()
        self.packet_timeout = (self.tx_time_per_byte * packet_length) + (LATENCY_TIMER * 2.0) + 2.0

    def setPacketTimeoutMillis(self, msec: float) -> None:
        """A timeout of ``msec`` ms from now."""
        self.packet_start_time = self.getCurrentTime()
        self.packet_timeout = msec

    def isPacketTimeout(self) -> bool:
        """Whether the timeout has passed (it is then cleared, as the SDK does)."""
        if self.getTimeSinceStart() > self.packet_timeout:
            self.packet_timeout = 0
            return True
        return False

    def getCurrentTime(self) -> float:
        """The bus clock in ms."""
        return self.bus.clock.now() * 1000.0

    def getTimeSinceStart(self) -> float:
        """Ms since the timeout was set."""
        return self.getCurrentTime() - self.packet_start_time

    def deadline_s(self) -> float | None:
        """When the pending timeout expires on the bus clock (s, just past), or None."""
        if not self.packet_timeout:
            return None
        return (self.packet_start_time + self.packet_timeout) / 1000.0 + TIMEOUT_MARGIN_S
