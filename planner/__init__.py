"""stringfold's planner: crease patterns, meshes, folding motions and string plans.

Pure geometry and numerics: imports none of ``rig``, ``firmware_sim`` or ``calibration``.
Lengths are millimetres and angles radians throughout.
"""
from .patterns.model import Assignment, Crease, CreasePattern, SourceRef
from .errors import PatternError
from .patterns.loading import load_pattern, save_pattern_fold

__all__ = [
    "Assignment", "Crease", "CreasePattern", "SourceRef", "PatternError",
    "load_pattern", "save_pattern_fold",
]
