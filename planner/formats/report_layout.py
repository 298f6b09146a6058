"""Layout helpers of ``report.html`` (:mod:`.report`): the holes to punch and labels that
do not overlap.

The holes a plan's threads use are numbered P1 ... consecutively for the operator (the
plan.json ids count every candidate point and skip); each gets its distance to the sheet's
edge (outline, cuts and holes: the flat mesh's edges of one face) and is flagged when that
is below the hole margin. :class:`LabelPlacer` puts text labels on a matplotlib axis clear
of each other and of markers, with leader lines when a label has to move off its point.
Threads get one colour each, the same in every figure and table.
"""
from __future__ import annotations

import base64
import io
import logging
import math

import numpy as np

logger = logging.getLogger(__name__)

__all__ = ["mpl_pyplot", "figure_png", "thread_colours", "boundary_segments", "edge_distance",
           "hole_margin_mm", "hole_rows", "point_labels", "LabelPlacer", "WARN"]

#: Colour of holes too close to the edge.
WARN = "#c62828"


def mpl_pyplot():
    """matplotlib.pyplot on the Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def figure_png(fig, crop: bool = True) -> str:
    """A figure as base64 PNG (closes it). ``crop=False`` for a figure already laid out by
    ``tight_layout`` (cropping draws it once more: a quarter of the time)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight" if crop else None)
    mpl_pyplot().close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def thread_colours(n: int) -> list[str]:
    """``n`` distinct colours (hex) for the threads, the same in every figure and table:
    tab10 up to 10 threads, tab20 up to 20, evenly spaced hues beyond."""
    from matplotlib import colors

    plt = mpl_pyplot()
    if n <= 10:
        cmap = plt.get_cmap("tab10")
        return [colors.to_hex(cmap(q)) for q in range(n)]
    if n <= 20:
        cmap = plt.get_cmap("tab20")
        order = list(range(0, 20, 2)) + list(range(1, 20, 2))  # the dark ones first
        return [colors.to_hex(cmap(order[q])) for q in range(n)]
    cmap = plt.get_cmap("hsv")
    return [colors.to_hex(cmap(q / n)) for q in range(n)]


def boundary_segments(z) -> tuple[np.ndarray, np.ndarray]:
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
    a, b = boundary_segments(record.arrays)
    dist = edge_distance(np.array([h["u"] for h in holes], float).reshape(-1, 2), a, b)
    return [{"label": f"P{k + 1}", "id": h["id"], "u": list(h["u"]), "kind": pts[h["id"]]["kind"],
             "threads": uses.get(h["id"], []), "edge_mm": float(dist[k]),
             "near_edge": bool(dist[k] < margin - 1e-9), "margin_mm": margin}
            for k, h in enumerate(holes)]


def point_labels(record) -> dict[int, str]:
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
    def overlaps(box, others) -> bool:
        """Whether the box (x0, y0, x1, y1) overlaps any of ``others``."""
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
                if self._inside(box) and not self.overlaps(box, self.boxes) \
                        and not self.overlaps(box, self.obstacles) \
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
