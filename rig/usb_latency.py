"""The USB latency timer of a USB serial adapter (FTDI, as in the U2D2), on Linux.

An FTDI adapter holds received bytes for up to its latency timer (16 ms by default)
before passing them to the host, so every reply of a servo arrives up to 16 ms late: a
control loop of one Sync Write and one read per cycle then cannot run much faster than
30 Hz, and the SDK's sync reads time out. Linux shows the timer at
``/sys/bus/usb-serial/devices/<tty>/latency_timer`` (ms); 1 ms is what a rig wants.

:func:`latency_timer_ms` reads it for a device path (``/dev/ttyUSB0`` or a symlink to it,
such as ``/dev/serial/by-id/...``); :func:`check_latency_timer` warns, with the fix, when
it is above :data:`LATENCY_TIMER_MAX_MS`. Neither says anything for a device that is not
a USB serial one (a pty, an emulated bus's ``PortHandler``) or off Linux.
"""
from __future__ import annotations

import logging
import os
import sys
from pathlib import Path

log = logging.getLogger(__name__)

__all__ = ["LATENCY_TIMER_MAX_MS", "USB_SERIAL_SYSFS", "check_latency_timer",
           "latency_fix", "latency_timer_ms"]

#: Where Linux lists USB serial devices.
USB_SERIAL_SYSFS = Path("/sys/bus/usb-serial/devices")
#: A latency timer above this (ms) is warned about.
LATENCY_TIMER_MAX_MS = 1


def latency_timer_ms(device: str, sysfs: Path | str = USB_SERIAL_SYSFS) -> int | None:
    """The latency timer (ms) of the USB serial device at ``device``, or None.

    Parameters
    ----------
    device : str
        A device path (``/dev/ttyUSB0``; symlinks are resolved).
    sysfs : path
        The USB serial devices' folder (:data:`USB_SERIAL_SYSFS`; a test gives a fake one).

    Returns
    -------
    int or None
        None off Linux, for a device that is not a USB serial one, or an unreadable file.
    """
    if not sys.platform.startswith("linux"):
        return None
    tty = os.path.basename(os.path.realpath(device))
    path = Path(sysfs) / tty / "latency_timer"
    try:
        return int(path.read_text().strip())
    except (OSError, ValueError):
        return None


def latency_fix(tty: str) -> str:
    """How to set ``tty``'s latency timer to 1 ms, now and for good (text for a log)."""
    return (f"set it to 1 ms: echo 1 | sudo tee {USB_SERIAL_SYSFS}/{tty}/latency_timer "
            "(until unplugged), or for good a udev rule, e.g. in "
            "/etc/udev/rules.d/99-dynamixel-latency.rules: "
            'ACTION=="add", SUBSYSTEM=="usb-serial", DRIVER=="ftdi_sio", '
            'ATTR{latency_timer}="1" (then: sudo udevadm control --reload-rules and '
            "replug the adapter)")


def check_latency_timer(device: str, sysfs: Path | str = USB_SERIAL_SYSFS) -> int | None:
    """:func:`latency_timer_ms`, with a warning (and the fix) when above 1 ms.

    Returns
    -------
    int or None
        The latency timer (ms), None when there is none to read.
    """
    ms = latency_timer_ms(device, sysfs)
    if ms is not None and ms > LATENCY_TIMER_MAX_MS:
        tty = os.path.basename(os.path.realpath(device))
        log.warning("%s: USB latency timer is %d ms: every reply from the servos waits up "
                    "to that long in the adapter, which caps the control rate; %s",
                    device, ms, latency_fix(tty))
    elif ms is not None:
        log.info("%s: USB latency timer %d ms", device, ms)
    return ms
