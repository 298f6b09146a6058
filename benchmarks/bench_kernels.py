"""The compiled kernels against the numpy code they replace, on a folded pose.

    python benchmarks/bench_kernels.py [--edge-length 2.4] [--max-angle 60] [--repeat 20]

Pattern: ``../shared/patterns/origamisimulator/Curved_wavy_pleats.svg`` (the built-in curved
pleat when it is missing), meshed at ``--edge-length`` and folded to ``--max-angle``; the
last pose is the input. One JSON line per operation: the best and the median of
``--repeat`` calls in milliseconds, numpy and compiled (numba, after a warm-up call that
loads or compiles the kernel), and their ratio:

* ``gauss_newton_blocks``: :meth:`PrismModel.system_values` (blocks and gradient);
* ``energy``: :meth:`PrismModel.energy`;
* ``helical_update``: every face's screw step;
* ``assembly_scatter``: the blocks summed into the matrix's data (:meth:`BlockPattern.summed`);
* ``face_pairs``: :func:`overlapping_faces` (k-d trees against the grid);
* ``barrier_candidates``: :func:`vertex_face_pairs` at the barrier's reach;
* ``penetration_test``: :meth:`PoseQueries.penetrates` of the pose itself (every pair tested).
"""
from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as the CLI does, before numpy loads

import numpy as np  # noqa: E402

from stringfold.planner import load_pattern  # noqa: E402
from stringfold.planner.mesh.meshing import mesh_pattern  # noqa: E402
from stringfold.planner.motion.folding import FoldSettings, build_model, fold_motion  # noqa: E402
from stringfold.planner.sim import collision, jit, screws, sparse_pattern  # noqa: E402
from stringfold.planner.sim.contact import ContactGuard  # noqa: E402
from stringfold.planner.sim.primo import RigidState, helical_update  # noqa: E402

HERE = Path(__file__).resolve().parent
WAVY = HERE.parents[1] / "shared" / "patterns" / "origamisimulator" / "Curved_wavy_pleats.svg"


class _NumpyOnly:
    """While active, every caller sees no compiled kernels (the numpy code runs)."""

    def __enter__(self):
        self.saved = (screws.compiled, collision.kernels, sparse_pattern.kernels)
        screws.compiled = lambda: None
        collision.kernels = sparse_pattern.kernels = lambda name: None

    def __exit__(self, *exc):
        screws.compiled, collision.kernels, sparse_pattern.kernels = self.saved


def _time(fn, repeat: int) -> tuple[float, float]:
    fn()  # warm-up: loads (or compiles) a kernel
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return 1e3 * min(ts), 1e3 * float(np.median(ts))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--pattern", default=str(WAVY) if WAVY.exists() else "builtin:curved-pleat")
    ap.add_argument("--edge-length", type=float, default=2.4)
    ap.add_argument("--max-angle", type=float, default=60.0)
    ap.add_argument("--repeat", type=int, default=20)
    a = ap.parse_args()
    if jit.kernels("prism_kernels") is None:
        raise SystemExit("numba is not available (or STRINGFOLD_NO_NUMBA is set): nothing to compare")
    mesh = mesh_pattern(load_pattern(a.pattern, epsilon=a.edge_length), a.edge_length)
    settings = FoldSettings(max_angle_deg=a.max_angle, poses=2)
    motion = fold_motion(mesh, settings)
    model, mean_edge = build_model(mesh, settings)
    model.alpha = np.radians(a.max_angle) * np.sign(model.fold_angles(RigidState(motion.R[-1], motion.trans[-1])))
    state = RigidState(motion.R[-1], motion.trans[-1])
    rng = np.random.default_rng(0)
    u = 1e-3 * rng.normal(size=(model.n_faces, 6))
    pattern = model.block_pattern(0)
    guard = ContactGuard(mesh, model, mean_edge, settings)
    V = model.vertex_positions(state)
    faces = mesh.faces
    values = model.system_values(state)[0]

    def fresh(fn):  # no value remembered for the state
        return lambda: (model._state_cache.clear(), fn())

    ops = {
        "gauss_newton_blocks": fresh(lambda: model.system_values(state)),
        "energy": fresh(lambda: model.energy(state)),
        "helical_update": lambda: helical_update(state, u, 0.5),
        "assembly_scatter": lambda: pattern.summed(values),
        "face_pairs": lambda: collision.overlapping_faces(*collision.face_geometry(V, faces)[1:]),
        "barrier_candidates": lambda: collision.vertex_face_pairs(
            V, faces, mesh.vertices, 2 * guard.dhat, guard.exclude, None, guard.rest_faces),
        "penetration_test": lambda: guard.queries(V).penetrates(V),
    }
    for name, fn in ops.items():
        with _NumpyOnly():
            np_best, np_med = _time(fn, a.repeat)
        best, med = _time(fn, a.repeat)
        print(json.dumps({"benchmark": "kernels", "op": name, "faces": int(model.n_faces),
                          "edges": int(len(model.fi)), "numpy_ms": [round(np_best, 2), round(np_med, 2)],
                          "compiled_ms": [round(best, 2), round(med, 2)],
                          "ratio_best": round(np_best / max(best, 1e-9), 1)}), flush=True)


if __name__ == "__main__":
    main()
