"""The command line's own costs; one JSON line per measurement.

    python benchmarks/bench_cli.py [--repeat N] [--no-interrupt]

* ``"benchmark": "cli_help"``: ``stringfold --version``, ``stringfold --help`` and each
  command's ``--help`` in a fresh process: the median wall seconds and CPU seconds (user +
  sys of the child, from ``resource.getrusage``) over ``--repeat`` runs. The wall time on
  a shared machine follows the others' load; the CPU time is the figure to compare;
* ``"benchmark": "cli_interrupt"``: ``stringfold plan`` on the built-in pleat (3 pleats,
  12 mm edges, 3 solutions validated by 2 worker processes), SIGINT once validation has
  begun (the progress line of the strings stage is on stderr): seconds from the signal to
  the exit, the exit code, whether the workers are gone and whether an output folder was
  left.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

EXE = shutil.which("stringfold")
CMD = [EXE] if EXE else [sys.executable, "-m", "stringfold"]
COMMANDS = ["inspect", "mesh", "fold", "strings", "plan", "export", "sweep", "demo", "rig",
            "runs", "sim-bus", "calibrate", "track"]


def _timed(argv: list[str]) -> tuple[float, float]:
    """(wall s, CPU s) of one run of ``argv`` to its end."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def bench_help(repeat: int) -> None:
    for args in [["--version"], ["--help"]] + [[c, "--help"] for c in COMMANDS]:
        runs = [_timed(CMD + args) for _ in range(repeat)]
        print(json.dumps({"benchmark": "cli_help", "args": " ".join(args), "repeat": repeat,
                          "wall_s": round(statistics.median(w for w, _ in runs), 3),
                          "cpu_s": round(statistics.median(c for _, c in runs), 3)}),
              flush=True)


def _children(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid and fields[0] != "Z":
                out.append(int(entry.name))
    return out


def bench_interrupt() -> None:
    with tempfile.TemporaryDirectory(prefix="bench-cli-") as tmp:
        out = Path(tmp) / "plan"
        proc = subprocess.Popen(
            CMD + ["plan", "builtin:curved-pleat?pleats=3", "--edge-length", "12", "-o",
                   str(out), "--winches", "per-thread", "--rounds", "1", "--solutions", "3",
                   "--jobs", "2", "--no-compare"],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        t0 = time.perf_counter()
        for line in proc.stderr:
            if line.startswith("  strings 1:"):
                break
        started = time.perf_counter() - t0
        time.sleep(1.0)  # well into the validations
        workers = _children(proc.pid)
        t1 = time.perf_counter()
        proc.send_signal(signal.SIGINT)
        stderr = proc.stderr.read()
        proc.wait()
        seconds = time.perf_counter() - t1
        alive = [w for w in workers if Path(f"/proc/{w}").exists()]
        print(json.dumps({"benchmark": "cli_interrupt", "stage": "validation 1",
                          "validation_began_s": round(started, 2),
                          "exit_after_sigint_s": round(seconds, 3), "exit_code": proc.returncode,
                          "workers": len(workers), "workers_alive_after": len(alive),
                          "output_left": out.exists() or any(Path(tmp).iterdir()),
                          "traceback": "Traceback" in stderr}), flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--no-interrupt", action="store_true")
    args = ap.parse_args()
    print(json.dumps({"benchmark": "host", "cpus": os.cpu_count(),
                      "load_1min": os.getloadavg()[0]}), flush=True)
    bench_help(args.repeat)
    if not args.no_interrupt:
        bench_interrupt()


if __name__ == "__main__":
    main()
