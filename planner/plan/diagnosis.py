"""Why a plan did not reach its target, in terms a designer can act on (issue 14).

Three findings, each from what the plan already computed:

* **lagging creases**: the folding creases whose simulated fold angle is furthest from the
  target's at the scheduled time where the simulation is furthest from the target
  (Hausdorff), with both angles;
* **creases no string spans**: a string shortens when the sheet folds between its ends,
  so a folding crease that no selected string crosses on the flat sheet (nor ends on) is
  folded by no string directly;
* **tension only**: at each time sample the target velocity is fitted by the candidates'
  modes twice, once with non-negative weights (threads can only pull) and once with free
  weights (pushes allowed). When the free fit is much better, the target needs
  compression somewhere, which no thread gives (the paper's tension-only limitation):
  props or another crease sampling are the way out, not more strings.

Then what to try, from the options the plan ran with.
"""
from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass, field

import numpy as np
import shapely

from ..motion.folding import FoldSettings, build_model
from ..sim.primo import RigidState
from ..strings.points import parse_sampling_spec
from ..strings.selection import nnls_gram

log = logging.getLogger(__name__)

__all__ = ["Diagnosis", "diagnose", "far_side_creases", "tension_only_fit", "unspanned_creases"]

#: The free fit's residual below this fraction of the pull-only fit's means "needs compression".
COMPRESSION_RATIO = 0.5


@dataclass
class Diagnosis:
    """See the module docstring; residuals are relative (0: exact fit, 1: no fit)."""

    worst_t: float
    hausdorff_rel_max: float
    lagging_creases: list = field(default_factory=list)  # {crease, assignment, target_deg, simulated_deg}
    unspanned_creases: list = field(default_factory=list)  # "C3", ...
    pull_residual: float | None = None
    free_residual: float | None = None
    needs_compression: bool = False
    suggestions: list = field(default_factory=list)
    #: the target motion's own stop reason when it ended before its drive's end (the plan
    #: can at most fold that far), else None
    target_stopped: str | None = None
    #: lagging creases that fold away from the threads' side (mountains under threads on
    #: the front, valleys under threads on the back): no string there can span them; empty
    #: when the threads may run on both sides
    far_side_creases: list = field(default_factory=list)
    side: str = ""

    def document(self) -> dict:
        d = asdict(self)
        d["needs_compression"] = bool(d["needs_compression"])
        for k in ("worst_t", "hausdorff_rel_max", "pull_residual", "free_residual"):
            if d[k] is not None:
                d[k] = round(float(d[k]), 6)
        return d

    def words(self) -> str:
        """One paragraph for the CLI and the report."""
        parts = [f"the simulated sheet ends {100 * self.hausdorff_rel_max:.1f}% of the diagonal "
                 f"from the target (worst at t = {self.worst_t:.2f})"]
        if self.lagging_creases:
            lag = ", ".join(f"{c['crease']} {c['simulated_deg']:.0f} of {c['target_deg']:.0f} deg"
                            for c in self.lagging_creases[:4])
            parts.append(f"furthest from their target angles there: {lag}")
        if self.far_side_creases:
            kind = "mountains" if self.side == "front" else "valleys"
            parts.append(f"{', '.join(self.far_side_creases[:6])} are {kind}, which threads on "
                         f"the {self.side} side cannot span (a string across one would run "
                         "through the sheet): they fold only as the sheet carries them")
        if self.unspanned_creases:
            parts.append("no selected string spans " + ", ".join(self.unspanned_creases[:8])
                         + (" ..." if len(self.unspanned_creases) > 8 else ""))
        if self.needs_compression:
            parts.append(f"pulling alone cannot follow the target: with pushes allowed the "
                         f"candidates would fit its motion to {100 * self.free_residual:.0f}% "
                         f"residual, with pulls only to {100 * self.pull_residual:.0f}% (threads "
                         "give tension only)")
        if self.target_stopped:
            parts.append(f"the target motion itself stops early ({self.target_stopped})")
        out = "; ".join(parts) + "."
        if self.suggestions:
            out += " Try: " + "; ".join(self.suggestions) + "."
        return out


def far_side_creases(lagging: list[dict], side: str) -> list[str]:
    """The lagging creases (``{crease, assignment, ...}``) that fold away from the threads'
    ``side``: mountains (``M``) fall away from the front, valleys (``V``) from the back.
    A string on that side across one would run through the sheet, so none spans it.
    Threads on ``both`` sides have no far side: none."""
    away = {"front": "M", "back": "V"}.get(side)
    return [c["crease"] for c in lagging if away is not None and c["assignment"] == away]


