"""Actuation points off the creases: on panels and on the sheet's boundary (issue 14).

The paper samples the sheet uniformly besides the creases (section 4, "Initialization").
Panel points are a hexagonal grid at a spacing over the flat sheet, each snapped to the
nearest mesh vertex and kept only when that vertex lies at least a margin from every crease
and from the sheet's edge (a punched hole there would tear or weaken the crease). Boundary
points are samples along the sheet's outline at a spacing (a thread tied at the edge, e.g.
through a notch or a clip), kept a margin away from the folding creases' ends on the
boundary, which are crease points already.
"""
from __future__ import annotations

import logging

import numpy as np
import shapely
from scipy.spatial import cKDTree

from ..mesh.meshing import CreaseMesh
from ..patterns.model import Assignment

log = logging.getLogger(__name__)

__all__ = ["panel_vertices", "boundary_vertices", "crease_distance", "boundary_distance"]


def _segments(mesh: CreaseMesh, mask: np.ndarray):
    P = mesh.vertices[:, :2]
    e = mesh.edges[mask]
    return shapely.multilinestrings(shapely.linestrings(np.stack([P[e[:, 0]], P[e[:, 1]]], axis=1)))


def crease_distance(mesh: CreaseMesh, points: np.ndarray) -> np.ndarray:
    """(k,) float: distance (mm) of flat points to the nearest crease that is not boundary.

    Parameters
    ----------
    points : (k, 2) float
    """
    not_boundary = np.array([c.assignment is not Assignment.BOUNDARY for c in mesh.pattern.creases] + [False])
    mask = not_boundary[mesh.edge_crease]  # edge_crease -1 reads the trailing False
    if not mask.any():
        return np.full(len(points), np.inf)
    return shapely.distance(shapely.points(points), _segments(mesh, mask))


def boundary_distance(mesh: CreaseMesh, points: np.ndarray) -> np.ndarray:
    """(k,) float: distance (mm) of flat points to the sheet's edge (outline and holes)."""
    mask = mesh.edge_faces[:, 1] < 0
    return shapely.distance(shapely.points(points), _segments(mesh, mask))


def _hex_grid(lo: np.ndarray, hi: np.ndarray, spacing: float) -> np.ndarray:
    """(k, 2) float: a hexagonal grid of the given spacing centred on a box."""
    dy = spacing * np.sqrt(3) / 2
    nx = int(np.floor((hi[0] - lo[0]) / spacing)) + 1
    ny = int(np.floor((hi[1] - lo[1]) / dy)) + 1
    x0 = lo[0] + 0.5 * ((hi[0] - lo[0]) - (nx - 1) * spacing)
    y0 = lo[1] + 0.5 * ((hi[1] - lo[1]) - (ny - 1) * dy)
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny))
    x = x0 + spacing * (ix + 0.5 * (iy % 2))
    y = y0 + dy * iy
    return np.stack([x.ravel(), y.ravel()], axis=1)


def panel_vertices(mesh: CreaseMesh, spacing: float, margin: float) -> np.ndarray:
    """Mesh vertices of a uniform (hexagonal) sampling of the panels.

    Parameters
    ----------
    mesh : CreaseMesh
    spacing : float
        Grid spacing in mm.
    margin : float
        Least distance (mm) of a point from any crease and from the sheet's edge.

    Returns
    -------
    (k,) int
        Distinct mesh vertices, in grid order.
    """
    P = mesh.vertices[:, :2]
    grid = _hex_grid(P.min(axis=0), P.max(axis=0), spacing)
    dist, v = cKDTree(P).query(grid)
    v = v[dist < 0.5 * spacing]
    _, first = np.unique(v, return_index=True)
    v = v[np.sort(first)]
    if len(v) == 0:
        return v
    ok = (crease_distance(mesh, P[v]) >= margin) & (boundary_distance(mesh, P[v]) >= margin)
    return v[ok]


def boundary_vertices(mesh: CreaseMesh, spacing: float, margin: float, avoid: np.ndarray) -> np.ndarray:
    """Mesh vertices on the sheet's outline, about ``spacing`` apart.

    Parameters
    ----------
    spacing : float
        Arc-length spacing in mm along the outline.
    margin : float
        Least distance (mm) from every vertex of ``avoid`` (the crease points: ends of
        folding creases on the boundary) and from the other chosen points.
    avoid : (a,) int
        Mesh vertices already chosen.

    Returns
    -------
    (k,) int
    """
    ring = shapely.LinearRing(mesh.pattern.outline)
    n = max(int(np.floor(ring.length / spacing)), 1)
    samples = shapely.get_coordinates(shapely.line_interpolate_point(ring, np.arange(n) * ring.length / n))
    on_edge = np.unique(mesh.edges[mesh.edge_faces[:, 1] < 0])
    P = mesh.vertices[:, :2]
    _, k = cKDTree(P[on_edge]).query(samples)
    v = on_edge[k]
    _, first = np.unique(v, return_index=True)
    v = v[np.sort(first)]
    if len(avoid) and len(v):
        d, _ = cKDTree(P[avoid]).query(P[v])
        v = v[d >= margin]
    return v
