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
"""
from __future__ import annotations

import base64
import html
import io
import logging
import math

import numpy as np

from ..sim.alignment import align_rigidly

logger = logging.getLogger(__name__)

__all__ = ["report_html", "png_data_uri", "draw_sheet", "FIGURES", "hole_rows",
           "hole_margin_mm", "thread_colours", "edge_distance"]

COLOURS = {"M": "#d62728", "V": "#1f77b4", "B": "black", "F": "#c8c850", "U": "#cc00cc",
           "C": "#2ca02c", "J": "#c8c850"}

#: What the strain figures of plan.json measure (the same measure in both places).
STRAIN_MEANS = "the largest stretch of a mesh edge, |length / flat length - 1|"
#: Colour of holes too close to the edge.
WARN = "#c62828"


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


def thread_colours(n: int) -> list[str]:
    """``n`` distinct colours (hex) for the threads, the same in every figure and table:
    tab10 up to 10 threads, tab20 up to 20, evenly spaced hues beyond."""
    from matplotlib import colors

    plt = _plt()
    if n <= 10:
        cmap = plt.get_cmap("tab10")
        return [colors.to_hex(cmap(q)) for q in range(n)]
    if n <= 20:
        cmap = plt.get_cmap("tab20")
        order = list(range(0, 20, 2)) + list(range(1, 20, 2))  # the dark ones first
        return [colors.to_hex(cmap(order[q])) for q in range(n)]
    cmap = plt.get_cmap("hsv")
    return [colors.to_hex(cmap(q / n)) for q in range(n)]


def _boundary_segments(z) -> tuple[np.ndarray, np.ndarray]:
    """Ends (k, 2) of the flat mesh's boundary edges (edges of one face: the outline, cuts
    and holes), mm."""
    F = np.asarray(z["faces"])
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    u, count = np.unique(e, axis=0, return_counts=True)
    b = u[count == 1]
    V = np.asarray(z["rest_vertices"])[:, :2]
    return V[b[:, 0]], V[b[:, 1]]


def edge_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(k,) float: distance of flat ``points`` (k, 2) to the nearest segment ``a``-``b``
    ((s, 2) each), mm."""
    P = np.asarray(points, float).reshape(-1, 2)
    if not len(a) or not len(P):
        return np.full(len(P), np.inf)
    d = b - a
    dd = np.maximum((d * d).sum(axis=1), 1e-300)
    t = np.clip(((P[:, None, :] - a[None]) * d[None]).sum(axis=2) / dd[None], 0.0, 1.0)
    closest = a[None] + t[..., None] * d[None]
    return np.linalg.norm(P[:, None, :] - closest, axis=2).min(axis=1)


def hole_margin_mm(record) -> float:
    """The least distance (mm) of a hole from the sheet's edge that the plan asks of its
    points: the hole margin of the chosen solution's sampling (``--sampling ...,margin:MM``,
    else a quarter of the panel spacing, at least 2 mm)."""
    from ..errors import PatternError
    from ..strings.points import MIN_MARGIN_MM, parse_sampling_spec

    d, sol = record.doc, record.solution
    size = d["pattern"]["sheet_size_mm"]
    spec = next((r.get("sampling") for r in d.get("rounds") or []
                 if r.get("round") == sol.get("round")), None)
    if not spec:
        return MIN_MARGIN_MM
    try:
        return float(parse_sampling_spec(spec, math.hypot(*size)).hole_margin())
    except PatternError:
        logger.warning("report: sampling %r of round %s does not parse; hole margin %g mm",
                       spec, sol.get("round"), MIN_MARGIN_MM)
        return MIN_MARGIN_MM


