"""Run a sweep's tasks on ``dask.distributed`` and store each result as it arrives.

:func:`run_sweep` takes the tasks of a spec that are not done yet (:meth:`.SweepStore.todo`);
when there are none it returns at once and starts no cluster. Otherwise it connects to the
scheduler at ``scheduler`` or starts a ``LocalCluster`` of one single-threaded worker process
per core (``workers`` to size it), submits one Dask task per plan (key
``stringfold-plan-KEY``) and, as each finishes, writes its plan folder and its row (the
client is the only writer of the sweep's folder). A task that raises, or whose worker dies,
is a ``failed`` row with the message; the sweep goes on. Ctrl-C (``KeyboardInterrupt``)
cancels what is left, puts ``running`` rows back to ``pending``, closes the cluster and
raises again: the store then holds exactly the tasks that finished.

Every row records the :func:`.task.code_fingerprint` of the worker that planned it; a worker
whose code differs from the planner files beside the client (it started before they were
edited, or is another install) is named in a warning, once, since the task key holds only
the stringfold version.

Workers announce a task's start with a Dask event (topic :data:`EVENT_TOPIC`), which marks
its row ``running`` and counts it as running in the progress.
"""
from __future__ import annotations

import logging
import os
import queue
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import EXIT_BAD_INPUT, StringfoldError

log = logging.getLogger(__name__)

__all__ = ["EVENT_TOPIC", "DaskUnavailable", "SweepResult", "default_workers", "run_sweep"]

EVENT_TOPIC = "stringfold-sweep"


class DaskUnavailable(StringfoldError):
    """``dask.distributed`` is not installed (the ``sweep`` extra): a setup problem, exit 2."""

    exit_code = EXIT_BAD_INPUT


@dataclass
class SweepResult:
    """What a call of :func:`run_sweep` did.

    Attributes
    ----------
    tasks : int
        Tasks of the spec.
    skipped : int
        Tasks already done (or failed, without ``retry_failed``), not run again.
    submitted, done, failed : int
        Tasks sent to the cluster, and of them those that finished done / failed.
    seconds : float
        Wall time of the call.
    scheduler, dashboard : str or None
        The scheduler's address and the dashboard's link (None when nothing ran).
    workers : int
        Worker threads when the tasks were submitted.
    failures : list of (key, error)
    """

    tasks: int = 0
    skipped: int = 0
    submitted: int = 0
    done: int = 0
    failed: int = 0
    seconds: float = 0.0
    scheduler: str | None = None
    dashboard: str | None = None
    workers: int = 0
    failures: list = field(default_factory=list)


def default_workers() -> int:
    """Cores this process may run on (the LocalCluster's workers by default)."""
    try:
        return len(os.sched_getaffinity(0)) or 1
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _dask_task(key: str, pattern: str, argv: list, pattern_bytes: bytes | None) -> dict:
    """The function a worker runs: announce the start, then :func:`.task.run_plan_task`."""
    from .task import run_plan_task

    try:
        from distributed import get_worker

        w = get_worker()
        w.log_event(EVENT_TOPIC, {"key": key, "started": time.time(), "worker": str(w.address)})
    except Exception:  # not on a worker (or an old scheduler): no start event, no harm
        pass
    return run_plan_task(key, pattern, argv, pattern_bytes)


def _connect(scheduler: str | None, workers: int | None, log_level: int):
    try:
        from distributed import Client, LocalCluster
    except ImportError as exc:
        raise DaskUnavailable(
            f"stringfold sweep needs dask.distributed ({exc}): pip install 'stringfold[sweep]'"
        ) from None
    if scheduler:
        try:
            client = Client(scheduler, timeout="30s")
        except OSError as exc:
            raise DaskUnavailable(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
        return client, None
    n = workers or default_workers()
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address=":8787", silence_logs=log_level)
    try:
        client = Client(cluster)
    except BaseException:
        cluster.close()
        raise
    return client, cluster


def _failure(exc: BaseException, what: str) -> dict:
    return {"ok": False, "error": f"{what}: {type(exc).__name__}: {exc}",
            "traceback": "".join(traceback.format_exception(type(exc), exc, exc.__traceback__)),
            "finished": time.time()}


