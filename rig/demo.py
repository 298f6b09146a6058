"""``stringfold demo``: plan the bundled pattern, fold it on the emulated rig, write the report.

1. ``stringfold plan`` on :data:`DEMO_PATTERN` with its defaults (mesh, target motion,
   strings, one thread per string, a per-thread schedule validated by simulation, the
   fewest winches whose shared schedule still validates, the paper's uniform pull with
   props for comparison);
2. a rehearsal: an emulated bus (:mod:`firmware_sim`, one XM430-W350 winch per winch of the
   schedule, reeling all its threads, at
   1 Mbaud, 10 mm spools) whose winches pull the plan's simulated sheet, driven by the
   rig's :class:`~rig.fold_runner.FoldRunner` exactly as a real rig would be (prepare,
   home, one sync write and one sync read per control cycle, the safety envelope, safe
   stop), then how far the sheet the rig folded is from the plan's target. By default the
   bus is the lockstep one (``firmware_sim.lockstep``: in this process, no pty, a virtual
   clock that the rig's waits advance), so the rehearsal's figures (``cycles``,
   ``stop_reason``, ``reeled_mm``, ``hausdorff_rel_to_final_target``, ...) are the same
   value for value on an idle or a loaded machine; ``--realtime`` rehearses on a pty bus
   on the wall clock (:class:`firmware_sim.bus.SimBus`) instead, whose figures depend on
   how busy the machine is. ``seconds`` is wall time either way and not part of that
   promise;
3. the files: the plan's (report.html gets a "Rehearsal on the emulated rig" section),
   the pattern, mesh, motion and strings, ``rig_log.csv``, ``rehearsal.json`` and
   ``report.json``.

This module is where the rig meets the emulator; the rig itself never imports it. The
planner is used through its public API only (``from stringfold.planner import NAME``).
"""
from __future__ import annotations

import html
import logging
import sys
import time
from contextlib import ExitStack
from pathlib import Path

import numpy as np

from stringfold.planner import EXIT_FAULT, EXIT_OK

log = logging.getLogger(__name__)

__all__ = ["DEMO_PATTERN", "LOCKSTEP_PLANT_PERIOD_S", "register_demo", "rehearse"]

DEMO_PATTERN = "builtin:curved-pleat"
BAUD = 1_000_000
#: Bus time between two steps of the simulated sheet in the lockstep rehearsal (s). On
#: the virtual clock every step is taken (the wall time grows with their number: ~0.3 s
#: each for the demo's sheet); 0.1 s keeps the demo to about a minute and a half and ends
#: the sheet 2.4% of the diagonal from the target (0.02 s, the plant's own: 2.0%, ~4 min).
LOCKSTEP_PLANT_PERIOD_S = 0.1


def _emulated_bus(stack: ExitStack, ids: list[int], plant, realtime: bool):
    """The emulated bus entered on ``stack`` and a :class:`MotorsBus` on it (connected)."""
    from .motors_bus import MotorsBus

    if realtime:
        from stringfold.firmware_sim.bus import SimBus

        sim = stack.enter_context(SimBus.from_ids(ids, baud=BAUD, return_delay=0, plant=plant))
        return stack.enter_context(MotorsBus(sim.device_path, ids, baud=BAUD))
    from stringfold.firmware_sim.lockstep import LockstepBus

    sim = stack.enter_context(LockstepBus.from_ids(ids, plant=plant, baud=BAUD))
    return stack.enter_context(MotorsBus(sim.port_handler(), ids, baud=BAUD,
                                         time_source=sim.clock))