def tension_only_fit(G: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[float, float]:
    """Worst relative residual over the time samples, pulls only and free weights.

    Parameters
    ----------
    G : (n, m, m) float
        Gram matrices of the modes (:class:`~stringfold.planner.strings.modes.ModeSet`).
    b : (n, m) float
    c : (n,) float
        Squared norms of the target fields.

    Returns
    -------
    pull, free : float
        ``max_j |X_j - sum_i x_i X_ij|^2 / |X_j|^2`` with ``x >= 0``, and with ``x`` free.
    """
    pull = free = 0.0
    for Gj, bj, cj in zip(G, b, c):
        if not cj > 0:
            continue
        x = nnls_gram(Gj, bj)
        pull = max(pull, float(cj - 2 * bj @ x + x @ Gj @ x) / cj)
        w, U = np.linalg.eigh(Gj)
        keep = w > 1e-10 * max(float(w.max()), 1e-300)
        proj = U[:, keep].T @ bj
        free = max(free, float(cj - np.sum(proj**2 / w[keep])) / cj)
    return max(pull, 0.0), max(free, 0.0)


def unspanned_creases(mesh, point_uv: np.ndarray, pairs: np.ndarray, point_vertex: np.ndarray) -> list[int]:
    """Ids of folding creases that no string crosses or ends on, on the flat sheet.

    Parameters
    ----------
    point_uv : (a, 2) float
        Flat positions of the actuation points (mm).
    pairs : (s, 2) int
        The strings' actuation points.
    point_vertex : (a,) int
    """
    folding = [c for c in mesh.pattern.creases if c.assignment.folds]
    if not folding or len(pairs) == 0:
        return [c.id for c in folding]
    lines = shapely.linestrings(np.stack([point_uv[pairs[:, 0]], point_uv[pairs[:, 1]]], axis=1))
    ends = set(mesh.vertex_crease[point_vertex[pairs.ravel()]].tolist())
    out = []
    for c in folding:
        if c.id in ends:
            continue
        crease = shapely.LineString(mesh.pattern.crease_points(c))
        if not shapely.intersects(lines, crease).any():
            out.append(c.id)
    return out


def _crease_angles(mesh, R: np.ndarray, trans: np.ndarray) -> dict[int, float]:
    """Mean fold angle (deg, length-weighted) of every folding crease at one pose."""
    model, _ = build_model(mesh, FoldSettings())
    ang = np.degrees(model.fold_angles(RigidState(R, trans)))
    crease = mesh.edge_crease[model.edge_index]
    length = mesh.edge_lengths()[model.edge_index]
    out = {}
    for c in mesh.pattern.creases:
        on = crease == c.id
        if c.assignment.folds and on.any():
            out[c.id] = float(np.average(ang[on], weights=length[on]))
    return out


def diagnose(mesh, motion, string_plan, solution, options) -> Diagnosis:
    """Why ``solution`` (a :class:`~stringfold.planner.plan.rounds.SolutionResult`) misses
    the target (module docstring); ``options`` are the plan's :class:`PlanOptions`."""
    v = solution.validation
    sim = v.simulated
    worst = int(np.argmax(v.hausdorff_rel))
    t = float(sim.t[worst])
    k = int(np.abs(motion.t - t).argmin())
    target = _crease_angles(mesh, motion.R[k], motion.trans[k])
    reached = _crease_angles(mesh, sim.R[worst], sim.trans[worst])
    kind = {c.id: c.assignment.value for c in mesh.pattern.creases}
    lag = sorted(target, key=lambda cid: -abs(target[cid] - reached.get(cid, 0.0)))
    lagging = [{"crease": f"C{cid}", "assignment": kind[cid], "target_deg": round(target[cid], 2),
                "simulated_deg": round(reached.get(cid, math.nan), 2)}
               for cid in lag[:6] if abs(target[cid] - reached.get(cid, 0.0)) > 5.0]
    pts = string_plan.points
    unspanned = unspanned_creases(mesh, pts.position, solution.pairs, pts.vertex)
    modes = string_plan.modes
    pull = free = None
    needs = False
    if modes is not None and modes.G.shape[1] > 0:
        pull, free = tension_only_fit(modes.G, modes.bvec, modes.c)
        needs = bool(pull > 0.05 and free < COMPRESSION_RATIO * pull)
    sampling = getattr(string_plan, "sampling", "") or options.strings.sampling
    spec = parse_sampling_spec(sampling)
    tips = []
    if not spec.panels:
        tips.append(f"points on the panels (--sampling {sampling},panels:"
                    f"{max(round(0.1 * mesh.pattern.diagonal), 5)})")
    elif spec.panels > 0.05 * mesh.pattern.diagonal:
        tips.append(f"denser points on the panels (panels:{max(round(0.5 * spec.panels), 3)} "
                    "in --sampling or --extra-points)")
    if unspanned and not spec.boundary:
        tips.append("points on the boundary (add ,boundary:MM to --sampling)")
    tips.append(f"a lower --omega than {options.strings.omega * options.omega_factor ** (options.rounds - 1):.3g} "
                "or more --rounds (more strings)")
    if getattr(options.strings, "anchors", "none") == "none":
        tips.append("anchor strings that pull points towards the base plate (--anchors below "
                    f"or --anchors grid:{max(round(0.1 * mesh.pattern.diagonal), 5)})")
    if needs or solution.props:
        tips.append("props (the uniform pull with props is in the comparisons)")
    if options.threads != "per-string":
        tips.append("--threads per-string")
    side = str(getattr(string_plan.candidates, "side", "") or "")
    away = {"front": "M", "back": "V"}.get(side)
    far = far_side_creases(lagging, side)
    if far:
        other = "back" if side == "front" else "front"
        how = "each thread on the side its strings stay clear of"
        if getattr(options.strings, "side", "") == "auto":  # its one round on both sides ran
            how += ("; auto's one round on both sides, at the first omega, ended further "
                    "from the target, and --side both runs every round on both sides")
        kinds = "mountains" if away == "M" else "valleys"
        tips.insert(0, f"threads on the {other} side too, for the {kinds} (--side both: "
                       f"{how}), or fewer of them in the pattern")
    stop = str(getattr(motion, "stop_reason", "") or "")
    stopped = stop if stop and not stop.startswith("reached") else None
    if stopped:
        tips.append("a target motion that folds further (stringfold fold --help: --max-strain, "
                    "--remesh, a finer --edge-length)")
    return Diagnosis(t, v.hausdorff_rel_max, lagging, [f"C{c}" for c in unspanned], pull, free,
                     needs, tips, stopped, far, side)
