"""The figures of ``report.html`` (:mod:`.report`), each a base64 PNG drawn with matplotlib.

The crease pattern with the holes (P1 ..., red rings near the edge) and the threads in their
colours, labels clear of each other; target and simulated poses with the threads, holes and
a scale bar (orthographic views); thread shortening and the schedule as one small panel per
thread, so ten or more threads stay readable; the validation curves, a curve hidden under
another named in the legend (:func:`hidden_curves`).
"""
from __future__ import annotations

import math

import numpy as np

from ..sim.alignment import rigid_fit
from .report_layout import (WARN, LabelPlacer, figure_png, hole_margin_mm, hole_rows,
                            mpl_pyplot, point_labels, thread_colours)

__all__ = ["FIGURES", "COLOURS", "pattern_figure", "fig_pattern", "draw_sheet", "nice_length",
           "fig_motion", "thread_legs", "target_lengths", "thread_panels", "fig_lengths",
           "hidden_curves", "validation_curves", "fig_validation", "fig_schedule"]

COLOURS = {"M": "#d62728", "V": "#1f77b4", "B": "black", "F": "#c8c850", "U": "#cc00cc",
           "C": "#2ca02c", "J": "#c8c850"}


def pattern_figure(record, margin_mm: float | None = None):
    """The crease-pattern figure and its :class:`LabelPlacer` (for tests of the labels)."""
    from matplotlib.collections import LineCollection

    plt = mpl_pyplot()
    z, sol, d = record.arrays, record.solution, record.doc
    V, E, A = z["rest_vertices"], z["edges"], z["edge_assignment"]
    w = float(np.ptp(V[:, 0])) or 1.0
    h = float(np.ptp(V[:, 1])) or 1.0
    fig, ax = plt.subplots(figsize=(7.5, 7.5 * h / w + 0.4))
    show = A != "F"
    segs = V[E[show]][:, :, :2]
    ax.add_collection(LineCollection(segs, colors=[COLOURS.get(a, "grey") for a in A[show]],
                                     linewidths=[1.4 if a == "B" else 0.9 for a in A[show]]))
    pad = 0.09 * max(w, h)
    ax.set_xlim(float(V[:, 0].min()) - pad, float(V[:, 0].max()) + pad)
    ax.set_ylim(float(V[:, 1].min()) - pad, float(V[:, 1].max()) + pad)
    ax.set_aspect("equal", adjustable="box")
    pts = {p["id"]: p for p in d["actuation_points"]}
    loops = sol["loops"]
    colours = thread_colours(len(loops))
    label = point_labels(record)
    rows = hole_rows(record, margin_mm)
    for q, lp in enumerate(loops):
        surface = [p for p in lp["points"] if pts[p]["kind"] != "anchor"]
        P = np.array([pts[p]["u"] for p in surface], float).reshape(-1, 2)
        if len(P) > 1:
            ax.plot(P[:, 0], P[:, 1], color=colours[q], lw=2.2, alpha=0.9,
                    solid_capstyle="round", zorder=3)
        if len(P) < len(lp["points"]):  # an anchor string: a square at its sheet end
            ax.plot(P[:, 0], P[:, 1], "s", ms=11, mfc="none", mec=colours[q], mew=2.0, zorder=4)
    for r in rows:
        x, y = r["u"]
        if r["near_edge"]:
            ax.plot(x, y, "o", ms=11, mfc="none", mec=WARN, mew=1.6, zorder=4)
        ax.plot(x, y, "o", ms=6, mfc="white", mec="black", mew=1.2, zorder=4)
    placer = LabelPlacer(fig, ax)
    for q, lp in enumerate(loops):
        surface = [p for p in lp["points"] if pts[p]["kind"] != "anchor"]
        P = np.array([pts[p]["u"] for p in surface], float).reshape(-1, 2)
        placer.add_line(lp["name"], P)
    for r in rows:
        placer.block(r["u"], 6.0 if not r["near_edge"] else 8.0)
    for r in rows:  # hole labels first, just beside their holes
        placer.place(r["label"], [r["u"]], owner="holes", first_radius=10,
                     colour=WARN if r["near_edge"] else "black", fontsize=7.5,
                     fontweight="bold" if r["near_edge"] else "normal")
    for q, lp in enumerate(loops):
        surface = [p for p in lp["points"] if pts[p]["kind"] != "anchor"]
        P = np.array([pts[p]["u"] for p in surface], float).reshape(-1, 2)
        plate = [label[p] for p in lp["points"] if pts[p]["kind"] == "anchor"]
        if len(P) > 1:  # spots along the thread, from the middle of its longest string out
            seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
            order = np.argsort(-seg)
            spots = [P[i] + f * (P[i + 1] - P[i]) for i in order
                     for f in (0.5, 0.35, 0.65, 0.2, 0.8)]
            first = 0.0
        else:
            spots, first = [P[0]], 10.0
        text = lp["name"] + (f"\u2192{plate[0]}" if plate else "")
        placer.place(text, spots, owner=lp["name"], first_radius=first, colour=colours[q],
                     fontsize=8, fontweight="bold",
                     bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none",
                           "alpha": 0.9})
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    margin = rows[0]["margin_mm"] if rows else hole_margin_mm(record)
    ax.set_title("Crease pattern (red mountain, blue valley), holes P, threads L; "
                 f"red rings: holes closer than {margin:g} mm to the edge", fontsize=9)
    return fig, placer


