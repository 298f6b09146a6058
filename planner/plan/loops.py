"""Threads: selected strings traced into loops, closed at an anchor (paper section 4,
"Rigging").

Strings are the edges of a graph on the actuation points. Tracing starts at an end of an
unused string (a point of odd valence when there is one) and follows unused strings,
choosing at random (seeded) where several are left, until it is stuck; every string is
used exactly once. A loop that does not close on itself is closed at the anchor: the
thread runs from the anchor to the loop's first point, along its strings, and back from
its last point to the anchor, where the winch pulls it.

The anchor sits on the threads' side of the sheet, below the folded model when that rests
on a plane: at the centroid of the final target pose, moved half the sheet diagonal along
the mean normal of the threads' side. A plan whose threads run on both sides (``--side
both``) has an anchor beyond each side, and every thread runs to the anchor of its own
side (:attr:`Loop.side`); strings of different sides are never traced into one loop.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Loop", "trace_loops", "place_anchor", "loop_lengths"]


@dataclass
class Loop:
    """One thread.

    Attributes
    ----------
    points : list of int
        Actuation point ids in threading order.
    strings : list of int
        Indices (into the solution's strings) of the strings it runs along, in order.
    closed : bool
        True when the loop returns to its first point (then it does not use the anchor).
    side : str
        ``front`` or ``back``: the side of the sheet the thread runs on (its anchor's);
        empty when not known (a plan from before threads had sides: the plan's side).
    """

    points: list[int]
    strings: list[int]
    closed: bool
    side: str = ""


def trace_loops(pairs: np.ndarray, seed: int = 0, sides=None) -> list[Loop]:
    """Trace strings ``pairs`` ((s, 2) actuation point ids) into loops.

    ``sides`` ((s,) str, optional): the side of every string; then the strings of each
    side are traced on their own (front first), and every loop carries its side.
    """
    if sides is not None:
        sides = np.asarray(sides)
        out = []
        for name in ("front", "back"):
            ids = np.flatnonzero(sides == name)
            if len(ids):
                out += [Loop(lp.points, [int(ids[k]) for k in lp.strings], lp.closed, name)
                        for lp in trace_loops(np.asarray(pairs)[ids], seed)]
        return out
    rng = np.random.default_rng(seed)
    unused = set(range(len(pairs)))
    incident: dict[int, list[int]] = {}
    for k, (a, b) in enumerate(pairs.tolist()):
        incident.setdefault(a, []).append(k)
        incident.setdefault(b, []).append(k)
    loops = []
    while unused:
        valence = {v: sum(1 for k in ks if k in unused) for v, ks in incident.items()}
        odd = sorted(v for v, n in valence.items() if n % 2 == 1)
        live = sorted(v for v, n in valence.items() if n > 0)
        start = odd[0] if odd else live[0]
        points, strings, here = [start], [], start
        while True:
            options = [k for k in incident[here] if k in unused]
            if not options:
                break
            k = options[0] if len(options) == 1 else int(rng.choice(options))
            unused.discard(k)
            a, b = pairs[k]
            here = int(b) if int(a) == here else int(a)
            points.append(here)
            strings.append(k)
        loops.append(Loop(points, strings, closed=len(points) > 2 and points[0] == points[-1]))
    return loops


def place_anchor(final_vertices: np.ndarray, normals_side: np.ndarray, diagonal: float) -> np.ndarray:
    """(3,) anchor point: below the final pose on the threads' side (see module docstring).

    Parameters
    ----------
    final_vertices : (n, 3) float
    normals_side : (n, 3) float
        Unit normals pointing to the threads' side at the final pose.
    """
    direction = normals_side.mean(axis=0)
    direction /= max(np.linalg.norm(direction), 1e-12)
    return final_vertices.mean(axis=0) + 0.5 * diagonal * direction


def loop_lengths(loops: list[Loop], point_vertex: np.ndarray, V: np.ndarray, anchor: np.ndarray,
                 holes: np.ndarray | None = None) -> np.ndarray:
    """(q,) float: thread length of every loop at vertex positions ``V`` (mm).

    ``anchor``: (3,) the anchor of every open loop, or (q, 3) one per loop (the anchor of
    its side). ``holes`` (h, 3): fixed holes of anchor strings (``point_vertex`` ids
    ``n + h``); a thread that ends at one runs down through it to its winch (no leg to
    ``anchor``).
    """
    anchor = np.asarray(anchor, dtype=float)
    per_loop = anchor.reshape(-1, 3) if anchor.ndim == 2 else np.broadcast_to(anchor, (len(loops), 3))
    n = len(V)
    if holes is not None and len(holes):
        V = np.concatenate([V, np.asarray(holes, float)])
    out = np.zeros(len(loops))
    for i, lp in enumerate(loops):
        ids = point_vertex[lp.points]
        P = V[ids]
        length = np.linalg.norm(np.diff(P, axis=0), axis=1).sum()
        if (ids >= n).any():
            out[i] = length
            continue
        if not lp.closed:
            length += np.linalg.norm(P[0] - per_loop[i]) + np.linalg.norm(P[-1] - per_loop[i])
        out[i] = length
    return out
