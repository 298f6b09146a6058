"""Points along drawn strokes: curves sampled at arc-length spacing, every stroke's coarse
points computed once, and the segment budget of the import limit ``max_segments``.

Used by :func:`~.builder.build_pattern`.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import svgelements as se

from .limits import LimitError

if TYPE_CHECKING:
    from .builder import Stroke

__all__ = ["CoarseStrokes", "SegmentBudget", "coarse_points", "segment_points",
           "stroke_extent", "stroke_polyline"]


class SegmentBudget:
    """Segments left before the import limit ``max_segments``."""

    def __init__(self, limit: int):
        self.used, self.limit = 0, limit

    def take(self, n: int, where) -> None:
        self.used += n
        if self.used > self.limit:
            raise LimitError("segments after sampling curves at epsilon (counted so far)",
                             self.used, self.limit, "max_segments", where)


def segment_points(seg, step: float, budget: SegmentBudget | None = None, where=None) -> np.ndarray:
    """(k, 2) float: points along one segment, ends included, spaced about ``step``."""
    if isinstance(seg, (se.Line, se.Close)):
        if budget is not None:
            budget.take(1, where)
        return np.array([[seg.start.x, seg.start.y], [seg.end.x, seg.end.y]], dtype=float)
    # Length from a 64-chord polyline (within about 1e-4 of the arc length for the curves
    # of a drawing; svgelements' adaptive quadrature costs 0.5 ms a curve).
    coarse = np.asarray(seg.npoint(np.linspace(0.0, 1.0, 65)), dtype=float)
    length = float(np.linalg.norm(np.diff(coarse, axis=0), axis=1).sum())
    n = max(1, int(math.ceil(length / step - 1e-9))) if step > 0 else 1
    if budget is not None:
        budget.take(n, where)  # before anything is allocated
    if 16 * n + 1 <= len(coarse):  # short curves: the 64 chords are the arc-length table
        dense, pts = np.linspace(0.0, 1.0, len(coarse)), coarse
    else:
        dense = np.linspace(0.0, 1.0, 16 * n + 1)
        pts = np.asarray(seg.npoint(dense), dtype=float)
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))]
    if arc[-1] <= 0:
        return pts[[0, -1]]
    t = np.interp(np.linspace(0.0, arc[-1], n + 1), arc, dense)
    out = np.asarray(seg.npoint(t), dtype=float)
    out[0] = pts[0]
    out[-1] = pts[-1]
    return out


def stroke_polyline(stroke: Stroke, step: float, budget: SegmentBudget | None = None) -> np.ndarray:
    parts = [segment_points(s, step, budget, stroke.source) for s in stroke.segments]
    pts = np.concatenate([parts[0]] + [p[1:] for p in parts[1:]])
    return pts


def stroke_extent(strokes: list[Stroke]) -> np.ndarray:
    """[xmin, ymin, xmax, ymax] of strokes, curves sampled coarsely."""
    pts = np.concatenate([coarse_points(s) for s in strokes])
    return np.concatenate([pts.min(axis=0), pts.max(axis=0)])


def coarse_points(stroke: Stroke) -> np.ndarray:
    out = []
    for seg in stroke.segments:
        if isinstance(seg, (se.Line, se.Close)):
            out.append([[seg.start.x, seg.start.y], [seg.end.x, seg.end.y]])
        else:
            out.append(np.asarray(seg.npoint(np.linspace(0, 1, 65)), dtype=float))
    if not out:
        return np.zeros((0, 2))
    return np.concatenate([np.asarray(o, dtype=float) for o in out])


class CoarseStrokes:
    """Every stroke's coarse points (:func:`coarse_points`) in one array, computed once."""

    def __init__(self, strokes: list[Stroke]):
        parts = [coarse_points(s) for s in strokes]
        self.sizes = np.array([len(p) for p in parts])
        self.owner = np.repeat(np.arange(len(parts)), self.sizes)
        self.points = np.concatenate(parts) if parts else np.zeros((0, 2))
        self.parts = parts

    def lengths(self) -> np.ndarray:
        """(len(strokes),) drawn length of each stroke."""
        d = np.linalg.norm(np.diff(self.points, axis=0), axis=1)
        same = self.owner[1:] == self.owner[:-1]
        return np.bincount(self.owner[:-1][same], weights=d[same], minlength=len(self.sizes))

    def extent(self, which: np.ndarray) -> np.ndarray:
        """[xmin, ymin, xmax, ymax] of the strokes selected by a boolean mask."""
        pts = self.points[which[self.owner]]
        return np.concatenate([pts.min(axis=0), pts.max(axis=0)])