def fig_pattern(record, margin_mm: float | None = None) -> str:
    """Crease pattern, holes (P1 ...), threads (L1 ...), labels clear of each other."""
    fig, _ = pattern_figure(record, margin_mm)
    return figure_png(fig)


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


def nice_length(x: float) -> float:
    """The largest 1, 2 or 5 x 10^k not above ``x`` (a scale bar's length)."""
    if not x > 0:
        return 1.0
    k = math.floor(math.log10(x))
    return max(m * 10.0 ** k for m in (1, 2, 5) if m * 10.0 ** k <= x)


def _scale_bar(ax, centre, lim, length):
    """A bar of ``length`` mm along the screen's horizontal at the bottom of the view (the
    axis is orthographic, so it is true to scale at any depth)."""
    a = math.radians(ax.azim)
    right = np.array([-math.sin(a), math.cos(a), 0.0])
    base = np.asarray(centre, float) + np.array([0.0, 0.0, -0.82 * lim])
    p, q = base - 0.5 * length * right, base + 0.5 * length * right
    ax.plot(*np.array([p, q]).T, color="black", lw=2.5, zorder=10)
    ax.text(*(base + np.array([0.0, 0.0, -0.1 * lim])), f"{length:g} mm", ha="center",
            va="top", fontsize=8)


def _thread_points(record, V) -> list[np.ndarray]:
    """Per thread, its surface points at vertex positions ``V`` (mm)."""
    pts = {p["id"]: p for p in record.doc["actuation_points"]}
    pv = np.asarray(record.arrays["point_vertex"])
    return [np.array([V[pv[p]] for p in lp["points"] if pts[p]["kind"] != "anchor"],
                     float).reshape(-1, 3) for lp in record.solution["loops"]]


def thread_legs(record) -> list[list[tuple[int, np.ndarray]]]:
    """Per thread, its legs off the sheet: (point id, the fixed end in the sheet's frame, mm):
    an anchor string to its base-plate hole, an open thread's two ends to the anchor."""
    d = record.doc
    pts = {p["id"]: p for p in d["actuation_points"]}
    anchor = np.asarray(d["anchor_mm"], float)
    out = []
    for lp in record.solution["loops"]:
        ids = lp["points"]
        plate = [pts[p] for p in ids if pts[p]["kind"] == "anchor"]
        surface = [p for p in ids if pts[p]["kind"] != "anchor"]
        if plate:
            out.append([(p, np.asarray(plate[0]["xyz_mm"], float)) for p in surface[:1]])
        elif not lp["closed"] and surface:
            out.append([(surface[0], anchor), (surface[-1], anchor)])
        else:
            out.append([])
    return out


