"""Camera intrinsics: the model, its JSON file, ChArUco boards and calibration from them.

Units: pixels for the camera matrix and image sizes, millimetres for boards and every 3D
point, radians for angles. Distortion coefficients are OpenCV's (``k1, k2, p1, p2[, k3
...]``), dimensionless, on normalised image coordinates.

``camera.json`` (``"schema": "stringfold.camera/1"``, JSON Schema
:data:`calibration.schemas.CAMERA_SCHEMA`, checked on load)::

    {"schema": "stringfold.camera/1",
     "units": {"K": "px", "image_size": "px", "dist": "OpenCV coefficients, dimensionless"},
     "image_size": [1280, 960], "K": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]],
     "dist": [k1, k2, p1, p2, k3], "rms_px": 0.21, "views": 12, "source": "..."}

Calibration uses OpenCV throughout: :class:`cv2.aruco.CharucoDetector` finds the board's
chessboard corners, :meth:`cv2.aruco.CharucoBoard.matchImagePoints` pairs them with board
points and :func:`cv2.calibrateCamera` solves for ``K`` and ``dist``.
"""
from __future__ import annotations

import logging
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from .schemas import (
    CAMERA_SCHEMA,
    CAMERA_SCHEMA_ID,
    CalibrationError,
    read_json,
    validate_document,
)

from stringfold.planner.formats.atomic import write_json_atomic

__all__ = [
    "MM_PER_INCH",
    "CalibrationError",
    "CameraModel",
    "CharucoCalibration",
    "aruco_dictionary",
    "calibrate_charuco",
    "charuco_board_image",
    "detect_charuco",
    "load_images",
    "make_charuco_board",
    "write_charuco_board_png",
]

log = logging.getLogger(__name__)

MM_PER_INCH = 25.4


def aruco_dictionary(name: str) -> cv2.aruco.Dictionary:
    """The predefined ArUco dictionary called ``name`` (e.g. ``"DICT_4X4_50"``).

    Raises
    ------
    CalibrationError
        For a name OpenCV does not know, listing a few it does.
    """
    code = getattr(cv2.aruco, str(name), None) if str(name).startswith("DICT_") else None
    if not isinstance(code, int):
        raise CalibrationError(f"unknown ArUco dictionary {name!r} (try DICT_4X4_50, "
                               "DICT_5X5_100, DICT_6X6_250, DICT_APRILTAG_36h11)", "dictionary")
    return cv2.aruco.getPredefinedDictionary(code)


@dataclass
class CameraModel:
    """Pinhole camera with OpenCV lens distortion.

    Parameters
    ----------
    K : ndarray, shape (3, 3)
        Camera matrix in pixels, ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``.
    dist : ndarray, shape (k,)
        OpenCV distortion coefficients (k = 0, 4, 5, 8, 12 or 14), dimensionless.
    image_size : tuple of int
        ``(width, height)`` in pixels.
    rms_px : float, optional
        RMS reprojection error of the calibration, pixels.
    views : int, optional
        Number of views the calibration used.
    source : str, optional
        Where the model came from (free text).
    """

    K: np.ndarray
    dist: np.ndarray
    image_size: tuple[int, int]
    rms_px: float | None = None
    views: int | None = None
    source: str | None = None

    def __post_init__(self):
        self.K = np.asarray(self.K, dtype=float).reshape(3, 3)
        self.dist = np.asarray(self.dist, dtype=float).ravel()
        self.image_size = (int(self.image_size[0]), int(self.image_size[1]))

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    def project(self, points: np.ndarray, R: np.ndarray | None = None,
                t: np.ndarray | None = None) -> np.ndarray:
        """Pixel positions of 3D points (with distortion).

        Parameters
        ----------
        points : ndarray, shape (n, 3)
            Points in mm, in the world frame (or the camera frame when ``R``, ``t`` are None).
        R : ndarray, shape (3, 3), optional
            World-to-camera rotation; ``x_cam = R @ x + t``.
        t : ndarray, shape (3,), optional
            World-to-camera translation, mm.

        Returns
        -------
        ndarray, shape (n, 2)
            Pixels (x right, y down from the top-left pixel's centre).
        """
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        rvec = np.zeros(3) if R is None else cv2.Rodrigues(np.asarray(R, dtype=float))[0]
        tvec = np.zeros(3) if t is None else np.asarray(t, dtype=float).reshape(3)
        img, _ = cv2.projectPoints(pts, rvec, tvec, self.K, self.dist)
        return img.reshape(-1, 2)

    def to_dict(self) -> dict:
        """The ``camera.json`` object (pixels; distortion dimensionless)."""
        return {
            "schema": CAMERA_SCHEMA_ID,
            "units": {"K": "px", "image_size": "px [width, height]",
                      "dist": "OpenCV coefficients k1,k2,p1,p2[,k3...], dimensionless",
                      "rms_px": "px"},
            "image_size": list(self.image_size),
            "K": [[float(v) for v in row] for row in self.K],
            "dist": [float(v) for v in self.dist],
            "rms_px": None if self.rms_px is None else float(self.rms_px),
            "views": self.views,
            "source": self.source,
        }

    @classmethod
    def from_dict(cls, doc: object, where: str = "camera.json") -> CameraModel:
        """Build from a ``camera.json`` object, checked against the schema.

        Raises
        ------
        CalibrationError
            Naming ``where`` and the first bad field.
        """
        validate_document(doc, CAMERA_SCHEMA, where)
        K = np.asarray(doc["K"], dtype=float)
        if not np.allclose(K[2], [0.0, 0.0, 1.0]) or K[1, 0] != 0.0:
            raise CalibrationError("field K: last row must be [0, 0, 1] and K[1][0] zero", where)
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise CalibrationError("field K: focal lengths fx = K[0][0] and fy = K[1][1] must "
                                   "be positive", where)
        if len(doc["dist"]) not in (0, 4, 5, 8, 12, 14):
            raise CalibrationError(f"field dist: {len(doc['dist'])} coefficients; OpenCV takes "
                                   "0, 4, 5, 8, 12 or 14", where)
        return cls(K, np.asarray(doc["dist"], dtype=float), tuple(doc["image_size"]),
                   doc.get("rms_px"), doc.get("views"), doc.get("source"))

    def save(self, path: str | Path) -> Path:
        """Write ``camera.json`` to ``path``; returns it."""
        path = Path(path)
        write_json_atomic(path, self.to_dict())
        return path

    @classmethod
    def load(cls, path: str | Path) -> CameraModel:
        """Read a ``camera.json``.

        Raises
        ------
        CalibrationError
            A missing file, malformed JSON (with the line) or a field that does not follow
            the schema, naming the file and the field.
        """
        return cls.from_dict(read_json(path, "camera"), str(path))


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