def hole_rows(record, margin_mm: float | None = None) -> list[dict]:
    """The holes to punch, numbered consecutively for the operator.

    Each row: ``label`` (``P1`` ...; the plan.json ids skip the candidate points that no
    thread uses), ``id`` (the point's index in plan.json ``actuation_points``, unchanged),
    ``u`` (mm on the flat sheet), ``kind``, ``threads`` (names), ``edge_mm`` (distance to
    the nearest edge of the sheet: outline, cut or hole) and ``near_edge`` (closer than
    ``margin_mm``, default :func:`hole_margin_mm`).
    """
    margin = hole_margin_mm(record) if margin_mm is None else float(margin_mm)
    pts = {p["id"]: p for p in record.doc["actuation_points"]}
    uses: dict[int, list[str]] = {}
    for lp in record.solution["loops"]:
        for p in lp["points"]:
            uses.setdefault(p, [])
            if lp["name"] not in uses[p]:
                uses[p].append(lp["name"])
    holes = record.holes
    a, b = _boundary_segments(record.arrays)
    dist = edge_distance(np.array([h["u"] for h in holes], float).reshape(-1, 2), a, b)
    return [{"label": f"P{k + 1}", "id": h["id"], "u": list(h["u"]), "kind": pts[h["id"]]["kind"],
             "threads": uses.get(h["id"], []), "edge_mm": float(dist[k]),
             "near_edge": bool(dist[k] < margin - 1e-9), "margin_mm": margin}
            for k, h in enumerate(holes)]


def _point_labels(record) -> dict[int, str]:
    """plan.json point id -> the report's label (P1 ... for holes, H1 ... for plate holes)."""
    out = {h["id"]: f"P{k + 1}" for k, h in enumerate(record.holes)}
    out.update({h["id"]: h["hole"] for h in record.plate_holes})
    return out


class LabelPlacer:
    """Places text labels on a 2D axis so that no two overlap (display pixels).

    Each label goes to the first free spot near one of its anchor points: on the anchor,
    then on rings of growing radius around it, preferring spots clear of the other
    threads' lines; a label moved off its anchor gets a thin leader line back to it.
    ``boxes`` holds every placed label's box (x0, y0, x1, y1), ``obstacles`` the markers.
    The axis limits must be final (they are frozen here).
    """

    RADII = (0, 10, 16, 24, 34, 46, 60, 78, 100, 128, 160, 200, 250)
    PAD = 2.0

    def __init__(self, fig, ax):
        self.fig, self.ax = fig, ax
        ax.set_autoscale_on(False)
        fig.canvas.draw()
        self.renderer = fig.canvas.get_renderer()
        self.frame = ax.get_window_extent(self.renderer)
        self.boxes: list[tuple[float, float, float, float]] = []
        self.obstacles: list[tuple[float, float, float, float]] = []
        self.lines: dict[str, np.ndarray] = {}  # owner -> (k, 2) pixel samples of its lines
        self.leaders = 0

    def px(self, xy) -> np.ndarray:
        return self.ax.transData.transform(np.asarray(xy, float).reshape(-1, 2))

    def block(self, xy, half: float) -> None:
        """A marker of ``half`` pixels around the data point ``xy`` that labels avoid."""
        x, y = self.px(xy)[0]
        self.obstacles.append((x - half, y - half, x + half, y + half))

    def add_line(self, owner: str, P) -> None:
        """A polyline (data (k, 2)) of ``owner``; other owners' labels prefer not to cover it."""
        Q = self.px(P)
        parts = [Q[:1]]
        for p, q in zip(Q[:-1], Q[1:]):
            n = max(2, int(np.linalg.norm(q - p) / 3.0))
            parts.append(p + np.linspace(0, 1, n)[1:, None] * (q - p))
        old = self.lines.get(owner)
        self.lines[owner] = np.concatenate(([old] if old is not None else []) + parts)

    @staticmethod
    def _hits(box, others) -> bool:
        x0, y0, x1, y1 = box
        return any(x0 < b[2] and b[0] < x1 and y0 < b[3] and b[1] < y1 for b in others)

    def _covers_lines(self, box, owner) -> bool:
        x0, y0, x1, y1 = box
        for who, Q in self.lines.items():
            if who != owner and np.any((Q[:, 0] > x0) & (Q[:, 0] < x1) & (Q[:, 1] > y0)
                                       & (Q[:, 1] < y1)):
                return True
        return False

    def _inside(self, box) -> bool:
        f = self.frame
        return box[0] >= f.x0 and box[1] >= f.y0 and box[2] <= f.x1 and box[3] <= f.y1

    def place(self, text: str, anchors, owner: str = "", first_radius: float = 0.0,
              colour="black", **kw):
        """Place ``text`` near one of ``anchors`` (data (k, 2)); returns the Text."""
        ax = self.ax
        t = ax.text(0, 0, text, ha="center", va="center", color=colour, zorder=6, **kw)
        ext = t.get_window_extent(self.renderer)
        w, h = ext.width / 2 + self.PAD, ext.height / 2 + self.PAD
        A = self.px(anchors)
        radii = [r for r in self.RADII if r >= first_radius] or [first_radius]
        angles = np.deg2rad([45, 135, -45, -135, 90, -90, 0, 180, 22, 158, -22, -158, 68, 112,
                             -68, -112])

        def spots(rs):
            for r in rs:
                for a in A:
                    for ang in (angles if r else (0.0,)):
                        c = a + r * np.array([np.cos(ang), np.sin(ang)])
                        yield r, a, c, (c[0] - w, c[1] - h, c[0] + w, c[1] + h)

        near = [r for r in radii if r <= 50]
        choice = None
        for rs, strict in ((near, True), (near, False), (radii, True), (radii, False)):
            for r, a, c, box in spots(rs):
                if self._inside(box) and not self._hits(box, self.boxes) \
                        and not self._hits(box, self.obstacles) \
                        and not (strict and self._covers_lines(box, owner)):
                    choice = (r, a, c, box)
                    break
            if choice:
                break
        if choice is None:  # nowhere free: the spot overlapping least, said in the log
            logger.warning("report: no free spot for label %r; it overlaps another", text)
            r, a, c, box = next(spots(radii[:1]))
            choice = (r, a, c, box)
        r, a, c, box = choice
        inv = ax.transData.inverted()
        t.set_position(inv.transform(c))
        self.boxes.append(box)
        if r > (first_radius + 8 if first_radius else 0):
            # a leader from the anchor to the nearest point of the label's box
            edge = np.clip(a, [box[0], box[1]], [box[2], box[3]])
            (p, q) = inv.transform(np.array([a, edge]))
            ax.plot([p[0], q[0]], [p[1], q[1]], color=colour, lw=0.7, alpha=0.8, zorder=5)
            self.leaders += 1
        return t


