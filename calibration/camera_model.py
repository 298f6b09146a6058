"""The camera: a pinhole model with OpenCV lens distortion, and its file ``camera.json``.

Units: pixels for the camera matrix and image sizes, millimetres for every 3D point.
Distortion coefficients are OpenCV's (``k1, k2, p1, p2[, k3 ...]``), dimensionless, on
normalised image coordinates. The model is made by
:func:`calibration.charuco_calibration.calibrate_charuco` (or typed in).

``camera.json`` (``"schema": "stringfold.camera/1"``, JSON Schema
:data:`calibration.schemas.CAMERA_SCHEMA`, checked on load)::

    {"schema": "stringfold.camera/1",
     "units": {"K": "px", "image_size": "px", "dist": "OpenCV coefficients, dimensionless"},
     "image_size": [1280, 960], "K": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]],
     "dist": [k1, k2, p1, p2, k3], "rms_px": 0.21, "views": 12, "source": "..."}
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .errors import CalibrationError
from .schemas import CAMERA_SCHEMA, CAMERA_SCHEMA_ID, JsonDocument, validate_document

__all__ = ["CameraModel"]


@dataclass
class CameraModel(JsonDocument):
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
    quality : dict, optional
        How far to trust it, as ``calibrate camera`` found (``coverage``, ``distortion``,
        ``held_out_rms_px``, ``warnings``); informative, not read back into the model.

    ``save(path)`` and ``load(path)`` write and read ``camera.json``
    (:class:`~calibration.schemas.JsonDocument`).
    """

    K: np.ndarray
    dist: np.ndarray
    image_size: tuple[int, int]
    rms_px: float | None = None
    views: int | None = None
    source: str | None = None
    quality: dict | None = None

    file_kind = "camera"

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
            **({"quality": self.quality} if self.quality is not None else {}),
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
        quality = doc.get("quality")
        return cls(K, np.asarray(doc["dist"], dtype=float), tuple(doc["image_size"]),
                   doc.get("rms_px"), doc.get("views"), doc.get("source"),
                   quality if isinstance(quality, dict) else None)
