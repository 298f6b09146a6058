"""The pseudo-terminal a bus serves on: the pty pair, the client's line speed, the device
link, and reply bytes written at wire pace.

- :func:`open_pty`: a pty pair whose slave side the bus keeps open in raw mode, so the
  client may close and reopen the device (dynamixel-sdk does on every ``setBaudRate``)
  without the master seeing a hang-up.
- :func:`line_speed`: the speed the client set, read from the pty (``tcgetattr`` on the
  master sees the slave's termios; custom rates through ``TCGETS2``).
- :func:`make_link` / :func:`remove_link`: the optional symlink to the device.
- :func:`write_paced`: reply bytes released no earlier than they would have arrived at
  :data:`BITS_PER_BYTE` bits per byte, in slices of a few milliseconds of wire time.
"""
from __future__ import annotations

import fcntl
import logging
import os
import select
import struct
import termios
import time
import tty
from collections.abc import Sequence
from pathlib import Path

from stringfold.planner import InputError

from .protocol import BITS_PER_BYTE

log = logging.getLogger(__name__)

__all__ = ["BITS_PER_BYTE", "DeviceLinkError", "SPIN_OWN_PROCESS_S", "SPIN_S", "line_speed",
           "make_link", "open_pty", "remove_link", "wait_until", "write_paced"]

#: Longest piece of a reply written at once (s of wire time); each piece is released when
#: its last byte would have arrived.
_SLICE_S = 0.004
#: Waits shorter than this (s) spin (keeping the interpreter lock) instead of sleeping: an
#: in-process client that busy-polls (dynamixel_sdk does) would otherwise hold the lock
#: for a whole switch interval (5 ms) each time the bus thread gives it up.
_SPIN_S = SPIN_S = 0.002
#: What a bus in its own process spins (s): sleeping frees the core for the client, and a
#: thread at real-time priority that spun through every reply (most of a core at a few
#: hundred round trips a second) ran into the kernel's real-time throttling (95 % of each
#: second: replies held back by tens of ms); its wake-up from a sleep is within tens of us.
SPIN_OWN_PROCESS_S = 0.0002

_SPEEDS = {getattr(termios, n): int(n[1:]) for n in dir(termios)
           if n.startswith("B") and n[1:].isdigit()}
_BOTHER = getattr(termios, "BOTHER", 0o010000)
_TCGETS2 = 0x802C542A  # Linux x86/ARM: _IOR('T', 0x2A, struct termios2)


class DeviceLinkError(InputError, FileExistsError):
    """The ``link`` path exists and is not a symlink (it is not overwritten)."""


def open_pty() -> tuple[int, int, str]:
    """A pty pair: (master fd, non-blocking; slave fd, raw; the slave's device path)."""
    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    return master, slave, os.ttyname(slave)


def line_speed(fd: int) -> int | None:
    """Line speed (bits/s) the client set on the pty, or None if unknown."""
    try:
        attrs = termios.tcgetattr(fd)
    except termios.error:
        return None
    speed = attrs[4]
    if speed in _SPEEDS:
        return _SPEEDS[speed]
    if speed == _BOTHER:  # custom rate set through TCSETS2 (pyserial does for odd rates)
        try:
            buf = fcntl.ioctl(fd, _TCGETS2, bytes(44))
            return struct.unpack("IIIIB19sII", buf)[6]
        except OSError:
            return None
    return None


def make_link(link: Path, device_path: str) -> None:
    """Make ``link`` a symlink to ``device_path``, replacing a symlink already there.

    Raises
    ------
    DeviceLinkError
        ``link`` exists and is not a symlink (an InputError and a FileExistsError).
    """
    if link.is_symlink():
        link.unlink()
    elif link.exists():
        raise DeviceLinkError(f"--link {link}: exists and is not a symlink; "
                              "refusing to overwrite it")
    link.symlink_to(device_path)
    log.info("linked %s -> %s", link, device_path)


def remove_link(link: Path | None, device_path: str | None) -> None:
    """Remove ``link`` if it is still a symlink to ``device_path``."""
    if link is not None and link.is_symlink():
        try:
            if os.readlink(link) == device_path:
                link.unlink()
        except OSError as exc:
            log.warning("could not remove %s: %s", link, exc)


def wait_until(deadline: float, spin_s: float = _SPIN_S) -> None:
    """Return at ``deadline`` (``time.monotonic`` s): sleep, then spin the last ``spin_s``
    (at most; s)."""
    rem = deadline - time.monotonic()
    if rem > spin_s:
        time.sleep(rem - spin_s / 2)
    while time.monotonic() < deadline:
        pass


def write_paced(fd: int, schedule: Sequence[tuple[float, bytes]], byte_s: float,
                spin_s: float = _SPIN_S) -> int:
    """Write replies at wire pace.

    Parameters
    ----------
    fd : int
        The pty master.
    schedule : sequence of (float, bytes)
        Each reply's first byte time (``time.monotonic`` s) and its bytes.
    byte_s : float
        Wire time of one byte (s).
    spin_s : float
        Waits up to this long (s) spin instead of sleeping (:data:`SPIN_S`, for a client in
        the same interpreter; a bus in its own process sleeps all but
        :data:`SPIN_OWN_PROCESS_S`).

    Returns
    -------
    int
        Replies written.
    """
    per_slice = max(1, int(_SLICE_S / byte_s))
    for begin, data in schedule:
        for i in range(0, len(data), per_slice):
            chunk = data[i:i + per_slice]
            wait_until(begin + (i + len(chunk)) * byte_s, spin_s)
            _write_all(fd, chunk)
    return len(schedule)


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        try:
            n = os.write(fd, view)
        except BlockingIOError:
            select.select([], [fd], [], 0.01)
            continue
        except OSError as exc:
            log.warning("pty write failed: %s", exc)
            return
        view = view[n:]
