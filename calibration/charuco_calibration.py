"""ChArUco boards and camera calibration from photographs of one.

Units: millimetres for boards and every 3D point, pixels in images, dots per inch for
printing. Calibration uses OpenCV throughout: :class:`cv2.aruco.CharucoDetector` finds the
board's chessboard corners, :meth:`cv2.aruco.CharucoBoard.matchImagePoints` pairs them with
board points and :func:`cv2.calibrateCamera` solves for the camera matrix ``K`` (px) and
the distortion ``dist`` of a :class:`calibration.camera_model.CameraModel`. How far the
result can be trusted (coverage of the frame, the distortion terms it supports, a held-out
check, every view's error and the views dropped with why) is in
:mod:`calibration.calibration_quality` and on the :class:`CharucoCalibration`.
"""
from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from .aruco_dictionaries import aruco_dictionary
from .calibration_quality import (
    Coverage,
    coverage_is_low,
    distortion_terms,
    frame_coverage,
    held_out_error,
    held_out_views,
)
from .camera_model import CameraModel
from .errors import CalibrationError
from .images import gray_image

__all__ = [
    "MM_PER_INCH",
    "CharucoCalibration",
    "calibrate_charuco",
    "charuco_board_image",
    "detect_charuco",
    "make_charuco_board",
    "write_charuco_board_png",
]

log = logging.getLogger(__name__)

MM_PER_INCH = 25.4


# --------------------------------------------------------------------------- boards


def make_charuco_board(squares_x: int = 7, squares_y: int = 5, square_mm: float = 30.0,
                       marker_mm: float = 22.0,
                       dictionary: str = "DICT_5X5_100") -> cv2.aruco.CharucoBoard:
    """A ChArUco board with its lengths in mm.

    Parameters
    ----------
    squares_x, squares_y : int
        Chessboard squares across and down (at least 3 each).
    square_mm : float
        Side of a chessboard square, mm.
    marker_mm : float
        Side of the ArUco marker inside each white square, mm (less than ``square_mm``).
    dictionary : str
        ArUco dictionary name; it must hold ``squares_x * squares_y // 2`` markers.

    Returns
    -------
    cv2.aruco.CharucoBoard
        Object points in mm (``board.getChessboardCorners()``, shape
        ``((squares_x - 1) * (squares_y - 1), 3)``).

    Raises
    ------
    CalibrationError
        Impossible sizes or a dictionary too small for the board.
    """
    if squares_x < 3 or squares_y < 3:
        raise CalibrationError(f"a ChArUco board needs at least 3 x 3 squares, got "
                               f"{squares_x} x {squares_y}", "board")
    if not 0 < marker_mm < square_mm:
        raise CalibrationError(f"marker_mm ({marker_mm}) must be positive and smaller than "
                               f"square_mm ({square_mm})", "board")
    d = aruco_dictionary(dictionary)
    need = squares_x * squares_y // 2
    if d.bytesList.shape[0] < need:
        raise CalibrationError(f"{dictionary} has {d.bytesList.shape[0]} markers; a "
                               f"{squares_x} x {squares_y} board needs {need}", "board")
    return cv2.aruco.CharucoBoard((int(squares_x), int(squares_y)), float(square_mm),
                                  float(marker_mm), d)


def charuco_board_image(board: cv2.aruco.CharucoBoard, dpi: float = 300.0,
                        margin_mm: float = 10.0) -> np.ndarray:
    """The board as a grayscale image at ``dpi`` with a white margin.

    Parameters
    ----------
    board : cv2.aruco.CharucoBoard
        Lengths in mm (see :func:`make_charuco_board`).
    dpi : float
        Pixels per inch of the printed image.
    margin_mm : float
        White margin around the board, mm.

    Returns
    -------
    ndarray, shape (h, w), uint8
        ``w = round((squares_x * square_mm + 2 margin_mm) * dpi / 25.4)`` and likewise ``h``.
    """
    sx, sy = board.getChessboardSize()
    sq = board.getSquareLength()
    px_per_mm = dpi / MM_PER_INCH
    w = round((sx * sq + 2 * margin_mm) * px_per_mm)
    h = round((sy * sq + 2 * margin_mm) * px_per_mm)
    margin_px = round(margin_mm * px_per_mm)
    return board.generateImage((w, h), marginSize=margin_px, borderBits=1)