def load_images(paths: Iterable[str | Path]) -> list[np.ndarray]:
    """Read images as grayscale uint8 arrays.

    Raises
    ------
    CalibrationError
        Naming a file OpenCV cannot read.
    """
    out = []
    for p in paths:
        img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise CalibrationError("cannot read this image (missing or not an image)", str(p))
        out.append(img)
    return out


def _gray(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if image.dtype != np.uint8:
        image = np.clip(image, 0, 255).astype(np.uint8)
    return image


def detect_charuco(image: np.ndarray, board: cv2.aruco.CharucoBoard
                   ) -> tuple[np.ndarray, np.ndarray]:
    """ChArUco corners seen in one image.

    Returns
    -------
    corners : ndarray, shape (c, 2)
        Subpixel chessboard corners, pixels.
    ids : ndarray, shape (c,)
        Their ids on the board.
    """
    detector = cv2.aruco.CharucoDetector(board)
    corners, ids, _, _ = detector.detectBoard(_gray(image))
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
    """

    camera: CameraModel
    rms_px: float
    per_image_errors: np.ndarray
    corners_per_image: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    used: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))

    def __iter__(self):
        return iter((self.camera, self.rms_px, self.per_image_errors))

    def to_dict(self) -> dict:
        return {"camera": self.camera.to_dict(), "rms_px": float(self.rms_px),
                "per_image_rms_px": [None if not np.isfinite(e) else float(e)
                                     for e in self.per_image_errors],
                "corners_per_image": [int(c) for c in self.corners_per_image],
                "used": [bool(u) for u in self.used]}


def calibrate_charuco(images: Sequence[np.ndarray], board: cv2.aruco.CharucoBoard,
                      min_views: int = 5, min_corners: int = 8, flags: int = 0,
                      names: Sequence[str] | None = None) -> CharucoCalibration:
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

    Returns
    -------
    CharucoCalibration
        Unpacks as ``(camera, rms_px, per_image_errors)``; ``per_image_errors`` (v,) px,
        NaN for unusable views.

    Raises
    ------
    CalibrationError
        Images of different sizes, or fewer than ``min_views`` usable views (saying how many
        corners each view gave).
    """
    if len(images) == 0:
        raise CalibrationError("no images to calibrate from", "calibration")
    names = list(names) if names is not None else [f"image {i}" for i in range(len(images))]
    grays = [_gray(im) for im in images]
    size = (grays[0].shape[1], grays[0].shape[0])
    for g, n in zip(grays, names):
        if (g.shape[1], g.shape[0]) != size:
            raise CalibrationError(f"image is {g.shape[1]} x {g.shape[0]} px, the first is "
                                   f"{size[0]} x {size[1]}: all views must come from one "
                                   "camera setting", n)
    detector = cv2.aruco.CharucoDetector(board)
    obj_pts, img_pts, used_idx = [], [], []
    counts = np.zeros(len(grays), dtype=int)
    for i, g in enumerate(grays):
        corners, ids, _, _ = detector.detectBoard(g)
        if corners is None or ids is None:
            continue
        counts[i] = len(ids)
        if len(ids) < min_corners:
            log.info("%s: %d ChArUco corners, fewer than %d: skipped", names[i], len(ids),
                     min_corners)
            continue
        if board.checkCharucoCornersCollinear(ids):
            log.info("%s: ChArUco corners all on one line: skipped", names[i])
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
                         f"ChArUco calibration from {len(used_idx)} views")
    log.info("calibrated from %d/%d views: rms %.3f px, fx %.1f fy %.1f cx %.1f cy %.1f",
             len(used_idx), len(grays), rms, K[0, 0], K[1, 1], K[0, 2], K[1, 2])
    return CharucoCalibration(camera, float(rms), per_image, counts, used)
