"""Import and mesh at about 1k, 5k and 20k faces; large and hostile imports; one JSON
line per measurement.

    python benchmarks/bench_import_mesh.py [--repeat N] [--large-only | --no-large]

Patterns: the built-in curved pleat and, when ``../shared/patterns`` is there, the wavy
pleats SVG. The edge length for a face count F on a sheet of area A is
sqrt(4 A / (sqrt(3) F)).

Large imports (``"benchmark": "import_large"``), each in a fresh process so that its
figures are its own: process CPU seconds and peak resident memory (``VmHWM``, which
includes the interpreter and its imports, ``baseline_rss_mb``), and what happened
(imported, or the error's first words). Files are generated in a temporary folder:

* ``random-2000-long``: 2,000 random lines across a 400 px sheet (about 870,000 segment
  pairs, 430,000 crossings), default limits: refused with the pair count;
* ``random-2000-long-unlimited``: the same with the pair limit at 2,000,000 and a
  0.001 mm merge tolerance: what noding it costs;
* ``random-2000-short``: 2,000 random lines of up to 10% of the sheet, 0.001 mm merge
  tolerance: imported;
* ``grid-690``: 690 mountain lines across and 690 valley lines down (476,100 pairs and
  crossings, just under the limit), 0.01 mm merge tolerance: imported;
* ``random-19k-tiny``: 19,000 random lines 2 px long (just under the element limit),
  0.0001 mm merge tolerance: imported;
* ``curves-19k``: 19,000 cubic Bezier paths on a grid (curves cost most per element);
* ``random-650k``: 650,000 random lines (a 47 MB file): refused by the element count.
"""
from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from stringfold.planner import load_pattern
from stringfold.planner.mesh.meshing import mesh_pattern

SHARED = Path(__file__).resolve().parents[2] / "shared" / "patterns"


def best_of(func, repeat):
    best, out = math.inf, None
    for _ in range(repeat):
        t = time.perf_counter()
        out = func()
        best = min(best, time.perf_counter() - t)
    return best, out


HEAD = '<svg xmlns="http://www.w3.org/2000/svg" width="400" height="400" viewBox="0 0 400 400">'
RECT = '<rect x="0" y="0" width="400" height="400" fill="none" stroke="#000"/>'


def write_lines(path: Path, a: np.ndarray, b: np.ndarray) -> Path:
    rows = [HEAD, RECT] + [
        f'<line x1="{p[0]:.3f}" y1="{p[1]:.3f}" x2="{q[0]:.3f}" y2="{q[1]:.3f}" '
        f'stroke="{"red" if i % 2 else "blue"}"/>' for i, (p, q) in enumerate(zip(a, b))]
    path.write_text("\n".join(rows + ["</svg>"]))
    return path


def random_long(path: Path, n: int) -> Path:
    rng = np.random.default_rng(1)
    return write_lines(path, rng.uniform(0, 400, (n, 2)), rng.uniform(0, 400, (n, 2)))


def random_short(path: Path, n: int) -> Path:
    rng = np.random.default_rng(2)
    c = rng.uniform(21, 379, (n, 2))
    ang = rng.uniform(0, math.pi, n)
    d = np.stack([np.cos(ang), np.sin(ang)], 1) * rng.uniform(10, 20, n)[:, None]
    return write_lines(path, c - d, c + d)


def random_tiny(path: Path, n: int) -> Path:
    """n random lines 2 px long (a file near the element limit)."""
    rng = np.random.default_rng(5)
    c = rng.uniform(3, 397, (n, 2))
    ang = rng.uniform(0, math.pi, n)
    d = np.stack([np.cos(ang), np.sin(ang)], 1)
    return write_lines(path, c - d, c + d)


