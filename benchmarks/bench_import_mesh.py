"""Import and mesh at about 1k, 5k and 20k faces; one JSON line per measurement.

    python benchmarks/bench_import_mesh.py [--repeat N]

Patterns: the built-in curved pleat and, when ``../shared/patterns`` is there, the wavy
pleats SVG. The edge length for a face count F on a sheet of area A is
sqrt(4 A / (sqrt(3) F)).
"""
from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    specs = ["builtin:curved-pleat"]
    wavy = SHARED / "origamisimulator" / "Curved_wavy_pleats.svg"
    if wavy.exists():
        specs.append(str(wavy))
    for spec in specs:
        for target in (1_000, 5_000, 20_000):
            probe = load_pattern(spec)
            length = math.sqrt(4 * probe.area / (math.sqrt(3) * target))
            t_import, pattern = best_of(lambda: load_pattern(spec, epsilon=length / 2), args.repeat)
            t_mesh, mesh = best_of(lambda: mesh_pattern(pattern, length), args.repeat)
            print(json.dumps({
                "benchmark": "import_mesh", "pattern": spec.split("/")[-1],
                "target_faces": target, "faces": len(mesh.faces), "edge_length_mm": round(length, 4),
                "import_s": round(t_import, 4), "mesh_s": round(t_mesh, 4),
            }), flush=True)


if __name__ == "__main__":
    main()