def _pattern_figure(record, margin_mm: float | None = None):
    """The crease-pattern figure and its :class:`LabelPlacer` (for tests of the labels)."""
    from matplotlib.collections import LineCollection

    plt = _plt()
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
    label = _point_labels(record)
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
    fig, _ = _pattern_figure(record, margin_mm)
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


def _draw_threads(ax, record, V, colours, near):
    """The threads (coloured polylines a hair off the sheet) and holes on a 3D pose."""
    pv = np.asarray(record.arrays["point_vertex"])
    for q, P in enumerate(_thread_points(record, V)):
        if len(P) > 1:
            ax.plot(*P.T, color=colours[q], lw=1.8, zorder=8)
        elif len(P):
            ax.plot(*P.T, "s", ms=4, color=colours[q], zorder=8)
    for r in near:
        x = V[pv[r["id"]]]
        ax.plot([x[0]], [x[1]], [x[2]], "o", ms=3.2, mfc="white",
                mec=WARN if r["near_edge"] else "black", mew=0.9, zorder=9)


def fig_motion(record, columns: int = 4, margin_mm: float | None = None) -> str:
    """Target (top) and simulated (bottom) poses at matched fold progress, with the threads,
    the holes and a scale bar (orthographic views)."""
    plt = _plt()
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
        sim = align_rigidly(z["simulated_vertices"][k], target)
        for row, (V, colour, title) in enumerate((
                (target, (0.92, 0.86, 0.72), f"target t = {tt[i]:.2f}"),
                (sim, (0.70, 0.80, 0.95),
                 f"simulated t = {st[k]:.2f}\nHausdorff {100 * h[k]:.1f}% of diagonal"))):
            ax = fig.add_subplot(2, columns, row * columns + c + 1, projection="3d")
            draw_sheet(ax, V, F, lim, colour)
            ax.set_proj_type("ortho")
            _draw_threads(ax, record, V, colours, rows)
            _scale_bar(ax, V.mean(axis=0), lim, bar)
            ax.set_title(title, fontsize=9)
    fig.suptitle("Threads in their colours (table under the crease pattern), holes as "
                 f"circles (red: near the edge); scale bar {bar:g} mm", fontsize=9)
    fig.tight_layout()
    return _png(fig)


