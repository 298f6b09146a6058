"""OpenCV's predefined ArUco dictionaries, by name, and the cells of one marker.

Shared by the ChArUco board (:mod:`calibration.charuco_calibration`), the sheet's markers
(:mod:`calibration.marker_layout`), their detection (:mod:`calibration.marker_detection`)
and the synthetic camera.
"""
from __future__ import annotations

import cv2
import numpy as np

from .errors import CalibrationError

__all__ = ["aruco_dictionary", "marker_bits"]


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


def marker_bits(dictionary: str, marker_id: int, border_bits: int = 1) -> np.ndarray:
    """The marker's cells, row 0 at the top: True is black.

    Parameters
    ----------
    dictionary : str
        ArUco dictionary name.
    marker_id : int
        The marker's id in it.
    border_bits : int
        Width of the black border, cells.

    Returns
    -------
    ndarray, shape (b + 2 border_bits, b + 2 border_bits), bool
        ``b`` the dictionary's marker size (4 for DICT_4X4_*).
    """
    d = aruco_dictionary(dictionary)
    cells = d.markerSize + 2 * border_bits
    img = cv2.aruco.generateImageMarker(d, int(marker_id), cells, borderBits=border_bits)
    return img < 128
