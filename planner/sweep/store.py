"""``DIR/sweep.sqlite`` and the plan folders of a sweep, kept consistent with each other.

One row per task in the table ``tasks`` (``key`` is the primary key):

=====================  ==================================================================
column                 meaning
=====================  ==================================================================
key                    the task key (:func:`~.spec.task_key`)
pattern                ``stringfold plan``'s PATTERN (absolute path or ``builtin:...``)
pattern_sha256         of the file's bytes (of the ``builtin:`` text)
options                JSON object: the spec's values for this task
command                JSON list: the ``stringfold plan`` command that makes the same plan
folder                 the plan folder, relative to DIR (``plans/SLUG-KEY12``)
status                 ``pending``, ``running``, ``done`` or ``failed``
validated              1 / 0 (NULL until done)
hausdorff_rel_max      the chosen solution's worst Hausdorff distance / sheet diagonal
strings, threads       of the chosen solution
winches                winches of the chosen schedule
faces, rounds          mesh faces; selection rounds run
chosen_omega           omega of the round whose solution was chosen
seconds                wall time of the task on its worker
error, traceback       why a failed task failed (one line; Python's traceback)
worker                 ``host:pid`` that ran it
attempts               times it was submitted
started, finished      UTC, ISO 8601
stringfold_version     of the worker
code_fingerprint       of the planner code the worker ran (:func:`~.task.code_fingerprint`)
spec_order             position in the last spec that named it
=====================  ==================================================================

and a table ``meta`` (``name``, ``value``): the spec's path and text, the sweep's start and
end. Every change is one SQLite transaction, so a killed sweep leaves the rows of the tasks
that finished and nothing half-written. A plan folder is written whole under a temporary
name beside its place (each file atomically, :mod:`~stringfold.planner.formats.atomic`) and
renamed into place before its row says ``done``; a sweep that starts again removes the
temporary folders a killed one left, and plans again a ``done`` task whose folder is gone.
Only one sweep writes a folder at a time (an exclusive lock on ``DIR/.sweep.lock``).
"""
from __future__ import annotations

import datetime as _dt
import json
import logging
import os
import shutil
import sqlite3
import uuid
from pathlib import Path

from ..errors import InputError
from ..formats.atomic import write_files

log = logging.getLogger(__name__)

__all__ = ["DB_NAME", "STATUSES", "SweepStore"]

DB_NAME = "sweep.sqlite"
STATUSES = ("pending", "running", "done", "failed")
FIGURES = ("validated", "hausdorff_rel_max", "strings", "threads", "winches", "faces",
           "rounds", "chosen_omega")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (name TEXT PRIMARY KEY, value TEXT);
