"""Round-trip latency of the emulated bus against the wire-time floor.

    python benchmarks/bench_bus.py [--bauds 57600 1000000] [--servos 4] [--repeat 200]
                                   [--return-delay 0] [--in-process]

Client: the real dynamixel_sdk (ping of one servo, GroupSyncRead and its fastSyncRead of
Present Position from every servo). Server: ``python -m stringfold.firmware_sim`` in its own process
(so client and bus do not share an interpreter lock), or in this process with
``--in-process``. The floor is the wire time of the bytes at 10 bits per byte, request plus
replies, plus the Return Delay Time of every answering servo (one for a fast read):

    ping             (10 + 14) bytes                     + 1 delay
    sync read        (14 + n) + n * (11 + 4) bytes        + n delays
    fast sync read   (14 + n) + (8 + n * (4 + 4)) bytes   + 1 delay

Prints a table (median and 90th percentile of the successful round trips, the floor, the
median overhead above the floor, and how many round trips failed: an in-process bus can
be starved of the interpreter lock by the SDK's busy-polling read loop).

Reply latency against a plant (issue 11)::

    python benchmarks/bench_bus.py --plan PLAN_DIR [--bauds 57600] [--repeat 2000]
                                   [--busy] [--plant-thread]

runs ``stringfold sim-bus --plan PLAN_DIR`` (one winch per thread, the plant in its own
process) and times sync reads of Present Position from every servo: median, p99, max and
how many missed the SDK's reply window (its packet timeout: the reply's bytes + 2 x 16 ms
latency timer + 2 ms). ``--busy`` keeps every core busy meanwhile (one ``while True:
pass`` process per core, killed afterwards); ``--plant-thread`` serves the same bus with the
plant on a thread of the bus process (the design before issue 11), for comparison.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from dynamixel_sdk import COMM_SUCCESS, GroupSyncRead, PacketHandler, PortHandler

from stringfold.firmware_sim.control_table import (
    CONTROL_TABLES,
    RETURN_DELAY_UNIT_S,
    Item,
    Model,
)
from stringfold.firmware_sim.protocol import INSTRUCTION_OVERHEAD, STATUS_OVERHEAD
from stringfold.firmware_sim.pty_line import BITS_PER_BYTE

PRESENT = CONTROL_TABLES[Model.XM430_W350][Item.PRESENT_POSITION]
ADDR_PRESENT, SIZE_PRESENT = PRESENT.address, PRESENT.size


def floors(baud: int, n: int, delay_s: float) -> dict[str, float]:
    """Wire time (s) of each operation with ``n`` servos answering after ``delay_s``."""
    byte = BITS_PER_BYTE / baud
    ping = INSTRUCTION_OVERHEAD + STATUS_OVERHEAD + 3  # model number (2), firmware (1)
    sync_request = INSTRUCTION_OVERHEAD + 4 + n  # address, length, the IDs
    return {
        "ping": ping * byte + delay_s,
        "sync read": (sync_request + n * (STATUS_OVERHEAD + SIZE_PRESENT)) * byte
        + n * delay_s,
        # one packet: header, ID, LEN, INST, then per servo ERR, ID, data, CRC
        "fast sync read": (sync_request + (8 + n * (4 + SIZE_PRESENT))) * byte + delay_s,
    }


def measure(path: str, baud: int, ids: list[int], repeat: int) -> dict[str, list[float]]:
    port = PortHandler(path)
    if not port.openPort() or not port.setBaudRate(baud):
        raise SystemExit(f"cannot open {path} at {baud}")
    ph = PacketHandler(2.0)
    sr = GroupSyncRead(port, ph, ADDR_PRESENT, SIZE_PRESENT)
    for i in ids:
        sr.addParam(i)
    ops = {
        "ping": lambda: ph.ping(port, ids[0])[1],
        "sync read": sr.txRxPacket,
        "fast sync read": sr.fastSyncRead,
    }
    times: dict[str, list[float]] = {k: [] for k in ops}
    failures: dict[str, int] = {k: 0 for k in ops}
    for name, op in ops.items():
        for _ in range(5):  # warm up
            op()
        for _ in range(repeat):
            t = time.perf_counter()
            try:
                result = op()
            except IndexError:  # the SDK's fast read parser on a short packet
                result = -1
            dt = time.perf_counter() - t
            if result != COMM_SUCCESS:
                failures[name] += 1
                time.sleep(0.05)  # let the bus drain before the next request
                continue
            times[name].append(dt)
    port.closePort()
    return times, failures


#: A bus with a winch plant on a thread of its own process (the pre-issue-11 design).
PLANT_THREAD_SERVER = """
import sys, threading
from stringfold.firmware_sim.bus import SimBus
from stringfold.firmware_sim.winch_plant import plant_from_plan
ids = [int(i) for i in sys.argv[2].split(",")]
bus = SimBus.from_ids(ids, baud=int(sys.argv[3]), return_delay=0,
                      plant=plant_from_plan(sys.argv[1], ids)).start()
