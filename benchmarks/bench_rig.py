"""Control-cycle time of the rig against the wire-time floor.

    python benchmarks/bench_rig.py [--bauds 57600 1000000] [--max-winches 8] [--repeat 100]
                                   [--in-process] [--json]

One control cycle of rig.fold_runner.FoldRunner is ONE Sync Write of goal positions and ONE
(Fast, when the firmware has it) Sync Read of its 9-byte monitor block (rig.monitor) (torque enable, hardware error status, bus
watchdog, present current, present position, mapped through indirect addresses):
FoldRunner.exchange(). The
servos are ``python -m stringfold.firmware_sim`` in its own process (return delay 0), or in this
process with ``--in-process``. The floor is the wire time at 10 bits per byte:

    sync write   14 + 5 n bytes
    sync read    (14 + n) + n * (11 + 9) bytes
    fast sync read (14 + n) + 8 + n * (4 + 9) bytes (rig.link_budget, the floor printed)

For 1..N winches it prints the median and 90th percentile cycle time, the floor, and the
highest control rate the median allows; ``--json`` prints one JSON object per row instead.
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time

from stringfold.rig import FoldRunner, MotorsBus, RigError, SafetyEnvelope, Winch
from stringfold.rig.monitor import MONITOR_SIZE


def floor_s(baud: int, n: int) -> float:
    return ((14 + 5 * n) + (14 + n) + n * (11 + MONITOR_SIZE)) * 10.0 / baud


def measure(path: str, baud: int, n: int, repeat: int) -> tuple[list[float], int, float]:
    ids = list(range(1, n + 1))
    with MotorsBus(path, ids, baud=baud) as bus:
        runner = FoldRunner(bus, [Winch(i, k) for k, i in enumerate(ids)], SafetyEnvelope(),
                            num_retry=2)
        runner.prepare()
        homes = runner.home()
        runner.num_retry = 0  # time single tries; failures are counted
        times, failed = [], 0
        try:
            for k in range(repeat + 5):
                goals = {i: homes[i] + (k % 2) for i in ids}
                t = time.perf_counter()
                try:
                    runner.exchange(goals)
                except RigError:  # a lost reply (counted; the rig retries it)
                    failed += 1
                    time.sleep(0.05)
                    continue
                if k >= 5:
                    times.append(time.perf_counter() - t)
        finally:
            runner.num_retry = 2
            runner.safe_stop()
    return times, failed, runner.link.budget.wire_time_s  # the read the runner chose


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n", 2)[2])
    ap.add_argument("--bauds", type=int, nargs="+", default=[57600, 1_000_000],
                    help="line speeds (default 57600 1000000)")
    ap.add_argument("--max-winches", type=int, default=8, help="1..N winches (default 8)")
    ap.add_argument("--repeat", type=int, default=100, help="cycles per row (default 100)")
    ap.add_argument("--in-process", action="store_true",
                    help="run the emulated bus in this process instead of a subprocess")
    ap.add_argument("--json", action="store_true", help="JSON lines instead of a table")
    args = ap.parse_args()
    ids = list(range(1, args.max_winches + 1))
    rows = []
    for baud in args.bauds:
        if args.in_process:
            from stringfold.firmware_sim.bus import SimBus

            bus = SimBus.from_ids(ids, baud=baud, return_delay=0).start()
            path, stop = bus.device_path, bus.stop
        else:
            proc = subprocess.Popen(
                [sys.executable, "-m", "stringfold.firmware_sim", "--servos", ",".join(map(str, ids)),
                 "--baud", str(baud), "--return-delay", "0"], stdout=subprocess.PIPE, text=True)
            path = proc.stdout.readline().strip()

            def stop(proc=proc):
                proc.terminate()
                proc.wait(timeout=10)
        try:
            for n in range(1, args.max_winches + 1):
                times, failed, floor = measure(path, baud, n, args.repeat)
                ts = sorted(times)
                med = statistics.median(ts)
                rows.append({"bench": "rig_cycle", "baud": baud, "winches": n,
                             "median_ms": round(med * 1e3, 3),
                             "p90_ms": round(ts[int(0.9 * (len(ts) - 1))] * 1e3, 3),
                             "floor_ms": round(floor * 1e3, 3),
                             "max_rate_hz": round(1.0 / med, 1), "failed": failed,
                             "bus": "in-process" if args.in_process else "subprocess"})
        finally:
            stop()
    if args.json:
        for r in rows:
            print(json.dumps(r))
        return
    print(f"control cycle = 1 sync write + 1 sync read ({MONITOR_SIZE} B), {args.repeat} cycles, "
          f"bus {'in-process' if args.in_process else 'in a subprocess'}, return delay 0")
    print(f"{'baud':>8} {'winches':>7} {'median ms':>10} {'p90 ms':>8} {'floor ms':>9} "
          f"{'max Hz':>7} {'failed':>6}")
    for r in rows:
        print(f"{r['baud']:>8} {r['winches']:>7} {r['median_ms']:>10.3f} {r['p90_ms']:>8.3f} "
              f"{r['floor_ms']:>9.3f} {r['max_rate_hz']:>7.1f} {r['failed']:>6}")


if __name__ == "__main__":
    main()