CREATE TABLE IF NOT EXISTS tasks (
    key TEXT PRIMARY KEY,
    pattern TEXT NOT NULL,
    pattern_sha256 TEXT NOT NULL,
    options TEXT NOT NULL,
    command TEXT NOT NULL,
    folder TEXT NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('pending', 'running', 'done', 'failed')),
    validated INTEGER,
    hausdorff_rel_max REAL,
    strings INTEGER,
    threads INTEGER,
    winches INTEGER,
    faces INTEGER,
    rounds INTEGER,
    chosen_omega REAL,
    seconds REAL,
    error TEXT,
    traceback TEXT,
    worker TEXT,
    attempts INTEGER NOT NULL DEFAULT 0,
    started TEXT,
    finished TEXT,
    stringfold_version TEXT,
    code_fingerprint TEXT,
    spec_order INTEGER
);
"""


def _utc(t: float | None = None) -> str:
    when = _dt.datetime.fromtimestamp(t, _dt.timezone.utc) if t else _dt.datetime.now(_dt.timezone.utc)
    return when.isoformat(timespec="seconds")


def _fsync_folder(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


class SweepStore:
    """The sweep folder: its database, its plan folders and its lock.

    Parameters
    ----------
    folder : str or Path
        DIR (created if needed).

    Raises
    ------
    InputError
        DIR is a file, or another sweep holds its lock.
    """

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        if self.folder.exists() and not self.folder.is_dir():
            raise InputError("exists and is not a folder", str(self.folder))
        self.folder.mkdir(parents=True, exist_ok=True)
        self._lock = self._take_lock()
        self.db = sqlite3.connect(self.folder / DB_NAME, isolation_level=None)
        self.db.row_factory = sqlite3.Row
        self.db.execute("PRAGMA busy_timeout = 10000")
        with self._tx():
            for stmt in _SCHEMA.split(";"):
                if stmt.strip():
                    self.db.execute(stmt)
            have = {r["name"] for r in self.db.execute("PRAGMA table_info(tasks)")}
            if "code_fingerprint" not in have:  # a store of an earlier stringfold
                self.db.execute("ALTER TABLE tasks ADD COLUMN code_fingerprint TEXT")
        self._clean_partial()

    # ------------------------------------------------------------------ housekeeping
    def _take_lock(self):
        lock = open(self.folder / ".sweep.lock", "a+")
        try:
            import fcntl
        except ImportError:  # Windows: no lock (one sweep per folder is then the user's care)
            return lock
        try:
            fcntl.flock(lock.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock.close()
            raise InputError("another sweep is writing this folder (its .sweep.lock is held)",
                             str(self.folder)) from None
        return lock

    def _clean_partial(self) -> None:
        plans = self.folder / "plans"
        if not plans.is_dir():
            return
        for p in plans.iterdir():
            if p.is_dir() and (p.name.startswith(".part-") or p.name.startswith(".old-")):
                log.info("removing %s, left by an interrupted sweep", p)
                shutil.rmtree(p, ignore_errors=True)

    def _tx(self):
        db = self.db

        class _Tx:
            def __enter__(self_inner):
                db.execute("BEGIN IMMEDIATE")

            def __exit__(self_inner, exc_type, exc, tb):
                db.execute("ROLLBACK" if exc_type else "COMMIT")
                return False

        return _Tx()

    def close(self) -> None:
        """Close the database and release the lock."""
        try:
            self.db.close()
        finally:
            self._lock.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    # ------------------------------------------------------------------ rows
    def set_meta(self, **values) -> None:
        with self._tx():
            for k, v in values.items():
                self.db.execute("INSERT OR REPLACE INTO meta (name, value) VALUES (?, ?)",
                                (k, v if isinstance(v, str) or v is None else json.dumps(v)))

    def meta(self) -> dict:
        return {r["name"]: r["value"] for r in self.db.execute("SELECT name, value FROM meta")}

    def sync(self, tasks) -> None:
        """Add the spec's tasks not in the table yet (``pending``), note their order, and
        make ``running`` rows (a sweep that was killed) ``pending`` again; one transaction.

        A task whose row an earlier stringfold keyed otherwise (one of its ``legacy_keys``,
        :func:`~.keys.legacy_task_keys`) keeps that row, its status and its plan folder,
        under the task's key now."""
        with self._tx():
            self.db.execute("UPDATE tasks SET status = 'pending' WHERE status = 'running'")
            rekeyed = 0
            for t in tasks:
                if self.status(t.key) is not None:
                    continue
                for old in getattr(t, "legacy_keys", ()):
                    if old != t.key and self.status(old) is not None:
                        self.db.execute("UPDATE tasks SET key = ? WHERE key = ?", (t.key, old))
                        rekeyed += 1
                        break
            if rekeyed:
                log.info("%d task(s) of an earlier stringfold's store kept under their new "
                         "keys", rekeyed)
            for i, t in enumerate(tasks):
                self.db.execute(
                    "INSERT OR IGNORE INTO tasks (key, pattern, pattern_sha256, options, command,"
                    " folder, status) VALUES (?, ?, ?, ?, ?, ?, 'pending')",
                    (t.key, t.pattern, t.pattern_sha256, json.dumps(t.options),
                     json.dumps(t.command()), t.folder))
                self.db.execute("UPDATE tasks SET spec_order = ? WHERE key = ?", (i, t.key))

    def status(self, key: str) -> str | None:
        r = self.db.execute("SELECT status FROM tasks WHERE key = ?", (key,)).fetchone()
        return r["status"] if r else None

    def row(self, key: str) -> dict | None:
        r = self.db.execute("SELECT * FROM tasks WHERE key = ?", (key,)).fetchone()
        return dict(r) if r else None

    def rows(self) -> list[dict]:
        """Every row, in spec order (rows of earlier specs last)."""
        return [dict(r) for r in self.db.execute(
            "SELECT * FROM tasks ORDER BY spec_order IS NULL, spec_order, key")]

    def todo(self, tasks, retry_failed: bool = False) -> list:
        """The tasks to run: ``pending`` ones, ``done`` ones whose plan folder is gone, and
        with ``retry_failed`` the ``failed`` ones."""
        out = []
        for t in tasks:
            s = self.status(t.key)
            if s == "done":
                row = self.row(t.key)
                if (self.folder / row["folder"] / "plan.json").is_file():
                    continue
                log.warning("%s: its plan folder %s is gone; planning it again",
                            t.key[:12], row["folder"])
            elif s == "failed" and not retry_failed:
                continue
            out.append(t)
        return out

    def counts(self, keys=None) -> dict:
        """Rows by status (of ``keys`` only, when given)."""
        out = dict.fromkeys(STATUSES, 0)
        if keys is None:
            for r in self.db.execute("SELECT status, COUNT(*) AS n FROM tasks GROUP BY status"):
                out[r["status"]] = r["n"]
        else:
            for k in keys:
                s = self.status(k)
                if s:
                    out[s] += 1
        return out

    def mark_submitted(self, keys) -> None:
        with self._tx():
            for k in keys:
                self.db.execute("UPDATE tasks SET attempts = attempts + 1 WHERE key = ?", (k,))

    def mark_running(self, key: str, worker: str | None, started: float | None) -> None:
        with self._tx():
            self.db.execute("UPDATE tasks SET status = 'running', worker = ?, started = ? "
                            "WHERE key = ? AND status IN ('pending', 'failed')",
                            (worker, _utc(started), key))

    def reset_running(self) -> int:
        """``running`` rows back to ``pending`` (the sweep stops); returns how many."""
        with self._tx():
            return self.db.execute(
                "UPDATE tasks SET status = 'pending' WHERE status = 'running'").rowcount

    def record(self, task, result: dict) -> str:
        """Store a task's result (:func:`~.task.run_plan_task`): its folder, then its row.

        Returns
        -------
        str
            The row's new status, ``done`` or ``failed``.
        """
        from stringfold import __version__

        ok = bool(result.get("ok"))
        if ok:
            self._install(task.folder, result["files"])
        fig = result.get("figures") or {}
        values = {
            "status": "done" if ok else "failed",
            # a row kept from an earlier store may name another folder
            "folder": task.folder, "command": json.dumps(task.command()),
            **{k: (fig.get("hausdorff") if k == "hausdorff_rel_max" else fig.get(k))
               for k in FIGURES},
            "seconds": result.get("seconds"),
            "error": None if ok else result.get("error", "unknown error"),
            "traceback": None if ok else result.get("traceback"),
            "worker": result.get("worker"),
            "started": _utc(result["started"]) if result.get("started") else None,
            "finished": _utc(result["finished"]) if result.get("finished") else _utc(),
            "stringfold_version": result.get("version", __version__),
            "code_fingerprint": result.get("code"),
        }
        if values["validated"] is not None:
            values["validated"] = int(values["validated"])
        sets = ", ".join(f"{k} = ?" for k in values)
        with self._tx():
            self.db.execute(f"UPDATE tasks SET {sets} WHERE key = ?", (*values.values(), task.key))
        return values["status"]

    def _install(self, folder: str, files: dict[str, bytes]) -> Path:
        """Write a plan folder whole: into ``.part-NAME-*`` beside it, then renamed."""
        final = self.folder / folder
        final.parent.mkdir(parents=True, exist_ok=True)
        tag = uuid.uuid4().hex[:8]
        part = final.parent / f".part-{final.name}-{tag}"
        write_files(part, files)
        if final.exists():
            old = final.parent / f".old-{final.name}-{tag}"
            os.rename(final, old)
            os.rename(part, final)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.rename(part, final)
        _fsync_folder(final.parent)
        return final