def _draw_threads(ax, record, V, colours, near, move=None, stub: float = 20.0):
    """The threads on a 3D pose: their strings (coloured lines), the first ``stub`` mm of
    their legs to the anchor or base-plate hole (dashed; ``move`` (R, t) takes the sheet's
    frame to the pose's), and the holes."""
    pv = np.asarray(record.arrays["point_vertex"])
    R, t = move if move is not None else (np.eye(3), np.zeros(3))
    for q, (P, legs) in enumerate(zip(_thread_points(record, V), thread_legs(record))):
        if len(P) > 1:
            ax.plot(*P.T, color=colours[q], lw=1.8, zorder=8)
        elif len(P):
            ax.plot(*P.T, "s", ms=4, color=colours[q], zorder=8)
        for p, end in legs:
            a, b = V[pv[p]], R @ end + t
            n = float(np.linalg.norm(b - a))
            if n > 1e-9:
                b = a + (b - a) * min(1.0, stub / n)
                ax.plot(*np.array([a, b]).T, color=colours[q], lw=1.1, ls=(0, (2, 1.5)),
                        zorder=8)
    for r in near:
        x = V[pv[r["id"]]]
        ax.plot([x[0]], [x[1]], [x[2]], "o", ms=3.2, mfc="white",
                mec=WARN if r["near_edge"] else "black", mew=0.9, zorder=9)


def fig_motion(record, columns: int = 4, margin_mm: float | None = None) -> str:
    """Target (top) and simulated (bottom) poses at matched fold progress, with the threads,
    the holes and a scale bar (orthographic views)."""
    plt = mpl_pyplot()
    z = record.arrays
    F = z["faces"]
    tt, st = z["target_t"], z["simulated_t"]
    want = np.linspace(0, 1, columns + 1)[1:]
    lim = 0.5 * float(np.ptp(z["rest_vertices"], axis=0).max())
    bar = nice_length(0.9 * lim)
    colours = thread_colours(len(record.solution["loops"]))
    rows = hole_rows(record, margin_mm)
    fig = plt.figure(figsize=(3.0 * columns, 6.6))
    h = record.solution["validation"]["hausdorff_rel"]
    for c, t in enumerate(want):
        i = int(np.abs(tt - t).argmin())
        k = int(np.abs(st - t).argmin())
        target = z["target_vertices"][i]
        R, shift = rigid_fit(z["simulated_vertices"][k], target)
        sim = np.asarray(z["simulated_vertices"][k], float) @ R.T + shift
        for row, (V, colour, move, title) in enumerate((
                (target, (0.92, 0.86, 0.72), None, f"target t = {tt[i]:.2f}"),
                (sim, (0.70, 0.80, 0.95), (R, shift),
                 f"simulated t = {st[k]:.2f}\nHausdorff {100 * h[k]:.1f}% of diagonal"))):
            ax = fig.add_subplot(2, columns, row * columns + c + 1, projection="3d")
            draw_sheet(ax, V, F, lim, colour)
            ax.set_proj_type("ortho")
            _draw_threads(ax, record, V, colours, rows, move, stub=0.25 * lim)
            _scale_bar(ax, V.mean(axis=0), lim, bar)
            ax.set_title(title, fontsize=9)
    fig.suptitle("Threads in their colours (table under the crease pattern), dashed: their "
                 "first stretch off the sheet towards the anchor or base-plate hole;\nholes as "
                 f"circles (red: near the edge); scale bar {bar:g} mm (orthographic views)",
                 fontsize=9)
    fig.tight_layout()
    return figure_png(fig, crop=False)


def target_lengths(record) -> np.ndarray:
    """(p, q) pulled length per thread along the target motion (mm)."""
    from ..plan.validation import target_thread_lengths

    z = record.arrays
    return target_thread_lengths(record.loops, z["point_vertex"], z["target_vertices"],
                                 record.anchor_positions)


