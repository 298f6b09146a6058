"""``report.html``: one self-contained page for the operator, made from a plan record.

Images are PNGs drawn with matplotlib and embedded as base64 data URIs, so the page needs
no other file and no network: the crease pattern with holes, strings and loops labelled;
target and simulated poses side by side; string lengths over time (target against
simulated); the validation (Hausdorff distance over time against the threshold, for the
chosen schedule and the comparisons); the schedule (length and rate per loop over time).
Tables: validation figures of every solution and round, props, the rigging (holes to punch
in mm, each loop's threading order, the anchor), the sheet model and seconds per stage.
"""
from __future__ import annotations

import base64
import html
import io

import numpy as np

from ..sim.alignment import align_rigidly

__all__ = ["report_html", "png_data_uri", "draw_sheet", "FIGURES"]

COLOURS = {"M": "#d62728", "V": "#1f77b4", "B": "black", "F": "#c8c850", "U": "#cc00cc",
           "C": "#2ca02c", "J": "#c8c850"}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    _plt().close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def fig_pattern(record) -> str:
    """Crease pattern, holes (P ids), strings and their loops."""
    from matplotlib.collections import LineCollection

    plt = _plt()
    z, sol = record.arrays, record.solution
    V, E, A = z["rest_vertices"], z["edges"], z["edge_assignment"]
    w = float(np.ptp(V[:, 0])) or 1.0
    h = float(np.ptp(V[:, 1])) or 1.0
    fig, ax = plt.subplots(figsize=(7.5, 7.5 * h / w + 0.4))
    show = A != "F"
    segs = V[E[show]][:, :, :2]
    ax.add_collection(LineCollection(segs, colors=[COLOURS.get(a, "grey") for a in A[show]],
                                     linewidths=[1.4 if a == "B" else 0.9 for a in A[show]]))
    pts = {p["id"]: np.array(p["u"]) for p in record.doc["actuation_points"]}
    cmap = plt.get_cmap("tab10")
    names = {s["name"]: s for s in sol["strings"]}
    placed: list[np.ndarray] = []
    box = np.array([0.16 * w, 0.04 * h])  # a label's extent, about
    kinds = {p["id"]: p for p in record.doc["actuation_points"]}
    for q, lp in enumerate(sol["loops"]):
        plate = [kinds[p]["hole"] for p in lp["points"] if kinds[p]["kind"] == "anchor"]
        if plate:  # an anchor string: straight down from its point to a base-plate hole
            x, y = pts[lp["points"][0]]
            ax.plot(x, y, "s", ms=9, mfc="none", mec=cmap(q % 10), mew=2.0)
            ax.annotate(f"{lp['name']} \u2193 {plate[0]}", (x, y), xytext=(6, -10),
                        textcoords="offset points", fontsize=8, color=cmap(q % 10),
                        fontweight="bold")
            continue
        P = np.array([pts[p] for p in lp["points"]])
        ax.plot(P[:, 0], P[:, 1], color=cmap(q % 10), lw=2.2, alpha=0.9, solid_capstyle="round")
        for sname in lp["strings"]:
            s = names[sname]
            u, v = np.array(s["u"]), np.array(s["v"])
            # the first spot along the string that is clear of the labels placed so far
            spots = [u + f * (v - u) for f in (0.5, 0.35, 0.65, 0.25, 0.75, 0.15, 0.85)]
            def crowding(x):  # 0 when clear of every placed label, else how deep inside
                if not placed:
                    return 0.0
                return float(np.max(np.min(1 - np.abs(x - np.array(placed)) / box, axis=1).clip(0)))

            mid = min(spots, key=crowding)
            placed.append(mid)
            ax.text(mid[0], mid[1], f"{lp['name']} ({sname})", fontsize=8, ha="center",
                    va="center", color=cmap(q % 10), fontweight="bold",
                    bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.85})
    for hole in record.holes:
        x, y = hole["u"]
        ax.plot(x, y, "o", ms=6, mfc="white", mec="black", mew=1.2)
        ax.annotate(f"P{hole['id']}", (x, y), xytext=(4, 4), textcoords="offset points", fontsize=7)
    ax.set_aspect("equal")
    ax.autoscale()
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title("Crease pattern (red mountain, blue valley), holes P, threads L (string)",
                 fontsize=9)
    return _png(fig)


