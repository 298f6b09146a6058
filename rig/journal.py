"""The run journal: every run and every control cycle, in an SQLite database on disk.

One file (default :data:`DEFAULT_JOURNAL` in the working directory, ``--journal FILE`` or
rig.json ``"journal"``), standard-library :mod:`sqlite3` in WAL mode, schema version
:data:`SCHEMA_VERSION` in ``PRAGMA user_version``. A run's cycles are committed as the run
goes, in batches of at most :data:`COMMIT_PERIOD_S` of run time, so after a ``kill -9``
of ``rig run`` (or of the bus) the journal holds every cycle up to the last commit and
opens cleanly (WAL: a commit is one append; a torn one is rolled back). ``synchronous =
NORMAL``: a commit is a write, not an fsync (about 0.5 ms for 25 cycles of 5 winches; FULL
took about 7 ms, too long for a 10 ms control cycle), so a power cut may lose the last
commits but never the database's consistency; no checkpoint runs during a run (one runs
at its end).

Tables (units in the column names; ``*_utc``: ISO 8601 UTC; JSON in text columns):

``runs``, one row per run, resume or release:
    ``id`` (INTEGER PRIMARY KEY), ``kind`` (``run`` | ``resume`` | ``release``),
    ``parent_id`` (the run a resume continues or a release releases), ``plan_dir``,
    ``plan_sha256`` (of plan.json), ``port``, ``baud``, ``servo_ids`` (JSON list, winch
    order), ``models`` / ``firmware`` (JSON: servo ID -> model number / firmware
    version), ``winches`` (JSON list: ``servo_id``, ``loop_index``, ``spool_radius_mm``,
    ``reel_in_positive``, ``home_ticks``), ``loop_names`` (JSON), ``rig_config`` (JSON),
    ``speed_scale``, ``control_hz``, ``pid``, ``host``, ``started_utc``, ``ended_utc``
    (NULL: still going, or it ended without a stop: killed, a power cut), ``outcome``
    (NULL | ``completed`` | ``stopped`` | ``interrupted`` | ``refused`` | ``lost port``),
    ``stop_reason``, ``holding`` (1: ended holding the threads, torque on),
    ``released_utc``, ``abandoned_utc``, ``timing`` (JSON: control rate, overruns ...),
    ``notes`` (JSON list: how the run talked to the servos).
``cycles``, one row per control cycle:
    ``run_id``, ``cycle`` (0, 1, ... without a gap), ``time_s`` (the cycle's slot on the
    run's clock), ``schedule_s`` (where it commanded on the plan's time axis), ``event``.
``cycle_winches``, one row per cycle and winch:
    ``run_id``, ``cycle``, ``winch`` (0-based, the schedule's winch index order),
    ``servo_id``, ``commanded_mm``, ``commanded_ticks``, ``present_mm``,
    ``present_ticks``, ``current_ma``, ``hardware_error``, ``watchdog`` (Bus Watchdog
    register, -1: expired), ``torque`` (NULL: not read that cycle).
``events``:
    ``run_id``, ``cycle`` (NULL: outside the control loop), ``time_utc``, ``kind``
    (``homing``, ``pause``, ``fault``, ``stop``, ``hold``, ``turn recovered``, ...),
    ``detail``.
"""
from __future__ import annotations

import datetime
import hashlib
import json
import logging
import os
import socket
import sqlite3
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .errors import RigInputError
from .run_log import CycleRow, RunLog

log = logging.getLogger(__name__)

__all__ = ["COMMIT_PERIOD_S", "DEFAULT_JOURNAL", "Journal", "JournalError", "RunWriter",
           "SCHEMA_VERSION", "plan_sha256", "utc_now"]

#: The journal's file name in the working directory unless told.
DEFAULT_JOURNAL = "stringfold-runs.sqlite"
#: ``PRAGMA user_version`` of the layout below.
SCHEMA_VERSION = 1
#: At most this much run time (s) of cycles between two commits.
COMMIT_PERIOD_S = 0.25

