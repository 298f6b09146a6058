"""Files of a string plan: ``strings.json`` and ``strings.svg`` (after the paper's Fig. 4).

``strings.json`` (lengths in mm on the flat sheet, x right, y up from the sheet's
lower-left corner; times are fold progress in [0, 1]):

- ``schema``: ``"stringfold.strings/1"``; ``source``; ``units``;
- ``sampling``, ``omega``, ``times`` (the t_j), ``side`` (where the threads run: ``front``,
  ``back`` or ``both``, each string on its own side);
- ``actuation_points``: ``{"id", "u": [x, y], "kind"}``;
- ``candidates``: counts ``before_pruning``, ``after_pruning`` and by reason (``kept_front``,
  ``kept_back`` per side), the kept ``pairs`` of actuation point ids and their ``sides``;
- ``solutions``: per solution ``strings`` (``name`` a, b, c, ...; endpoints ``u``, ``v``;
  ``points`` ids; ``side``; ``weights`` lambda_ij per time), ``objective``, ``gap``,
  ``lower_bound``, ``residual_per_time``, ``seconds``, ``solver``, ``crossings``;
- ``seconds``: per stage.
"""
from __future__ import annotations

import io

import numpy as np

from .atomic import json_bytes

__all__ = ["string_name", "strings_document", "strings_json", "strings_svg"]


def string_name(k: int) -> str:
    """a, b, ..., z, aa, ab, ..."""
    name = ""
    k += 1
    while k:
        k, r = divmod(k - 1, 26)
        name = chr(ord("a") + r) + name
    return name


def strings_document(plan, source: str, options) -> dict:
    """The JSON object of ``strings.json`` (see the module docstring) of a
    :class:`~stringfold.planner.strings.planning.StringPlan` found with ``options``
    (:class:`~stringfold.planner.strings.planning.StringOptions`) on the pattern ``source``."""
    points, pairs = plan.points, plan.pairs
    holes = plan.anchor_positions
    pos = np.r_[points.position, holes[:, :2]]  # anchor strings end at a base-plate hole
    sides = plan.pair_side if getattr(plan, "pair_side", None) is not None else \
        np.full(len(pairs), plan.candidates.side)
    sols, counter = [], 0
    for sol, cross in zip(plan.solutions, plan.crossings):
        strings = []
        for k, cand in enumerate(sol.strings):
            a, b = pairs[cand]
            strings.append({"name": string_name(counter), "points": [int(a), int(b)],
                            "u": np.round(pos[a], 4).tolist(), "v": np.round(pos[b], 4).tolist(),
                            "side": str(sides[cand]),
                            "weights": np.round(sol.weights[:, k], 6).tolist()})
            counter += 1
        names = {int(c): s["name"] for c, s in zip(sol.strings, strings)}
        sols.append({
            "strings": strings,
            "objective": round(float(sol.objective), 6),
            "gap": round(float(sol.gap), 6),
            "lower_bound": round(float(sol.lower_bound), 6) if np.isfinite(sol.lower_bound) else None,
            "residual_per_time": np.round(sol.residual_per_time, 6).tolist(),
            "seconds": round(float(sol.seconds), 3),
            "solver": sol.solver,
            "crossings": [{"strings": [names[int(sol.strings[i])] for i in c["strings"]],
                           "t": round(c["t"], 4), "distance_mm": c["distance_mm"]} for c in cross],
        })
    return {
        "schema": "stringfold.strings/1",
        "source": source,
        "units": {"length": "mm", "time": "fold progress 0..1"},
        "sampling": options.sampling, "omega": options.omega,
        "times": [round(float(t), 6) for t in plan.times],
        "side": plan.candidates.side,
        "actuation_points": [{"id": i, "u": np.round(p, 4).tolist(), "kind": k}
                             for i, (p, k) in enumerate(zip(points.position, points.kind))]
        + [{"id": len(points) + h, "u": np.round(x[:2], 4).tolist(), "kind": "anchor",
            "hole": f"H{h + 1}", "xyz_mm": np.round(x, 4).tolist()} for h, x in enumerate(holes)],
        "candidates": {**plan.candidates.counts(), "pairs": [[int(a), int(b)] for a, b in pairs],
                       "sides": [str(x) for x in sides]},
        "solutions": sols,
        "seconds": {k: round(v, 3) for k, v in plan.seconds.items()},
        "symmetries": [s.name for s in plan.symmetries],
        "symmetry_tied": plan.tied,
    }


def strings_json(doc: dict) -> bytes:
    """``strings.json`` of a :func:`strings_document`."""
    return json_bytes(doc)


def strings_svg(pattern, points, pairs: np.ndarray, doc: dict) -> bytes:
    """``strings.svg``: the crease pattern with the candidate strings, then one panel per
    solution of ``doc`` (a :func:`strings_document`); with threads on both sides, the
    back's strings dashed in purple.

    Parameters
    ----------
    pattern : CreasePattern
    points : ActuationPoints
    pairs : (m, 2) int
        Actuation point ids of the candidate strings.
    doc : dict
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = {"M": "#d62728", "V": "#1f77b4", "B": "black", "F": "#bbbb00", "U": "#cc00cc",
               "C": "#2ca02c", "J": "#bbbb00"}
    panels = 1 + len(doc["solutions"])
    w, h = pattern.bbox[2], pattern.bbox[3]
    fig, axes = plt.subplots(1, panels, figsize=(3.2 * panels, 3.2 * h / w + 0.6), squeeze=False)
    for ax_i, ax in enumerate(axes[0]):
        for c in pattern.creases:
            pts = pattern.crease_points(c)
            ax.plot(pts[:, 0], pts[:, 1], color=colours.get(c.assignment.value, "grey"),
                    lw=0.8 if c.assignment.value != "B" else 1.2)
        if ax_i == 0:
            uv_all = np.array([p["u"] for p in doc["actuation_points"]])
            for a, b in pairs:
                if b >= len(points):  # an anchor string: straight down, drawn as its point
                    ax.plot(*points.position[a], "s", ms=3, mfc="none", mec="0.55")
                    continue
                ax.plot(*np.stack([uv_all[a], uv_all[b]]).T, color="0.55", lw=0.5)
            ax.set_title(f"{len(pairs)} candidate strings", fontsize=8)
        else:
            sol = doc["solutions"][ax_i - 1]
            for s in sol["strings"]:
                if s["points"][1] >= len(points):
                    ax.plot(*s["u"], "s", ms=5, mfc="none", mec="#ff7f0e", mew=1.5)
                    ax.text(s["u"][0], s["u"][1], s["name"] + "\u2193", fontsize=8)
                    continue
                uv = np.array([s["u"], s["v"]])
                back = s.get("side") == "back" and doc.get("side") == "both"
                ax.plot(uv[:, 0], uv[:, 1], color="#9467bd" if back else "#ff7f0e", lw=1.6,
                        ls="--" if back else "-")
                mid = uv.mean(axis=0)
                ax.text(mid[0], mid[1], s["name"], fontsize=8, ha="center", va="center",
                        bbox={"boxstyle": "round,pad=0.1", "fc": "white", "ec": "none"})
            ax.set_title(f"#{ax_i}  objective {sol['objective']:.3f}, gap {sol['gap']:.0%}",
                         fontsize=8)
        ax.plot(points.position[:, 0], points.position[:, 1], "k.", ms=3)
        ax.set_aspect("equal")
        ax.set_axis_off()
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="svg")
    plt.close(fig)
    return buf.getvalue()