def target_lengths(record) -> np.ndarray:
    """(p, q) pulled length per thread along the target motion (mm)."""
    from ..plan.validation import target_thread_lengths

    z = record.arrays
    return target_thread_lengths(record.loops, z["point_vertex"], z["target_vertices"],
                                 record.anchor_positions)


def _panels(n: int, xlabel: str, ylabel: str, width: float = 10.0, height: float = 1.9,
            most: int = 5):
    """Small multiples: one panel per thread on a grid, shared axes; unused panels hidden;
    axis labels on the left column and under the lowest panel of each column."""
    plt = _plt()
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
    fig, axes, panels = _panels(len(loops), "fold progress t", "shortening (mm)")
    for q, (lp, ax) in enumerate(zip(loops, panels)):
        ax.plot(z["target_t"], L[0, q] - L[:, q], color=colours[q], lw=1.6)
        ax.plot(z["simulated_t"], L[0, q] - z["simulated_lengths_mm"][:, q], "o", ms=3,
                mfc="none", color="black", mew=0.8)
        ax.set_title(lp["name"], fontsize=8, color=colours[q], fontweight="bold")
    fig.suptitle("Thread shortening from the flat sheet: target (line) and simulated "
                 "(circles), one panel per thread", fontsize=9)
    fig.tight_layout()
    return _png(fig)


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


def _validation_curves(record) -> list[tuple[str, np.ndarray, np.ndarray]]:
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
    plt = _plt()
    sol = record.solution
    fig, ax = plt.subplots(figsize=(7.5, 3.8))
    curves = _validation_curves(record)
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
    return _png(fig)


def fig_schedule(record) -> str:
    """Per-thread length (solid, left axis) and rate (dashed, right axis) over time, one
    panel per thread."""
    s = record.doc["schedule"]
    t = np.array(s["time_s"])
    L, R = np.array(s["length_mm"], float), np.array(s["rate_mm_s"], float)
    n = len(s["loops"])
    colours = thread_colours(n)
    fig, axes, panels = _panels(n, "time (s)", "length (mm)")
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
    return _png(fig)


#: figure id -> (title, function)
FIGURES = {
    "pattern": ("Crease pattern, holes and threads", fig_pattern),
    "motion": ("Target and simulated motion with threads, holes and a scale bar", fig_motion),
    "lengths": ("String lengths over time, one panel per thread", fig_lengths),
    "validation": ("Validation", fig_validation),
    "schedule": ("Schedule, one panel per thread", fig_schedule),
}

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


def _thread_table(record) -> str:
    """The colour table of the threads: swatch, name, winch, holes in order, strings, cut."""
    d, sol = record.doc, record.solution
    colours = thread_colours(len(sol["loops"]))
    label = _point_labels(record)
    winch = d["schedule"]["winch"]
    body = []
    for q, lp in enumerate(sol["loops"]):
        body.append([f"<span class='sw' style='background:{colours[q]}'></span>",
                     lp["name"], winch[q] if q < len(winch) else "",
                     " \u2192 ".join(label.get(p, f"point {p}") for p in lp["points"]),
                     ", ".join(lp["strings"]),
                     "closed" if lp["closed"] else "open",
                     f"{lp['thread_path_mm'] + TIE_MARGIN_MM:.0f}"])
    return _table(["colour", "thread", "winch", "holes, in threading order", "strings", "",
                   "cut (mm)"], body, left=5, raw={0})


