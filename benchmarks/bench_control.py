"""Achieved control rate of the rig's run loop against the wire-time limit.

    python benchmarks/bench_control.py [--bauds 57600 1000000] [--winches 1 4 8]
                                       [--seconds 2] [--priority rt|normal] [--json]

For each baud and number of winches, ``python -m stringfold.firmware_sim`` runs in its own
process (a pty, the wall clock, factory Return Delay Time: the runner's prepare sets it to
0); a FoldRunner prepares (Fast Sync Read when the firmware has it), homes and runs a
schedule of ``--seconds``. The limit is the wire time of the same packets
(rig.link_budget: Sync Write of goals, the read's request and reply, 10 bits per byte).

The loop is paced on absolute deadlines (cycle k at k / control_hz), so asking for more
than a cycle can do wastes the rest of every slot a cycle overran into. The benchmark
therefore asks for the wire limit, then for 90 %, 80 %, ... of it down to the first
rate the loop keeps with at most 1 % of its cycles overrunning, then bisects between
that rate and the lowest one it did not keep until they are 2 % of the limit apart. It
reports the highest rate kept (``achieved_hz``: cycles / schedule time at that rate)
beside the wire limit and the ratio. It prints one JSON line per run, then the table.

Priority: the emulator serves at real-time round-robin priority (``stringfold sim-bus``
asks for it); the benchmark's own process, the rig's control loop, asks for the same by
default (``--priority rt``; ``normal`` leaves it at ordinary priority). On a host whose
cores are busy with other work an ordinary process waits for a core every few cycles
(4-winch cycles of 1.6 ms at 1 Mbaud: p99 5-8 ms, max 9-15 ms with the load average at
9 on two cores; at real-time priority p99 1.8-1.9 ms), so at ordinary priority the table
measures the host's other load more than the loop. A real rig's control process is
best run the same way (``chrt -r 1 stringfold rig run ...``, as root or with
``CAP_SYS_NICE``). The client reads through the rig's waiting port (no busy-poll), so a
real-time client does not starve the emulator or the host.
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import subprocess
import sys
import time
from types import SimpleNamespace

import numpy as np

from stringfold.rig import FoldRunner, MotorsBus, SafetyEnvelope, Winch


def schedule(n: int, seconds: float):
    t = np.linspace(0.0, seconds, 21)
    reel = np.outer(t / seconds, np.full(n, 2.0))  # 2 mm in ``seconds``
    return SimpleNamespace(time_s=t, lengths=200.0 - reel, winch=np.arange(n))


def measure(baud: int, n: int, seconds: float, hz: float) -> dict:
    ids = list(range(1, n + 1))
    proc = subprocess.Popen(
        [sys.executable, "-m", "stringfold.firmware_sim", "--servos", ",".join(map(str, ids)),
         "--baud", str(baud)], stdout=subprocess.PIPE, text=True)
    try:
        path = proc.stdout.readline().strip()
        with MotorsBus(path, ids, baud=baud) as bus:
            runner = FoldRunner(bus, [Winch(i, k) for k, i in enumerate(ids)],
                                SafetyEnvelope(max_speed_mm_s=20), control_hz=hz,
                                settle_s=0.0)
            runner.prepare()
            runner.home()
            t = time.perf_counter()
            log = runner.run(schedule(n, seconds))
            wall = time.perf_counter() - t
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    budget = runner.link.budget
    span = float(log.time_s[-1]) + 1.0 / hz  # the slots the cycles ran in
    achieved = len(log.time_s) / span
    return {"bench": "control_rate", "baud": baud, "winches": n, "read": budget.kind.name,
            "cycles": len(log.time_s), "asked_hz": hz, "achieved_hz": round(achieved, 1),
            "wire_limit_hz": round(budget.max_rate_hz, 1),
            "ratio": round(achieved / budget.max_rate_hz, 3), "overruns": log.overruns,
            "skipped_slots": log.skipped_slots, "wall_s": round(wall, 2),
            "completed": bool(log.completed)}


def kept(row: dict) -> bool:
    """The loop kept the rate asked: at most 1 % of its cycles overran."""
    return row["overruns"] <= 0.01 * row["cycles"]


def sustained(baud: int, n: int, seconds: float, resolution: float = 0.02) -> dict:
    """The highest rate kept with <= 1 % overruns: steps of 10 % of the wire limit down
    from the limit (or the runner's 1000 Hz cap) to the first rate kept, then bisection
    between it and the lowest rate not kept until they are ``resolution`` of the limit
    apart. The row of the highest rate kept (``search``: the rates tried, in order);
    the last row tried when none was kept."""
    first = measure(baud, n, seconds, 1000.0)  # the most a FoldRunner takes
    limit = first["wire_limit_hz"]
    print(json.dumps(first), flush=True)
    tried = [first]

    def run(hz: float) -> dict:
        row = measure(baud, n, seconds, round(min(hz, 1000.0), 1))
        print(json.dumps(row), flush=True)
        tried.append(row)
        return row

    best, failed_hz = (first, None) if kept(first) else (None, 1000.0)
    if best is None:
        for frac in np.arange(1.0, 0.05, -0.1):
            if limit * frac >= 1000.0:
                continue  # asked already
            row = run(limit * frac)
            if kept(row):
                best = row
                break
            failed_hz = row["asked_hz"]
    if best is not None and failed_hz is not None:
        while failed_hz - best["asked_hz"] > resolution * limit:
            row = run(0.5 * (failed_hz + best["asked_hz"]))
            if kept(row):
                best = row
            else:
                failed_hz = row["asked_hz"]
    out = dict(best if best is not None else tried[-1])
    out["search"] = [(r["asked_hz"], r["overruns"]) for r in tried]
    return out


def raise_priority(kind: str) -> str:
    """Ask for real-time round-robin priority (``kind`` ``"rt"``); what was granted."""
    if kind != "rt":
        return "ordinary"
    try:
        os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(os.sched_get_priority_min(
            os.SCHED_RR)))
        return "real-time round-robin"
    except (AttributeError, OSError) as exc:
        print(f"real-time priority not granted ({exc}): ordinary priority", file=sys.stderr)
        return "ordinary"


def cpu_ticks() -> tuple[int, int] | None:
    """(steal, total) CPU ticks of the host so far (Linux ``/proc/stat``), or None: on a
    virtual machine the time its host ran others on our cores (no priority helps then)."""
    try:
        with open("/proc/stat") as fh:
            fields = [int(x) for x in fh.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    return (fields[7] if len(fields) > 7 else 0), sum(fields)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n", 2)[2])
    ap.add_argument("--bauds", type=int, nargs="+", default=[57600, 1_000_000])
    ap.add_argument("--winches", type=int, nargs="+", default=[1, 4, 8])
    ap.add_argument("--seconds", type=float, default=2.0, help="schedule length (s)")
    ap.add_argument("--priority", choices=("rt", "normal"), default="rt",
                    help="the control loop's scheduling (default rt: real-time round-robin)")
    ap.add_argument("--json", action="store_true", help="JSON lines only")
    args = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)
    granted = raise_priority(args.priority)
    load, ticks = os.getloadavg()[0], cpu_ticks()
    rows = [sustained(baud, n, args.seconds) for baud in args.bauds for n in args.winches]
    if args.json:
        return
    end = cpu_ticks()
    steal = "" if ticks is None or end is None or end[1] == ticks[1] else \
        f", CPU steal {100.0 * (end[0] - ticks[0]) / (end[1] - ticks[1]):.1f} %"
    print(f"\nhighest control rate kept with <= 1 % overruns over {args.seconds:g} s of "
          f"schedule; emulator in its own process (pty, wall clock); control loop at "
          f"{granted} priority; load average {load:.1f} at the start, "
          f"{os.getloadavg()[0]:.1f} at the end ({os.cpu_count()} cores{steal})")
    print(f"{'baud':>8} {'winches':>7} {'read':>9} {'achieved Hz':>11} {'wire Hz':>8} "
          f"{'ratio':>6} {'overruns':>8}")
    for r in rows:
        print(f"{r['baud']:>8} {r['winches']:>7} {r['read']:>9} {r['achieved_hz']:>11.1f} "
              f"{r['wire_limit_hz']:>8.1f} {r['ratio']:>6.3f} {r['overruns']:>8}")


if __name__ == "__main__":
    main()