def curves(path: Path, n: int) -> Path:
    """n small cubic Bezier paths, one per cell of a grid (they do not touch)."""
    side = int(math.ceil(math.sqrt(n)))
    cell = 396 / side
    rows = [HEAD, RECT]
    for i in range(n):
        x, y = 2 + cell * (i % side), 2 + cell * (i // side)
        rows.append(f'<path d="M {x:.3f},{y + cell / 2:.3f} c {cell / 4:.3f},{-cell / 3:.3f} '
                    f'{cell / 2:.3f},{cell / 3:.3f} {0.8 * cell:.3f},0" fill="none" '
                    f'stroke="{"red" if i % 2 else "blue"}"/>')
    path.write_text("\n".join(rows + ["</svg>"]))
    return path


def grid(path: Path, n: int) -> Path:
    """n mountain lines across, n valley lines down, jittered."""
    rng = np.random.default_rng(3)
    step = 398 / n
    ys, xs = (np.linspace(1, 399, n) + rng.uniform(-step / 4, step / 4, n) for _ in range(2))
    rows = [HEAD, RECT]
    rows += [f'<line x1="0.5" y1="{y:.4f}" x2="399.5" y2="{y:.4f}" stroke="red"/>' for y in ys]
    rows += [f'<line x1="{x:.4f}" y1="0.5" x2="{x:.4f}" y2="399.5" stroke="blue"/>' for x in xs]
    path.write_text("\n".join(rows + ["</svg>"]))
    return path


# Peak memory from VmHWM, which starts afresh at exec (ru_maxrss of a child inherits the
# parent's peak at fork on Linux).
CHILD = """
import json, sys, time
from stringfold.planner import PatternError, load_pattern
from stringfold.planner.patterns.limits import ImportLimits
def peak_mb():
    for row in open("/proc/self/status"):
        if row.startswith("VmHWM:"):
            return int(row.split()[1]) / 1024
path, merge_tol, pairs = sys.argv[1], sys.argv[2], sys.argv[3]
base = peak_mb()
t = time.process_time()
try:
    kw = {"merge_tol": float(merge_tol)} if merge_tol != "-" else {}
    if pairs != "-":
        kw["limits"] = ImportLimits(max_segment_pairs=int(pairs))
    p = load_pattern(path, **kw)
    outcome = f"imported: {len(p.creases)} creases, {len(p.vertices)} vertices, {len(p.edges)} edges"
except PatternError as exc:
    outcome = "refused: " + exc.reason[:160]
print(json.dumps({"cpu_s": round(time.process_time() - t, 2),
                  "maxrss_mb": round(peak_mb()),
                  "baseline_rss_mb": round(base), "outcome": outcome}))
"""

LARGE = [  # name, writer, size, merge tolerance (mm), pair limit
    ("random-2000-long", random_long, 2000, "-", "-"),
    ("random-2000-long-unlimited", random_long, 2000, "0.001", "2000000"),
    ("random-2000-short", random_short, 2000, "0.001", "-"),
    ("grid-690", grid, 690, "0.01", "-"),
    ("random-19k-tiny", random_tiny, 19_000, "0.0001", "-"),
    ("curves-19k", curves, 19_000, "0.0001", "-"),
    ("random-650k", random_long, 650_000, "-", "-"),
]


def large_imports() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        for name, writer, n, merge_tol, pairs in LARGE:
            path = writer(Path(tmp) / f"{name}.svg", n)
            out = subprocess.run([sys.executable, "-c", CHILD, str(path), merge_tol, pairs],
                                 capture_output=True, text=True, check=True)
            row = {"benchmark": "import_large", "case": name,
                   "file_kb": round(path.stat().st_size / 1024)}
            row.update(json.loads(out.stdout.strip().splitlines()[-1]))
            print(json.dumps(row), flush=True)
            path.unlink()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    which = ap.add_mutually_exclusive_group()
    which.add_argument("--large-only", action="store_true", help="only the large imports")
    which.add_argument("--no-large", action="store_true", help="skip the large imports")
    args = ap.parse_args()
    if not args.large_only:
        import_and_mesh(args.repeat)
    if not args.no_large:
        large_imports()


def import_and_mesh(repeat: int) -> None:
    specs = ["builtin:curved-pleat"]
    wavy = SHARED / "origamisimulator" / "Curved_wavy_pleats.svg"
    if wavy.exists():
        specs.append(str(wavy))
    for spec in specs:
        for target in (1_000, 5_000, 20_000):
            probe = load_pattern(spec)
            length = math.sqrt(4 * probe.area / (math.sqrt(3) * target))
            t_import, pattern = best_of(lambda: load_pattern(spec, epsilon=length / 2), repeat)
            t_mesh, mesh = best_of(lambda: mesh_pattern(pattern, length), repeat)
            print(json.dumps({
                "benchmark": "import_mesh", "pattern": spec.split("/")[-1],
                "target_faces": target, "faces": len(mesh.faces), "edge_length_mm": round(length, 4),
                "import_s": round(t_import, 4), "mesh_s": round(t_mesh, 4),
            }), flush=True)


if __name__ == "__main__":
    main()
