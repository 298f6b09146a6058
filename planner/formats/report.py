"""``report.html``: one self-contained page for the operator, made from a plan record.

Images are PNGs drawn with matplotlib and embedded as base64 data URIs, so the page needs
no other file and no network: the crease pattern with the holes to punch (numbered P1 ...
consecutively; each row of the rigging table names its plan.json point) and the threads
(labels placed clear of each other, with leader lines when moved off their thread, and a
colour table of the threads under the figure); target and simulated poses side by side,
with the threads, the holes and a scale bar; string lengths over time (target against
simulated) and the schedule (length and rate over time), one small panel per thread; the
validation (Hausdorff distance over time against the threshold, for the chosen schedule
and the comparisons; curves hidden under another are named).
Tables: validation figures of every solution and round, props, the rigging (holes to punch
in mm, each one's distance to the sheet's edge, those closer than the hole margin flagged,
each thread's threading order, the anchor and which side of the printed sheet it is on),
the sheet model and seconds per stage. Every strain figure says what it measures.
The figures are drawn in :mod:`.report_figures`, the hole numbering, edge distances, colours
and label placement are in :mod:`.report_layout`.
"""
from __future__ import annotations

import html
import logging

import numpy as np

from .report_figures import (FIGURES, draw_sheet, fig_lengths, fig_motion, fig_pattern,
                             fig_schedule, fig_validation, hidden_curves, validation_curves)
from .report_layout import figure_png, hole_margin_mm, hole_rows, point_labels, thread_colours

logger = logging.getLogger(__name__)

__all__ = ["report_html", "png_data_uri", "draw_sheet", "FIGURES", "STRAIN_MEANS"]

#: What the strain figures of plan.json measure (the same measure in both places).
STRAIN_MEANS = "the largest stretch of a mesh edge, |length / flat length - 1|"

CSS = """
body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
h1{font-size:1.5em} h2{font-size:1.2em;border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.8em}
table{border-collapse:collapse;margin:.6em 0;font-size:.9em} td,th{border:1px solid #ccc;padding:.25em .6em;text-align:right}
th{background:#f2f2f2} td.l,th.l{text-align:left} img{max-width:100%}
.ok{color:#1a7f37;font-weight:bold} .bad{color:#c62828;font-weight:bold} .note{background:#fff8e1;padding:.6em 1em;border-left:4px solid #f0b400}
.warn{background:#fdecea;padding:.6em 1em;border-left:4px solid #c62828}
tr.near td{background:#fdecea} .sw{display:inline-block;width:1.6em;height:.8em;vertical-align:middle;border-radius:2px}
figure{margin:1em 0} figcaption{font-size:.85em;color:#555}
"""


def _table(header: list[str], rows: list[list], left: int = 1, row_class=None,
           raw: set[int] = frozenset()) -> str:
    """An HTML table; cells in columns ``raw`` are HTML already, the rest are escaped;
    ``row_class(i)`` gives a row's class."""
    e = html.escape
    out = ["<table><tr>" + "".join(f"<th class='{'l' if i < left else ''}'>{e(str(h))}</th>"
                                   for i, h in enumerate(header)) + "</tr>"]
    for n, row in enumerate(rows):
        cls = row_class(n) if row_class else ""
        out.append(f"<tr class='{cls}'>" if cls else "<tr>")
        out[-1] += "".join(f"<td class='{'l' if i < left else ''}'>"
                           f"{c if i in raw else e(str(c))}</td>" for i, c in enumerate(row))
        out[-1] += "</tr>"
    return "\n".join(out) + "</table>"


def _pct(x) -> str:
    return f"{100 * x:.2f}%"


#: Thread beyond its path to tie and spool (mm).
TIE_MARGIN_MM = 100.0


def thread_sides(record) -> list[str]:
    """The side (``front``, ``back``) of every thread of the chosen solution (a plan.json
    from before threads had sides: the plan's side)."""
    side = record.doc["side"] if record.doc["side"] in ("front", "back") else "front"
    return [lp.get("side", side) for lp in record.solution["loops"]]


