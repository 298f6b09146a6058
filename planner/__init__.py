"""stringfold's planner: crease patterns, meshes, folding motions and string plans.

Pure geometry and numerics: imports none of ``rig``, ``firmware_sim`` or ``calibration``.
Lengths are millimetres and angles radians throughout.
"""
from .crease_pattern import Assignment, Crease, CreasePattern, SourceRef
from .errors import PatternError
from .pattern_io import load_pattern, save_pattern_fold

__version__ = "0.1.0"

__all__ = [
    "Assignment", "Crease", "CreasePattern", "SourceRef", "PatternError",
    "load_pattern", "save_pattern_fold",
]