def thread_panels(n: int, xlabel: str, ylabel: str, width: float = 10.0, height: float = 1.9,
            most: int = 5):
    """Small multiples: one panel per thread on a grid, shared axes; unused panels hidden;
    axis labels on the left column and under the lowest panel of each column."""
    plt = mpl_pyplot()
    cols = max(1, min(most, n))
    rows = max(1, math.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(width, height * rows + 0.7), sharex=True,
                             sharey=True, squeeze=False)
    flat = axes.ravel()
    for ax in flat[n:]:
        ax.set_visible(False)
    for k, ax in enumerate(flat[:n]):
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=7)
        if k + cols >= n:  # the lowest panel of its column
            ax.tick_params(labelbottom=True)
            ax.set_xlabel(xlabel, fontsize=7)
        if k % cols == 0:
            ax.set_ylabel(ylabel, fontsize=7)
    return fig, axes, flat[:n]


def fig_lengths(record) -> str:
    """Thread shortening over fold progress, one panel per thread: target (line) and
    simulated (circles)."""
    z = record.arrays
    L = target_lengths(record)
    loops = record.solution["loops"]
    colours = thread_colours(len(loops))
    fig, axes, panels = thread_panels(len(loops), "fold progress t", "shortening (mm)")
    for q, (lp, ax) in enumerate(zip(loops, panels)):
        ax.plot(z["target_t"], L[0, q] - L[:, q], color=colours[q], lw=1.6)
        ax.plot(z["simulated_t"], L[0, q] - z["simulated_lengths_mm"][:, q], "o", ms=3,
                mfc="none", color="black", mew=0.8)
        ax.set_title(lp["name"], fontsize=8, color=colours[q], fontweight="bold")
    fig.suptitle("Thread shortening from the flat sheet: target (line) and simulated "
                 "(circles), one panel per thread", fontsize=9)
    fig.tight_layout()
    return figure_png(fig, crop=False)


def hidden_curves(curves: list[tuple[str, np.ndarray, np.ndarray]], tol: float = 0.004,
                  least: float = 0.15) -> list[tuple[str, str, str]]:
    """Curves ``(label, x, y)``, drawn in this order, that a later one covers.

    Two curves coincide where they are within ``tol`` of the largest y range (both taken
    on the union of their x over the x range they share). Returns ``(hidden, over, where)``
    for every pair that coincides everywhere (``where`` empty) or over at least ``least``
    of that range (``where`` the stretches, e.g. ``"t 0.00-0.77"``).
    """
    ys = [np.asarray(y, float) for _, _, y in curves]
    span = max((float(np.ptp(y)) for y in ys if len(y)), default=0.0) or 1.0
    out = []
    for j in range(len(curves)):
        for i in range(j):
            (li, xi, yi), (lj, xj, yj) = curves[i], curves[j]
            xi, xj = np.asarray(xi, float), np.asarray(xj, float)
            if len(xi) < 2 or len(xj) < 2:
                continue
            lo, hi = max(xi.min(), xj.min()), min(xi.max(), xj.max())
            if not hi > lo:
                continue
            x = np.union1d(xi, xj)
            x = x[(x >= lo) & (x <= hi)]
            close = np.abs(np.interp(x, xi, yi) - np.interp(x, xj, yj)) <= tol * span
            if close.all():
                out.append((li, lj, ""))
                continue
            runs, k = [], 0
            while k < len(x):
                if close[k]:
                    m = k
                    while m + 1 < len(x) and close[m + 1]:
                        m += 1
                    if m > k:
                        runs.append((x[k], x[m]))
                    k = m + 1
                else:
                    k += 1
            if sum(b - a for a, b in runs) >= least * (hi - lo):
                out.append((li, lj, ", ".join(f"t {a:.2f}-{b:.2f}" for a, b in runs
                                              if b - a > 0.02 * (hi - lo))))
    return out


