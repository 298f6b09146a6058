"""Time per image of sheet tracking: marker detection and per-marker poses, and the match.

    python benchmarks/bench_tracking.py [--plan DIR] [--sizes 640x480 1280x960]
                                        [--markers 10 20 30] [--repeat 20] [--t 0.6]
                                        [--refinement subpix apriltag]

Images are rendered by calibration.synthetic_camera (pose at fold progress ``--t``, camera
500 mm from the sheet, 25 degrees off its mean normal, the same field of view at every size:
fx = 1.17 x width, 2 grey levels of noise, 0.7 px blur). Layouts of 10 and 20 markers are
16 mm squares, 30 markers 12 mm squares (that many do not fit at 16 mm on the 150 mm
pleat). Without ``--plan`` the small plan of the tests is made first (builtin curved-pleat,
3 pleats, about 10 s). Prints JSON lines: image size, markers placed and seen, median
seconds of ``observe`` (detection + IPPE_SQUARE per marker) and of ``match`` (all target
poses and the refinement), t error and the RMS residual over the diagonal.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from stringfold.calibration.camera_model import CameraModel
from stringfold.calibration.marker_placement import layout_for_plan
from stringfold.calibration.sheet_tracking import SheetTracker
from stringfold.calibration.synthetic_camera import look_at, render_sheet


def small_plan(folder: Path):
    from stringfold.planner import PlanOptions, StringOptions, load_pattern, make_plan, save_plan

    pattern = load_pattern("builtin:curved-pleat?pleats=3", epsilon=12.0)
    plan = make_plan(pattern, PlanOptions(strings=StringOptions(omega=0.01, solutions=1),
                                          rounds=1), edge_length=12.0, compare=False)
    return save_plan(plan, folder)[0]


def view(V, F, distance=500.0, tilt_deg=25.0):
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    n = np.cross(b - a, c - a).sum(0)
    n /= np.linalg.norm(n)
    side = np.cross(n, [1.0, 0, 0])
    side /= np.linalg.norm(side)
    d = np.cos(np.deg2rad(tilt_deg)) * n + np.sin(np.deg2rad(tilt_deg)) * side
    return look_at(V.mean(0) + distance * d, V.mean(0), up=-np.cross(d, [1.0, 0, 0]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 2)[2])
    ap.add_argument("--plan", type=Path, help="plan folder (default: make the small one)")
    ap.add_argument("--sizes", nargs="+", default=["640x480", "1280x960"],
                    help="image sizes WxH in pixels")
    ap.add_argument("--markers", nargs="+", type=int, default=[10, 20, 30],
                    help="markers on the sheet")
    ap.add_argument("--repeat", type=int, default=20, help="timed runs per case")
    ap.add_argument("--t", type=float, default=0.6, help="fold progress of the pose")
    ap.add_argument("--refinement", nargs="+", default=["subpix"],
                    choices=["subpix", "apriltag"], help="ArUco corner refinement")
    args = ap.parse_args(argv)

    if args.plan is None:
        tmp = tempfile.mkdtemp(prefix="bench-tracking-")
        record = small_plan(Path(tmp))
    else:
        from stringfold.planner import read_plan

        record = read_plan(args.plan)
    z = record.arrays
    i = int(np.argmin(np.abs(z["target_t"] - args.t)))
    V, F, t_true = z["target_vertices"][i], z["faces"], float(z["target_t"][i])
    R, tvec = view(V, F)
    for size in args.sizes:
        w, h = (int(v) for v in size.lower().split("x"))
        f = 1.17 * w
        cam = CameraModel([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1]],
                          [-0.08, 0.03, 0, 0, 0], (w, h))
        for m in args.markers:
            side = 16.0 if m <= 20 else 12.0
            gap = 8.0 if m <= 20 else 5.0
            layout = layout_for_plan(record, marker_mm=side, gap_mm=gap, count=m)
            img = render_sheet(V, F, layout, cam, R, tvec, noise_sigma=2.0, blur_sigma=0.7,
                               seed=1)
            for ref in args.refinement:
                tracker = SheetTracker(cam, layout, record, corner_refinement=ref)
                obs_s, match_s = [], []
                res, obs = None, None
                for _ in range(args.repeat):
                    t0 = time.perf_counter()
                    obs = tracker.observe(img)
                    t1 = time.perf_counter()
                    obs_s.append(t1 - t0)
                    if len(obs) >= tracker.min_markers:
                        res = tracker.match(obs)
                        match_s.append(time.perf_counter() - t1)
                print(json.dumps({
                    "image": size, "markers": len(layout), "marker_mm": side,
                    "seen": len(obs), "refinement": ref,
                    "observe_s": round(statistics.median(obs_s), 4),
                    "match_s": round(statistics.median(match_s), 4) if match_s else None,
                    "t_true": round(t_true, 4),
                    "t_err": None if res is None else round(res.t_est - t_true, 4),
                    "rms_rel": None if res is None else round(res.rms_rel, 5),
                }), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
