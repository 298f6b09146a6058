"""How far a camera calibration can be trusted: coverage of the frame, the distortion model
it supports, and a held-out check.

A lens model fitted to corners that cover only the image centre extrapolates at the image
corners: measured with rendered ChArUco views (640 x 480 px, 12 views of the centre), the
full OpenCV model fitted k3 = 5.8 (truth 0) at 0.13 px of reprojection error, and mapped
the image corners 29 px wrong; reprojection error cannot show that. So:

- :func:`frame_coverage`: the fraction of a grid of cells over the frame that holds
  corners, and the *reach*: for each quadrant of the image, the largest distance from the
  image centre of a corner in it over the half-diagonal; the smallest of the four (1: some
  corner is at every image corner; a lens model is extrapolated beyond it);
- :func:`distortion_terms`: the radial terms that reach supports (k3 only with wide
  coverage, :data:`REACH_FOR_K3`; k2 from :data:`REACH_FOR_K2`; k1 and the tangential
  p1, p2 always), as :func:`cv2.calibrateCamera` flags;
- :func:`held_out_error`: the reprojection error of views left out of a fit (their pose
  solved with the fitted intrinsics): what the error on a new view will be.
"""
from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

log = logging.getLogger(__name__)

__all__ = ["CELLS_WARN", "GRID", "REACH_FOR_K2", "REACH_FOR_K3", "REACH_WARN", "Coverage",
           "coverage_is_low", "distortion_terms", "frame_coverage", "held_out_error",
           "held_out_views"]

#: Cells across and down the frame for :attr:`Coverage.cells`.
GRID = (8, 6)
#: Reach (:attr:`Coverage.reach`) from which k3 is fitted, and from which k2 is.
REACH_FOR_K3 = 0.85
REACH_FOR_K2 = 0.5
#: Share of the grid's cells that must hold corners for k3 as well.
CELLS_FOR_K3 = 0.6
#: Below this reach or this share of cells, a calibration warns (an error with strict):
#: the image corners are extrapolated. Measured on rendered views (640 x 480 px): views
#: of the centre reach 0.52 (50% of the cells) and map the image corners 3.6 px wrong
#: with k1, k2 (29 px with k3); views over the frame reach 0.76 (100%) and 0.8 px.
REACH_WARN = 0.7
CELLS_WARN = 0.5


@dataclass(frozen=True)
class Coverage:
    """Where the corners of the used views fall in the frame.

    Attributes
    ----------
    cells : float
        Fraction of the :data:`GRID` cells over the frame holding at least one corner.
    reach : float
        Smallest over the image's four quadrants of the largest radius (from the image
        centre, over the half-diagonal) a corner has in it: 0..1.
    quadrant_reach : tuple of float
        The four: top-left, top-right, bottom-left, bottom-right.
    grid : tuple of int
        (across, down).
    """

    cells: float
    reach: float
    quadrant_reach: tuple[float, float, float, float]
    grid: tuple[int, int] = GRID

    def to_dict(self) -> dict:
        return {"cells": round(self.cells, 4), "reach": round(self.reach, 4),
                "quadrant_reach": [round(q, 4) for q in self.quadrant_reach],
                "grid": list(self.grid)}

    def describe(self) -> str:
        return (f"{100 * self.cells:.0f}% of the {self.grid[0]} x {self.grid[1]} cells of the "
                f"frame hold corners, which reach {100 * self.reach:.0f}% of the way from the "
                "centre to the image corners (the least covered one)")


def frame_coverage(points_px: Sequence[np.ndarray], image_size: tuple[int, int],
                   grid: tuple[int, int] = GRID) -> Coverage:
    """Coverage of the frame by corners.

    Parameters
    ----------
    points_px : sequence of ndarray, each (c, 2) or (c, 1, 2)
        Corners of each used view, pixels.
    image_size : (int, int)
        (width, height), pixels.
    grid : (int, int)
        Cells across and down.
    """
    w, h = image_size
    pts = np.concatenate([np.asarray(p, dtype=float).reshape(-1, 2) for p in points_px]) \
        if len(points_px) else np.zeros((0, 2))
    gx, gy = grid
    cx = np.clip((pts[:, 0] / w * gx).astype(int), 0, gx - 1)
    cy = np.clip((pts[:, 1] / h * gy).astype(int), 0, gy - 1)
    cells = len(set(zip(cx.tolist(), cy.tolist()))) / (gx * gy)
    c = np.array([(w - 1) / 2, (h - 1) / 2])
    d = pts - c
    r = np.linalg.norm(d, axis=1) / np.hypot(w / 2, h / 2)
    quads = []
    for sx, sy in ((-1, -1), (1, -1), (-1, 1), (1, 1)):
        inq = (np.sign(d[:, 0]) == sx) & (np.sign(d[:, 1]) == sy)
        quads.append(float(r[inq].max()) if inq.any() else 0.0)
    return Coverage(float(cells), float(min(quads)), tuple(quads), tuple(grid))