def validation_curves(record) -> list[tuple[str, np.ndarray, np.ndarray]]:
    d, sol = record.doc, record.solution
    curves = [("per-loop schedule (chosen)", np.asarray(d["schedule"]["t"], float),
               100 * np.asarray(sol["validation"]["hausdorff_rel"], float))]
    styles = {"uniform": "uniform pull (paper)", "uniform_props": "uniform pull with props",
              "shared_winch": "shared winch"}
    for key, label in styles.items():
        c = d["comparisons"].get(key)
        if c:
            curves.append((label, np.asarray(c["t"], float),
                           100 * np.asarray(c["validation"]["hausdorff_rel"], float)))
    return curves


def fig_validation(record) -> str:
    """Hausdorff distance over time for the chosen schedule and the comparisons; a curve
    hidden under a later one is named in the legend and drawn wider beneath it."""
    plt = mpl_pyplot()
    sol = record.solution
    fig, ax = plt.subplots(figsize=(7.5, 3.8))
    curves = validation_curves(record)
    under = {a: (b, where) for a, b, where in hidden_curves(curves)}
    styles = [dict(ls="-", marker="o", ms=3, lw=2), dict(ls="--", marker="s", ms=3, lw=1.3),
              dict(ls="-.", marker="^", ms=3, lw=1.3), dict(ls=":", marker="v", ms=3, lw=1.6)]
    for n, (label, x, y) in enumerate(curves):
        st = dict(styles[n % len(styles)])
        if label in under:  # wider and paler, so it shows round the curve drawn on it
            st.update(lw=st["lw"] + 3.5, alpha=0.45, marker=None)
            over, where = under[label]
            label = f"{label} (under {over}{' for ' + where if where else ''})"
        ax.plot(x, y, label=label, **st)
    ax.axhline(100 * sol["validation"]["threshold"], color="k", lw=0.8, ls=":",
               label="threshold")
    ax.set_xlabel("fold progress t")
    ax.set_ylabel("Hausdorff / diagonal (%)")
    ax.set_title("Simulated against target shape at matched fold progress", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    return figure_png(fig)


def fig_schedule(record) -> str:
    """Per-thread length (solid, left axis) and rate (dashed, right axis) over time, one
    panel per thread."""
    s = record.doc["schedule"]
    t = np.array(s["time_s"])
    L, R = np.array(s["length_mm"], float), np.array(s["rate_mm_s"], float)
    n = len(s["loops"])
    colours = thread_colours(n)
    fig, axes, panels = thread_panels(n, "time (s)", "length (mm)")
    lo, hi = float(R.min(initial=0.0)), float(R.max(initial=0.0))
    span = (hi - lo) or 1.0
    cols = axes.shape[1]
    for q, (name, ax) in enumerate(zip(s["loops"], panels)):
        ax.plot(t, L[:, q], color=colours[q], lw=1.6)
        tw = ax.twinx()
        tw.plot(t, R[:, q], color="0.35", lw=1.0, ls="--")
        tw.set_ylim(lo - 0.08 * span, hi + 0.08 * span)
        last = q % cols == cols - 1 or q == n - 1
        tw.tick_params(labelsize=7, labelright=last)
        if last:
            tw.set_ylabel("rate (mm/s)", fontsize=7)
        ax.set_title(f"{name} (winch {s['winch'][q]})", fontsize=8, color=colours[q],
                     fontweight="bold")
    fig.suptitle(f"Contraction schedule ({s['kind']}): length (solid, left axis, mm) and "
                 "rate (dashed, right axis, mm/s, negative reels in), one panel per thread",
                 fontsize=9)
    fig.tight_layout()
    return figure_png(fig, crop=False)


#: figure id -> (title, function)
FIGURES = {
    "pattern": ("Crease pattern, holes and threads", fig_pattern),
    "motion": ("Target and simulated motion with threads, holes and a scale bar", fig_motion),
    "lengths": ("String lengths over time, one panel per thread", fig_lengths),
    "validation": ("Validation", fig_validation),
    "schedule": ("Schedule, one panel per thread", fig_schedule),
}
