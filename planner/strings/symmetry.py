"""Symmetries of a crease pattern with its assignment, and symmetric string groups.

Candidates are the rotations by 90, 180 and 270 degrees about the sheet's centre and the
reflections in the horizontal, vertical and diagonal lines through it. One is a symmetry
when the outline and every crease, assignment and target angle included, map onto
themselves within ``tol`` (mm). Under a symmetry, actuation points map to actuation points
and strings to strings; strings related by symmetries form one group, which the selection
treats as one variable (paper section 4, "A note on symmetry").
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..patterns.model import CreasePattern

__all__ = ["Symmetry", "detect_symmetries", "string_groups"]


@dataclass(frozen=True)
class Symmetry:
    """``x -> A (x - centre) + centre``."""

    name: str
    A: np.ndarray
    centre: np.ndarray

    def apply(self, xy: np.ndarray) -> np.ndarray:
        return (xy - self.centre) @ self.A.T + self.centre


def _candidates(centre):
    out = []
    for deg in (180, 90, 270):
        r = math.radians(deg)
        A = np.array([[math.cos(r), -math.sin(r)], [math.sin(r), math.cos(r)]]).round(12)
        out.append(Symmetry(f"rotation {deg}", A, centre))
    for name, deg in (("mirror horizontal axis", 0), ("mirror vertical axis", 90),
                      ("mirror diagonal", 45), ("mirror antidiagonal", 135)):
        r = math.radians(2 * deg)
        A = np.array([[math.cos(r), math.sin(r)], [math.sin(r), -math.cos(r)]]).round(12)
        out.append(Symmetry(name, A, centre))
    return out


def detect_symmetries(pattern: CreasePattern, tol: float | None = None) -> list[Symmetry]:
    """Symmetries of the pattern (see the module docstring); tol defaults to 0.5% of the
    sheet diagonal."""
    tol = 0.005 * pattern.diagonal if tol is None else tol
    centre = 0.5 * (pattern.bbox[:2] + pattern.bbox[2:])
    V, E = pattern.vertices, pattern.edges
    keys = [(c.assignment.value, None if c.fold_angle is None else round(c.fold_angle, 6))
            for c in pattern.creases]
    edge_key = np.array([hash(keys[c]) for c in pattern.edge_crease])
    mids = 0.5 * (V[E[:, 0]] + V[E[:, 1]])
    samples = np.concatenate([V[E[:, 0]], mids, V[E[:, 1]]])
    sample_key = np.tile(edge_key, 3)
    by_key = {k: shapely.MultiLineString([V[e].tolist() for e in E[edge_key == k]])
              for k in np.unique(edge_key)}
    found = []
    for sym in _candidates(centre):
        mapped = sym.apply(samples)
        ok = True
        for k, geom in by_key.items():
            pts = mapped[sample_key == k]
            if shapely.distance(geom, shapely.points(pts)).max() > tol:
                ok = False
                break
        if ok:
            found.append(sym)
    return found


def string_groups(symmetries: list[Symmetry], positions: np.ndarray, pairs: np.ndarray,
                  tol: float) -> list[np.ndarray]:
    """Candidate strings grouped into orbits of the symmetries.

    Parameters
    ----------
    positions : (a, 2) float
        Actuation points on the flat sheet.
    pairs : (m, 2) int
        Candidate strings as actuation point pairs.

    Returns
    -------
    list of (k,) int
        Candidate indices per group, every candidate in exactly one.
    """
    m = len(pairs)
    index = {tuple(sorted(p)): i for i, p in enumerate(pairs.tolist())}
    tree = cKDTree(positions)
    rows, cols = [np.arange(m)], [np.arange(m)]
    for sym in symmetries:
        d, image = tree.query(sym.apply(positions))
        if (d > tol).any():
            continue  # the points are not symmetric under it
        for i, (a, b) in enumerate(pairs.tolist()):
            j = index.get(tuple(sorted((int(image[a]), int(image[b])))))
            if j is not None:
                rows.append(np.array([i]))
                cols.append(np.array([j]))
    r, c = np.concatenate(rows), np.concatenate(cols)
    _, label = connected_components(coo_matrix((np.ones(len(r)), (r, c)), shape=(m, m)),
                                    directed=False)
    order = np.argsort(label, kind="stable")
    bounds = np.r_[0, np.cumsum(np.bincount(label))]
    groups = [order[bounds[k]:bounds[k + 1]] for k in range(len(bounds) - 1)]
    return sorted(groups, key=lambda g: int(g.min()))
