"""The ``stringfold runs`` command: what the run journal holds (:mod:`rig.journal`).

- ``runs list [--json]``: one line (or object) per run, oldest first: ``id``, ``kind``,
  ``plan``, ``started``, ``ended``, ``outcome``, ``cycles``, ``state`` (``unfinished``,
  ``holding``, ``finished``, ``abandoned``, ``running?``);
- ``runs show RUN [--json] [--cycles]``: its summary, outcome and stop reason, the largest
  tracking error and current per winch, where each thread stands (the last read reel
  against the schedule's final one) and its events; ``--cycles`` (always in ``--json``)
  lists every journaled cycle;
- ``runs export RUN --csv FILE``: the run as ``rig run --log`` writes it.

``register_runs(subparsers)`` adds it (the ``stringfold.commands`` plug-in; the rig's own
``register_rig`` calls it too, so the command exists before its entry point is installed).
"""
from __future__ import annotations

import argparse
import json
import logging
import math
from pathlib import Path

from stringfold.planner import EXIT_OK

log = logging.getLogger(__name__)

__all__ = ["register_runs", "run_summary"]

DESCRIPTION = """\
What the run journal holds (an SQLite file written by 'stringfold rig run', 'rig resume',
'rig release' and the demo; --journal FILE, default ./stringfold-runs.sqlite): every run,
and every control cycle of it, committed as the run went.
"""


def register_runs(subparsers) -> argparse.ArgumentParser | None:
    """Add ``runs`` to the ``stringfold`` CLI (once)."""
    if "runs" in subparsers.choices:
        return None
    fmt = argparse.RawDescriptionHelpFormatter
    p = subparsers.add_parser("runs", help="list, show and export the journaled runs",
                              description=DESCRIPTION, formatter_class=fmt)
    sub = p.add_subparsers(dest="runs_action", metavar="ACTION", required=True)

    def journal_arg(q):
        q.add_argument("--journal", type=Path, metavar="FILE",
                       help="the run journal (default ./stringfold-runs.sqlite)")

    a = sub.add_parser("list", help="every run, oldest first")
    a.add_argument("--json", action="store_true", help="a JSON list of objects")
    journal_arg(a)
    a.set_defaults(func=cmd_list)
    s = sub.add_parser("show", help="one run: outcome, tracking, current, threads")
    s.add_argument("run", type=int, metavar="RUN")
    s.add_argument("--json", action="store_true", help="as JSON (with every cycle)")
    s.add_argument("--cycles", action="store_true", help="also list every cycle")
    journal_arg(s)
    s.set_defaults(func=cmd_show)
    e = sub.add_parser("export", help="a run as the log CSV of 'rig run --log'")
    e.add_argument("run", type=int, metavar="RUN")
    e.add_argument("--csv", type=Path, required=True, metavar="FILE")
    journal_arg(e)
    e.set_defaults(func=cmd_export)
    return p


def _open(args):
    from .journal import Journal
    from .run_session import journal_path

    return Journal(journal_path(args), create=False)


def _state(run: dict, open_ids: dict) -> str:
    if run["abandoned_utc"] is not None:
        return "abandoned"
    if run["id"] in open_ids:
        return open_ids[run["id"]]
    if run["ended_utc"] is None:
        return "running?"
    return "finished"


def _listing(journal) -> list[dict]:
    runs = journal.runs()
    open_ids = {}
    for rig in {(r["port"], tuple(sorted(r["servo_ids"]))) for r in runs}:
        open_ids.update({r["id"]: r["state"]
                         for r in journal.open_runs(rig[0], rig[1], runs)})
    return [{"id": r["id"], "kind": r["kind"], "parent": r["parent_id"], "plan": r["plan_dir"],
             "port": r["port"], "servos": r["servo_ids"], "started": r["started_utc"],
             "ended": r["ended_utc"], "outcome": r["outcome"], "stop_reason": r["stop_reason"],
             "cycles": r["cycles"], "holding": bool(r["holding"]),
             "state": _state(r, open_ids)} for r in runs]


def cmd_list(args) -> int:
    with _open(args) as journal:
        items = _listing(journal)
    if args.json:
        print(json.dumps(items, indent=1))
        return EXIT_OK
    for r in items:
        print(f"{r['id']:4d}  {r['kind']:<7}  {r['started']}  {r['cycles']:6d} cycles  "
              f"{(r['outcome'] or 'no end'):<11}  {r['state']:<10}  {r['plan']}"
              + (f"  (continues {r['parent']})" if r["parent"] and r["kind"] == "resume" else ""))
    return EXIT_OK