def run_sweep(spec, store, *, scheduler: str | None = None, workers: int | None = None,
              retry_failed: bool = False, on_event=None,
              dask_log_level: int = logging.ERROR) -> SweepResult:
    """Plan the spec's tasks that are not done, on Dask, storing each as it arrives.

    Parameters
    ----------
    spec : SweepSpec
    store : SweepStore
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``); default: a LocalCluster.
    workers : int, optional
        The LocalCluster's worker processes (default :func:`default_workers`).
    retry_failed : bool
        Run the tasks of ``failed`` rows again.
    dask_log_level : int
        Level of the LocalCluster's Dask loggers, in this process and its workers.
    on_event : callable, optional
        ``on_event(kind, info)`` for the command's output: ``"cluster"`` (``scheduler``,
        ``dashboard``, ``workers``, ``local``), ``"submitted"`` (``total``), ``"running"``
        (``key``), ``"result"`` (``key``, ``status``, ``error``, ``seconds``).

    Returns
    -------
    SweepResult

    Raises
    ------
    DaskUnavailable
        Dask is not installed, or the scheduler cannot be reached.
    KeyboardInterrupt
        After a clean stop (see the module docstring).
    """
    t0 = time.perf_counter()
    emit = on_event or (lambda kind, info: None)
    store.sync(spec.tasks)
    todo = store.todo(spec.tasks, retry_failed=retry_failed)
    result = SweepResult(tasks=len(spec.tasks), skipped=len(spec.tasks) - len(todo))
    if not todo:
        result.seconds = time.perf_counter() - t0
        return result
    store.set_meta(spec_path=str(Path(spec.path).resolve()), spec_text=spec.text,
                   last_start=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
    client, cluster = _connect(scheduler, workers, dask_log_level)
    by_future = {}
    try:
        from distributed import as_completed

        result.scheduler = client.scheduler.address
        result.dashboard = client.dashboard_link if cluster is not None else _dashboard(client)
        result.workers = sum(client.nthreads().values())
        emit("cluster", {"scheduler": result.scheduler, "dashboard": result.dashboard,
                         "workers": result.workers, "local": cluster is not None})
        started = queue.SimpleQueue()
        client.subscribe_topic(EVENT_TOPIC, lambda event: started.put(event[1]))
        by_key = {t.key: t for t in todo}
        from .task import current_code_fingerprint

        code = current_code_fingerprint()
        store.set_meta(code_fingerprint=code)
        warned = set()
        for t in todo:
            data = None if t.is_builtin else Path(t.pattern).read_bytes()
            fut = client.submit(_dask_task, t.key, t.pattern, list(t.argv), data,
                                key=f"stringfold-plan-{t.key}", retries=0)
            by_future[fut] = t
        store.mark_submitted(by_key)
        result.submitted = len(todo)
        emit("submitted", {"total": len(todo)})
        ac = as_completed(list(by_future))
        remaining = set(by_future)
        finished = set()  # keys whose result is stored (a late start event must not undo it)
        while remaining:
            while True:  # start events, in the order they came
                try:
                    msg = started.get_nowait()
                except queue.Empty:
                    break
                key = msg.get("key") if isinstance(msg, dict) else None
                if key in by_key and key not in finished:
                    store.mark_running(key, msg.get("worker"), msg.get("started"))
                    emit("running", {"key": key})
            batch = ac.next_batch(block=False)
            if not batch:
                time.sleep(0.2)
                continue
            for fut in batch:
                t = by_future[fut]
                remaining.discard(fut)
                finished.add(t.key)
                if fut.status == "finished":
                    res = fut.result()
                elif fut.status == "error":
                    res = _failure(fut.exception(), "the task's worker failed")
                else:
                    res = {"ok": False, "error": f"the cluster dropped the task ({fut.status})",
                           "finished": time.time()}
                worker_code = res.get("code")
                if worker_code and worker_code != code and res.get("worker") not in warned:
                    warned.add(res.get("worker"))
                    log.warning("worker %s planned with other planner code (fingerprint %s) "
                                "than the files here (%s): it started before they were edited, "
                                "or is another install; restart the workers for plans of this "
                                "code (each row records its code_fingerprint)",
                                res.get("worker"), worker_code, code)
                status = store.record(t, res)
                fut.release()
                if status == "done":
                    result.done += 1
                else:
                    result.failed += 1
                    result.failures.append((t.key, res.get("error")))
                emit("result", {"key": t.key, "status": status, "error": res.get("error"),
                                "seconds": res.get("seconds")})
    finally:
        left = [f for f in by_future if not f.done()]
        if left:
            try:
                client.cancel(left)
            except Exception as exc:  # the cluster may already be gone
                log.debug("cancel: %s", exc)
        n = store.reset_running()
        if n:
            log.info("%d running task(s) put back to pending", n)
        store.set_meta(last_end=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
        try:
            client.close()
        finally:
            if cluster is not None:
                cluster.close()
    result.seconds = time.perf_counter() - t0
    return result


def _dashboard(client) -> str | None:
    try:
        return client.dashboard_link
    except Exception:
        return None