_DDL = """
CREATE TABLE IF NOT EXISTS runs (
    id INTEGER PRIMARY KEY, kind TEXT NOT NULL, parent_id INTEGER REFERENCES runs(id),
    plan_dir TEXT, plan_sha256 TEXT, port TEXT NOT NULL, baud INTEGER,
    servo_ids TEXT NOT NULL, models TEXT, firmware TEXT, winches TEXT, loop_names TEXT,
    rig_config TEXT, speed_scale REAL, control_hz REAL, pid INTEGER, host TEXT,
    started_utc TEXT NOT NULL, ended_utc TEXT, outcome TEXT, stop_reason TEXT,
    holding INTEGER NOT NULL DEFAULT 0, released_utc TEXT, abandoned_utc TEXT,
    timing TEXT, notes TEXT);
CREATE TABLE IF NOT EXISTS cycles (
    run_id INTEGER NOT NULL REFERENCES runs(id), cycle INTEGER NOT NULL,
    time_s REAL NOT NULL, schedule_s REAL NOT NULL, event TEXT,
    PRIMARY KEY (run_id, cycle)) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS cycle_winches (
    run_id INTEGER NOT NULL, cycle INTEGER NOT NULL, winch INTEGER NOT NULL,
    servo_id INTEGER NOT NULL, commanded_mm REAL, commanded_ticks INTEGER, present_mm REAL,
    present_ticks INTEGER, current_ma REAL, hardware_error INTEGER, watchdog INTEGER,
    torque INTEGER, PRIMARY KEY (run_id, cycle, winch)) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS events (
    run_id INTEGER NOT NULL REFERENCES runs(id), cycle INTEGER, time_utc TEXT NOT NULL,
    kind TEXT NOT NULL, detail TEXT);
"""


class JournalError(RigInputError):
    """A journal that cannot be opened or is not one (exit code 2), or a run not in it."""


def utc_now() -> str:
    """The time now, ISO 8601 UTC to the millisecond."""
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="milliseconds")


def plan_sha256(plan_dir) -> str | None:
    """SHA-256 (hex) of a plan folder's plan.json, None when it cannot be read."""
    try:
        return hashlib.sha256((Path(plan_dir) / "plan.json").read_bytes()).hexdigest()
    except OSError:
        return None


def _num(x) -> float | None:
    x = float(x)
    return None if np.isnan(x) else x


def _int(x) -> int | None:
    x = float(x)
    return None if np.isnan(x) else int(round(x))


