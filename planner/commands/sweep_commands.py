"""``stringfold sweep SPEC.toml -o DIR``: many plans at once on Dask (:mod:`..sweep`)."""
from __future__ import annotations

import logging
import signal
import sys
from pathlib import Path

log = logging.getLogger(__name__)

__all__ = ["cmd_sweep", "register_sweep"]


class _Progress:
    """A tqdm bar over the submitted tasks (done / failed / running), on a terminal."""

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.bar = None
        self.done = self.failed = self.running = 0

    def start(self, total: int):
        from tqdm import tqdm

        self.bar = tqdm(total=total, desc="sweep", unit="plan", file=sys.stderr,
                        disable=self.quiet or None, dynamic_ncols=True)
        self._post()

    def _post(self):
        if self.bar is not None:
            self.bar.set_postfix(done=self.done, failed=self.failed, running=self.running,
                                 refresh=True)

    def running_task(self):
        self.running += 1
        self._post()

    def result(self, status: str):
        self.running = max(0, self.running - 1)
        if status == "done":
            self.done += 1
        else:
            self.failed += 1
        if self.bar is not None:
            self.bar.update(1)
        self._post()

    def write(self, text: str):
        if self.quiet:
            return
        if self.bar is not None:
            self.bar.write(text, file=sys.stderr)
        else:
            print(text, file=sys.stderr)

    def close(self):
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def _write_html(store) -> Path:
    from ..formats.atomic import write_text_atomic
    from ..sweep.report import sweep_html

    return write_text_atomic(store.folder / "sweep.html",
                             sweep_html(store.rows(), f"stringfold sweep: {store.folder.name}",
                                        store.meta()))


def cmd_sweep(args) -> int:
    from ..sweep.runner import run_sweep
    from ..sweep.spec import load_spec
    from ..sweep.store import DB_NAME, SweepStore

    spec = load_spec(args.spec)  # a bad spec fails here, before anything is written
    out = Path(args.output)
    if args.dry_run:
        for t in spec.tasks:
            print(" ".join(t.command(out / t.folder)))
        print(f"{len(spec.tasks)} tasks")
        return 0
    if args.workers is not None and args.workers < 1:
        from ..errors import InputError

        raise InputError(f"--workers must be at least 1, got {args.workers}", "stringfold sweep")
    if args.workers is not None and args.scheduler:
        log.warning("--workers sizes a LocalCluster; with --scheduler the cluster's own "
                    "workers run the tasks")
    progress = _Progress(args.quiet)
    by_key = {t.key: t for t in spec.tasks}
    with SweepStore(out) as store:
        store.sync(spec.tasks)
        before = store.counts([t.key for t in spec.tasks])
        todo = store.todo(spec.tasks, retry_failed=args.retry_failed)
        print(f"sweep: {len(spec.tasks)} tasks from {args.spec}: {before['done']} done, "
              f"{before['failed']} failed, {len(todo)} to run"
              + ("" if args.retry_failed or not before["failed"] else
                 " (--retry-failed runs the failed ones again)"))

        def on_event(kind, info):
            if kind == "cluster":
                if info["local"]:
                    dash = info["dashboard"] or "none"
                    if info["dashboard"] and not _has_bokeh():
                        dash += " (not served: pip install 'bokeh>=3.1' for it)"
                    print(f"dask: local cluster, {info['workers']} workers of 1 thread at "
                          f"{info['scheduler']}; dashboard {dash}", flush=True)
                else:
                    print(f"dask: scheduler {info['scheduler']}, {info['workers']} worker threads"
                          + (f"; dashboard {info['dashboard']}" if info["dashboard"] else ""),
                          flush=True)
            elif kind == "submitted":
                progress.start(info["total"])
            elif kind == "running":
                progress.running_task()
            elif kind == "result":
                progress.result(info["status"])
                if info["status"] != "done":
                    progress.write(f"failed: {by_key[info['key']].folder}: {info['error']}")
                _write_html(store)

        level = _quiet_dask(args.verbose) if todo else logging.ERROR
        old = _sigterm_as_interrupt()
        interrupted = False
        try:
            result = run_sweep(spec, store, scheduler=args.scheduler, workers=args.workers,
                               retry_failed=args.retry_failed, on_event=on_event,
                               dask_log_level=level)
        except KeyboardInterrupt:
            interrupted = True
            raise
        finally:
            progress.close()
            if old is not None:
                signal.signal(signal.SIGTERM, old)
            html = _write_html(store)
            after = store.counts([t.key for t in spec.tasks])
            if interrupted:
                print(f"sweep interrupted: {after['done']} done, {after['failed']} failed, "
                      f"{after['pending']} not run (run the same command again to go on); "
                      f"wrote {out / DB_NAME}, {html}", file=sys.stderr)
    if result.submitted == 0:
        print(f"nothing to run; wrote {out / DB_NAME}, {html} in {result.seconds:.1f} s")
    else:
        print(f"ran {result.submitted} tasks in {result.seconds:.1f} s: {result.done} done, "
              f"{result.failed} failed; all {len(spec.tasks)}: {after['done']} done, "
              f"{after['failed']} failed")
        print(f"wrote {out / DB_NAME}, {html}, {result.done} plan folders under {out / 'plans'}")
    return 0