def write_charuco_board_png(path: str | Path, board: cv2.aruco.CharucoBoard,
                            dpi: float = 300.0, margin_mm: float = 10.0) -> dict:
    """Write a printable PNG of the board (its dpi in the file, so it prints 1:1).

    Returns
    -------
    dict
        ``path``, ``dpi``, ``size_px`` [w, h], ``size_mm`` [w, h] of the page image,
        ``board_mm`` [w, h] of the squares, ``square_mm``, ``marker_mm``, ``margin_mm``:
        check the printed square with a ruler against ``square_mm``.
    """
    from PIL import Image

    img = charuco_board_image(board, dpi, margin_mm)
    path = Path(path)
    Image.fromarray(img).save(path, dpi=(dpi, dpi))
    sx, sy = board.getChessboardSize()
    sq = board.getSquareLength()
    info = {"path": str(path), "dpi": float(dpi), "size_px": [img.shape[1], img.shape[0]],
            "size_mm": [img.shape[1] * MM_PER_INCH / dpi, img.shape[0] * MM_PER_INCH / dpi],
            "board_mm": [sx * sq, sy * sq], "square_mm": sq,
            "marker_mm": board.getMarkerLength(), "margin_mm": margin_mm}
    log.info("wrote %s: %d x %d squares of %.1f mm at %g dpi", path, sx, sy, sq, dpi)
    return info


# --------------------------------------------------------------------------- calibration


def detect_charuco(image: np.ndarray, board: cv2.aruco.CharucoBoard
                   ) -> tuple[np.ndarray, np.ndarray]:
    """ChArUco corners seen in one image.

    Parameters
    ----------
    image : ndarray, shape (h, w) or (h, w, 3)
        A view of the board (made grayscale uint8 with :func:`calibration.images.gray_image`).
    board : cv2.aruco.CharucoBoard
        The board (mm), see :func:`make_charuco_board`.

    Returns
    -------
    corners : ndarray, shape (c, 2)
        Subpixel chessboard corners, pixels.
    ids : ndarray, shape (c,)
        Their ids on the board.
    """
    detector = cv2.aruco.CharucoDetector(board)
    corners, ids, _, _ = detector.detectBoard(gray_image(image))
    if corners is None or ids is None or len(ids) == 0:
        return np.zeros((0, 2)), np.zeros(0, dtype=int)
    return corners.reshape(-1, 2).astype(float), ids.ravel().astype(int)


@dataclass
class CharucoCalibration:
    """Result of :func:`calibrate_charuco`; unpacks as ``(camera, rms_px, per_image_errors)``.

    Attributes
    ----------
    camera : CameraModel
    rms_px : float
        RMS reprojection error over every corner used, pixels.
    per_image_errors : ndarray, shape (v,)
        RMS reprojection error per input image, pixels; NaN for images not used.
    corners_per_image : ndarray, shape (v,)
        ChArUco corners found per image (0 when none).
    used : ndarray, shape (v,), bool
        Images used in the calibration.
    names : list of str
        The images' names.
    dropped : list of (str, str)
        Name and why of every image not used.
    coverage : Coverage or None
        Of the frame by the used views' corners.
    distortion : str
        Radial terms fitted (``"k1,k2,k3"``, ``"k1,k2"``, ``"k1"``; p1, p2 always).
    held_out_rms_px : float or None
        Reprojection error of the views left out of a check fit (None: too few views).
    held_out : list of str
        Their names.
    warnings : list of str
        What limits the result (low coverage for the model), one line each.
    terms_note : str
        Why terms were left out of the distortion model (empty for all of them).
    """

    camera: CameraModel
    rms_px: float
    per_image_errors: np.ndarray
    corners_per_image: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    used: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    names: list = field(default_factory=list)
    dropped: list = field(default_factory=list)
    coverage: Coverage | None = None
    distortion: str = "k1,k2,k3"
    held_out_rms_px: float | None = None
    held_out: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    terms_note: str = ""

    def __iter__(self):
        return iter((self.camera, self.rms_px, self.per_image_errors))

    def to_dict(self) -> dict:
        return {"camera": self.camera.to_dict(), "rms_px": float(self.rms_px),
                "per_image_rms_px": [None if not np.isfinite(e) else float(e)
                                     for e in self.per_image_errors],
                "corners_per_image": [int(c) for c in self.corners_per_image],
                "used": [bool(u) for u in self.used], "names": list(self.names),
                "dropped": [{"image": n, "why": w} for n, w in self.dropped],
                "coverage": None if self.coverage is None else self.coverage.to_dict(),
                "distortion": self.distortion, "held_out_rms_px": self.held_out_rms_px,
                "held_out": list(self.held_out), "warnings": list(self.warnings)}