print(bus.device_path, flush=True)
threading.Event().wait()
"""


def plan_servos(plan_dir: str) -> list[int]:
    """One servo ID per thread of the plan (1..q)."""
    import json

    doc = json.loads((Path(plan_dir) / "plan.json").read_text())
    return list(range(1, len(doc["schedule"]["length_mm"][0]) + 1))


def sync_read_latency(path: str, baud: int, ids: list[int], repeat: int):
    """Times (s) of ``repeat`` sync reads that succeeded, and how many missed the window."""
    port = PortHandler(path)
    if not port.openPort() or not port.setBaudRate(baud):
        raise SystemExit(f"cannot open {path} at {baud}")
    sr = GroupSyncRead(port, PacketHandler(2.0), ADDR_PRESENT, SIZE_PRESENT)
    for i in ids:
        sr.addParam(i)
    for _ in range(20):  # warm up
        sr.txRxPacket()
    times, misses = [], 0
    for _ in range(repeat):
        t = time.perf_counter()
        result = sr.txRxPacket()
        dt = time.perf_counter() - t
        if result != COMM_SUCCESS:
            misses += 1
            time.sleep(0.05)
            continue
        times.append(dt)
    port.closePort()
    return times, misses


def sdk_window_s(baud: int, n: int) -> float:
    """dynamixel_sdk's packet timeout for a sync read of n Present Positions (s)."""
    byte_ms = 1000.0 / baud * 10.0
    return (byte_ms * n * (STATUS_OVERHEAD + SIZE_PRESENT) + 2 * 16.0 + 2.0) / 1000.0


def main_plan(args) -> None:
    """The reply-latency table against ``stringfold sim-bus --plan`` (see the docstring)."""
    ids = plan_servos(args.plan)
    spinners = []
    rows = []
    try:
        if args.busy:
            spinners = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
                        for _ in range(os.cpu_count() or 1)]
        for baud in args.bauds:
            if args.plant_thread:
                cmd = [sys.executable, "-c", PLANT_THREAD_SERVER, str(args.plan),
                       ",".join(map(str, ids)), str(baud)]
            else:
                cmd = [sys.executable, "-m", "stringfold.firmware_sim", "--servos",
                       ",".join(map(str, ids)), "--baud", str(baud), "--return-delay", "0",
                       "--plan", str(args.plan)]
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
            try:
                path = proc.stdout.readline().strip()
                time.sleep(1.0)  # the plant is stepping
                times, misses = sync_read_latency(path, baud, ids, args.repeat)
            finally:
                proc.terminate()
                proc.wait(timeout=30)
            ts = sorted(times) or [float("nan")]
            rows.append((baud, statistics.median(ts) * 1e3, ts[int(0.99 * (len(ts) - 1))] * 1e3,
                         ts[-1] * 1e3, sdk_window_s(baud, len(ids)) * 1e3, misses))
    finally:
        for sp in spinners:  # by pid, each one we started
            sp.kill()
            sp.wait()
    where = "plant on a thread of the bus process" if args.plant_thread else "plant in its own process"
    print(f"sync read of {len(ids)} servos against sim-bus --plan ({where}), "
          f"{'every core busy' if args.busy else 'idle'}, {args.repeat} round trips")
    print(f"{'baud':>8} {'median ms':>10} {'p99 ms':>8} {'max ms':>8} {'window ms':>10} "
          f"{'missed':>6}")
    for baud, med, p99, mx, window, missed in rows:
        print(f"{baud:>8} {med:>10.3f} {p99:>8.3f} {mx:>8.3f} {window:>10.2f} {missed:>6}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n", 2)[2])
    ap.add_argument("--bauds", type=int, nargs="+", default=[57600, 1_000_000],
                    help="line speeds to measure (default 57600 1000000)")
    ap.add_argument("--servos", type=int, default=4, help="servos on the bus (default 4)")
    ap.add_argument("--repeat", type=int, default=200, help="round trips per row (default 200)")
    ap.add_argument("--return-delay", type=int, default=0,
                    help="Return Delay Time register, 2 us units (default 0; factory 250)")
    ap.add_argument("--in-process", action="store_true",
                    help="run the bus in this process instead of a subprocess")
    ap.add_argument("--plan", help="reply latency against sim-bus --plan PLAN (a plan folder)")
    ap.add_argument("--busy", action="store_true", help="with --plan: every core busy")
    ap.add_argument("--plant-thread", action="store_true",
                    help="with --plan: the plant on a thread of the bus process (before issue 11)")
    args = ap.parse_args()
    if args.plan is not None:
        main_plan(args)
        return
    ids = list(range(1, args.servos + 1))
    delay_s = args.return_delay * RETURN_DELAY_UNIT_S
    rows = []
    for baud in args.bauds:
        if args.in_process:
            from stringfold.firmware_sim.bus import SimBus
            bus = SimBus.from_ids(ids, baud=baud, return_delay=args.return_delay).start()
            path, stop = bus.device_path, bus.stop
        else:
            proc = subprocess.Popen(
                [sys.executable, "-m", "stringfold.firmware_sim", "--servos", ",".join(map(str, ids)),
                 "--baud", str(baud), "--return-delay", str(args.return_delay)],
                stdout=subprocess.PIPE, text=True)
            path = proc.stdout.readline().strip()

            def stop(proc=proc):
                proc.terminate()
                proc.wait(timeout=10)
        try:
            times, failures = measure(path, baud, ids, args.repeat)
        finally:
            stop()
        for name, floor in floors(baud, len(ids), delay_s).items():
            ts = sorted(times[name])
            med = statistics.median(ts)
            p90 = ts[int(0.9 * (len(ts) - 1))]
            rows.append((baud, name, med * 1e3, p90 * 1e3, floor * 1e3, (med - floor) * 1e3,
                         failures[name]))
    print(f"{len(ids)} servos, return delay {delay_s * 1e6:.0f} us, "
          f"{'in-process' if args.in_process else 'bus in a subprocess'}, {args.repeat} round trips")
    print(f"{'baud':>8} {'operation':<15} {'median ms':>10} {'p90 ms':>8} {'floor ms':>9} "
          f"{'over ms':>8} {'failed':>6}")
    for baud, name, med, p90, floor, over, failed in rows:
        print(f"{baud:>8} {name:<15} {med:>10.3f} {p90:>8.3f} {floor:>9.3f} {over:>8.3f} "
              f"{failed:>6}")


if __name__ == "__main__":
    main()
