"""Camera images from files, and as the grayscale uint8 arrays OpenCV's detectors take."""
from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import cv2
import numpy as np

from .errors import CalibrationError

__all__ = ["gray_image", "load_images"]


def load_images(paths: Iterable[str | Path]) -> list[np.ndarray]:
    """Read images as grayscale uint8 arrays.

    Parameters
    ----------
    paths : iterable of str or Path
        Image files (any format OpenCV reads).

    Returns
    -------
    list of ndarray, each (h, w) uint8
        Pixels.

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


def gray_image(image: np.ndarray) -> np.ndarray:
    """``image`` as grayscale uint8.

    Parameters
    ----------
    image : ndarray, shape (h, w) or (h, w, 3)
        Pixels; three channels are taken as BGR; values outside 0..255 are clipped.

    Returns
    -------
    ndarray, shape (h, w), uint8
    """
    image = np.asarray(image)
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if image.dtype != np.uint8:
        image = np.clip(image, 0, 255).astype(np.uint8)
    return image
