"""Synthetic camera images of a posed sheet with its markers, and of a ChArUco board.

For tests and dry runs of the tracker without a camera. Millimetres for every 3D point,
pixels in the image; a camera pose is ``(R, t)`` with ``x_cam = R @ x_world + t`` (OpenCV:
x right, y down, z forward).

How an image is made: the scene is drawn with the pinhole part of the camera (``K``) at
``supersample`` times the resolution, averaged down (``cv2.INTER_AREA``), then the lens
distortion of the camera is applied by :func:`cv2.remap` through the exact inverse map
(:func:`cv2.undistortPoints` of every pixel), and optional blur and seeded Gaussian noise
are added.

Sheet: its triangles are drawn far to near (painter's order) in a light grey shaded by
how squarely they face the camera, over a dark background. Each marker's texture
(:func:`cv2.aruco.generateImageMarker`) is warped by :func:`cv2.warpPerspective` with the
homography of its four projected 3D corners (which follow its face's plane) and kept only
where the visible surface at that pixel is the marker's plane (a depth test), and only if
its printed side faces the camera.
"""
from __future__ import annotations

import logging

import cv2
import numpy as np

from .aruco_dictionaries import aruco_dictionary
from .camera_model import CameraModel
from .marker_layout import MarkerLayout, marker_points

__all__ = [
    "apply_distortion",
    "finish_image",
    "look_at",
    "marker_image_corners",
    "paint_over_markers",
    "render_board",
    "render_sheet",
]

log = logging.getLogger(__name__)

_DIST_MAPS: dict = {}


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = (0.0, 1.0, 0.0)
            ) -> tuple[np.ndarray, np.ndarray]:
    """Camera pose looking from ``eye`` at ``target``, image up towards ``up``.

    Parameters
    ----------
    eye, target : array_like, shape (3,)
        Camera centre and the point at the image centre, mm.
    up : array_like, shape (3,)
        World direction that appears upwards in the image.

    Returns
    -------
    R : ndarray, shape (3, 3)
        World-to-camera rotation (rows: camera x, y, z axes in the world).
    t : ndarray, shape (3,)
        World-to-camera translation, mm.
    """
    eye = np.asarray(eye, dtype=float)
    z = np.asarray(target, dtype=float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, dtype=float))
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at: up is parallel to the viewing direction")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ eye


def _ss_matrix(K: np.ndarray, ss: int) -> np.ndarray:
    # pixel centre i of the original image is at ss * i + (ss - 1) / 2 in the supersampled one
    S = np.array([[ss, 0, (ss - 1) / 2], [0, ss, (ss - 1) / 2], [0, 0, 1.0]])
    return S @ K