def _thread_table(record) -> str:
    """The colour table of the threads: swatch, name, winch, side, holes in order, strings,
    cut."""
    d, sol = record.doc, record.solution
    colours = thread_colours(len(sol["loops"]))
    label = point_labels(record)
    winch = d["schedule"]["winch"]
    sides = thread_sides(record)
    body = []
    for q, lp in enumerate(sol["loops"]):
        body.append([f"<span class='sw' style='background:{colours[q]}'></span>",
                     lp["name"], winch[q] if q < len(winch) else "", sides[q],
                     " \u2192 ".join(label.get(p, f"point {p}") for p in lp["points"]),
                     ", ".join(lp["strings"]),
                     "closed" if lp["closed"] else "open",
                     f"{lp['thread_path_mm'] + TIE_MARGIN_MM:.0f}"])
    return _table(["colour", "thread", "winch", "side", "holes, in threading order", "strings",
                   "ends", "cut (mm)"], body, left=6, raw={0})


def _anchor_words(record, side: str) -> str:
    """Where the anchor of the threads of ``side`` is: coordinates and which side of the
    printed sheet (+z: in front of the printed side, facing the operator), from the folded
    model's centre."""
    z = record.arrays
    anchor = record.anchor_of(side)
    centre = np.asarray(z["target_vertices"][-1], float).mean(axis=0)
    off = anchor - centre
    where = "in front of" if off[2] > 0 else "behind"
    said = {"front": "in front of", "back": "behind"}[side]
    if said != where:
        logger.warning("report: the anchor lies %s the printed side but its threads run on "
                       "the %s side", where, side)
    return (f"Anchor: ({anchor[0]:.1f}, {anchor[1]:.1f}, {anchor[2]:.1f}) mm in the sheet's "
            f"frame (the flat sheet in z = 0, +z towards you as you look at the printed side), "
            f"that is <b>{where} the printed side</b>, {np.linalg.norm(off):.0f} mm from the "
            f"folded model's centre ({centre[0]:.1f}, {centre[1]:.1f}, {centre[2]:.1f}) mm, "
            f"on the threads' ({html.escape(side)}) side")


def _sides_words(record) -> tuple[str, str]:
    """The sentence on which side the threads run, and the paragraphs on the anchors."""
    e = html.escape
    sides = thread_sides(record)
    names = [lp["name"] for lp in record.solution["loops"]]
    used = [s for s in ("front", "back") if s in sides]
    if len(used) == 1:
        head = (f"Threads run on the <b>{e(used[0])}</b> side (front = the printed side, "
                "facing you).")
        return head, f"<p>{_anchor_words(record, used[0])}; every open thread runs through " \
                     "it to its winch.</p>"
    groups = "; ".join(f"on the <b>{s}</b>: {', '.join(n for n, x in zip(names, sides) if x == s)}"
                       for s in used)
    head = (f"Threads run on <b>both sides</b> of the sheet (front = the printed side, facing "
            f"you), each towards the anchor beyond its own side ({groups}); a winch reels "
            "threads of one side only.")
    anchors = "".join(f"<p>{s.capitalize()} threads: {_anchor_words(record, s)}; every open "
                      f"{s} thread runs through it to its winch.</p>" for s in used)
    return head, anchors


