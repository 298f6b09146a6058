"""Planning reach: ``stringfold plan`` with default options on every shared pattern and
every built-in, one row each (issue 14).

    python benchmarks/bench_reach.py [--out DIR] [--only SUBSTRING ...] [--timeout S]
                                     [--parallel N] [--plan-args ARGS]

Patterns: every file of ``../shared/patterns`` (SVG and FOLD) and every ``builtin:`` name.
Each plan runs as its own ``stringfold plan PATTERN -o DIR/NAME`` process (what a user
runs; a crash or a refusal is a row, not the end of the table). ``--parallel N`` (default:
the number of cores) runs N plans at once, each with ``--jobs 1``: a plan's motion and
string stages use one core, so two plans side by side keep both cores of a 2-core
machine busy where one plan with a pool of two leaves one idle most of the time. Plans
are deterministic, so the table's plans are the same either way; the seconds are each
plan's wall time beside the others (``cpu_s`` its own CPU time). Prints a Markdown table:
faces, candidates kept, strings, threads, winches, worst Hausdorff (% of the diagonal),
validated, seconds (wall, the process), the target motion's final mean fold (a plan
validates against the target motion it has: one that stopped early is a partial fold), and
the first words of why not, then one JSON line per pattern.
"""
from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

SHARED = Path(__file__).resolve().parents[2] / "shared" / "patterns"


def patterns() -> list[str]:
    from stringfold.planner.patterns.builtins import BUILTIN_PATTERNS as BUILTINS

    files = sorted(str(p) for p in SHARED.rglob("*") if p.suffix.lower() in (".svg", ".fold"))
    return files + [f"builtin:{name}" for name in sorted(BUILTINS)]


def row(spec: str, out: Path, timeout: float, jobs: int | None = None,
        extra: list[str] = ()) -> dict:
    name = Path(spec).stem if not spec.startswith("builtin:") else spec.replace(":", "-")
    folder = out / name
    cmd = [sys.executable, "-m", "stringfold.planner.cli", "plan", spec, "-o", str(folder)]
    if jobs:
        cmd += ["--jobs", str(jobs)]
    cmd += list(extra)
    t0 = time.perf_counter()
    with tempfile.TemporaryFile("w+") as err_file:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err_file, text=True)
        timer = threading.Timer(timeout, proc.kill)
        timer.start()
        _, status, usage = os.wait4(proc.pid, 0)  # its CPU time, its reaped workers included
        timed_out = not timer.is_alive()
        timer.cancel()
        proc.returncode = os.waitstatus_to_exitcode(status)
        err_file.seek(0)
        err = err_file.read().strip().splitlines()[-1:] or [""]
    rc = proc.returncode
    if timed_out:
        rc, err = None, [f"timed out after {timeout:g} s"]
    seconds = time.perf_counter() - t0
    cpu = usage.ru_utime + usage.ru_stime
    r = {"pattern": name, "exit": rc, "seconds": round(seconds, 1), "cpu_s": round(cpu, 1)}
    plan = folder / "plan.json"
    if rc == 0 and plan.exists():
        d = json.loads(plan.read_text())
        sol = d["solutions"][d["chosen"]]
        r.update(faces=d["mesh"]["faces"],
                 fold_deg=d["motion"]["mean_fold_deg_final"],
                 motion_stop=d["motion"]["stop_reason"].split(":")[0][:60],
                 candidates=d["rounds"][sol["round"] - 1]["candidates"]["after_pruning"],
                 strings=len(sol["strings"]), threads=len(sol["loops"]),
                 winches=len(set(d["schedule"]["winch"])),
                 hausdorff_pct=round(100 * sol["validation"]["hausdorff_rel_max"], 2),
                 validated=d["validated"],
                 why=(d.get("diagnosis") or {}).get("words", ""))
    else:
        r.update(validated=False, why=err[0][:160])
    return r


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="/tmp/bench_reach", help="plan folders (default %(default)s)")
    ap.add_argument("--only", nargs="*", default=None, help="patterns whose name holds one of these")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per plan")
    ap.add_argument("--parallel", type=int, default=os.cpu_count() or 1,
                    help="plans at once, each with --jobs 1 (default: the cores, %(default)s)")
    ap.add_argument("--plan-args", default="", metavar="ARGS",
                    help="more flags for every plan, one string (e.g. --plan-args=--adaptive); "
                         "default: none, the defaults the table is about")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    specs = [p for p in patterns() if not args.only or any(s in p for s in args.only)]
    t0 = time.perf_counter()
    load0 = os.getloadavg()[0]
    jobs = 1 if args.parallel > 1 else None
    with ThreadPoolExecutor(max(args.parallel, 1)) as pool:
        futures = [pool.submit(row, spec, out, args.timeout, jobs, shlex.split(args.plan_args)) for spec in specs]
        for f in as_completed(futures):
            print(json.dumps(f.result()), flush=True)
    rows = [f.result() for f in futures]
    print(f"\n| pattern | faces | target fold | candidates | strings | threads | winches | Hausdorff | validated | s | CPU s | why not |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['pattern']} | {r.get('faces', '')} | {r.get('fold_deg', '')} | {r.get('candidates', '')} | "
              f"{r.get('strings', '')} | {r.get('threads', '')} | {r.get('winches', '')} | "
              f"{str(r.get('hausdorff_pct', '')) + '%' if 'hausdorff_pct' in r else ''} | "
              f"{'yes' if r['validated'] else 'no'} | {r['seconds']:.0f} | {r['cpu_s']:.0f} | {r['why'][:90]} |")
    print(f"\ntotal {time.perf_counter() - t0:.0f} s for {len(rows)} patterns, {args.parallel} at "
          f"once; load average {load0:.1f} at the start, {os.getloadavg()[0]:.1f} at the end "
          f"({os.cpu_count()} cores)")


if __name__ == "__main__":
    main()