def rehearse(plan_dir: Path, record, *, progress=None, settle_steps: int = 20,
             realtime: bool = False, plant_period_s: float | None = None,
             journal=None) -> dict:
    """Fold the plan on an emulated rig; returns the rehearsal figures (JSON-ready) with
    the rig's :class:`RunLog` under ``"log"`` and the folded sheet under ``"vertices"``.

    The envelope allows the plan's reel plus 10% and its fastest step plus 20%; a run the
    rig stops (a fault) is reported, not raised.

    Parameters
    ----------
    plan_dir : path
        The plan's folder (its winch plant is built from it).
    record : planner PlanRecord
        The plan read back (its schedule and loop names).
    progress : callable, optional
        ``progress(schedule_s, duration_s)`` once per control cycle (s).
    settle_steps : int
        Plant steps the sheet is given to settle after the run (the winches stopped).
    realtime : bool
        False (default): the lockstep bus on its virtual clock, the figures reproducible
        value for value; True: the pty bus on the wall clock. ``seconds`` (wall time of
        the rehearsal) is never reproducible.
    plant_period_s : float, optional
        Bus time between two steps of the simulated sheet (s; default
        :data:`LOCKSTEP_PLANT_PERIOD_S` on the lockstep bus, the winch plant's own on the
        pty bus, where the sheet steps as often as the machine lets it).
    journal : path, optional
        Journal the rehearsal there (:mod:`rig.journal`; a run on the port
        ``"emulated"``); ``"journal_run"`` in the figures is its number.
    """
    from stringfold.firmware_sim.winch_plant import WinchSettings, dry_run_summary, plant_from_plan

    from .envelope import SafetyEnvelope
    from .errors import RunStopped
    from .fold_runner import FoldRunner
    from .winch import Winch, winch_reels

    sched = record.schedule
    # one servo per winch of the schedule: servo k reels winch k's threads
    ids = list(range(1, int(np.max(sched.winch)) + 2))
    if plant_period_s is None and not realtime:
        plant_period_s = LOCKSTEP_PLANT_PERIOD_S
    plant = plant_from_plan(plan_dir, ids, None if plant_period_s is None else
                            WinchSettings(period_s=float(plant_period_s)))
    winches = [Winch(i, k, spool_radius_mm=plant.settings.spool_radius_mm) for k, i in enumerate(ids)]
    # the envelope as SafetyEnvelope.check measures: reel per row and speed per step
    reel = winch_reels(sched, winches)
    speed = np.abs(np.diff(reel, axis=0)) / np.diff(sched.time_s)[:, None]
    envelope = SafetyEnvelope(max_reel_mm=float(1.1 * reel.max() + 1.0),
                              max_payout_mm=float(max(0.0, -reel.min()) + 1.0),
                              max_speed_mm_s=float(1.2 * speed.max() + 0.1))
    t0 = time.perf_counter()
    frames = {"steps": -1, "time_s": [], "vertices": []}
    with ExitStack() as stack:
        bus = _emulated_bus(stack, ids, plant, realtime)
        clock = bus.time_source  # the wall's, or the lockstep bus's virtual one
        runner = FoldRunner(bus, winches, envelope, time_source=clock)
        writer = None
        if journal is not None:
            from .journal import Journal

            j = stack.enter_context(Journal(journal))
            writer = j.start_run(kind="run", port="emulated", servo_ids=ids, plan_dir=plan_dir,
                                 baud=BAUD, winches=winches,
                                 loop_names=record.doc["schedule"]["loops"],
                                 rig_config={"final_reel_mm": reel[-1].round(4).tolist()},
                                 control_hz=runner.control_hz, speed_scale=1.0)
        try:
            runner.prepare()
            runner.home()
            if writer is not None:
                writer.update(winches=[{"servo_id": w.servo_id, "loop_index": w.loop_index,
                                        "spool_radius_mm": w.spool_radius_mm,
                                        "reel_in_positive": w.reel_in_positive,
                                        "home_ticks": w.home_ticks} for w in winches],
                              models={str(k): v for k, v in runner.models.items()})
            def record_sheet(elapsed, total):
                # every new plant step's sheet, at the schedule's time: rehearsal.glb
                snap = plant.snapshot()
                if snap["steps"] != frames["steps"]:
                    frames["steps"] = snap["steps"]
                    frames["time_s"].append(float(elapsed))
                    frames["vertices"].append(snap["vertices"])
                if progress is not None:
                    progress(elapsed, total)

            run_log = runner.run(sched, progress=record_sheet,
                                 loop_names=record.doc["schedule"]["loops"],
                                 sinks=[writer] if writer is not None else ())
        except RunStopped as exc:  # the servos are safe; the rehearsal reports the fault
            run_log = exc.run_log
        finally:
            if writer is not None:
                rl = runner.last_log
                writer.finish("completed" if rl is not None and rl.completed else "stopped",
                              rl.stop_reason if rl is not None else "failed",
                              timing={"control_hz": runner.control_hz} if rl is None else
                              {"control_hz": rl.control_hz, "overruns": rl.overruns,
                               "skipped_slots": rl.skipped_slots, "max_late_s": rl.max_late_s},
                              notes=rl.notes if rl is not None else ())
        steps, deadline = plant.snapshot()["steps"], clock.now() + 30
        while plant.snapshot()["steps"] < steps + settle_steps and clock.now() < deadline:
            clock.sleep(0.05)  # the sheet settles under the stopped winches
    dry = dry_run_summary(plant)
    snap = plant.snapshot()
    return {
        "units": {"length": "mm", "time": "s", "tension": "N"},
        "servos": ids, "model": "XM430-W350", "baud": BAUD,
        "clock": "wall (pty bus)" if realtime else "virtual (lockstep bus)",
        "spool_radius_mm": plant.settings.spool_radius_mm,
        "envelope": {"max_reel_mm": envelope.max_reel_mm, "max_payout_mm": envelope.max_payout_mm,
                     "max_speed_mm_s": envelope.max_speed_mm_s,
                     "current_limit_ma": envelope.current_limit_ma},
        "completed": bool(run_log.completed), "stop_reason": run_log.stop_reason,
        "cycles": int(len(run_log.time_s)),
        "max_tracking_error_mm": np.round(run_log.max_tracking_error_mm, 4).tolist(),
        "winch_threads": [w["loop"] for w in dry["winches"]],
        "reeled_mm": [w["reeled_mm"] for w in dry["winches"]],
        "planned_reel_mm": dry["schedule_reel_mm"],
        "tension_n": [w["tension_n"] for w in dry["winches"]],
        "max_strain": dry["max_strain"],
        "hausdorff_rel_to_final_target": dry["hausdorff_rel_to_final_target"],
        "hausdorff_rel_planned": record.solution["validation"]["hausdorff_rel"][-1],
        "seconds": round(time.perf_counter() - t0, 2),
        **({"journal_run": writer.run_id} if writer is not None else {}),
        "log": run_log, "vertices": snap["vertices"],
        "frames": (np.array(frames["time_s"]), np.array(frames["vertices"])),
    }


