"""Simulated time that advances only when told (the lockstep bus's clock).

:class:`VirtualClock` is a time source in the rig's sense (``now()`` and
``sleep(seconds)``, see ``rig/time_source.py``) whose time is a number the program moves
forward, never the host's clock: a client that waits with :meth:`VirtualClock.sleep`
takes no wall time, and what happens meanwhile on the emulated bus (servo motion, plant
steps, replies on the wire) is computed at exact, repeatable instants however busy the
machine is.

Whatever must happen "while time passes" is the clock's *driver*: a callable
``driver(t)`` that the clock calls with the new time before it shows it (the lockstep bus
runs its plant steps and pending transactions up to ``t`` there). Time never goes back;
advancing to an earlier time does nothing.
"""
from __future__ import annotations

import logging
from collections.abc import Callable

log = logging.getLogger(__name__)

__all__ = ["VirtualClock"]


class VirtualClock:
    """Simulated seconds, advanced only by :meth:`advance_to` and :meth:`sleep`.

    Parameters
    ----------
    start : float
        The time it shows at first (s).
    driver : callable, optional
        ``driver(t)`` is called with every new time ``t`` (s) before :meth:`now` shows
        it, to bring whatever runs on this clock up to ``t``. It must not advance the
        clock itself.

    Examples
    --------
    >>> clock = VirtualClock()
    >>> clock.sleep(0.25); clock.now()
    0.25
    >>> clock.advance_to(0.1); clock.now()   # time does not go back
    0.25
    """

    def __init__(self, start: float = 0.0, driver: Callable[[float], None] | None = None) -> None:
        self._now = float(start)
        self._driver = driver
        self._advancing = False

    def now(self) -> float:
        """The simulated time (s)."""
        return self._now

    def advance_to(self, t: float) -> None:
        """Move the time forward to ``t`` (s); an earlier ``t`` changes nothing.

        Raises
        ------
        RuntimeError
            Called from the driver (a programming error: the driver is what advances).
        """
        t = float(t)
        if t <= self._now:
            return
        if self._advancing:
            raise RuntimeError("the clock's driver must not advance the clock")
        if self._driver is not None:
            self._advancing = True
            try:
                self._driver(t)
            finally:
                self._advancing = False
        self._now = t

    def sleep(self, seconds: float) -> None:
        """Let ``seconds`` (s) of simulated time pass; 0 or less returns at once."""
        if seconds > 0:
            self.advance_to(self._now + float(seconds))

    def __repr__(self) -> str:
        return f"VirtualClock(now={self._now:.6f})"
