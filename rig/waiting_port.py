"""The SDK's ``PortHandler`` on a device path, waiting for bytes instead of polling.

:func:`waiting_port_handler` makes the ``PortHandler`` a :class:`~rig.motors_bus.MotorsBus`
opens on a device path. The SDK's packet code (``PacketHandler``, the group classes)
runs unchanged on it; only its byte I/O differs from the SDK's own:

- ``readPort`` waits in ``select`` until a byte arrives or the SDK's packet timeout is
  due, then reads what arrived (at most what was asked) from the port's descriptor:
  ``rxPacket`` polls ``readPort`` until its timeout, and a process that spins is the
  first a busy host's scheduler preempts (round trips of 1.4 ms took 5-12 ms at the 90th
  percentile); one that sleeps is woken when its reply arrives;
- ``readPort`` and ``writePort`` use the descriptor pyserial opened (non-blocking) with
  one ``os.read`` / ``os.write`` each, where pyserial's ``read`` and ``write`` cost two
  more ``select`` calls and their Python around every call (a control cycle makes a
  write, a write and two reads).

The port's failures are the ones pyserial raises: ``OSError`` (EIO when the adapter is
unplugged or the emulated bus killed), and ``serial.SerialException`` for a device that
reports bytes and reads none (:data:`~rig.motors_bus.PORT_FAILURES`).
"""
from __future__ import annotations

import logging
import os
import select

log = logging.getLogger(__name__)

__all__ = ["waiting_port_handler"]


def waiting_port_handler(sdk, path: str):
    """The SDK's ``PortHandler`` on ``path`` with the waiting byte I/O (module docstring).

    Parameters
    ----------
    sdk : module
        ``dynamixel_sdk``.
    path : str
        The device (``/dev/ttyUSB0``, a pty).
    """

    class WaitingPortHandler(sdk.PortHandler):
        def readPort(self, length):  # noqa: N802 (the SDK's name)
            fd = getattr(self.ser, "fd", None)
            if fd is None:
                return super().readPort(length)
            left_s = (self.packet_timeout - self.getTimeSinceStart()) / 1000.0
            if not select.select([fd], [], [], max(left_s, 0.0))[0]:
                return b""
            try:
                data = os.read(fd, length)
            except BlockingIOError:  # taken by another reader meanwhile
                return b""
            if not data:
                import serial

                raise serial.SerialException(
                    f"{path}: device reports readiness to read but returned no data "
                    "(device disconnected or multiple access on port?)")
            return data

        def writePort(self, packet):  # noqa: N802 (the SDK's name)
            fd = getattr(self.ser, "fd", None)
            if fd is None:
                return super().writePort(packet)
            view = memoryview(bytes(packet))
            total = len(view)
            while view:
                try:
                    n = os.write(fd, view)
                except BlockingIOError:  # the output buffer is full: wait, as pyserial does
                    select.select([], [fd], [], None)
                    continue
                view = view[n:]
            return total

    return WaitingPortHandler(path)
