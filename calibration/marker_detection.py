"""Find the sheet's ArUco markers in an image, and each marker's own pose (PnP, IPPE).

:meth:`MarkerDetector.observe` finds a layout's markers (:class:`cv2.aruco.ArucoDetector`
with subpixel or AprilTag corner refinement) and, per marker, :func:`cv2.solvePnPGeneric`
with ``SOLVEPNP_IPPE_SQUARE`` gives its corners and centre in the camera frame (mm) and the
normals of its two pose solutions (a small square seen nearly head-on is ambiguous between
two tilts). The result, an :class:`Observation`, knows nothing of the plan: fitting it to
the plan's poses is :mod:`calibration.pose_fitting`.

Camera frame: x right, y down, z forward (OpenCV), mm; image corners in pixels, pixel
centres at integers.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import cv2
import numpy as np

from .aruco_dictionaries import aruco_dictionary
from .camera_model import CameraModel
from .errors import CalibrationError
from .images import gray_image
from .marker_layout import MarkerLayout

__all__ = ["CORNER_REFINEMENTS", "MarkerDetector", "Observation", "marker_square",
           "unit_normals"]

log = logging.getLogger(__name__)

#: ArUco corner refinements :class:`MarkerDetector` offers
CORNER_REFINEMENTS = ("subpix", "apriltag")


@dataclass
class Observation:
    """Markers seen in one image.

    Attributes
    ----------
    ids : ndarray, shape (k,), int
        ArUco ids of the layout's markers seen (sorted).
    corners_px : ndarray, shape (k, 4, 2)
        Their refined image corners (ArUco order), pixels.
    corners_cam : ndarray, shape (k, 4, 3)
        Their corners in the camera frame, mm.
    centres_cam : ndarray, shape (k, 3)
        Their centres in the camera frame, mm.
    reprojection_px : ndarray, shape (k,)
        RMS reprojection error of each marker's pose, pixels.
    image_size : tuple of int
        (width, height), pixels.
    unknown_ids : list of int
        Ids detected that are not in the layout (or seen twice), ignored.
    seconds : float
        Time spent detecting and estimating, s.
    normals_cam : ndarray, shape (k, 2, 3), optional
        Unit normals of each marker's two IPPE pose solutions, camera frame (None: only
        ``corners_cam`` tells the marker's plane).
    """

    ids: np.ndarray
    corners_px: np.ndarray
    corners_cam: np.ndarray
    centres_cam: np.ndarray
    reprojection_px: np.ndarray
    image_size: tuple[int, int]
    unknown_ids: list
    seconds: float = 0.0
    normals_cam: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.ids)

    def to_dict(self) -> dict:
        return {"units": {"corners_px": "px", "centres_cam": "mm, camera frame (x right, "
                          "y down, z forward)", "seconds": "s"},
                "ids": self.ids.tolist(), "corners_px": self.corners_px.round(4).tolist(),
                "centres_cam": self.centres_cam.round(4).tolist(),
                "reprojection_px": self.reprojection_px.round(5).tolist(),
                "image_size": list(self.image_size), "unknown_ids": list(self.unknown_ids),
                "seconds": self.seconds}


def unit_normals(corners: np.ndarray) -> np.ndarray:
    """Unit normals of squares given by their corners.

    Parameters
    ----------
    corners : ndarray, shape (k, 4, 3)
        ArUco corner order (TL, TR, BR, BL), mm.

    Returns
    -------
    ndarray, shape (k, 3)
        The normal on the printed side's back (-z of the marker frame, towards a camera
        that sees the printed side).
    """
    n = np.cross(corners[:, 2] - corners[:, 0], corners[:, 3] - corners[:, 1])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def marker_square(marker_mm: float) -> np.ndarray:
    """A marker's corners in its own frame (z = 0, centre at the origin), ArUco order.

    Parameters
    ----------
    marker_mm : float
        Side of the black square, mm.

    Returns
    -------
    ndarray, shape (4, 3), float64
        mm (the object points of ``SOLVEPNP_IPPE_SQUARE``).
    """
    h = marker_mm / 2
    return np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]], dtype=np.float64)


class MarkerDetector:
    """Detect a layout's markers and estimate each one's pose.

    Parameters
    ----------
    camera : CameraModel
        Intrinsics (px).
    layout : MarkerLayout
        The sheet's markers (their dictionary, side in mm and border).
    corner_refinement : {"subpix", "apriltag"}
        ArUco corner refinement: cornerSubPix (fast; corners about 0.3 px inside the
        square on rendered sheets) or AprilTag edge fitting (unbiased, about 40 times
        slower).

    Raises
    ------
    CalibrationError
        An unknown corner refinement or dictionary.
    """

    def __init__(self, camera: CameraModel, layout: MarkerLayout,
                 corner_refinement: str = "subpix"):
        self.camera, self.layout = camera, layout
        self.index = layout.index_of()
        self.square = marker_square(layout.marker_mm)
        params = cv2.aruco.DetectorParameters()
        params.markerBorderBits = int(layout.border_bits)
        if corner_refinement == "subpix":
            # cornerSubPix with a window of 0.3 of the marker's side: lowest noise measured on
            # rendered sheets (corners about 0.3 px inside the true square, std 0.06-0.17 px)
            params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
            params.cornerRefinementWinSize = 6
            params.relativeCornerRefinmentWinSize = 0.3
            params.cornerRefinementMaxIterations = 50
            params.cornerRefinementMinAccuracy = 0.01
            self.corner_offset_px = 0.0
        elif corner_refinement == "apriltag":
            # edge fitting: unbiased, 40x slower; its corners are in pixel-corner coordinates
            # (the top-left pixel spans 0..1), OpenCV's pixel centres are at integers
            params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_APRILTAG
            self.corner_offset_px = 0.5
        else:
            raise CalibrationError(f"corner_refinement must be 'subpix' or 'apriltag', not "
                                   f"{corner_refinement!r}", "tracker")
        self.corner_refinement = corner_refinement
        self.aruco = cv2.aruco.ArucoDetector(aruco_dictionary(layout.dictionary), params)

    def _detect(self, img: np.ndarray) -> tuple[dict[int, np.ndarray], list[int]]:
        """Image corners (4, 2) px of each layout marker seen once, and the ids ignored."""
        corners, ids, _ = self.aruco.detectMarkers(img)
        ids = [] if ids is None else ids.ravel().tolist()
        seen: dict[int, np.ndarray] = {}
        unknown = []
        for mid, c in zip(ids, corners):
            if mid not in self.index or mid in seen:
                unknown.append(int(mid))
                continue
            seen[mid] = np.asarray(c, dtype=np.float64).reshape(4, 2) - self.corner_offset_px
        for mid in unknown:
            seen.pop(mid, None)  # seen twice: neither can be trusted
        if unknown:
            log.info("ignored marker ids %s (not in the layout or seen twice)", unknown)
        return seen, unknown

    def observe(self, image: np.ndarray) -> Observation:
        """Detect the layout's markers and estimate each one's pose.

        Parameters
        ----------
        image : ndarray, shape (h, w) or (h, w, 3), uint8
            Size should be ``camera.image_size`` (a warning is logged otherwise).

        Returns
        -------
        Observation
        """
        t0 = time.perf_counter()
        img = gray_image(image)
        size = (img.shape[1], img.shape[0])
        if size != self.camera.image_size:
            log.warning("image is %d x %d px, the camera model is for %d x %d", *size,
                        *self.camera.image_size)
        seen, unknown = self._detect(img)
        K, dist = self.camera.K, self.camera.dist
        poses, tilts = {}, {}
        for mid in sorted(seen):
            n, rvecs, tvecs, _ = cv2.solvePnPGeneric(self.square, seen[mid], K, dist,
                                                     flags=cv2.SOLVEPNP_IPPE_SQUARE)
            if n:  # solutions come best first
                poses[mid] = (rvecs[0], tvecs[0])
                # -z of the marker frame: the normal unit_normals gives its corners
                normals = [-cv2.Rodrigues(r)[0][:, 2] for r in rvecs[:2]]
                tilts[mid] = np.array(normals + normals[:1])[:2]
            else:
                log.warning("marker %d: solvePnP found no pose; left out", mid)
        keep = sorted(poses)
        k = len(keep)
        cpx = np.zeros((k, 4, 2))
        ccam = np.zeros((k, 4, 3))
        cen = np.zeros((k, 3))
        rep = np.zeros(k)
        for j, mid in enumerate(keep):
            c = seen[mid]
            rvec, tvec = poses[mid]
            proj, _ = cv2.projectPoints(self.square, rvec, tvec, K, dist)
            rep[j] = np.sqrt(np.mean(np.sum((proj.reshape(4, 2) - c) ** 2, axis=1)))
            cpx[j] = c
            ccam[j] = self.square @ cv2.Rodrigues(rvec)[0].T + tvec.ravel()
            cen[j] = tvec.ravel()
        normals = np.array([tilts[mid] for mid in keep]).reshape(k, 2, 3)
        return Observation(np.array(keep, dtype=int), cpx, ccam, cen, rep, size,
                           sorted(set(unknown)), time.perf_counter() - t0, normals)
