"""Import limits: how large a drawn pattern may be before it is refused.

A file is refused at once, with the count, when it holds more drawn elements, more segments
after curve sampling, or more candidate segment pairs (pairs of segments whose bounding
boxes overlap, which noding has to test for crossings) than the limits allow. The default
limits are far above every real crease pattern we know of (the largest third-party one,
Origami Simulator's Huffman tower, has 352 elements, 1,113 segments and 3,814 segment
pairs) and low enough that a file at the limits imports, or is refused for what it holds,
within about 10 s and 600 MB (``benchmarks/bench_import_mesh.py``: 19,000 curved paths
7 s / 206 MB; a 690 x 690 grid with 476,100 crossings 3.1 s / 495 MB; 2,000 random lines
across the sheet, 860,000 pairs, refused in 0.35 s / 127 MB).
"""
from __future__ import annotations

from dataclasses import dataclass

from ..errors import PatternError

__all__ = ["ImportLimits", "DEFAULT_LIMITS", "LimitError"]


@dataclass(frozen=True)
class ImportLimits:
    """Largest pattern an import accepts.

    Attributes
    ----------
    max_elements : int
        Drawn elements: SVG shapes (each ``<use>`` instance counts), FOLD edges.
    max_segments : int
        Straight segments after sampling curves at epsilon (for SVG path data, also the
        coordinate pairs of the file before parsing).
    max_segment_pairs : int
        Pairs of segments whose bounding boxes overlap (the crossing tests of noding).
    """

    max_elements: int = 20_000
    max_segments: int = 500_000
    max_segment_pairs: int = 500_000

    def __post_init__(self):
        for name in ("max_elements", "max_segments", "max_segment_pairs"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise PatternError(f"import limit {name} must be a positive integer, got {value!r}")


DEFAULT_LIMITS = ImportLimits()


class LimitError(PatternError):
    """A pattern larger than the import limits (a :class:`PatternError`)."""

    def __init__(self, what: str, count: int, limit: int, name: str, where=None,
                 estimated: bool = False):
        self.count, self.limit, self.limit_name = count, limit, name
        about = "about " if estimated else ""
        super().__init__(
            f"too large to import: {about}{count:,} {what}, more than the limit of {limit:,} "
            f"(import limit {name}); the commands' --{name.replace('_', '-')} N raises it",
            where,
        )