def _quiet_dask(verbose: int) -> int:
    """Dask's loggers at errors only (``-v`` warnings, ``-vv`` info); returns the level.

    Importing distributed configures its loggers (info, their own handler), so it is
    imported first; a missing Dask is left to the runner to report."""
    level = (logging.ERROR, logging.WARNING, logging.INFO)[min(verbose, 2)]
    try:
        import distributed  # noqa: F401
    except ImportError:
        return level
    for name in ("distributed", "tornado", "bokeh"):
        logging.getLogger(name).setLevel(level)
    return level


def _has_bokeh() -> bool:
    import importlib.util

    return importlib.util.find_spec("bokeh") is not None


def _sigterm_as_interrupt():
    """SIGTERM stops the sweep as Ctrl-C does (the store stays consistent); returns the old
    handler, or None when not in the main thread."""
    def handler(signum, frame):
        raise KeyboardInterrupt

    try:
        return signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread
        return None


def register_sweep(sub) -> None:
    p = sub.add_parser(
        "sweep", help="plan many patterns and option grids at once, on Dask",
        description="Expand SPEC.toml (patterns: files, globs, builtin:NAME?key=A..B; [options] "
                    "and [grid] of 'stringfold plan' options, [[cases]]; paths relative to the "
                    "spec) into plan tasks and run those not done yet on dask.distributed: a "
                    "LocalCluster of one single-threaded worker per core, or --scheduler. Each "
                    "plan is written to DIR/plans/SLUG-KEY/ as 'stringfold plan' writes it "
                    "(with --jobs 1), its row to DIR/sweep.sqlite as it arrives, and "
                    "DIR/sweep.html shows them all (a sortable table, winches against "
                    "Hausdorff). Running it again skips the tasks done (and failed, without "
                    "--retry-failed); Ctrl-C stops it cleanly. Needs the 'sweep' extra: pip "
                    "install 'stringfold[sweep]'.",
        epilog="Exit status: 0 every task ran (whatever the plans' verdicts: failures are rows), "
               "2 a bad spec (file, line and key named), 130 interrupted.",
    )
    p.add_argument("spec", metavar="SPEC.toml", help="the sweep spec (see the README)")
    p.add_argument("-o", "--output", required=True, metavar="DIR",
                   help="the sweep's folder (sweep.sqlite, sweep.html, plans/)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="a running Dask scheduler, e.g. tcp://10.0.0.5:8786 (default: start a "
                        "LocalCluster); its workers need stringfold installed")
    p.add_argument("--workers", type=int, metavar="N",
                   help="the LocalCluster's worker processes (default: one per core)")
    p.add_argument("--retry-failed", action="store_true",
                   help="run the tasks that failed before again")
    p.add_argument("--dry-run", action="store_true",
                   help="print the equivalent 'stringfold plan' commands and stop")
    p.set_defaults(func=cmd_sweep)