def _rehearsal_section(record, r: dict) -> str:
    """HTML of the rehearsal: a verdict, a table, the commanded/present plot, the sheet."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from stringfold.planner import align_rigidly, draw_sheet, png_data_uri

    run_log = r["log"]
    names = r.get("winch_threads") or record.doc["schedule"]["loops"]  # per winch
    fig, ax = plt.subplots(figsize=(7.5, 3.8))
    cmap = plt.get_cmap("tab10")
    for k in range(run_log.commanded_mm.shape[1]):
        ax.plot(run_log.time_s, run_log.commanded_mm[:, k], color=cmap(k % 10), lw=1.5,
                label=names[k] if k < len(names) else str(k))
        ax.plot(run_log.time_s, run_log.present_mm[:, k], ":", color=cmap(k % 10), lw=1.5)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("thread reeled in (mm)")
    ax.set_title("Winches: commanded (solid) and measured (dotted)", fontsize=9)
    ax.legend(fontsize=7, ncol=2)
    ax.grid(alpha=0.3)
    plot = png_data_uri(fig)
    z = record.arrays
    target = z["target_vertices"][-1]
    lim = 0.5 * float(np.ptp(z["rest_vertices"], axis=0).max())
    fig = plt.figure(figsize=(7.0, 3.4))
    a = fig.add_subplot(1, 2, 1, projection="3d")
    draw_sheet(a, target, z["faces"], lim, (0.92, 0.86, 0.72))
    a.set_title("target, t = 1", fontsize=9)
    b = fig.add_subplot(1, 2, 2, projection="3d")
    draw_sheet(b, align_rigidly(r["vertices"], target), z["faces"], lim, (0.75, 0.88, 0.75))
    b.set_title(f"folded on the emulated rig\n{100 * r['hausdorff_rel_to_final_target']:.1f}% "
                "of the diagonal from the target", fontsize=9)
    fig.tight_layout()
    sheets = png_data_uri(fig)
    rows = "".join(
        f"<tr><td class='l'>{html.escape(names[k])}</td><td>{sid}</td>"
        f"<td>{r['planned_reel_mm'][k]:.2f}</td><td>{r['reeled_mm'][k]:.2f}</td>"
        f"<td>{r['max_tracking_error_mm'][k]:.2f}</td><td>{r['tension_n'][k]:.2f}</td></tr>"
        for k, sid in enumerate(r["servos"]))
    verdict = ("completed" if r["completed"] else f"stopped: {html.escape(r['stop_reason'])}")
    return (
        f"<p>The schedule was run by the rig software on an emulated bus of {len(r['servos'])} "
        f"{r['model']} winches ({r['baud']} baud, {r['spool_radius_mm']:g} mm spools; clock: "
        f"{html.escape(r.get('clock', 'wall'))}) whose threads pull the simulated sheet: "
        f"{verdict} in {r['cycles']} control cycles. The folded sheet ends "
        f"{100 * r['hausdorff_rel_to_final_target']:.2f}% of the diagonal from the target "
        f"(the plan's simulation: "
        f"{100 * r['hausdorff_rel_planned']:.2f}%).</p>"
        f"<img alt='winch positions' src='{plot}'><img alt='folded sheet' src='{sheets}'>"
        "<table><tr><th class='l'>threads</th><th>servo</th><th>planned reel (mm)</th>"
        "<th>reeled (mm)</th><th>max tracking error (mm)</th><th>tension at the end (N)</th>"
        f"</tr>{rows}</table>"
    )


def cmd_demo(args) -> int:
    from stringfold.planner import (
        PatternError,
        PlanOptions,
        StageProgress,
        export_mesh,
        format_inspect,
        load_pattern,
        make_plan,
        pattern_to_fold,
        print_plan_summary,
        report_html,
        save_motion,
        save_plan,
        strings_document,
        strings_json,
        strings_svg,
        rehearsal_glb,
        write_bytes_atomic,
        write_files,
        write_json_atomic,
        write_text_atomic,
    )

    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise PatternError("exists and is not a folder", str(out))
    pattern = load_pattern(DEMO_PATTERN, epsilon=args.edge_length)
    print(format_inspect(pattern.summary()))
    progress = StageProgress(args.quiet)
    try:
        plan = make_plan(pattern, PlanOptions(), edge_length=args.edge_length, progress=progress)
    finally:
        progress.close()
    sp = plan.string_plans[plan.solution.round]
    strings = strings_document(sp, pattern.source, plan.options.strings)
    record, _ = save_plan(plan, out)
    write_json_atomic(out / "pattern.fold", pattern_to_fold(pattern))
    export_mesh(plan.mesh, out / "mesh.ply")
    save_motion(plan.motion, out)
    write_files(out, {"strings.json": strings_json(strings),
                      "strings.svg": strings_svg(pattern, sp.points, sp.pairs, strings)})
    print_plan_summary(record, out)

    from tqdm import tqdm

    bar = tqdm(total=round(float(record.schedule.time_s[-1]), 1), unit="s",
               desc="rehearsal on the emulated rig", file=sys.stderr, leave=False,
               disable=args.quiet or None)

    def rig_progress(elapsed, total):
        bar.n = round(min(elapsed, total), 1)
        bar.refresh()

    try:
        from .journal import DEFAULT_JOURNAL

        journal = getattr(args, "journal", None) or out / DEFAULT_JOURNAL
        rehearsal = rehearse(out, record, progress=rig_progress,
                             realtime=getattr(args, "realtime", False), journal=journal)
    finally:
        bar.close()
    run_log = rehearsal.pop("log")
    write_text_atomic(out / "rig_log.csv", run_log.to_csv())
    section = _rehearsal_section(record, {**rehearsal, "log": run_log})
    rehearsal.pop("vertices")
    times, poses = rehearsal.pop("frames")
    files = {}
    if len(times) >= 2:
        write_bytes_atomic(out / "rehearsal.glb", rehearsal_glb(
            times, poses, record.arrays["faces"], extras={"stringfold:source": record.doc["source"]}))
        files["rehearsal.glb"] = ("the rehearsed sheet as one animated mesh (glTF 2.0, metres, "
                                  "keyframes at the schedule's seconds)")
    write_json_atomic(out / "rehearsal.json", rehearsal)
    write_text_atomic(out / "report.html",
                      report_html(record, [("Rehearsal on the emulated rig", section)]))
    motion = plan.motion
    report = {"pattern": pattern.summary(), "mesh": plan.mesh.summary(), "motion": motion.summary(),
              "strings": {k: strings[k] for k in ("candidates", "solutions", "symmetries")},
              "plan": {"validated": record.doc["validated"], "chosen": record.solution,
                       "comparisons": record.doc["comparisons"]},
              "rehearsal": rehearsal,
              "files": {"pattern.fold": "crease pattern, FOLD 1.2, mm",
                        "mesh.ply": "crease-conforming mesh, mm",
                        "motion.*": "target folding motion (see motion.json 'files')",
                        "strings.json": "the chosen round's strings (see its schema field)",
                        "strings.svg": "candidate strings and solutions",
                        "rig_log.csv": "the rehearsal's control cycles: commanded and measured "
                                       "reel (mm) and current (mA) per servo",
                        "rehearsal.json": "the rehearsal's figures",
                        "stringfold-runs.sqlite": "the run journal of the rehearsal (every "
                                                  "control cycle; stringfold runs --journal)",
                        **files, **record.doc["files"]}}
    write_json_atomic(out / "report.json", report)
    state = "completed" if rehearsal["completed"] else f"STOPPED: {rehearsal['stop_reason']}"
    print(f"rehearsal      {len(rehearsal['servos'])} emulated winches, {state}; the sheet "
          f"ends {100 * rehearsal['hausdorff_rel_to_final_target']:.2f}% of the diagonal from "
          f"the target, tracking error at most {max(rehearsal['max_tracking_error_mm']):.2f} mm")
    print(f"open           {out / 'report.html'} in a browser")
    return EXIT_OK if rehearsal["completed"] else EXIT_FAULT


def register_demo(sub) -> None:
    p = sub.add_parser(
        "demo", help="plan the bundled pattern, fold it on the emulated rig, write the report",
        description=f"Plan the bundled pattern {DEMO_PATTERN} end to end ('stringfold plan' "
                    "with its defaults), then rehearse the fold: the rig software drives an "
                    "emulated Dynamixel bus whose winches pull the simulated sheet along the "
                    "plan's schedule. Writes to a folder: report.html (open it in a browser), "
                    "plan.json, schedule.csv, plan.fold, target.glb, simulated.glb, "
                    "rig_log.csv, rehearsal.json, the pattern (FOLD), the mesh (PLY), the "
                    "folding motion (npz, glb, FOLD, JSON), the strings (JSON, SVG) and "
                    "report.json. Exit status 4 when the rehearsal stopped on a fault. The "
                    "rehearsal runs on a virtual clock (the lockstep emulated bus, in this "
                    "process): its figures in rehearsal.json are the same on an idle or a "
                    "busy machine, except 'seconds', the wall time it took.",
    )
    p.add_argument("-o", "--output", default="stringfold-demo", metavar="DIR",
                   help="output folder (default %(default)s)")
    p.add_argument("--edge-length", type=float, metavar="MM", help="target edge length in mm")
    p.add_argument("--realtime", action="store_true",
                   help="rehearse on the wall clock over a pseudo-terminal bus instead (as a "
                   "real rig runs; its figures depend on how busy the machine is)")
    p.add_argument("--journal", type=Path, metavar="FILE",
                   help="journal the rehearsal there (default: stringfold-runs.sqlite in the "
                   "output folder)")
    p.set_defaults(func=cmd_demo)