def coverage_is_low(coverage: Coverage) -> bool:
    """Whether the image corners lie well beyond the views (:data:`REACH_WARN`,
    :data:`CELLS_WARN`): whatever the model, the mapping there is extrapolated."""
    return coverage.reach < REACH_WARN or coverage.cells < CELLS_WARN


def distortion_terms(coverage: Coverage) -> tuple[str, int, str]:
    """The radial terms the coverage supports.

    Returns
    -------
    name : str
        ``"k1,k2,k3"``, ``"k1,k2"`` or ``"k1"`` (p1, p2 always).
    flags : int
        :func:`cv2.calibrateCamera` flags fixing the others at 0.
    why : str
        Empty for the full model, else why the terms were left out.
    """
    if coverage.reach >= REACH_FOR_K3 and coverage.cells >= CELLS_FOR_K3:
        return "k1,k2,k3", 0, ""
    if coverage.reach >= REACH_FOR_K2:
        return "k1,k2", cv2.CALIB_FIX_K3, (
            f"k3 fixed at 0: it needs corners reaching {100 * REACH_FOR_K3:.0f}% of the way to "
            f"every image corner and {100 * CELLS_FOR_K3:.0f}% of the cells")
    return "k1", cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3, (
        f"k2 and k3 fixed at 0: k2 needs corners reaching {100 * REACH_FOR_K2:.0f}% of the "
        "way to every image corner")


def held_out_views(n: int, min_views: int) -> list[int]:
    """Which of ``n`` usable views to leave out of a check fit: every fifth (at least one),
    so long as ``min_views`` remain; none when too few."""
    k = max(1, n // 5)
    if n - k < min_views:
        return []
    step = n / k
    return sorted({int(step * j + step / 2) for j in range(k)})


def held_out_error(obj_pts: Sequence[np.ndarray], img_pts: Sequence[np.ndarray],
                   image_size: tuple[int, int], flags: int, out: Sequence[int]
                   ) -> tuple[float, np.ndarray]:
    """Fit without the views ``out``, then their reprojection error.

    Parameters
    ----------
    obj_pts, img_pts : sequences of ndarray, (c, 1, 3) mm and (c, 1, 2) px, float32
        Every usable view's board points and corners.
    image_size : (int, int)
    flags : int
        The :func:`cv2.calibrateCamera` flags of the fit.
    out : sequence of int
        Indices of the views left out.

    Returns
    -------
    rms_px : float
        RMS over the left-out views' corners, pixels (their pose solved with the fitted
        intrinsics, :func:`cv2.solvePnP`).
    per_view_px : ndarray, shape (len(out),)
    """
    keep = [i for i in range(len(obj_pts)) if i not in set(out)]
    _, K, dist, _, _ = cv2.calibrateCamera([obj_pts[i] for i in keep],
                                           [img_pts[i] for i in keep], image_size, None, None,
                                           flags=flags)
    sq, n, per = 0.0, 0, []
    for i in out:
        ok, rvec, tvec = cv2.solvePnP(obj_pts[i], img_pts[i], K, dist)
        proj, _ = cv2.projectPoints(obj_pts[i], rvec, tvec, K, dist)
        d = (proj - img_pts[i]).reshape(-1, 2)
        e = np.sum(d * d, axis=1)
        per.append(float(np.sqrt(e.mean())) if ok else float("inf"))
        sq, n = sq + float(e.sum()), n + len(e)
    return float(np.sqrt(sq / max(n, 1))), np.array(per)
