"""One worker thread beside the Gauss-Newton iterations.

The contact queries of a step (the barrier's pair search, the penetration test of a trial
state) do not depend on the sheet's Gauss-Newton system, and numpy and SciPy's k-d trees
release the interpreter lock in their loops, so they can run on the second core while
the main thread assembles the system or evaluates the trial's energy. The results are
the same as one after the other (no value is shared between the two but the read-only
state), so motions stay bit-identical.

``STRINGFOLD_BACKGROUND=0`` runs the jobs in the calling thread. A forked child (the
plan's side process) starts a worker of its own: the parent's does not exist there.

The two cores are then taken: by this worker and the main thread, and by PARDISO's two
threads while it factors. numpy's OpenBLAS would start threads of its own for the larger
products and keep them spinning after each (its threads wait busily), slowing the
factorisation beside them; :func:`sequential_blas` keeps it on the calling thread while
a motion runs (wavy pleats at 5146 faces: PARDISO's factorisation in the motion took
46-50 ms with OpenBLAS's threads, 25-37 ms without, in runs alternated side by side).
"""
from __future__ import annotations

import contextlib
import os
import threading
from concurrent.futures import Future, ThreadPoolExecutor

__all__ = ["enabled", "sequential_blas", "submit"]

_pool: ThreadPoolExecutor | None = None
_lock = threading.Lock()


def enabled() -> bool:
    """Whether jobs run in the worker thread (not with ``STRINGFOLD_BACKGROUND=0`` or on
    one core)."""
    return os.environ.get("STRINGFOLD_BACKGROUND", "1") != "0" and (os.cpu_count() or 1) > 1


def _forget_pool() -> None:
    global _pool, _lock
    _pool = None
    _lock = threading.Lock()


os.register_at_fork(after_in_child=_forget_pool)


def submit(fn, *args) -> Future:
    """``fn(*args)`` in the worker thread (or at once, in this one, when not
    :func:`enabled`); its result or exception through the returned future."""
    global _pool
    if not enabled():
        done: Future = Future()
        try:
            done.set_result(fn(*args))
        except BaseException as exc:  # handed over like the worker's
            done.set_exception(exc)
        return done
    with _lock:
        if _pool is None:
            _pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="stringfold-contact")
        return _pool.submit(fn, *args)


def sequential_blas():
    """A context in which numpy's OpenBLAS runs on the calling thread alone (threadpoolctl;
    a no-op where it is missing or numpy uses another BLAS). MKL, PARDISO's, keeps its
    threads."""
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:  # pragma: no cover - a dependency
        return contextlib.nullcontext()
    return ThreadpoolController().select(internal_api="openblas").limit(limits=1)
