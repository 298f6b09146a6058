"""The settings of adaptive remeshing (:mod:`.remesh`), apart so that the command line can
declare ``--remesh`` without importing the remesher's numerics (numpy, scipy, Triangle).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import PatternError

__all__ = ["RemeshSettings"]


@dataclass(frozen=True)
class RemeshSettings:
    """How the sizing field is made from a folded pose.

    Attributes
    ----------
    min_edge, max_edge : float or None
        Shortest and longest edge (mm); default half of and the pilot mesh's target edge
        length: by default no part of the sheet gets coarser than the uniform mesh
        (measured on wavy pleats, whose panels all curve a little: letting them coarsen to
        twice the length cost a degree of fold angle).
    angle_deg : float
        Largest turn of the surface normal along one edge (degrees): the edge length in a
        principal direction is ``radians(angle_deg) / |kappa|``.
    faces : int or None
        Face budget instead of ``angle_deg``: the angle is chosen so the remeshed sheet has
        about this many faces (within the clamps' reach).
    crease_edge : float or None
        Edge length at the folding (M, V) creases' vertices (mm), graded away from them:
        the sheet bends most beside the creases, and the fold angles a motion reaches grow
        with the resolution there. Default half of the pilot's target edge length; 0:
        curvature only.
    gradation : float
        Largest growth of the edge length per mm of distance (dimensionless).
    anisotropic : bool
        Mesh in the field's metric (:mod:`.anisotropic`: an isotropic mesh of the larger
        principal size, split and flipped in the metric) instead of isotropically at the
        smaller size.
    max_aspect : float
        Largest ratio of the two principal sizes.
    smoothing : int
        One-ring averaging passes over the curvature tensors (noise of the pilot pose).
    pose : int
        The pilot motion's pose whose curvature sizes the mesh (default -1, the last).
    max_passes : int
        Refinement passes of Triangle at most.
    """

    min_edge: float | None = None
    max_edge: float | None = None
    angle_deg: float = 8.0
    faces: int | None = None
    crease_edge: float | None = None
    gradation: float = 0.3
    anisotropic: bool = False
    max_aspect: float = 4.0
    smoothing: int = 2
    pose: int = -1
    max_passes: int = 8

    def check(self, where: str) -> None:
        """Raise PatternError for settings no remesh can use."""
        problems = []
        for name in ("min_edge", "max_edge", "crease_edge"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and (v > 0 or name == "crease_edge" and v == 0)):
                problems.append(f"--remesh-{name.replace('_', '-')} must be a positive number of mm")
        if (self.min_edge is not None and self.max_edge is not None
                and not self.min_edge <= self.max_edge):
            problems.append("--remesh-min-edge must not exceed --remesh-max-edge")
        if not 0 < self.angle_deg <= 90:
            problems.append("--remesh-angle must be in (0, 90] degrees")
        if self.faces is not None and self.faces < 2:
            problems.append("--remesh-faces must be at least 2")
        if not self.max_aspect >= 1:
            problems.append("--remesh-max-aspect must be at least 1")
        if not self.gradation > 0:
            problems.append("--remesh-gradation must be positive")
        if problems:
            raise PatternError("; ".join(problems), where)