def run_summary(journal, run_id: int) -> dict:
    """A run's summary (JSON-ready): its row, the largest tracking error and current per
    winch (mm, mA), where each thread stands, its events and every cycle."""
    import numpy as np

    run = journal.run(run_id)
    c = journal.cycles(run_id)
    state = next((r["state"] for r in _listing(journal) if r["id"] == run["id"]), "?")
    cmd, present, current = c["commanded_mm"], c["present_mm"], c["current_ma"]
    if len(cmd) > 1:  # each position against the previous cycle's command, as the run checks
        err = np.abs(cmd[:-1] - present[1:])
        track = np.where(np.isnan(err), 0.0, err).max(axis=0)
    else:
        track = np.zeros(len(run["servo_ids"]))
    with np.errstate(all="ignore"):
        peak = [None if np.isnan(current[:, j]).all() else float(np.nanmax(np.abs(current[:, j])))
                for j in range(current.shape[1])] if len(current) else [None] * len(track)
    final = (run["rig_config"] or {}).get("final_reel_mm")
    threads = []
    for j, sid in enumerate(run["servo_ids"]):
        col = present[:, j]
        ok = np.flatnonzero(~np.isnan(col))
        now = float(col[ok[-1]]) if ok.size else None
        threads.append({"servo": sid, "winch": j + 1, "present_mm": now,
                        "final_reel_mm": None if final is None else final[j],
                        "to_go_mm": None if final is None or now is None else
                        round(final[j] - now, 4)})
    return {"id": run["id"], "kind": run["kind"], "parent": run["parent_id"],
            "plan": run["plan_dir"], "plan_sha256": run["plan_sha256"], "port": run["port"],
            "servos": run["servo_ids"], "models": run["models"], "firmware": run["firmware"],
            "started": run["started_utc"], "ended": run["ended_utc"],
            "outcome": run["outcome"], "stop_reason": run["stop_reason"], "state": state,
            "holding": bool(run["holding"]), "cycles": int(len(c["cycle"])),
            "schedule_s": [float(c["schedule_s"][0]), float(c["schedule_s"][-1])]
            if len(c["cycle"]) else None,
            "max_tracking_error_mm": [round(float(x), 4) for x in track],
            "max_current_ma": [None if x is None else round(x, 1) for x in peak],
            "threads": threads, "events": journal.events(run["id"]),
            "cycle_rows": [{"cycle": int(c["cycle"][i]), "time_s": float(c["time_s"][i]),
                            "schedule_s": float(c["schedule_s"][i]), "event": c["event"][i],
                            "commanded_mm": _list(cmd[i]), "present_mm": _list(present[i]),
                            "current_ma": _list(current[i])} for i in range(len(c["cycle"]))]}


def _list(row) -> list:
    return [None if math.isnan(x) else round(float(x), 4) for x in row]


def _fmt(x, spec=".2f") -> str:
    return "-" if x is None else format(x, spec)


def cmd_show(args) -> int:
    with _open(args) as journal:
        s = run_summary(journal, args.run)
    if args.json:
        print(json.dumps(s, indent=1))
        return EXIT_OK
    print(f"run {s['id']} ({s['kind']}{', continues run ' + str(s['parent']) if s['parent'] else ''})"
          f": plan {s['plan']}")
    print(f"  port {s['port']}, servos {s['servos']}, started {s['started']}, ended "
          f"{s['ended'] or 'never (killed or a power cut: the journal has no end)'}")
    print(f"  outcome: {s['outcome'] or 'none'} ({s['state']}): {s['stop_reason'] or ''}")
    span = s["schedule_s"]
    print(f"  {s['cycles']} cycles journaled" +
          (f", the plan's {span[0]:.2f} .. {span[1]:.2f} s" if span else ""))
    for t, tr, cur in zip(s["threads"], s["max_tracking_error_mm"], s["max_current_ma"]):
        print(f"  winch {t['winch']} (servo {t['servo']}): stands at {_fmt(t['present_mm'])} mm "
              f"of {_fmt(t['final_reel_mm'])} mm; largest tracking error {tr:.2f} mm, "
              f"current {_fmt(cur, '.0f')} mA")
    for e in s["events"]:
        print(f"  event {e['time_utc']}: {e['kind']}" + (f": {e['detail']}" if e["detail"] else ""))
    if args.cycles:
        print("cycle,time_s,schedule_s,event," + ",".join(
            f"s{sid}_commanded_mm,s{sid}_present_mm,s{sid}_current_ma" for sid in s["servos"]))
        for r in s["cycle_rows"]:
            vals = [v for trio in zip(r["commanded_mm"], r["present_mm"], r["current_ma"])
                    for v in trio]
            print(f"{r['cycle']},{r['time_s']:.4f},{r['schedule_s']:.4f},{r['event'] or ''},"
                  + ",".join("" if v is None else str(v) for v in vals))
    return EXIT_OK


def cmd_export(args) -> int:
    from stringfold.planner import write_text_atomic

    with _open(args) as journal:
        text = journal.run_log(args.run).to_csv()
    write_text_atomic(args.csv, text)
    print(f"run {args.run}: {args.csv}")
    return EXIT_OK
