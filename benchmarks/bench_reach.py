"""Planning reach: ``stringfold plan`` with default options on every shared pattern and
every built-in, one row each (issue 14).

    python benchmarks/bench_reach.py [--out DIR] [--only SUBSTRING ...] [--timeout S]

Patterns: every file of ``../shared/patterns`` (SVG and FOLD) and every ``builtin:`` name.
Each plan runs as its own ``stringfold plan PATTERN -o DIR/NAME`` process (what a user
runs; a crash or a refusal is a row, not the end of the table). Prints a Markdown table:
faces, candidates kept, strings, threads, winches, worst Hausdorff (% of the diagonal),
validated, seconds (wall, the process), the target motion's final mean fold (a plan
validates against the target motion it has: one that stopped early is a partial fold), and
the first words of why not, then one JSON line per pattern.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

SHARED = Path(__file__).resolve().parents[2] / "shared" / "patterns"


def patterns() -> list[str]:
    from stringfold.planner.patterns.builtins import BUILTIN_PATTERNS as BUILTINS

    files = sorted(str(p) for p in SHARED.rglob("*") if p.suffix.lower() in (".svg", ".fold"))
    return files + [f"builtin:{name}" for name in sorted(BUILTINS)]


def row(spec: str, out: Path, timeout: float) -> dict:
    name = Path(spec).stem if not spec.startswith("builtin:") else spec.replace(":", "-")
    folder = out / name
    t0 = time.perf_counter()
    try:
        proc = subprocess.run([sys.executable, "-m", "stringfold.planner.cli", "plan", spec,
                               "-o", str(folder)], capture_output=True, text=True, timeout=timeout)
        rc, err = proc.returncode, proc.stderr.strip().splitlines()[-1:] or [""]
    except subprocess.TimeoutExpired:
        rc, err = None, [f"timed out after {timeout:g} s"]
    seconds = time.perf_counter() - t0
    r = {"pattern": name, "exit": rc, "seconds": round(seconds, 1)}
    plan = folder / "plan.json"
    if rc == 0 and plan.exists():
        d = json.loads(plan.read_text())
        sol = d["solutions"][d["chosen"]]
        r.update(faces=d["mesh"]["faces"],
                 fold_deg=d["motion"]["mean_fold_deg_final"],
                 motion_stop=d["motion"]["stop_reason"].split(":")[0][:60],
                 candidates=d["rounds"][sol["round"] - 1]["candidates"]["after_pruning"],
                 strings=len(sol["strings"]), threads=len(sol["loops"]),
                 winches=max(d["schedule"]["winch"]),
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
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    t0 = time.perf_counter()
    for spec in patterns():
        if args.only and not any(s in spec for s in args.only):
            continue
        rows.append(row(spec, out, args.timeout))
        print(json.dumps(rows[-1]), flush=True)
    print(f"\n| pattern | faces | target fold | candidates | strings | threads | winches | Hausdorff | validated | s | why not |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['pattern']} | {r.get('faces', '')} | {r.get('fold_deg', '')} | {r.get('candidates', '')} | "
              f"{r.get('strings', '')} | {r.get('threads', '')} | {r.get('winches', '')} | "
              f"{str(r.get('hausdorff_pct', '')) + '%' if 'hausdorff_pct' in r else ''} | "
              f"{'yes' if r['validated'] else 'no'} | {r['seconds']:.0f} | {r['why'][:90]} |")
    print(f"\ntotal {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