class Journal:
    """The journal database (open it with ``with Journal(path) as j:``).

    Parameters
    ----------
    path : path
        The SQLite file (made with the tables when missing).
    create : bool
        False: a missing file is an error (for commands that only read).

    Raises
    ------
    JournalError
        Not an SQLite file, a newer schema, or missing with ``create=False``.
    """

    def __init__(self, path, *, create: bool = True) -> None:
        self.path = Path(path)
        if not create and not self.path.is_file():
            raise JournalError(f"journal {self.path}: no such file (give --journal FILE)")
        try:
            self.db = sqlite3.connect(str(self.path), timeout=10.0, isolation_level=None)
            self.db.execute("PRAGMA journal_mode=WAL")
            self.db.execute("PRAGMA synchronous=NORMAL")
            version = self.db.execute("PRAGMA user_version").fetchone()[0]
            if version > SCHEMA_VERSION:
                raise JournalError(f"journal {self.path}: schema version {version} is newer "
                                   f"than this stringfold's ({SCHEMA_VERSION})")
            if version < SCHEMA_VERSION:
                self.db.executescript(_DDL)
                self.db.execute(f"PRAGMA user_version={SCHEMA_VERSION}")
        except sqlite3.DatabaseError as exc:
            raise JournalError(f"journal {self.path}: not a journal ({exc})") from None
        self.db.row_factory = sqlite3.Row

    def close(self) -> None:
        """Close the database (a checkpoint folds the WAL back into the file)."""
        try:
            self.db.close()
        except sqlite3.Error as exc:
            log.warning("journal %s: closing: %s", self.path, exc)

    def __enter__(self) -> Journal:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ writing

    def start_run(self, *, kind: str, port: str, servo_ids: Sequence[int],
                  parent_id: int | None = None, plan_dir=None, baud: int | None = None,
                  winches=(), models=None, firmware=None, loop_names=None, rig_config=None,
                  speed_scale: float | None = None, control_hz: float | None = None
                  ) -> RunWriter:
        """A new row of ``runs`` (committed at once) and the writer of its cycles."""
        winch_docs = [{"servo_id": w.servo_id, "loop_index": w.loop_index,
                       "spool_radius_mm": w.spool_radius_mm,
                       "reel_in_positive": w.reel_in_positive, "home_ticks": w.home_ticks}
                      for w in winches]
        cur = self.db.execute(
            "INSERT INTO runs (kind, parent_id, plan_dir, plan_sha256, port, baud, servo_ids, "
            "models, firmware, winches, loop_names, rig_config, speed_scale, control_hz, pid, "
            "host, started_utc) VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
            (kind, parent_id, None if plan_dir is None else str(Path(plan_dir).resolve()),
             None if plan_dir is None else plan_sha256(plan_dir), str(port), baud,
             json.dumps([int(s) for s in servo_ids]), json.dumps(models or {}),
             json.dumps(firmware or {}), json.dumps(winch_docs), json.dumps(loop_names),
             json.dumps(rig_config), speed_scale, control_hz, os.getpid(),
             socket.gethostname(), utc_now()))
        return RunWriter(self, int(cur.lastrowid), [int(s) for s in servo_ids])

    def update_run(self, run_id: int, **columns) -> None:
        """Set columns of one run (values JSON-encoded when not plain)."""
        cols = {k: (json.dumps(v) if isinstance(v, (list, dict)) else v)
                for k, v in columns.items()}
        self.db.execute(f"UPDATE runs SET {', '.join(f'{k} = ?' for k in cols)} WHERE id = ?",
                        (*cols.values(), int(run_id)))

    def add_event(self, run_id: int, kind: str, detail: str = "",
                  cycle: int | None = None) -> None:
        self.db.execute("INSERT INTO events (run_id, cycle, time_utc, kind, detail) "
                        "VALUES (?,?,?,?,?)", (int(run_id), cycle, utc_now(), kind, detail))

    # ------------------------------------------------------------------ reading

    def run(self, run_id) -> dict:
        """One run's row as a dict (JSON columns decoded), with ``cycles``.

        Raises
        ------
        JournalError
            No such run.
        """
        try:
            rid = int(run_id)
        except (TypeError, ValueError):
            raise JournalError(f"{run_id!r} is not a run number (see stringfold runs list)"
                               ) from None
        row = self.db.execute("SELECT * FROM runs WHERE id = ?", (rid,)).fetchone()
        if row is None:
            raise JournalError(f"journal {self.path}: no run {rid} (see stringfold runs list)")
        return self._doc(row)

    def _doc(self, row, cycles: int | None = None) -> dict:
        d = dict(row)
        for k in ("servo_ids", "models", "firmware", "winches", "loop_names", "rig_config",
                  "timing", "notes"):
            d[k] = json.loads(d[k]) if d[k] is not None else None
        d["cycles"] = cycles if cycles is not None else self.db.execute(
            "SELECT COUNT(*) FROM cycles WHERE run_id = ?", (d["id"],)).fetchone()[0]
        return d

    def runs(self) -> list[dict]:
        """Every run, oldest first."""
        counts = dict(self.db.execute("SELECT run_id, COUNT(*) FROM cycles GROUP BY run_id"))
        return [self._doc(r, counts.get(r["id"], 0))
                for r in self.db.execute("SELECT * FROM runs ORDER BY id")]

    def events(self, run_id: int) -> list[dict]:
        return [dict(r) for r in self.db.execute(
            "SELECT cycle, time_utc, kind, detail FROM events WHERE run_id = ? ORDER BY rowid",
            (int(run_id),))]

    def cycles(self, run_id: int) -> dict:
        """A run's cycles as arrays: ``cycle``, ``time_s``, ``schedule_s`` (c,), ``event``
        (list), and (c, w) ``commanded_mm``, ``commanded_ticks``, ``present_mm``,
        ``present_ticks``, ``current_ma``, ``hardware_error``, ``watchdog``, ``torque``
        (NaN: not read)."""
        run = self.run(run_id)
        w = len(run["servo_ids"])
        rows = self.db.execute("SELECT cycle, time_s, schedule_s, event FROM cycles WHERE "
                               "run_id = ? ORDER BY cycle", (run["id"],)).fetchall()
        out = {"cycle": np.array([r[0] for r in rows], dtype=int),
               "time_s": np.array([r[1] for r in rows], dtype=float),
               "schedule_s": np.array([r[2] for r in rows], dtype=float),
               "event": [r[3] for r in rows]}
        names = ("commanded_mm", "commanded_ticks", "present_mm", "present_ticks",
                 "current_ma", "hardware_error", "watchdog", "torque")
        arrays = {k: np.full((len(rows), w), np.nan) for k in names}
        index = {int(c): i for i, c in enumerate(out["cycle"])}
        for r in self.db.execute(f"SELECT cycle, winch, {', '.join(names)} FROM cycle_winches "
                                 "WHERE run_id = ?", (run["id"],)):
            i = index.get(int(r[0]))
            if i is None or not 0 <= r[1] < w:
                continue
            for k, v in zip(names, r[2:]):
                if v is not None:
                    arrays[k][i, r[1]] = v
        out.update(arrays)
        return out

    def run_log(self, run_id: int) -> RunLog:
        """A run as a :class:`RunLog` (for its CSV: ``stringfold runs export``)."""
        run = self.run(run_id)
        c = self.cycles(run_id)
        timing = run["timing"] or {}
        reason = run["stop_reason"] or ("ended without a stop (killed or a power cut?)"
                                        if run["ended_utc"] is None else "")
        return RunLog(run["servo_ids"], c["time_s"], c["commanded_mm"], c["present_mm"],
                      c["current_ma"], reason, run["outcome"] == "completed",
                      schedule_s=c["schedule_s"],
                      control_hz=float(timing.get("control_hz", run["control_hz"] or 0.0)),
                      overruns=int(timing.get("overruns", 0)),
                      skipped_slots=int(timing.get("skipped_slots", 0)),
                      max_late_s=float(timing.get("max_late_s", 0.0)),
                      notes=list(run["notes"] or []), holding=bool(run["holding"]))

    def same_rig(self, port: str, servo_ids: Sequence[int], runs=None) -> list[dict]:
        """Runs on ``port`` with the same servos (as a set), oldest first (of ``runs``,
        default every run)."""
        want = sorted(int(s) for s in servo_ids)
        return [r for r in (self.runs() if runs is None else runs) if r["port"] == str(port)
                and sorted(r["servo_ids"]) == want]

    def open_runs(self, port: str, servo_ids: Sequence[int], runs=None) -> list[dict]:
        """The runs of this rig that leave threads reeled: unfinished ones (stopped,
        interrupted, killed: not completed, moved, not abandoned, not continued by a resume
        that moved) and completed ones still holding their threads. Each gets ``state``:
        ``"unfinished"`` or ``"holding"``."""
        every = self.runs() if runs is None else runs
        continued = {r["parent_id"] for r in every  # a resume may be on another port
                     if r["kind"] in ("resume", "release") and r["cycles"] > 0}
        runs = self.same_rig(port, servo_ids, every)
        out = []
        for r in runs:
            if r["kind"] == "release" or r["abandoned_utc"] is not None:
                continue
            if r["outcome"] == "completed":
                if r["holding"] and r["released_utc"] is None:
                    out.append({**r, "state": "holding"})
            elif r["cycles"] > 0 and r["id"] not in continued:
                out.append({**r, "state": "unfinished"})
        return out

    def chain(self, run_id: int) -> list[dict]:
        """The run and the runs it resumed, first run first."""
        out = [self.run(run_id)]
        while out[0]["parent_id"] is not None and out[0]["kind"] == "resume":
            out.insert(0, self.run(out[0]["parent_id"]))
        return out


