"""A sweep of 8 plan tasks against the same plans run one at a time (issue 16's done-when).

    python benchmarks/bench_sweep.py [-o DIR] [--spec SPEC.toml] [--scheduler ADDRESS]
                                     [--workers N] [--skip-single]

Runs each task of the spec as its own ``stringfold plan ... --jobs 1`` process (wall time of
each, interpreter start included, as an operator would run them), then the whole spec as
one ``stringfold sweep`` process in a fresh folder (cluster start included; a LocalCluster
of one worker per core, or ``--scheduler``), and prints one JSON object: the single times and
their sum, the sweep's time, sum / sweep (the issue asks for at least 1.6 on 2 cores), the
CPU seconds of both (the LocalCluster's workers are the sweep's children) and the sum of the
sweep's task times on its workers, the load average before and after (other work on a
shared machine moves the wall times: compare the CPU seconds there), and whether every
sweep plan.json equals its single run's (timing fields aside). With ``--skip-single`` it
only times the sweep and compares it with the single runs already in ``DIR/single``.

The default spec (written to ``DIR/spec.toml``): ``builtin:curved-crease`` with bulge 0.1
and 0.2 x omega 0.01, 0.003 x edge length 18, 22 mm, 80 degrees, 7 poses.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import sqlite3
import shutil
import subprocess
import sys
import time
from pathlib import Path

from stringfold.planner.sweep.spec import load_spec

SPEC = """\
patterns = ["builtin:curved-crease?bulge=0.1,0.2"]

[options]
max-angle = 80
motion-poses = 7

[grid]
omega = [0.01, 0.003]
edge-length = [18, 22]
"""


def without_timing(obj):
    if isinstance(obj, dict):
        return {k: without_timing(v) for k, v in obj.items() if k != "seconds"}
    if isinstance(obj, list):
        return [without_timing(v) for v in obj]
    return obj


def children_cpu() -> float:
    """CPU seconds (user + sys) of the waited-for child processes and their children."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def stringfold() -> list[str]:
    exe = Path(sys.executable).with_name("stringfold")
    return [str(exe)] if exe.is_file() else [sys.executable, "-m", "stringfold"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", default="bench-sweep", metavar="DIR")
    ap.add_argument("--spec", help="a spec instead of the default (8 tasks)")
    ap.add_argument("--scheduler", metavar="ADDRESS", help="run the sweep on this Dask scheduler")
    ap.add_argument("--workers", type=int, help="LocalCluster workers (default one per core)")
    ap.add_argument("--skip-single", action="store_true",
                    help="reuse DIR/single from an earlier run")
    args = ap.parse_args()
    out = Path(args.output).resolve()
    out.mkdir(parents=True, exist_ok=True)
    spec_path = Path(args.spec).resolve() if args.spec else out / "spec.toml"
    if not args.spec:
        spec_path.write_text(SPEC)
    spec = load_spec(spec_path)
    single = out / "single"
    times = {}
    cpu_single = 0.0
    load_before = os.getloadavg()
    if not args.skip_single:
        shutil.rmtree(single, ignore_errors=True)
        for t in spec.tasks:
            cmd = stringfold() + ["-q"] + t.command(single / Path(t.folder).name)[1:]
            t0, c0 = time.perf_counter(), children_cpu()
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
            times[t.folder] = round(time.perf_counter() - t0, 1)
            cpu_single += children_cpu() - c0
            print(json.dumps({"single": t.folder, "seconds": times[t.folder]}), file=sys.stderr,
                  flush=True)
    name = "sweep-scheduler" if args.scheduler else "sweep"
    swept = out / name
    shutil.rmtree(swept, ignore_errors=True)
    cmd = stringfold() + ["-q", "sweep", str(spec_path), "-o", str(swept)]
    cmd += ["--scheduler", args.scheduler] if args.scheduler else []
    cmd += ["--workers", str(args.workers)] if args.workers else []
    load_mid = os.getloadavg()
    t0, c0 = time.perf_counter(), children_cpu()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    sweep_s = time.perf_counter() - t0
    cpu_sweep = children_cpu() - c0
    db = sqlite3.connect(swept / "sweep.sqlite")
    task_s = db.execute("SELECT SUM(seconds) FROM tasks").fetchone()[0]
    db.close()
    equal = 0
    for t in spec.tasks:
        ref = single / Path(t.folder).name / "plan.json"
        mine = swept / t.folder / "plan.json"
        if ref.is_file() and mine.is_file():
            equal += without_timing(json.loads(ref.read_text())) == without_timing(
                json.loads(mine.read_text()))
    doc = {"tasks": len(spec.tasks), "cores": os.cpu_count(),
           "scheduler": args.scheduler or "LocalCluster",
           "sweep_s": round(sweep_s, 1), "sweep_task_seconds_sum": round(task_s or 0, 1),
           "plan_json_equal_to_single": equal,
           "load_avg_before_single": [round(x, 1) for x in load_before],
           "load_avg_before_sweep": [round(x, 1) for x in load_mid],
           "load_avg_after": [round(x, 1) for x in os.getloadavg()]}
    if not args.scheduler:  # the LocalCluster's workers are this sweep's children
        doc["sweep_cpu_s"] = round(cpu_sweep, 1)
    if times:
        total = sum(times.values())
        doc.update(single_s=times, sum_single_s=round(total, 1), sum_single_cpu_s=round(cpu_single, 1),
                   speedup=round(total / sweep_s, 2))
    print(json.dumps(doc, indent=1))


if __name__ == "__main__":
    main()
