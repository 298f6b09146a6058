"""Adaptive remeshing of the flat sheet from the curvature of a folded pose (paper section 6.3).

The paper keeps a sizing field of symmetric positive definite matrices ``Q_v`` per vertex,
updated from curvature during the deformation (Narain et al. 2012), and remeshes with
Bossen and Heckbert's local operations. Here the sheet is remeshed once, between two
motions:

1. a pilot motion on the uniform mesh gives a folded pose (the final one by default);
2. :func:`curvature_tensors`: the curvature tensor of that pose at every vertex, from the
   dihedral angles across the panels' edges (Cohen-Steiner and Morvan's edge-based
   estimator), in the flat sheet's frame (curved folding is developable: the flat sheet is
   the surface's own metric). Crease edges are left out: they are folds, not curvature;
3. :func:`sizing_from_pose`: edge lengths from it, after Narain et al.: along a principal
   direction of curvature ``kappa`` an edge turns the normal by at most ``angle``, so its
   length is ``angle / |kappa|``; at the folding creases' vertices at most ``crease_edge``
   (the sheet bends most beside its creases); clamped to ``[min_edge, max_edge]`` and
   graded (the size grows by at most ``gradation`` mm per mm away from fine regions). A
   face budget instead of the angle picks the angle that gives that many faces;
4. :func:`remesh_pattern`: the flat sheet meshed again conforming to every crease (Triangle,
   constrained Delaunay, every crease a constrained segment, the minimum-angle bound kept),
   refined with a per-triangle area bound from the sizing field until every triangle meets
   it; cuts are opened as in :func:`~planner.mesh.meshing.mesh_pattern`.

Anisotropy: the sizing field is anisotropic (two principal sizes and directions per
vertex: short across the curvature, long along the rulings; their ratio at most
``max_aspect``). By default the mesh built from it is **isotropic**: Triangle has no metric,
so each triangle gets the area of the *smaller* principal size; curved parts get the
resolution and flat panels stay coarse, but a curved panel is refined in both directions.
With ``anisotropic`` the isotropic mesh is made for the *larger* size and then split and
flipped in the field's metric (:mod:`.anisotropic`): triangles stretch along the rulings,
without the minimum-angle bound (no smoothing or collapses, so some slivers). The refinement
beside the creases is isotropic either way. New vertices on a crease lie on its sampled
polyline (not re-projected on the original curve).

A remeshed mesh is a deterministic function of the pattern, the pilot mesh and the sizing
field's per-vertex sizes, which :class:`~planner.mesh.adaptive.RemeshRecord` keeps
(:func:`~planner.mesh.adaptive.remesh_from_record` makes the same mesh again without the
pilot motion).
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
import triangle
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from ..patterns.model import CreasePattern
from .anisotropic import refine_in_metric
from .remesh_settings import RemeshSettings
from .meshing import (AREA_FACTOR, CreaseMesh, crease_mesh_from_triangle,
                      pattern_triangle_input)

log = logging.getLogger(__name__)

__all__ = ["RemeshSettings", "SizingField", "curvature_tensors", "sizing_from_pose",
           "remesh_pattern", "predicted_faces"]

#: Mean area of Triangle's triangles under an area bound ``AREA_FACTOR * sqrt(3)/4 h^2``,
#: over the equilateral area of ``h`` (the mean edge comes out near ``h``).
_EQUILATERAL = math.sqrt(3) / 4




@dataclass
class SizingField:
    """An edge-length field on the flat sheet, sampled at the pilot mesh's vertices.

    Attributes
    ----------
    points : (n, 2) float
        Flat positions of the samples (mm).
    sizes : (n, 2) float
        Principal edge lengths (mm), ascending: across the curvature, then along it.
    directions : (n, 2) float
        Unit direction of the first (shorter) principal size in the flat frame.
    min_edge, max_edge : float
        The clamps (mm).
    angle_deg : float
        The normal turn per edge the sizes were made for.
    """

    points: np.ndarray
    sizes: np.ndarray
    directions: np.ndarray
    min_edge: float
    max_edge: float
    angle_deg: float
    _interp: object = field(default=None, repr=False)

    @property
    def metric(self) -> np.ndarray:
        """(n, 2, 2) float: ``Q_v = sum_i u_i u_i^T / h_i^2`` (1/mm^2), unit ball = one edge."""
        u = self.directions
        w = np.stack([u, np.stack([-u[:, 1], u[:, 0]], axis=1)], axis=1)  # (n, 2, 2) rows
        return np.einsum("nki,nk,nkj->nij", w, 1.0 / self.sizes**2, w)

    @property
    def iso(self) -> np.ndarray:
        """(n,) float: the isotropic size used for meshing, the smaller principal size (mm)."""
        return self.sizes[:, 0]

    def size_at(self, xy: np.ndarray) -> np.ndarray:
        """Isotropic size (mm) at flat points.

        Parameters
        ----------
        xy : (k, 2) float

        Returns
        -------
        (k,) float
            Inverse-distance weighting of the four nearest samples (squared distances; a
            point on a sample gets its value), clamped to the field's range.
        """
        return np.clip(self._blend(xy, self.iso), self.min_edge, self.max_edge)

    def metric_at(self, xy: np.ndarray) -> np.ndarray:
        """(k, 2, 2) float: the metric ``Q`` (1/mm^2) at flat points ``xy`` (k, 2), blended
        component-wise like :meth:`size_at`."""
        return self._blend(xy, self.metric.reshape(-1, 4)).reshape(-1, 2, 2)

    def _blend(self, xy: np.ndarray, values: np.ndarray) -> np.ndarray:
        if self._interp is None:
            self._interp = cKDTree(self.points)
        d, i = self._interp.query(xy, k=min(4, len(self.points)))
        d, i = np.atleast_2d(d.T).T, np.atleast_2d(i.T).T
        w = 1.0 / np.maximum(d, 1e-9) ** 2
        w /= w.sum(axis=1, keepdims=True)
        if values.ndim == 1:
            return (w * values[i]).sum(axis=1)
        return np.einsum("kj,kjc->kc", w, values[i])


def _face_normals(V: np.ndarray, faces: np.ndarray) -> np.ndarray:
    n = np.cross(V[faces[:, 1]] - V[faces[:, 0]], V[faces[:, 2]] - V[faces[:, 0]])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


def _vertex_adjacency(n: int, edges: np.ndarray):
    """Row-normalised one-ring averaging operator (self included), (n, n) sparse."""
    i = np.r_[edges[:, 0], edges[:, 1], np.arange(n)]
    j = np.r_[edges[:, 1], edges[:, 0], np.arange(n)]
    a = coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n)).tocsr()
    deg = np.asarray(a.sum(axis=1)).ravel()
    return coo_matrix((1.0 / deg[i], (i, j)), shape=(n, n)).tocsr()


def curvature_tensors(mesh: CreaseMesh, V: np.ndarray, smoothing: int = 2) -> np.ndarray:
    """Curvature tensor (shape operator) of a pose at each vertex, in the flat frame.

    Cohen-Steiner and Morvan's estimator over each vertex's barycentric cell: every panel
    edge ``e`` (not a crease, two faces) adds ``beta_e |e| / 2 * t_e t_e^T`` to both its
    ends, ``beta_e`` the signed dihedral angle of the pose and ``t_e`` the edge's flat unit
    direction; over the cell's area that is the tensor whose large eigenvalue lies *along*
    the bent edges (the rulings); rotated by 90 degrees it is the shape operator. Creases
    (folds) and cuts are left out, so a fold is not curvature.

    Parameters
    ----------
    mesh : CreaseMesh
    V : (n, 3) float
        Vertex positions of the pose (mm).
    smoothing : int
        One-ring averaging passes.

    Returns
    -------
    (n, 2, 2) float
        Symmetric, 1/mm; eigenvalues are the principal curvatures (signed, the flat sheet's
        +z side outward), eigenvectors their flat directions.
    """
    X = mesh.vertices[:, :2]
    faces, edges, ef = mesh.faces, mesh.edges, mesh.edge_faces
    inner = (ef[:, 1] >= 0) & (mesh.edge_crease < 0)
    e, f0, f1 = edges[inner], ef[inner, 0], ef[inner, 1]
    nrm = _face_normals(V, faces)
    u = X[e[:, 1]] - X[e[:, 0]]
    L = np.linalg.norm(u, axis=1)
    u = u / L[:, None]
    # Orient each edge with f0 on its left in the flat sheet so the sign is consistent.
    c0 = X[faces[f0]].mean(axis=1) - X[e[:, 0]]
    left = u[:, 0] * c0[:, 1] - u[:, 1] * c0[:, 0] > 0
    d = V[e[:, 1]] - V[e[:, 0]]
    d = np.where(left[:, None], d, -d) / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
    n0, n1 = nrm[f0], nrm[f1]
    beta = np.arctan2(np.einsum("ij,ij->i", np.cross(n0, n1), d), np.einsum("ij,ij->i", n0, n1))
    w = 0.5 * beta * L
    outer = w[:, None, None] * np.einsum("ei,ej->eij", u, u)
    n = len(X)
    T = np.zeros((n, 2, 2))
    np.add.at(T, e[:, 0], outer)
    np.add.at(T, e[:, 1], outer)
    area = np.zeros(n)
    np.add.at(area, faces.ravel(), np.repeat(mesh.face_areas / 3.0, 3))
    T /= np.maximum(area, 1e-300)[:, None, None]
    if smoothing > 0:
        A = _vertex_adjacency(n, edges)
        flat = T.reshape(n, 4)
        for _ in range(smoothing):
            flat = A @ flat
        T = flat.reshape(n, 2, 2)
    # Shape operator: T rotated by 90 degrees, tr(T) I - T in 2D.
    tr = T[:, 0, 0] + T[:, 1, 1]
    return tr[:, None, None] * np.eye(2) - T


def _grade(h: np.ndarray, edges: np.ndarray, lengths: np.ndarray, g: float) -> np.ndarray:
    """Largest field ``<= h`` with ``h[v] <= h[u] + g d(u, v)``, ``d`` the distance along
    mesh edges: ``g`` times a multi-source shortest path from a source joined to every
    vertex ``u`` by ``h[u] / g`` (Dijkstra)."""
    n = len(h)
    i = np.r_[edges[:, 0], edges[:, 1], np.full(n, n)]
    j = np.r_[edges[:, 1], edges[:, 0], np.arange(n)]
    w = np.r_[lengths, lengths, h / g]
    graph = coo_matrix((w, (i, j)), shape=(n + 1, n + 1)).tocsr()
    return g * dijkstra(graph, indices=n)[:n]


def predicted_faces(mesh: CreaseMesh, iso: np.ndarray) -> float:
    """Faces a Triangle mesh of the isotropic vertex sizes ``iso`` (n,) mm would have.

    The sheet's area over the equilateral area of the local size, integrated over the
    pilot mesh's faces (size at each face its vertices' mean).
    """
    hf = iso[mesh.faces].mean(axis=1)
    return float((mesh.face_areas / (_EQUILATERAL * hf**2)).sum())


def sizing_from_pose(mesh: CreaseMesh, V: np.ndarray, settings: RemeshSettings | None = None) -> SizingField:
    """The sizing field of a folded pose of ``mesh`` (see the module docstring).

    Parameters
    ----------
    mesh : CreaseMesh
        The mesh the pose was computed on (its flat vertices are the samples).
    V : (n, 3) float
        The pose's vertex positions (mm).
    settings : RemeshSettings, optional

    Returns
    -------
    SizingField
    """
    s = settings or RemeshSettings()
    h_min = s.min_edge if s.min_edge is not None else 0.5 * mesh.edge_length
    h_max = s.max_edge if s.max_edge is not None else mesh.edge_length
    S = curvature_tensors(mesh, V, s.smoothing)
    kappa, vec = np.linalg.eigh(S)  # ascending eigenvalues; columns are vectors
    order = np.argsort(-np.abs(kappa), axis=1)  # largest |kappa| first: the short size
    k_sorted = np.take_along_axis(np.abs(kappa), order, axis=1)
    first = np.take_along_axis(vec, order[:, None, :1], axis=2)[:, :, 0]
    lengths = mesh.edge_lengths()
    folding = [c.id for c in mesh.pattern.creases if c.assignment.folds]
    on_fold = np.isin(mesh.vertex_crease, folding) & (mesh.vertex_crease >= 0)
    crease_edge = 0.5 * mesh.edge_length if s.crease_edge is None else s.crease_edge

    def sizes_for(angle: float) -> np.ndarray:
        h = angle / np.maximum(k_sorted, 1e-300)
        if crease_edge > 0:
            h[on_fold] = np.minimum(h[on_fold], crease_edge)
        h = np.clip(h, h_min, h_max)
        return np.stack([_grade(h[:, 0], mesh.edges, lengths, s.gradation),
                         _grade(h[:, 1], mesh.edges, lengths, s.gradation)], axis=1)

    angle = math.radians(s.angle_deg)
    if s.faces is not None:
        # Bisection on log(angle): predicted faces fall as the angle grows.
        lo, hi = math.log(1e-4), math.log(math.pi / 2)
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if predicted_faces(mesh, sizes_for(math.exp(mid))[:, 0]) > s.faces:
                lo = mid
            else:
                hi = mid
        angle = math.exp(hi)
    sizes = sizes_for(angle)
    # The second size may have been graded below the first: keep them ordered.
    sizes = np.sort(sizes, axis=1)
    sizes[:, 1] = np.minimum(sizes[:, 1], s.max_aspect * sizes[:, 0])
    return SizingField(mesh.vertices[:, :2].copy(), sizes, first, float(h_min), float(h_max),
                       math.degrees(angle))


def remesh_pattern(pattern: CreasePattern, sizing: SizingField, min_angle_deg: float,
                   edge_length: float, max_passes: int = 8, anisotropic: bool = False) -> CreaseMesh:
    """Mesh the flat sheet again with edge lengths from a sizing field.

    A coarse constrained Delaunay mesh (every crease a segment, pattern edges split to the
    field's size at their midpoints, the longest edge ``sizing.max_edge``) is refined by
    Triangle with a per-triangle area bound, ``AREA_FACTOR * sqrt(3)/4 h^2`` for the
    field's smaller principal size ``h`` at each triangle's centroid, pass after pass until
    every triangle meets its bound (at most ``max_passes``). Triangle only adds vertices,
    also on segments (on the sampled crease), and keeps the minimum-angle bound.
    ``anisotropic``: that mesh is made for the *larger* principal size, then split and
    flipped in the field's metric (:func:`~planner.mesh.anisotropic.refine_in_metric`;
    the minimum-angle bound then no longer holds).

    Parameters
    ----------
    pattern : CreasePattern
    sizing : SizingField
    min_angle_deg : float
        Minimum triangle angle (degrees), as :func:`~planner.mesh.meshing.mesh_pattern`.
    edge_length : float
        Recorded on the mesh as its target edge length (the pilot's, mm).
    max_passes : int
    anisotropic : bool

    Returns
    -------
    CreaseMesh
    """
    if anisotropic:
        long = SizingField(sizing.points, sizing.sizes[:, [1, 1]], sizing.directions,
                           sizing.min_edge, sizing.max_edge, sizing.angle_deg)
        out = _isotropic(pattern, long, min_angle_deg, max_passes)
        out = refine_in_metric(out, sizing.metric_at)
    else:
        out = _isotropic(pattern, sizing, min_angle_deg, max_passes)
    return crease_mesh_from_triangle(pattern, out, min_angle_deg, edge_length)


def _isotropic(pattern: CreasePattern, sizing: SizingField, min_angle_deg: float,
               max_passes: int) -> dict:
    """Triangle's output for the isotropic size of ``sizing`` (see :func:`remesh_pattern`)."""
    v = pattern.vertices
    mid = 0.5 * (v[pattern.edges[:, 0]] + v[pattern.edges[:, 1]])
    tri_in = pattern_triangle_input(pattern, sizing.size_at(mid))
    q = f"q{min_angle_deg:.6g}"
    a_max = AREA_FACTOR * _EQUILATERAL * sizing.max_edge**2
    out = triangle.triangulate(tri_in, f"p{q}a{a_max:.17g}Q")
    for k in range(max_passes):
        P, T = out["vertices"], out["triangles"]
        p = P[T]
        area = 0.5 * np.abs((p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1])
                            - (p[:, 1, 1] - p[:, 0, 1]) * (p[:, 2, 0] - p[:, 0, 0]))
        bound = AREA_FACTOR * _EQUILATERAL * sizing.size_at(p.mean(axis=1))**2
        over = area > bound * (1 + 1e-9)
        log.debug("remesh pass %d: %d triangles, %d over their area bound", k, len(T), over.sum())
        if not over.any():
            break
        # Triangles within their bound keep no bound of their own (-1: none).
        out = triangle.triangulate(
            {"vertices": P, "triangles": T, "segments": out["segments"],
             "segment_markers": out["segment_markers"],
             "triangle_max_area": np.where(over, bound, -1.0)[:, None]},
            f"rp{q}aQ")
    return out