class RunWriter:
    """The cycles of one run into the journal (a :class:`~rig.run_log.RunSink`): rows are
    kept in memory and committed every :data:`COMMIT_PERIOD_S` of run time, and at
    :meth:`finish`. A failing write (a full disk) is logged once and the journal given up
    for the run: the run goes on.

    Attributes
    ----------
    run_id : int
    cycles : int
        Cycles handed in so far.
    """

    def __init__(self, journal: Journal, run_id: int, servo_ids: Sequence[int]) -> None:
        self.journal = journal
        self.run_id = run_id
        self.servo_ids = list(servo_ids)
        self.cycles = 0
        self.committed_cycles = 0
        self._rows: list[tuple] = []
        self._winch_rows: list[tuple] = []
        self._last_commit_s: float | None = None
        self._failed = False
        self.finished = False
        # no checkpoint (an fsync of the database) in the middle of a run: at finish
        self._guard("setup", lambda: journal.db.execute("PRAGMA wal_autocheckpoint=0"))

    def _guard(self, what, fn) -> None:
        if self._failed:
            return
        try:
            fn()
        except sqlite3.Error as exc:
            self._failed = True
            log.error("journal %s: %s failed (%s): the run goes on without it",
                      self.journal.path, what, exc)

    def cycle(self, row: CycleRow) -> None:
        self._rows.append((self.run_id, row.cycle, float(row.time_s), float(row.schedule_s),
                           row.event))
        for j, sid in enumerate(self.servo_ids):
            self._winch_rows.append((
                self.run_id, row.cycle, j, sid, _num(row.commanded_mm[j]),
                _int(row.commanded_ticks[j]), _num(row.present_mm[j]),
                _int(row.present_ticks[j]), _num(row.current_ma[j]),
                _int(row.hardware_error[j]), _int(row.watchdog[j]), _int(row.torque[j])))
        self.cycles += 1
        if self._last_commit_s is None:
            self._last_commit_s = row.time_s
        if row.time_s - self._last_commit_s >= COMMIT_PERIOD_S - 1e-9:
            self.commit()
            self._last_commit_s = row.time_s

    def commit(self) -> None:
        """Write the cycles kept so far in one transaction."""
        rows, winch_rows = self._rows, self._winch_rows
        self._rows, self._winch_rows = [], []
        if not rows:
            return

        def write():
            db = self.journal.db
            db.execute("BEGIN")
            try:
                db.executemany("INSERT INTO cycles VALUES (?,?,?,?,?)", rows)
                db.executemany("INSERT INTO cycle_winches VALUES (?,?,?,?,?,?,?,?,?,?,?,?)",
                               winch_rows)
                db.execute("COMMIT")
            except BaseException:
                db.execute("ROLLBACK")
                raise
            self.committed_cycles += len(rows)

        self._guard("commit", write)

    def event(self, kind: str, detail: str = "", cycle: int | None = None) -> None:
        self.commit()
        self._guard("event", lambda: self.journal.add_event(self.run_id, kind, detail, cycle))

    def update(self, **columns) -> None:
        """Set columns of this run's row (models, winches' homes, notes ...)."""
        self._guard("update", lambda: self.journal.update_run(self.run_id, **columns))

    def finish(self, outcome: str, stop_reason: str, *, holding: bool = False,
               timing: dict | None = None, notes: Sequence[str] = ()) -> None:
        """The last cycles, then the run's end, outcome and stop reason."""
        self.commit()
        self.update(ended_utc=utc_now(), outcome=outcome, stop_reason=stop_reason,
                    holding=int(holding), timing=dict(timing or {}), notes=list(notes))
        self.finished = True
        self._guard("checkpoint", lambda: self.journal.db.execute(
            "PRAGMA wal_checkpoint(PASSIVE)"))
        self._guard("setup", lambda: self.journal.db.execute("PRAGMA wal_autocheckpoint=1000"))
