"""Actuation points: where strings may be attached (paper section 4, "Initialization").

Points lie on the folding (mountain and valley) creases: their endpoints, their
intersections with other creases, and samples along them, either equidistant at a spacing
or by iterative midpoints (level 1: the midpoint, level 2: quarter points, ...). Each
point is a mesh vertex on its crease chain.

Sampling specs (``--sampling``): ``endpoints``, ``midpoints`` (= ``midpoints:1``),
``midpoints:K``, ``spacing:MM``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import PatternError
from ..mesh.meshing import CreaseMesh

__all__ = ["ActuationPoints", "actuation_points", "parse_sampling"]


@dataclass
class ActuationPoints:
    """Attachment points of the strings.

    Attributes
    ----------
    vertex : (a,) int
        Mesh vertex of each point.
    position : (a, 2) float
        Position on the flat sheet (mm).
    kind : list of str
        ``endpoint``, ``intersection`` or ``sample``.
    crease : (a,) int
        A folding crease through the point.
    """

    vertex: np.ndarray
    position: np.ndarray
    kind: list[str]
    crease: np.ndarray

    def __len__(self) -> int:
        return len(self.vertex)


def parse_sampling(spec: str) -> tuple[str, float]:
    """``(mode, value)`` of a sampling spec; raises PatternError for a bad one."""
    name, _, arg = spec.partition(":")
    try:
        if name == "endpoints" and not arg:
            return "midpoints", 0
        if name == "midpoints":
            level = int(arg) if arg else 1
            if level < 0 or level > 8:
                raise ValueError
            return "midpoints", level
        if name == "spacing":
            value = float(arg)
            if not value > 0:
                raise ValueError
            return "spacing", value
    except ValueError:
        pass
    raise PatternError(f"bad --sampling {spec!r}: use endpoints, midpoints[:K] or spacing:MM")


def actuation_points(mesh: CreaseMesh, sampling: str = "midpoints") -> ActuationPoints:
    """Actuation points of a mesh's folding creases.

    Parameters
    ----------
    mesh : CreaseMesh
    sampling : str
        See the module docstring.
    """
    mode, value = parse_sampling(sampling)
    pattern = mesh.pattern
    inter = set(mesh.pattern_vertex[pattern.intersections()].tolist())
    chosen: dict[int, tuple[str, int]] = {}
    P = mesh.vertices[:, :2]
    for c, chain in zip(pattern.creases, mesh.crease_chains):
        if not c.assignment.folds or len(chain) < 2:
            continue
        seg = np.linalg.norm(np.diff(P[chain], axis=0), axis=1)
        arc = np.r_[0.0, np.cumsum(seg)]
        total = arc[-1]
        if mode == "midpoints":
            frac = np.arange(1, 2**value) / 2**value if value else np.zeros(0)
        else:
            n = int(np.floor(total / value + 1e-9))
            frac = np.arange(1, n) * value / total if n > 1 else np.zeros(0)
            frac = frac[frac < 1]
        picks = [(int(chain[0]), "endpoint"), (int(chain[-1]), "endpoint")] if not c.closed else []
        picks += [(int(v), "intersection") for v in chain if int(v) in inter]
        if len(frac):
            idx = np.abs(arc[None, :] - (frac * total)[:, None]).argmin(axis=1)
            picks += [(int(chain[i]), "sample") for i in idx]
        for v, kind in picks:
            if v not in chosen or (kind != "sample" and chosen[v][0] == "sample"):
                chosen[v] = (kind, c.id)
    verts = np.array(sorted(chosen), dtype=int)
    if len(verts) < 2:
        raise PatternError("fewer than two actuation points: the pattern needs mountain or "
                           "valley creases", pattern.source)
    return ActuationPoints(verts, P[verts].copy(), [chosen[v][0] for v in verts],
                           np.array([chosen[v][1] for v in verts]))
