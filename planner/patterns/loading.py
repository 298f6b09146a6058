"""Load a crease pattern from a file or a built-in name; save it as FOLD.

Readers are registered by file suffix in :data:`READERS`; a file with another suffix is
recognised by its first character (``<`` SVG, ``{`` FOLD).
"""
from __future__ import annotations

from pathlib import Path

from .builtins import PREFIX as BUILTIN_PREFIX, read_builtin_strokes
from .limits import DEFAULT_LIMITS, ImportLimits
from .model import CreasePattern
from ..errors import PatternError
from ..formats.atomic import write_json_atomic
from ..formats.fold import pattern_to_fold
from .fold import read_fold_strokes
from .builder import build_pattern
from .svg import read_svg_strokes

__all__ = ["READERS", "load_pattern", "save_pattern_fold"]

#: suffix -> (reader, y axis points down in the file)
READERS = {
    ".svg": (lambda path, **kw: read_svg_strokes(path, strict=kw.get("strict", False),
                                                 limits=kw.get("limits")), True),
    ".fold": (lambda path, **kw: read_fold_strokes(path, frame=kw.get("frame"),
                                                   limits=kw.get("limits")), False),
}


def load_pattern(
    spec: str | Path,
    *,
    width: float | None = None,
    scale: float | None = None,
    epsilon: float | None = None,
    merge_tol: float | None = None,
    strict: bool = False,
    frame: int | None = None,
    limits: ImportLimits | None = None,
) -> CreasePattern:
    """Load a crease pattern.

    Parameters
    ----------
    spec : str or Path
        A ``.svg`` or ``.fold`` file, or ``builtin:NAME?key=value``.
    width, scale : float, optional
        Sheet width in mm, or mm per file unit.
    epsilon : float, optional
        Curve sampling distance in mm.
    merge_tol : float, optional
        Vertex merge distance in mm.
    strict : bool
        Refuse instead of warn: unknown SVG stroke colours, elements that draw nothing and
        a pattern without a boundary are errors.
    frame : int, optional
        FOLD frame to read.
    limits : ImportLimits, optional
        Largest pattern accepted (default :data:`~.limits.DEFAULT_LIMITS`).

    Raises
    ------
    PatternError
        Also :class:`~.limits.LimitError` for a pattern over the limits.
    """
    limits = DEFAULT_LIMITS if limits is None else limits
    spec_s = str(spec)
    if spec_s.startswith(BUILTIN_PREFIX):
        strokes, physical, warnings = read_builtin_strokes(spec_s)
        flip = False
    else:
        path = Path(spec_s)
        if not path.exists():
            raise PatternError("no such file", spec_s)
        if path.is_dir():
            raise PatternError("is a directory, not a pattern file", spec_s)
        suffix = path.suffix.lower()
        if suffix not in READERS:
            head = path.read_bytes()[:4096].lstrip()
            if not head:
                raise PatternError("the file is empty", spec_s)
            suffix = ".svg" if head[:1] == b"<" else ".fold" if head[:1] in (b"{", b"[") else None
            if suffix is None:
                raise PatternError("unknown file type: expected .svg or .fold", spec_s)
        reader, flip = READERS[suffix]
        strokes, physical, warnings = reader(path, strict=strict, frame=frame, limits=limits)
    return build_pattern(
        strokes, source=spec_s, physical=physical, flip_y=flip, width=width, scale=scale,
        epsilon=epsilon, merge_tol=merge_tol, warnings=warnings, strict=strict, limits=limits,
    )


def save_pattern_fold(pattern: CreasePattern, path: str | Path) -> None:
    """Write a pattern as FOLD 1.2 (millimetres), atomically."""
    write_json_atomic(path, pattern_to_fold(pattern))
