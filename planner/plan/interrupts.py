"""Ctrl-C during a plan: stop the worker processes at once instead of waiting for them.

A :class:`concurrent.futures.ProcessPoolExecutor` that a ``KeyboardInterrupt`` leaves
waits, on its way out, for the jobs already running (a validation takes tens of seconds).
:func:`workers_stopped_on_interrupt` installs a SIGINT handler for its block that first
terminates the worker processes started within it (SIGTERM, then SIGKILL after a grace
period), so the pool sees them gone, fails its pending jobs and shuts down at once, and then
raises ``KeyboardInterrupt`` as Python's own handler does. Forked workers inherit the
handler and ignore SIGINT (a Ctrl-C at a terminal reaches the whole process group): their
parent ends them, and none prints a traceback.
"""
from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import signal
import threading

log = logging.getLogger(__name__)

__all__ = ["stop_workers", "workers_stopped_on_interrupt"]

#: seconds a worker has to end after SIGTERM before it is killed
GRACE_S = 0.5


def stop_workers(spared: set[int] = frozenset()) -> int:
    """Terminate this process's multiprocessing children except ``spared`` (pids); returns
    how many were stopped."""
    children = [p for p in multiprocessing.active_children() if p.pid not in spared]
    for p in children:
        p.terminate()
    for p in children:
        p.join(GRACE_S)
        if p.is_alive():
            p.kill()
            p.join(GRACE_S)
    if children:
        log.info("interrupted: stopped %d worker process(es)", len(children))
    return len(children)


@contextlib.contextmanager
def workers_stopped_on_interrupt():
    """Within the block, Ctrl-C (SIGINT) stops the worker processes started in it, then
    raises ``KeyboardInterrupt``.

    Only in the main thread and while SIGINT has Python's default handler; otherwise (a
    host application's own handler, a worker thread) the block runs as it is.
    """
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGINT) is not signal.default_int_handler):
        yield
        return
    owner = os.getpid()
    spared = {p.pid for p in multiprocessing.active_children()}

    def on_interrupt(signum, frame):
        if os.getpid() != owner:  # a forked worker: its parent stops it
            return
        stop_workers(spared)
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, on_interrupt)
    try:
        yield
    except KeyboardInterrupt:  # raised some other way (another handler, a test)
        stop_workers(spared)
        raise
    finally:
        if os.getpid() == owner:
            signal.signal(signal.SIGINT, signal.default_int_handler)