def _rigging(record, margin_mm: float | None = None) -> str:
    d, sol = record.doc, record.solution
    e = html.escape
    pts = {p["id"]: p for p in d["actuation_points"]}
    label = point_labels(record)
    rows = hole_rows(record, margin_mm)
    margin = rows[0]["margin_mm"] if rows else hole_margin_mm(record)
    holes = _table(["hole", "x (mm)", "y (mm)", "to the edge (mm)", "kind", "threads",
                    "plan.json point"],
                   [[r["label"], f"{r['u'][0]:.2f}", f"{r['u'][1]:.2f}",
                     f"{r['edge_mm']:.1f}" + (" (too close)" if r["near_edge"] else ""),
                     r["kind"], " ".join(r["threads"]), f"actuation_points[{r['id']}]"]
                    for r in rows],
                   row_class=lambda n: "near" if rows[n]["near_edge"] else "")
    near = [r for r in rows if r["near_edge"]]
    warn = ""
    if near:
        warn = (f"<p class='warn'><b>{len(near)} of {len(rows)} holes lie closer than "
                f"{margin:g} mm to the sheet's edge</b> ({', '.join(r['label'] for r in near)}): "
                "a hole punched there tears out under the thread's pull. Tie the thread "
                "through a notch or a clip at the edge instead, or reinforce the edge (tape "
                "on both faces) before punching. The margin is the plan's hole margin "
                "(<code>--sampling ...,margin:MM</code>); new panel points keep it.</p>")
    plate = record.plate_holes
    if plate:
        holes += ("<p>Base-plate holes the anchor strings run to (mm in the sheet's frame, the "
                  "flat sheet in z = 0, +z in front of the printed side):</p>"
                  + _table(["base hole", "x (mm)", "y (mm)", "z (mm)", "threads",
                            "plan.json point"],
                           [[h["hole"], *(f"{c:.1f}" for c in h["xyz_mm"]),
                             " ".join(lp["name"] for lp in sol["loops"] if h["id"] in lp["points"]),
                             f"actuation_points[{h['id']}]"] for h in plate]))
    steps = []
    winch = d["schedule"]["winch"]
    sides = thread_sides(record)
    two = len(set(sides)) > 1
    for q, lp in enumerate(sol["loops"]):
        side = e(sides[q])
        chain = " &rarr; ".join(label.get(p, f"point {p}") for p in lp["points"])
        anchored = [pts[p] for p in lp["points"] if pts[p]["kind"] == "anchor"]
        first, last = label.get(lp["points"][0]), label.get(lp["points"][-1])
        anchor = f"the {side} anchor" if two else "the anchor"
        if anchored:
            x = anchored[0]["xyz_mm"]
            how = (f"tie it at hole {first} and run it on the {side} side straight to "
                   f"base-plate hole {e(anchored[0]['hole'])} at ({x[0]:.1f}, {x[1]:.1f}, "
                   f"{x[2]:.1f}) mm, through it to its winch")
        elif lp["closed"]:
            how = (f"thread through {chain} along strings {', '.join(lp['strings'])} on the "
                   f"{side} side, close it on itself")
        else:
            how = (f"from {anchor} to hole {first}, along the {side} face (strings "
                   f"{', '.join(lp['strings'])}) through {chain}, and from hole {last} back "
                   f"to {anchor}")
        steps.append(f"<li><b>{e(lp['name'])}</b> (winch {winch[q]}, {side} side): {how}; "
                     f"thread path {lp['thread_path_mm']:.0f} mm, cut "
                     f"{lp['thread_path_mm'] + TIE_MARGIN_MM:.0f}"
                     f" mm (with {TIE_MARGIN_MM:.0f} mm to tie and spool).</li>")
    head, anchors = _sides_words(record)
    return (
        f"<p>Punch a hole at each of the {len(rows)} points below, P1 to P{len(rows)} (numbered "
        "for this page; the last column is the point's id in plan.json, whose ids count every "
        "candidate point, so the used ones skip numbers). Positions in mm on the flat sheet, "
        "from its lower-left corner, x right, y up, as the pattern is drawn. "
        f"{head}</p>"
        + warn + holes + anchors
        + "<ol>" + "\n".join(steps) + "</ol>"
    )


def png_data_uri(fig) -> str:
    """A matplotlib figure as an ``<img>`` source (closes the figure)."""
    return "data:image/png;base64," + figure_png(fig)


def _figure(key: str, title: str, png: str, caption: str = "") -> str:
    e = html.escape
    cap = f"<figcaption>{caption}</figcaption>" if caption else ""
    return (f"<figure id='figure-{key}'><img id='fig-{key}' alt='{e(title)}' "
            f"src='data:image/png;base64,{png}'>{cap}</figure>")