def _anchor_words(record) -> str:
    """Where the anchor is: coordinates and which side of the printed sheet (+z: in front of
    the printed side, facing the operator), from the folded model's centre."""
    d, z = record.doc, record.arrays
    anchor = np.asarray(d["anchor_mm"], float)
    centre = np.asarray(z["target_vertices"][-1], float).mean(axis=0)
    off = anchor - centre
    side = "in front of" if off[2] > 0 else "behind"
    said = {"front": "in front of", "back": "behind"}.get(d["side"])
    if said and said != side:
        logger.warning("report: the anchor lies %s the printed side but the threads run on "
                       "the %s side", side, d["side"])
    return (f"Anchor: ({anchor[0]:.1f}, {anchor[1]:.1f}, {anchor[2]:.1f}) mm in the sheet's "
            f"frame (the flat sheet in z = 0, +z towards you as you look at the printed side), "
            f"that is <b>{side} the printed side</b>, {np.linalg.norm(off):.0f} mm from the "
            f"folded model's centre ({centre[0]:.1f}, {centre[1]:.1f}, {centre[2]:.1f}) mm, "
            f"on the threads' ({html.escape(d['side'])}) side")


def _rigging(record, margin_mm: float | None = None) -> str:
    d, sol = record.doc, record.solution
    e = html.escape
    pts = {p["id"]: p for p in d["actuation_points"]}
    label = _point_labels(record)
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
    for q, lp in enumerate(sol["loops"]):
        chain = " &rarr; ".join(label.get(p, f"point {p}") for p in lp["points"])
        anchored = [pts[p] for p in lp["points"] if pts[p]["kind"] == "anchor"]
        first, last = label.get(lp["points"][0]), label.get(lp["points"][-1])
        if anchored:
            x = anchored[0]["xyz_mm"]
            how = (f"tie it at hole {first} and run it on the {e(d['side'])} side straight to "
                   f"base-plate hole {e(anchored[0]['hole'])} at ({x[0]:.1f}, {x[1]:.1f}, "
                   f"{x[2]:.1f}) mm, through it to its winch")
        elif lp["closed"]:
            how = (f"thread through {chain} along strings {', '.join(lp['strings'])}, "
                   "close it on itself")
        else:
            how = (f"from the anchor to hole {first}, along the {e(d['side'])} face (strings "
                   f"{', '.join(lp['strings'])}) through {chain}, and from hole {last} back "
                   "to the anchor")
        steps.append(f"<li><b>{e(lp['name'])}</b> (winch {winch[q]}): {how}; thread path "
                     f"{lp['thread_path_mm']:.0f} mm, cut {lp['thread_path_mm'] + TIE_MARGIN_MM:.0f}"
                     f" mm (with {TIE_MARGIN_MM:.0f} mm to tie and spool).</li>")
    return (
        f"<p>Punch a hole at each of the {len(rows)} points below, P1 to P{len(rows)} (numbered "
        "for this page; the last column is the point's id in plan.json, whose ids count every "
        "candidate point, so the used ones skip numbers). Positions in mm on the flat sheet, "
        "from its lower-left corner, x right, y up, as the pattern is drawn. Threads run on "
        f"the <b>{e(d['side'])}</b> side (front = the printed side, facing you).</p>"
        + warn + holes
        + f"<p>{_anchor_words(record)}; every open thread runs through it to its winch.</p>"
        + "<ol>" + "\n".join(steps) + "</ol>"
    )


def png_data_uri(fig) -> str:
    """A matplotlib figure as an ``<img>`` source (closes the figure)."""
    return "data:image/png;base64," + _png(fig)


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
    pngs = {"pattern": fig_pattern(record, margin), "motion": fig_motion(record, margin_mm=margin),
            "lengths": fig_lengths(record), "validation": fig_validation(record),
            "schedule": fig_schedule(record)}
    hidden = hidden_curves(_validation_curves(record))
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
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>stringfold plan: {e(d['source'])}</title><style>{CSS}</style></head><body>
<h1>String plan for {e(d['source'])}</h1>
<p>{verdict}. {len(sol['strings'])} strings on {len(sol['loops'])} threads, {n_winch}
winch(es); the schedule takes {s['time_s'][-1]:.1f} s. Sheet {d['pattern']['sheet_size_mm'][0]:.1f}
&times; {d['pattern']['sheet_size_mm'][1]:.1f} mm, mesh of {m['faces']} faces; target motion of
{mo['poses']} poses to a mean fold of {mo['mean_fold_deg_final']:.1f}&deg; ({e(mo['stop_reason'])});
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
are drawn on the sheet in their colours, the holes as circles (red: near the edge);
orthographic views with a scale bar.</p>{figs['motion']}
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