DISTORTION_MODELS = {"k1": cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3, "k1,k2": cv2.CALIB_FIX_K3,
                     "k1,k2,k3": 0}
_ORDER = ("k1", "k1,k2", "k1,k2,k3")


def calibrate_charuco(images: Sequence[np.ndarray], board: cv2.aruco.CharucoBoard,
                      min_views: int = 5, min_corners: int = 8, flags: int = 0,
                      names: Sequence[str] | None = None, distortion: str = "auto",
                      strict: bool = False) -> CharucoCalibration:
    """Calibrate a camera from views of a ChArUco board.

    Parameters
    ----------
    images : sequence of ndarray, each (h, w) or (h, w, 3)
        Views of the board, all the same size.
    board : cv2.aruco.CharucoBoard
        The board (mm), see :func:`make_charuco_board`.
    min_views : int
        Fewest usable views to calibrate from.
    min_corners : int
        Fewest ChArUco corners (not all on one line) for a view to be usable.
    flags : int
        :func:`cv2.calibrateCamera` flags (e.g. ``cv2.CALIB_FIX_K3``).
    names : sequence of str, optional
        Names of the images (file names) for messages and the log.
    distortion : {"auto", "k1", "k1,k2", "k1,k2,k3"}
        Radial terms to fit (p1, p2 always): ``"auto"`` those the coverage supports
        (:func:`~calibration.calibration_quality.distortion_terms`).
    strict : bool
        A coverage too low for the terms fitted (or for k3 under ``"auto"``) is an error,
        not a warning.

    Returns
    -------
    CharucoCalibration
        Unpacks as ``(camera, rms_px, per_image_errors)``; ``per_image_errors`` (v,) px,
        NaN for unusable views.

    Raises
    ------
    CalibrationError
        Images of different sizes, fewer than ``min_views`` usable views (saying how many
        corners each view gave), an unknown ``distortion``, or with ``strict`` a coverage
        too low for the model.
    """
    if distortion != "auto" and distortion not in DISTORTION_MODELS:
        raise CalibrationError(f"distortion must be auto or one of "
                               f"{', '.join(DISTORTION_MODELS)}, not {distortion!r}",
                               "calibration")
    if len(images) == 0:
        raise CalibrationError("no images to calibrate from", "calibration")
    names = list(names) if names is not None else [f"image {i}" for i in range(len(images))]
    grays = [gray_image(im) for im in images]
    size = (grays[0].shape[1], grays[0].shape[0])
    for g, n in zip(grays, names):
        if (g.shape[1], g.shape[0]) != size:
            raise CalibrationError(f"image is {g.shape[1]} x {g.shape[0]} px, the first is "
                                   f"{size[0]} x {size[1]}: all views must come from one "
                                   "camera setting", n)
    detector = cv2.aruco.CharucoDetector(board)
    obj_pts, img_pts, used_idx = [], [], []
    counts = np.zeros(len(grays), dtype=int)
    dropped: list[tuple[str, str]] = []
    for i, g in enumerate(grays):
        corners, ids, _, _ = detector.detectBoard(g)
        if corners is None or ids is None:
            dropped.append((names[i], "no board corners found (blurred, too small, or out "
                                      "of view)"))
            continue
        counts[i] = len(ids)
        if len(ids) < min_corners:
            dropped.append((names[i], f"{len(ids)} corners, fewer than {min_corners} (blurred, "
                                      "partly out of view or hidden)"))
            continue
        if board.checkCharucoCornersCollinear(ids):
            dropped.append((names[i], "its corners are all on one line"))
            continue
        o, p = board.matchImagePoints(corners, ids)
        obj_pts.append(o.reshape(-1, 1, 3).astype(np.float32))
        img_pts.append(p.reshape(-1, 1, 2).astype(np.float32))
        used_idx.append(i)
    if len(used_idx) < min_views:
        per = ", ".join(f"{n}: {c}" for n, c in zip(names, counts))
        raise CalibrationError(f"only {len(used_idx)} usable views of the ChArUco board (need "
                               f"{min_views}, each with >= {min_corners} corners not on one "
                               f"line); corners found per image: {per}. Take more views of "
                               "the whole board from different angles and distances.",
                               "calibration")
    for n, why in dropped:
        log.info("%s: dropped: %s", n, why)
    coverage = frame_coverage(img_pts, size)
    terms, auto_flags, why = distortion_terms(coverage)
    warnings = []
    if distortion != "auto":
        if _ORDER.index(distortion) > _ORDER.index(terms):
            warnings.append(f"low coverage for distortion {distortion}: "
                            f"{coverage.describe()}; it supports {terms} ({why}). Add views "
                            "with the board near every image corner")
        terms, auto_flags, why = distortion, DISTORTION_MODELS[distortion], ""
    if coverage_is_low(coverage):
        warnings.append(f"low coverage: {coverage.describe()}; fitted distortion {terms}"
                        + (f" ({why})" if why else "") + ": the image beyond the views, its "
                        "corners, is extrapolated. Add views with the board near every image "
                        "corner")
    for w in warnings:
        if strict:
            raise CalibrationError(w + " (--strict)", "calibration")
        log.warning("%s", w)
    flags = flags | auto_flags
    held, held_rms = held_out_views(len(used_idx), min_views), None
    if held:
        held_rms, _ = held_out_error(obj_pts, img_pts, size, flags, held)
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(obj_pts, img_pts, size, None, None,
                                                     flags=flags)
    per_image = np.full(len(grays), np.nan)
    for k, i in enumerate(used_idx):
        proj, _ = cv2.projectPoints(obj_pts[k], rvecs[k], tvecs[k], K, dist)
        d = proj.reshape(-1, 2) - img_pts[k].reshape(-1, 2)
        per_image[i] = float(np.sqrt(np.mean(np.sum(d * d, axis=1))))
    used = np.zeros(len(grays), dtype=bool)
    used[used_idx] = True
    camera = CameraModel(K, dist.ravel(), size, float(rms), len(used_idx),
                         f"ChArUco calibration from {len(used_idx)} views, distortion {terms}",
                         {"coverage": coverage.to_dict(), "distortion": terms,
                          "held_out_rms_px": held_rms, "warnings": list(warnings),
                          "dropped": [{"image": n, "why": w} for n, w in dropped]})
    log.info("calibrated from %d/%d views: rms %.3f px, fx %.1f fy %.1f cx %.1f cy %.1f",
             len(used_idx), len(grays), rms, K[0, 0], K[1, 1], K[0, 2], K[1, 2])
    return CharucoCalibration(camera, float(rms), per_image, counts, used, names, dropped,
                              coverage, terms, held_rms, [names[used_idx[k]] for k in held],
                              warnings, why)