def draw_sheet(ax, V, F, lim, colour):
    """A shaded sheet (V (n, 3) mm, F (f, 3)) on a 3D axis, a cube of half-side ``lim`` mm."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    tri = V[F]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    shade = 0.55 + 0.45 * np.abs(n @ np.array([0.3, -0.4, 0.87]))
    face = np.clip(np.array(colour)[None, :] * shade[:, None], 0, 1)
    ax.add_collection3d(Poly3DCollection(tri, facecolors=face, edgecolors="none"))
    centre = V.mean(axis=0)
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
        setter(c - lim, c + lim)
    ax.set_box_aspect((1, 1, 1))
    ax.set_axis_off()
    ax.view_init(elev=28, azim=-60)


def fig_motion(record, columns: int = 4) -> str:
    """Target (top) and simulated (bottom) poses at matched fold progress."""
    plt = _plt()
    z = record.arrays
    F = z["faces"]
    tt, st = z["target_t"], z["simulated_t"]
    want = np.linspace(0, 1, columns + 1)[1:]
    lim = 0.5 * float(np.ptp(z["rest_vertices"], axis=0).max())
    fig = plt.figure(figsize=(3.0 * columns, 6.2))
    h = record.solution["validation"]["hausdorff_rel"]
    for c, t in enumerate(want):
        i = int(np.abs(tt - t).argmin())
        k = int(np.abs(st - t).argmin())
        target = z["target_vertices"][i]
        sim = align_rigidly(z["simulated_vertices"][k], target)
        ax = fig.add_subplot(2, columns, c + 1, projection="3d")
        draw_sheet(ax, target, F, lim, (0.92, 0.86, 0.72))
        ax.set_title(f"target t = {tt[i]:.2f}", fontsize=9)
        ax = fig.add_subplot(2, columns, columns + c + 1, projection="3d")
        draw_sheet(ax, sim, F, lim, (0.70, 0.80, 0.95))
        ax.set_title(f"simulated t = {st[k]:.2f}\nHausdorff {100 * h[k]:.1f}% of diagonal",
                     fontsize=9)
    fig.tight_layout()
    return _png(fig)


def target_lengths(record) -> np.ndarray:
    """(p, q) pulled length per thread along the target motion (mm)."""
    from ..plan.validation import target_thread_lengths

    z = record.arrays
    return target_thread_lengths(record.loops, z["point_vertex"], z["target_vertices"],
                                 record.anchor_positions)


def fig_lengths(record) -> str:
    """Thread lengths over fold progress: target (solid) and simulated (dots)."""
    plt = _plt()
    z = record.arrays
    L = target_lengths(record)
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    cmap = plt.get_cmap("tab10")
    for q, lp in enumerate(record.solution["loops"]):
        ax.plot(z["target_t"], L[0, q] - L[:, q], color=cmap(q % 10), lw=1.6, label=lp["name"])
        ax.plot(z["simulated_t"], L[0, q] - z["simulated_lengths_mm"][:, q], "o", ms=3.5,
                mfc="none", color=cmap(q % 10))
    ax.set_xlabel("fold progress t")
    ax.set_ylabel("shortening from the flat sheet (mm)")
    ax.set_title("String lengths: target (lines) and simulated (circles)", fontsize=9)
    ax.legend(fontsize=7, ncol=2)
    ax.grid(alpha=0.3)
    return _png(fig)


def fig_validation(record) -> str:
    """Hausdorff distance over time for the chosen schedule and the comparisons."""
    plt = _plt()
    d = record.doc
    fig, ax = plt.subplots(figsize=(7.5, 3.8))
    sol = record.solution
    ax.plot(d["schedule"]["t"], 100 * np.array(sol["validation"]["hausdorff_rel"]), "-o", ms=3,
            lw=2, label="per-loop schedule (chosen)")
    styles = {"uniform": "uniform pull (paper)", "uniform_props": "uniform pull with props",
              "shared_winch": "shared winch"}
    for key, label in styles.items():
        c = d["comparisons"].get(key)
        if c:
            ax.plot(c["t"], 100 * np.array(c["validation"]["hausdorff_rel"]), "--", lw=1.3,
                    label=label)
    ax.axhline(100 * sol["validation"]["threshold"], color="k", lw=0.8, ls=":",
               label="threshold")
    ax.set_xlabel("fold progress t")
    ax.set_ylabel("Hausdorff / diagonal (%)")
    ax.set_title("Simulated against target shape at matched fold progress", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    return _png(fig)


def fig_schedule(record) -> str:
    """Per-loop length and rate over time."""
    plt = _plt()
    s = record.doc["schedule"]
    t = np.array(s["time_s"])
    L, R = np.array(s["length_mm"]), np.array(s["rate_mm_s"])
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    cmap = plt.get_cmap("tab10")
    for q, name in enumerate(s["loops"]):
        a.plot(t, L[:, q], color=cmap(q % 10), label=f"{name} (winch {s['winch'][q]})")
        b.plot(t, R[:, q], color=cmap(q % 10))
    a.set_xlabel("time (s)")
    a.set_ylabel("length (mm)")
    b.set_xlabel("time (s)")
    b.set_ylabel("rate (mm/s, negative reels in)")
    a.legend(fontsize=7, ncol=2)
    for ax in (a, b):
        ax.grid(alpha=0.3)
    fig.suptitle(f"Contraction schedule ({s['kind']})", fontsize=9)
    fig.tight_layout()
    return _png(fig)


#: figure id -> (title, function)
FIGURES = {
    "pattern": ("Crease pattern, holes and threads", fig_pattern),
    "motion": ("Target and simulated motion", fig_motion),
    "lengths": ("String lengths over time", fig_lengths),
    "validation": ("Validation", fig_validation),
    "schedule": ("Schedule", fig_schedule),
}

CSS = """
body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
h1{font-size:1.5em} h2{font-size:1.2em;border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.8em}
table{border-collapse:collapse;margin:.6em 0;font-size:.9em} td,th{border:1px solid #ccc;padding:.25em .6em;text-align:right}
th{background:#f2f2f2} td.l,th.l{text-align:left} img{max-width:100%}
.ok{color:#1a7f37;font-weight:bold} .bad{color:#c62828;font-weight:bold} .note{background:#fff8e1;padding:.6em 1em;border-left:4px solid #f0b400}
"""


def _table(header: list[str], rows: list[list], left: int = 1) -> str:
    e = html.escape
    out = ["<table><tr>" + "".join(f"<th class='{'l' if i < left else ''}'>{e(str(h))}</th>"
                                   for i, h in enumerate(header)) + "</tr>"]
    for row in rows:
        out.append("<tr>" + "".join(f"<td class='{'l' if i < left else ''}'>{e(str(c))}</td>"
                                    for i, c in enumerate(row)) + "</tr>")
    return "\n".join(out) + "</table>"


def _pct(x) -> str:
    return f"{100 * x:.2f}%"


def _rigging(record) -> str:
    d, sol = record.doc, record.solution
    pts = {p["id"]: p for p in d["actuation_points"]}
    uses = {}
    for lp in sol["loops"]:
        for p in lp["points"]:
            uses.setdefault(p, []).append(lp["name"])
    holes = _table(["hole", "x (mm)", "y (mm)", "kind", "threads"],
                   [[f"P{h['id']}", f"{h['u'][0]:.2f}", f"{h['u'][1]:.2f}", pts[h["id"]]["kind"],
                     " ".join(dict.fromkeys(uses[h["id"]]))] for h in record.holes])
    anchor = d["anchor_mm"]
    plate = record.plate_holes
    if plate:
        holes += ("<p>Base-plate holes the anchor strings run to (mm in the sheet's frame, the "
                  "flat sheet in z = 0):</p>"
                  + _table(["base hole", "x (mm)", "y (mm)", "z (mm)", "threads"],
                           [[h["hole"], *(f"{c:.1f}" for c in h["xyz_mm"]),
                             " ".join(dict.fromkeys(uses[h["id"]]))] for h in plate]))
    steps = []
    margin = 100.0
    for q, lp in enumerate(sol["loops"]):
        chain = " &rarr; ".join(f"P{p}" for p in lp["points"])
        plate = [pts[p] for p in lp["points"] if pts[p]["kind"] == "anchor"]
        if plate:
            x = plate[0]["xyz_mm"]
            how = (f"tie it at hole P{lp['points'][0]} and run it on the {d['side']} side "
                   f"straight to base-plate hole {plate[0]['hole']} at ({x[0]:.1f}, {x[1]:.1f}, "
                   f"{x[2]:.1f}) mm, through it to its winch")
        elif lp["closed"]:
            how = (f"thread through {chain} along strings {', '.join(lp['strings'])}, "
                   "close it on itself")
        else:
            how = (f"from the anchor up through hole P{lp['points'][0]}, across the "
                   f"{d['side']} face along {', '.join(lp['strings'])} through {chain}, down "
                   f"through P{lp['points'][-1]} and back to the anchor")
        steps.append(f"<li><b>{html.escape(lp['name'])}</b> (winch {d['schedule']['winch'][q]}): "
                     f"{how}; thread path {lp['thread_path_mm']:.0f} mm, cut "
                     f"{lp['thread_path_mm'] + margin:.0f} mm (with {margin:.0f} mm to tie "
                     "and spool).</li>")
    return (
        f"<p>Punch a hole at every actuation point below (mm on the flat sheet, from its "
        f"lower-left corner, x right, y up, as the pattern is drawn). Threads run on the "
        f"<b>{html.escape(d['side'])}</b> side (front = the printed side, facing you).</p>"
        + holes
        + f"<p>Anchor: ({anchor[0]:.1f}, {anchor[1]:.1f}, {anchor[2]:.1f}) mm in the sheet's "
          "frame, below the folded model on the threads' side; every open thread passes "
          "through it to its winch.</p><ol>" + "\n".join(steps) + "</ol>"
    )


def png_data_uri(fig) -> str:
    """A matplotlib figure as an ``<img>`` source (closes the figure)."""
    return "data:image/png;base64," + _png(fig)


def report_html(record, extra_sections: list[tuple[str, str]] = ()) -> str:
    """The whole page (see the module docstring).

    ``extra_sections`` are ``(title, html)`` pairs appended before the timings, e.g. the
    rehearsal of the fold on the emulated rig that ``stringfold demo`` adds.
    """
    e = html.escape
    d, sol = record.doc, record.solution
    v = sol["validation"]
    verdict = (f"<span class='ok'>validated</span>: the simulated sheet stays within "
               f"{_pct(v['hausdorff_rel_max'])} of the sheet diagonal of the target at every "
               f"matched time (threshold {_pct(v['threshold'])})" if d["validated"] else
               f"<span class='bad'>not validated</span>: the closest solution reaches "
               f"{_pct(v['hausdorff_rel_max'])} of the diagonal (threshold "
               f"{_pct(v['threshold'])}); do not rig it as is")
    figs = {key: f"<img alt='{e(title)}' src='data:image/png;base64,{fn(record)}'>"
            for key, (title, fn) in FIGURES.items()}
    sols = _table(["solution", "round", "omega", "strings", "threads", "objective", "gap",
                   "Hausdorff max", "accepted", "max strain", "props"],
                  [[f"{s['id']}{' (chosen)' if s['id'] == d['chosen'] else ''}", s["round"], f"{s['omega']:.4g}",
                    len(s["strings"]), len(s["loops"]), f"{s['objective']:.4f}", _pct(s["gap"]),
                    _pct(s["validation"]["hausdorff_rel_max"]),
                    "yes" if s["validation"]["accepted"] else "no",
                    _pct(s["validation"]["max_strain"]), len(s["props"])]
                   for s in d["solutions"]])
    w = d.get("winches") or {}
    n_winch = max(s_ for s_ in d["schedule"]["winch"])
    chosen_label = "per-loop (chosen)" if n_winch == len(sol["loops"]) else \
        f"{n_winch} winch(es) (chosen)"
    comp_rows = [[chosen_label, _pct(v["hausdorff_rel_max"]), _pct(v["max_strain"]),
                  "none needed" if not sol["props"] else
                  ", ".join(f"{p['loop']} {p['length_mm']:.1f} mm" for p in sol["props"])]]
    for key, label in (("uniform", "uniform pull (paper)"),
                       ("uniform_props", "uniform pull with props"),
                       ("shared_winch", "shared winch")):
        c = d["comparisons"].get(key)
        if c:
            comp_rows.append([label, _pct(c["validation"]["hausdorff_rel_max"]),
                              _pct(c["validation"]["max_strain"]),
                              ", ".join(f"{p['loop']} {p['length_mm']:.1f} mm" for p in c["props"])
                              or "none"])
    comps = _table(["schedule", "Hausdorff max", "max strain", "props (loop, length)"], comp_rows)
    winch_html = ""
    if w.get("tried"):
        winch_html = (f"<p>Winches ({e(str(w['asked']))}): the threads are grouped onto fewer "
                      "winches by how alike their reel-in profiles are (one spool reels a "
                      "group's threads together), each grouping simulated and validated like "
                      f"the plan. Chosen: {w['chosen']} winch(es) for {w['threads']} "
                      "thread(s).</p>"
                      + _table(["winches", "threads per winch", "Hausdorff max", "validated"],
                               [[f"{r['winches']}{' (chosen)' if r['winches'] == w['chosen'] else ''}",
                                 " ".join(f"L{q + 1}:{g}" for q, g in enumerate(r["winch"])),
                                 _pct(r["hausdorff_rel_max"]), "yes" if r["validated"] else "no"]
                                for r in w["tried"]]))
    why = ""
    if d.get("diagnosis"):
        why = f"<p class='note'><b>Why not.</b> {e(d['diagnosis']['words'])}</p>"
    uni = d["comparisons"].get("uniform")
    props_text = ("The chosen per-loop schedule needs none." if not sol["props"] else
                  "The chosen schedule needs the props listed in the table above.")
    if uni:
        props_text += (f" The paper's uniform pull would need {len(uni['props'])}, listed above."
                       if uni["props"] else " The paper's uniform pull would need none.")
    m, mo = d["mesh"], d["motion"]
    pre = d["precreasing"]
    seconds = _table(["stage", "seconds"], [[k, f"{s:.1f}"] for k, s in d["seconds"].items()])
    s = d["schedule"]
    sched_rows = [[name, s["winch"][q], f"{s['length_mm'][0][q]:.1f}",
                   f"{s['length_mm'][-1][q]:.1f}",
                   f"{s['length_mm'][0][q] - s['length_mm'][-1][q]:.1f}",
                   f"{max(abs(r[q]) for r in s['rate_mm_s']):.2f}"]
                  for q, name in enumerate(s["loops"])]
    sched = _table(["loop", "winch", "start (mm)", "end (mm)", "reel in (mm)", "max rate (mm/s)"],
                   sched_rows)
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>stringfold plan: {e(d['source'])}</title><style>{CSS}</style></head><body>
<h1>String plan for {e(d['source'])}</h1>
<p>{verdict}. {len(sol['strings'])} strings on {len(sol['loops'])} threads, {n_winch}
winch(es); the schedule takes {s['time_s'][-1]:.1f} s. Sheet {d['pattern']['sheet_size_mm'][0]:.1f}
&times; {d['pattern']['sheet_size_mm'][1]:.1f} mm, mesh of {m['faces']} faces; target motion of
{mo['poses']} poses to a mean fold of {mo['mean_fold_deg_final']:.1f}&deg; ({e(mo['stop_reason'])}),
strain at most {_pct(mo['max_strain'])}.</p>
{why}
<p class="note"><b>Precrease the sheet.</b> {e(pre['note'])}</p>
<h2>Crease pattern, holes and threads</h2>{figs['pattern']}
<h2>Rigging</h2>{_rigging(record)}
<h2>Target and simulated motion</h2>
<p>Top row: the target motion; bottom row: the string-driven simulation of the chosen
schedule at the same fold progress, rigidly aligned to the target.</p>{figs['motion']}
<h2>String lengths</h2>{figs['lengths']}
<h2>Validation</h2>
<p>At each scheduled time the simulated sheet is aligned rigidly to the target pose of the
same fold progress and the symmetric Hausdorff distance between the two is taken, over the
sheet diagonal.</p>{figs['validation']}{comps}{winch_html}
<h3>Every solution (the Fig. 6 rounds lower omega until one passes)</h3>{sols}
<h2>Props</h2>
<p>Strings the simulation leaves too short at the end (the sheet overfolds there) need a
rigid prop of the listed length. {props_text}</p>
<h2>Schedule</h2>{figs['schedule']}{sched}
<p>Written to schedule.csv as <code>time_s,loop,length_mm,rate_mm_s</code>.</p>
{"".join(f"<h2>{e(title)}</h2>{body}" for title, body in extra_sections)}
<h2>Seconds per stage</h2>{seconds}
<p style="color:#888;font-size:.8em">stringfold {e(d.get('stringfold_version', ''))}; lengths
in mm, times in s, angles in degrees.</p>
</body></html>
"""