def apply_distortion(image: np.ndarray, camera: CameraModel) -> np.ndarray:
    """Distort a pinhole image (made with ``camera.K``) by ``camera.dist``.

    Parameters
    ----------
    image : ndarray, shape (h, w), float or uint8
        The undistorted image, same size as ``camera.image_size``.

    Returns
    -------
    ndarray, shape (h, w)
        The image the real lens would give (pixel p shows the scene seen along the ray
        through ``undistortPoints(p)``).
    """
    if not np.any(camera.dist):
        return image
    w, h = camera.image_size
    key = (w, h, camera.K.tobytes(), camera.dist.tobytes())
    maps = _DIST_MAPS.get(key)
    if maps is None:
        gx, gy = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        pts = np.stack([gx.ravel(), gy.ravel()], axis=1).reshape(-1, 1, 2)
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10)
        und = cv2.undistortPoints(pts, camera.K, camera.dist, P=camera.K, criteria=crit)
        und = und.reshape(h, w, 2).astype(np.float32)
        maps = (und[..., 0].copy(), und[..., 1].copy())
        if len(_DIST_MAPS) > 8:
            _DIST_MAPS.clear()
        _DIST_MAPS[key] = maps
    return cv2.remap(image, maps[0], maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def finish_image(image: np.ndarray, camera: CameraModel, supersample: int = 1,
                 noise_sigma: float = 0.0, blur_sigma: float = 0.0,
                 seed: int | None = 0) -> np.ndarray:
    """Average a supersampled float image down, distort, blur, add noise; uint8 out.

    Parameters
    ----------
    image : ndarray, shape (h * s, w * s), float, grey levels 0..255
    noise_sigma : float
        Gaussian pixel noise, grey levels (seeded by ``seed``).
    blur_sigma : float
        Gaussian blur, pixels.
    """
    w, h = camera.image_size
    img = image.astype(np.float32)
    if supersample > 1:
        img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
    img = apply_distortion(img, camera)
    if blur_sigma > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_sigma)
    if noise_sigma > 0:
        rng = np.random.default_rng(seed)
        img = img + rng.normal(0.0, noise_sigma, img.shape).astype(np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def render_board(board: cv2.aruco.CharucoBoard, camera: CameraModel, R: np.ndarray,
                 t: np.ndarray, background: float = 90.0, supersample: int = 2,
                 noise_sigma: float = 0.0, blur_sigma: float = 0.0,
                 seed: int | None = 0, texture_px_per_mm: float = 8.0) -> np.ndarray:
    """Image of a ChArUco board (its mm frame as the world: board plane z = 0).

    Parameters
    ----------
    board : cv2.aruco.CharucoBoard
        Lengths in mm; board point (x, y, 0) with x along the squares, y down the rows,
        origin at the board's top-left corner (OpenCV's convention).
    camera : CameraModel
    R, t : ndarray, shapes (3, 3), (3,)
        Board-to-camera pose, mm.
    texture_px_per_mm : float
        Resolution of the board texture that is warped.

    Returns
    -------
    ndarray, shape (h, w), uint8
    """
    sx, sy = board.getChessboardSize()
    sq = board.getSquareLength()
    tw, th = round(sx * sq * texture_px_per_mm), round(sy * sq * texture_px_per_mm)
    tex = board.generateImage((tw, th), marginSize=0, borderBits=1).astype(np.float32)
    # texture pixel centre (c, r) is the board point ((c + 0.5) / ppm, (r + 0.5) / ppm)
    A = np.array([[1 / texture_px_per_mm, 0, 0.5 / texture_px_per_mm],
                  [0, 1 / texture_px_per_mm, 0.5 / texture_px_per_mm], [0, 0, 1.0]])
    R = np.asarray(R, dtype=float)
    Kss = _ss_matrix(camera.K, supersample)
    H = Kss @ np.column_stack([R[:, 0], R[:, 1], np.asarray(t, dtype=float)]) @ A
    w, h = camera.image_size
    size = (w * supersample, h * supersample)
    img = cv2.warpPerspective(tex, H, size, flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=-1.0)
    img[img < 0] = background
    return finish_image(img, camera, supersample, noise_sigma, blur_sigma, seed)


def marker_image_corners(vertices: np.ndarray, faces: np.ndarray, layout: MarkerLayout,
                         camera: CameraModel, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Where each marker's corners appear in the image (with distortion).

    Returns
    -------
    ndarray, shape (m, 4, 2)
        Pixels, ArUco corner order.
    """
    _, corners = marker_points(vertices, faces, layout)
    return camera.project(corners.reshape(-1, 3), R, t).reshape(-1, 4, 2)


def paint_over_markers(image: np.ndarray, corners_px: np.ndarray, value: int = 200,
                       grow_px: float = 3.0) -> np.ndarray:
    """Paint markers over (as if covered), for tests of hidden markers.

    Parameters
    ----------
    image : ndarray, shape (h, w), uint8
    corners_px : ndarray, shape (k, 4, 2)
        Image corners of the markers to hide (see :func:`marker_image_corners`).
    value : int
        Grey level to paint with.
    grow_px : float
        Grow each quadrilateral about its centre by this many pixels.

    Returns
    -------
    ndarray, shape (h, w), uint8
        A copy.
    """
    out = image.copy()
    for q in np.asarray(corners_px, dtype=float):
        c = q.mean(0)
        d = q - c
        q2 = c + d * (1 + grow_px / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9))
        cv2.fillConvexPoly(out, np.rint(q2 * 16).astype(np.int32), int(value), cv2.LINE_8, 4)
    return out


def render_sheet(vertices: np.ndarray, faces: np.ndarray, layout: MarkerLayout,
                 camera: CameraModel, R: np.ndarray, t: np.ndarray,
                 background: float = 60.0, sheet: float = 225.0, ink: float = 20.0,
                 supersample: int = 2, noise_sigma: float = 0.0, blur_sigma: float = 0.0,
                 seed: int | None = 0, marker_px: int = 96,
                 depth_tol_mm: float = 2.0) -> np.ndarray:
    """Grayscale image of a posed sheet with its markers.

    Parameters
    ----------
    vertices : ndarray, shape (n, 3)
        The pose, mm (world frame).
    faces : ndarray, shape (f, 3)
        Triangles, counter-clockwise seen from +z on the flat sheet (the printed side).
    layout : MarkerLayout
        Markers printed on the +z side.
    camera : CameraModel
    R, t : ndarray, shapes (3, 3), (3,)
        World-to-camera pose, mm.
    background, sheet, ink : float
        Grey levels of the background, of paper facing the camera squarely, of the
        markers' black cells.
    supersample : int
        Render at this many times the resolution, then average down.
    noise_sigma, blur_sigma : float
        Gaussian noise (grey levels, seeded by ``seed``) and blur (pixels).
    marker_px : int
        Side of the marker texture that is warped.
    depth_tol_mm : float
        A marker pixel shows where the visible surface lies within this depth of the
        marker's plane.

    Returns
    -------
    ndarray, shape (h, w), uint8
    """
    V = np.asarray(vertices, dtype=float)
    F = np.asarray(faces, dtype=int)
    R = np.asarray(R, dtype=float)
    t = np.asarray(t, dtype=float).reshape(3)
    w, h = camera.image_size
    ss = int(supersample)
    W, Hh = w * ss, h * ss
    Kss = _ss_matrix(camera.K, ss)
    Kinv = np.linalg.inv(Kss)
    Vc = V @ R.T + t
    if (Vc[:, 2] <= 1.0).any():
        raise ValueError("render_sheet: part of the sheet is behind the camera")
    proj = Vc @ Kss.T
    uv = proj[:, :2] / proj[:, 2:3]
    # face planes in the camera frame: n . X = d
    a, b, c = Vc[F[:, 0]], Vc[F[:, 1]], Vc[F[:, 2]]
    n = np.cross(b - a, c - a)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    d = np.einsum("ij,ij->i", n, a)
    centroid = (a + b + c) / 3
    facing = np.abs(np.einsum("ij,ij->i", n, centroid / np.linalg.norm(centroid, axis=1,
                                                                         keepdims=True)))
    shade = sheet * (0.7 + 0.3 * facing)
    face_id = np.full((Hh, W), -1, dtype=np.int32)
    for fi in np.argsort(-centroid[:, 2], kind="stable"):
        pts = np.rint(uv[F[fi]] * 16).astype(np.int32)
        cv2.fillConvexPoly(face_id, pts, int(fi), cv2.LINE_8, 4)
    vis = face_id >= 0
    img = np.full((Hh, W), float(background), dtype=np.float32)
    img[vis] = shade[face_id[vis]]

    dct = aruco_dictionary(layout.dictionary)
    _, corners3 = marker_points(V, F, layout)
    cam_c = -R.T @ t
    s = float(marker_px)
    src = np.array([[-0.5, -0.5], [s - 0.5, -0.5], [s - 0.5, s - 0.5], [-0.5, s - 0.5]],
                   dtype=np.float32)
    for k, mid in enumerate(layout.ids):
        q = corners3[k]
        normal = np.cross(q[3] - q[0], q[1] - q[0])  # printed side (+z on the flat sheet)
        if np.dot(normal, cam_c - q.mean(0)) <= 0:
            continue
        qc = q @ R.T + t
        qp = qc @ Kss.T
        quv = qp[:, :2] / qp[:, 2:3]
        x0, y0 = np.floor(quv.min(0)).astype(int) - 2
        x1, y1 = np.ceil(quv.max(0)).astype(int) + 2
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, W), min(y1, Hh)
        if x1 <= x0 or y1 <= y0:
            continue
        tex = cv2.aruco.generateImageMarker(dct, int(mid), marker_px,
                                            borderBits=layout.border_bits)
        tex = tex.astype(np.float32) / 255.0
        Hm = cv2.getPerspectiveTransform(src, (quv - [x0, y0]).astype(np.float32))
        size = (x1 - x0, y1 - y0)
        warped = cv2.warpPerspective(tex, Hm, size, flags=cv2.INTER_LINEAR,
                                     borderMode=cv2.BORDER_CONSTANT, borderValue=1.0)
        # depth test: the marker's plane against the visible face's plane along each ray
        gx, gy = np.meshgrid(np.arange(x0, x1, dtype=float), np.arange(y0, y1, dtype=float))
        rays = np.stack([gx, gy, np.ones_like(gx)], axis=-1) @ Kinv.T
        mn = np.cross(qc[1] - qc[0], qc[3] - qc[0])
        mn /= np.linalg.norm(mn)
        md = float(mn @ qc[0])
        with np.errstate(divide="ignore", invalid="ignore"):
            z_marker = md / (rays @ mn)
            fid = face_id[y0:y1, x0:x1]
            fn = n[np.maximum(fid, 0)]
            z_face = d[np.maximum(fid, 0)] / np.einsum("ijk,ijk->ij", rays, fn)
        shown = (fid >= 0) & (np.abs(z_face - z_marker) <= depth_tol_mm)
        # outside the marker the warp is white (1): the paper stays as it is
        roi = img[y0:y1, x0:x1]
        printed = (ink / sheet + (1 - ink / sheet) * warped) * roi
        img[y0:y1, x0:x1] = np.where(shown, printed, roi)
    return finish_image(img, camera, ss, noise_sigma, blur_sigma, seed)