def report_html(record, extra_sections: list[tuple[str, str]] = (), *,
                hole_margin: float | None = None) -> str:
    """The whole page (see the module docstring).

    ``extra_sections`` are ``(title, html)`` pairs appended before the timings, e.g. the
    rehearsal of the fold on the emulated rig that ``stringfold demo`` adds.
    ``hole_margin`` (mm): holes closer than this to the sheet's edge are flagged; default
    the plan's own hole margin (:func:`hole_margin_mm`).
    """
    e = html.escape
    d, sol = record.doc, record.solution
    v = sol["validation"]
    margin = hole_margin_mm(record) if hole_margin is None else float(hole_margin)
    verdict = (f"<span class='ok'>validated</span>: the simulated sheet stays within "
               f"{_pct(v['hausdorff_rel_max'])} of the sheet diagonal of the target at every "
               f"matched time (threshold {_pct(v['threshold'])})" if d["validated"] else
               f"<span class='bad'>not validated</span>: the closest solution reaches "
               f"{_pct(v['hausdorff_rel_max'])} of the diagonal (threshold "
               f"{_pct(v['threshold'])}); do not rig it as is")
    if not d["motion"]["stop_reason"].startswith("reached"):
        verdict += (" <span class='bad'>of a partial fold</span>: the target motion stopped "
                    f"early ({html.escape(d['motion']['stop_reason'])}), at a mean fold of "
                    f"{d['motion']['mean_fold_deg_final']:.1f}&deg;")
    pngs = {"pattern": fig_pattern(record, margin), "motion": fig_motion(record, margin_mm=margin),
            "lengths": fig_lengths(record), "validation": fig_validation(record),
            "schedule": fig_schedule(record)}
    hidden = hidden_curves(validation_curves(record))
    hidden_note = "".join(
        f"<p class='note'>In the validation figure the curve <b>{e(a)}</b> is hidden under "
        f"<b>{e(b)}</b> {('for ' + e(where)) if where else 'everywhere'}: the two have the "
        "same values there (the hidden one is drawn wider and paler beneath).</p>"
        for a, b, where in hidden)
    figs = {key: _figure(key, title, pngs[key]) for key, (title, _) in FIGURES.items()}
    sim_strain = "max strain, simulated sheet"
    sols = _table(["solution", "round", "omega", "strings", "threads", "objective", "gap",
                   "Hausdorff max", "accepted", sim_strain, "props"],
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
    comps = _table(["schedule", "Hausdorff max", sim_strain, "props (loop, length)"], comp_rows)
    strain_note = (f"<p>Max strain, simulated sheet: {STRAIN_MEANS}, over the string-driven "
                   "simulation of that schedule (not the target motion's, which the summary "
                   "gives).</p>")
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
    sched = _table(["thread", "winch", "start (mm)", "end (mm)", "reel in (mm)",
                    "max rate (mm/s)"], sched_rows)
    csv_words = (d.get("files") or {}).get("schedule.csv") or "time_s,loop,length_mm,rate_mm_s"
    near = [r for r in hole_rows(record, margin) if r["near_edge"]]
    near_words = (f" <span class='bad'>{len(near)} hole(s) closer than {margin:g} mm to the "
                  "edge</span> (see the rigging)." if near else "")
    stop_words = mo["stop_reason"] + (f"; {mo['why']}" if mo.get("why") else "")
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>stringfold plan: {e(d['source'])}</title><style>{CSS}</style></head><body>
<h1>String plan for {e(d['source'])}</h1>
<p>{verdict}. {len(sol['strings'])} strings on {len(sol['loops'])} threads, {n_winch}
winch(es); the schedule takes {s['time_s'][-1]:.1f} s. Sheet {d['pattern']['sheet_size_mm'][0]:.1f}
&times; {d['pattern']['sheet_size_mm'][1]:.1f} mm, mesh of {m['faces']} faces; target motion of
{mo['poses']} poses to a mean fold of {mo['mean_fold_deg_final']:.1f}&deg; ({e(stop_words)});
max strain of the target motion {_pct(mo['max_strain'])} ({STRAIN_MEANS}, over the target
poses; the simulated sheet's is in the validation tables).{near_words}</p>
{why}
<p class="note"><b>Precrease the sheet.</b> {e(pre['note'])}</p>
<h2>Crease pattern, holes and threads</h2>{figs['pattern']}
<p>Threads, in the colours of every figure:</p>{_thread_table(record)}
<h2>Rigging</h2>{_rigging(record, margin)}
<h2>Target and simulated motion</h2>
<p>Top row: the target motion; bottom row: the string-driven simulation of the chosen
schedule at the same fold progress, rigidly aligned to the target. The threads' strings
are drawn on the sheet in their colours, dashed where they leave it towards the anchor or a
base-plate hole, the holes as circles (red: near the edge); orthographic views with a
scale bar.</p>{figs['motion']}
<h2>String lengths</h2>{figs['lengths']}
<h2>Validation</h2>
<p>At each scheduled time the simulated sheet is aligned rigidly to the target pose of the
same fold progress and the symmetric Hausdorff distance between the two is taken, over the
sheet diagonal.</p>{figs['validation']}{hidden_note}{comps}{strain_note}{winch_html}
<h3>Every solution (the Fig. 6 rounds lower omega until one passes)</h3>{sols}
<h2>Props</h2>
<p>Strings the simulation leaves too short at the end (the sheet overfolds there) need a
rigid prop of the listed length. {props_text}</p>
<h2>Schedule</h2>{figs['schedule']}{sched}
<p>Written to schedule.csv: {e(csv_words)}.</p>
{"".join(f"<h2>{e(title)}</h2>{body}" for title, body in extra_sections)}
<h2>Seconds per stage</h2>{seconds}
<p style="color:#888;font-size:.8em">stringfold {e(d.get('stringfold_version', ''))}; lengths
in mm, times in s, angles in degrees.</p>
</body></html>
"""
