"""glTF 2.0 binary (``.glb``) of a sheet's poses: the one glTF writer.

Two layouts, both in **metres** (glTF's unit; stringfold computes in millimetres and
divides by 1000 here) and both written without third-party code:

- :func:`motion_glb` (the default of every ``.glb`` stringfold writes: ``motion.glb``, a
  plan's ``target.glb`` and ``simulated.glb``, a rehearsal): **one mesh** whose base shape
  is the first pose and whose **morph targets** are the other poses (a target holds the
  pose's displacement from the first, m), and **one animation** that plays the poses in
  order: at keyframe ``k`` the weight of target ``k`` is 1 and every other weight 0, with
  linear interpolation, so between two keyframes the sheet moves linearly from one pose to
  the next. Keyframe times are in seconds: the schedule's seconds for a simulated or
  rehearsed motion, fold progress times a duration for a target motion
  (:func:`progress_times`). A viewer (three.js, Babylon.js, Blender, the Khronos sample
  viewer) shows one sheet and plays the fold.
- :func:`poses_glb` (static, an option): one mesh and one node per pose, all in place and
  not animated.

Common to both: the mesh has positions and triangle indices, no normals (the glTF spec
makes viewers shade such a mesh flat, computed from the morphed positions, which is what
folded paper with sharp creases looks like), a double-sided matte material; the root node
rotates stringfold's frame (x right and y up on the flat sheet, z out of its printed side)
into glTF's y-up convention, so the flat sheet lies on the viewer's floor, printed side
up: glTF ``(x, y, z) = (x, z, -y)`` of stringfold's. Names and ``extras`` say what each
keyframe is (``stringfold:t``, fold progress per keyframe, and ``stringfold:time_s``).
"""
from __future__ import annotations

import json
import logging
import math
import struct

import numpy as np

__all__ = ["SHEET_COLOUR", "SIMULATED_COLOUR", "REHEARSAL_COLOUR", "MM_TO_M",
           "PROGRESS_SECONDS", "Z_UP_TO_Y_UP", "keyframe_rows", "motion_glb", "poses_glb",
           "progress_times", "rehearsal_glb"]

logger = logging.getLogger(__name__)

#: base colours (sRGB, RGBA 0..255) of the target sheet, a simulated one and a rehearsed one
SHEET_COLOUR = (230, 220, 200, 255)
SIMULATED_COLOUR = (200, 215, 235, 255)
REHEARSAL_COLOUR = (200, 230, 200, 255)

#: metres per millimetre: glTF's unit is the metre
MM_TO_M = 1e-3

#: seconds of animation for a whole target motion (fold progress 0 .. 1) without a schedule
PROGRESS_SECONDS = 10.0

#: the root node's rotation (quaternion x, y, z, w): -90 degrees about x, stringfold's
#: z-up frame to glTF's y-up one
Z_UP_TO_Y_UP = (-math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5))

_FLOAT, _UINT16, _UINT32 = 5126, 5123, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_TRIANGLES = 4


def progress_times(t: np.ndarray, duration_s: float = PROGRESS_SECONDS) -> np.ndarray:
    """Keyframe times of a motion known by fold progress only.

    Parameters
    ----------
    t : (p,) float
        Fold progress of each pose, 0 (flat) .. 1 (the last target pose).
    duration_s : float
        Seconds the whole progress 0 .. 1 takes (e.g. the plan's schedule duration).

    Returns
    -------
    (p,) float
        ``t * duration_s`` (s).
    """
    if not duration_s > 0:
        raise ValueError(f"duration_s must be positive, got {duration_s}")
    return np.asarray(t, dtype=float) * float(duration_s)


def _linear(colour) -> list[float]:
    """sRGB 0..255 to glTF's linear ``baseColorFactor`` (alpha stays linear)."""
    c = np.asarray(colour, dtype=float) / 255.0
    rgb = np.where(c[:3] <= 0.04045, c[:3] / 12.92, ((c[:3] + 0.055) / 1.055) ** 2.4)
    return [round(float(x), 6) for x in rgb] + [round(float(c[3]), 6)]


class _Builder:
    """Accumulates the binary chunk and the JSON of one glTF asset."""

    def __init__(self, generator: str, extras: dict | None):
        self.bin = bytearray()
        self.doc: dict = {"asset": {"version": "2.0", "generator": generator},
                          "accessors": [], "bufferViews": []}
        if extras:
            self.doc["asset"]["extras"] = extras

    def view(self, data: bytes, target: int | None = None) -> int:
        while len(self.bin) % 4:
            self.bin.append(0)
        view = {"buffer": 0, "byteOffset": len(self.bin), "byteLength": len(data)}
        if target is not None:
            view["target"] = target
        self.bin.extend(data)
        self.doc["bufferViews"].append(view)
        return len(self.doc["bufferViews"]) - 1

    def floats(self, a: np.ndarray, kind: str, target: int | None = None,
               bounds: bool = False) -> int:
        """An accessor of float32 ``a`` ((k,) SCALAR or (k, 3) VEC3), min/max if ``bounds``."""
        a = np.ascontiguousarray(a, dtype="<f4")
        acc = {"bufferView": self.view(a.tobytes(), target), "componentType": _FLOAT,
               "count": int(a.shape[0]), "type": kind}
        if bounds:
            flat = a.reshape(a.shape[0], -1)
            acc["min"] = [float(x) for x in flat.min(axis=0)]
            acc["max"] = [float(x) for x in flat.max(axis=0)]
        self.doc["accessors"].append(acc)
        return len(self.doc["accessors"]) - 1

    def indices(self, faces: np.ndarray, n_vertices: int) -> int:
        dtype, ctype = ("<u2", _UINT16) if n_vertices <= 65535 else ("<u4", _UINT32)
        flat = np.ascontiguousarray(faces, dtype=dtype).ravel()
        self.doc["accessors"].append({
            "bufferView": self.view(flat.tobytes(), _ELEMENT_ARRAY_BUFFER),
            "componentType": ctype, "count": int(flat.size), "type": "SCALAR",
            "min": [int(flat.min())], "max": [int(flat.max())]})
        return len(self.doc["accessors"]) - 1

    def material(self, name: str, colour) -> int:
        self.doc.setdefault("materials", []).append({
            "name": name, "doubleSided": True,
            "pbrMetallicRoughness": {"baseColorFactor": _linear(colour), "metallicFactor": 0.0,
                                     "roughnessFactor": 0.9}})
        return len(self.doc["materials"]) - 1

    def glb(self) -> bytes:
        while len(self.bin) % 4:
            self.bin.append(0)
        self.doc["buffers"] = [{"byteLength": len(self.bin)}]
        js = json.dumps(self.doc, separators=(",", ":"), allow_nan=False).encode()
        js += b" " * (-len(js) % 4)
        total = 12 + 8 + len(js) + 8 + len(self.bin)
        return b"".join([struct.pack("<4sII", b"glTF", 2, total),
                         struct.pack("<I4s", len(js), b"JSON"), js,
                         struct.pack("<I4s", len(self.bin), b"BIN\x00"), bytes(self.bin)])


def _generator() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return f"stringfold {version('stringfold')}"
    except PackageNotFoundError:  # a source tree
        return "stringfold"


def _checked(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    V = np.asarray(vertices, dtype=float)
    F = np.asarray(faces)
    if V.ndim != 3 or V.shape[2] != 3 or len(V) == 0:
        raise ValueError(f"vertices must be (p, n, 3) with p >= 1, got {V.shape}")
    if F.ndim != 2 or F.shape[1] != 3 or len(F) == 0:
        raise ValueError(f"faces must be (f, 3), got {F.shape}")
    if F.min() < 0 or F.max() >= V.shape[1]:
        raise ValueError("faces index vertices that do not exist")
    if not np.all(np.isfinite(V)):
        raise ValueError("vertices hold NaN or infinite coordinates")
    return V, F


def motion_glb(vertices: np.ndarray, faces: np.ndarray, times_s: np.ndarray, name: str,
               colour: tuple[int, int, int, int] = SHEET_COLOUR, *,
               t: np.ndarray | None = None, extras: dict | None = None) -> bytes:
    """The bytes of a ``.glb`` of a motion: one mesh, morph targets, one animation.

    Parameters
    ----------
    vertices : (p, n, 3) float
        The mesh's vertices in each of p poses, mm (written in metres).
    faces : (f, 3) int
        Triangles, counter-clockwise from +z on the flat sheet.
    times_s : (p,) float
        Keyframe time of each pose, s, strictly increasing (the schedule's seconds, or
        :func:`progress_times` of the fold progress).
    name : str
        Name of the node, mesh and animation (``target``, ``simulated``, ``rehearsal``);
        morph target ``k`` is ``f"{name}_{k:03d}"`` for pose ``k`` (1 .. p-1; pose 0 is
        the base shape), listed in the mesh's ``extras.targetNames``.
    colour : (4,) int
        Base colour, sRGB RGBA 0..255.
    t : (p,) float, optional
        Fold progress of each pose, kept in the animation's ``extras`` (``stringfold:t``).
    extras : dict, optional
        More JSON-ready facts for ``asset.extras`` (e.g. ``{"stringfold:source": ...}``).

    Returns
    -------
    bytes
        A GLB file (glTF 2.0). With a single pose, the mesh only (no targets, no
        animation).

    Raises
    ------
    ValueError
        Shapes that do not match, non-finite coordinates, or times that do not increase.
    """
    V, F = _checked(vertices, faces)
    p = len(V)
    times = np.asarray(times_s, dtype=float)
    if times.shape != (p,):
        raise ValueError(f"times_s must be ({p},), one per pose, got {times.shape}")
    if not np.all(np.isfinite(times)) or (p > 1 and np.any(np.diff(times) <= 0)):
        raise ValueError("keyframe times must be finite and strictly increasing (s)")
    if t is not None and np.shape(t) != (p,):
        raise ValueError(f"t must be ({p},), one per pose, got {np.shape(t)}")
    # float32 in metres; morph deltas from the float32 base so the sum is exact per pose
    pos = (V * MM_TO_M).astype("<f4")
    b = _Builder(_generator(), {"stringfold:units": "m", "stringfold:layout": "morph-animation",
                                **(extras or {})})
    base = b.floats(pos[0], "VEC3", _ARRAY_BUFFER, bounds=True)
    targets = [{"POSITION": b.floats(pos[k] - pos[0], "VEC3", _ARRAY_BUFFER, bounds=True)}
               for k in range(1, p)]
    primitive = {"attributes": {"POSITION": base}, "indices": b.indices(F, V.shape[1]),
                 "material": b.material(f"{name} sheet", colour), "mode": _TRIANGLES}
    mesh = {"name": name, "primitives": [primitive]}
    if targets:
        primitive["targets"] = targets
        mesh["weights"] = [0.0] * len(targets)
        mesh["extras"] = {"targetNames": [f"{name}_{k:03d}" for k in range(1, p)]}
    b.doc["meshes"] = [mesh]
    b.doc["nodes"] = [{"name": name, "mesh": 0, "rotation": list(Z_UP_TO_Y_UP)}]
    b.doc["scenes"] = [{"name": name, "nodes": [0]}]
    b.doc["scene"] = 0
    if targets:
        # keyframe k: weight of target k (pose k) is 1, the others 0; pose 0 all zeros
        weights = np.zeros((p, p - 1), dtype="<f4")
        weights[np.arange(1, p), np.arange(p - 1)] = 1.0
        anim_extras = {"stringfold:time_s": np.round(times, 6).tolist()}
        if t is not None:
            anim_extras["stringfold:t"] = np.round(np.asarray(t, dtype=float), 6).tolist()
        b.doc["animations"] = [{
            "name": f"{name} fold",
            "samplers": [{"input": b.floats(times, "SCALAR", bounds=True),
                          "output": b.floats(weights.ravel(), "SCALAR"),
                          "interpolation": "LINEAR"}],
            "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}],
            "extras": anim_extras}]
    data = b.glb()
    logger.debug("%s.glb: %d poses, %d vertices, %d bytes", name, p, V.shape[1], len(data))
    return data


def poses_glb(vertices: np.ndarray, faces: np.ndarray, prefix: str,
              colour: tuple[int, int, int, int] = SHEET_COLOUR, *,
              extras: dict | None = None) -> bytes:
    """The bytes of a static ``.glb`` with one mesh and one node per pose, all in place.

    Parameters
    ----------
    vertices : (p, n, 3) float
        The mesh's vertices in each of p poses, mm (written in metres).
    faces : (f, 3) int
        Triangles, counter-clockwise from +z on the flat sheet.
    prefix : str
        Node and mesh names are ``f"{prefix}_{i:03d}"``; the root node is ``prefix``.
    colour : (4,) int
        Base colour, sRGB RGBA 0..255.
    extras : dict, optional
        More JSON-ready facts for ``asset.extras``.
    """
    V, F = _checked(vertices, faces)
    pos = (V * MM_TO_M).astype("<f4")
    b = _Builder(_generator(), {"stringfold:units": "m", "stringfold:layout": "static-poses",
                                **(extras or {})})
    idx = b.indices(F, V.shape[1])
    mat = b.material(f"{prefix} sheet", colour)
    b.doc["meshes"] = [{"name": f"{prefix}_{i:03d}", "primitives": [{
        "attributes": {"POSITION": b.floats(P, "VEC3", _ARRAY_BUFFER, bounds=True)},
        "indices": idx, "material": mat, "mode": _TRIANGLES}]} for i, P in enumerate(pos)]
    b.doc["nodes"] = [{"name": prefix, "rotation": list(Z_UP_TO_Y_UP),
                       "children": list(range(1, len(pos) + 1))}]
    b.doc["nodes"] += [{"name": f"{prefix}_{i:03d}", "mesh": i} for i in range(len(pos))]
    b.doc["scenes"] = [{"name": prefix, "nodes": [0]}]
    b.doc["scene"] = 0
    return b.glb()


def keyframe_rows(times_s: np.ndarray, max_keyframes: int) -> np.ndarray:
    """Which of many recorded rows to keep as keyframes: at most ``max_keyframes``, spread
    evenly in time, the first and the last always, every kept time later than the one
    before.

    Parameters
    ----------
    times_s : (k,) float
        When each row was recorded, s (never decreasing).
    max_keyframes : int
        At least 2.

    Returns
    -------
    (m,) int
        Row indices, increasing, with strictly increasing times.
    """
    T = np.asarray(times_s, dtype=float)
    if max_keyframes < 2:
        raise ValueError("max_keyframes must be at least 2")
    if not np.all(np.isfinite(T)) or np.any(np.diff(T) < 0):
        raise ValueError("recorded times must be finite and never decrease (s)")
    if len(T) == 0:
        return np.zeros(0, dtype=int)
    # the last row of every run of equal times (the latest state at that instant)
    last = np.flatnonzero(np.r_[np.diff(T) > 0, True])
    if len(last) <= max_keyframes:
        return last
    goals = np.linspace(T[last[0]], T[last[-1]], max_keyframes)
    pick = np.unique(last[np.clip(np.searchsorted(T[last], goals), 0, len(last) - 1)])
    return np.unique(np.r_[last[0], pick, last[-1]])


def rehearsal_glb(times_s: np.ndarray, vertices: np.ndarray, faces: np.ndarray, *,
                  max_keyframes: int = 120, extras: dict | None = None) -> bytes:
    """``rehearsal.glb``: a rehearsed (or tracked) sheet as one animated mesh, in metres.

    The sheet's vertices as recorded during a run (e.g. every few control cycles of the
    emulated rig), at most ``max_keyframes`` of them kept (:func:`keyframe_rows`; viewers
    handle tens to a few hundred morph targets), keyframed at the run's seconds.

    Parameters
    ----------
    times_s : (k,) float
        Schedule time of each recorded sheet, s (never decreasing).
    vertices : (k, n, 3) float
        The sheet at those times, mm.
    faces : (f, 3) int
        Triangles, counter-clockwise from +z on the flat sheet.
    max_keyframes : int
        Most poses written.
    extras : dict, optional
        More facts for ``asset.extras``.
    """
    T = np.asarray(times_s, dtype=float)
    V = np.asarray(vertices, dtype=float)
    if len(T) != len(V):
        raise ValueError(f"{len(T)} times for {len(V)} recorded sheets")
    rows = keyframe_rows(T, max_keyframes)
    logger.debug("rehearsal.glb: %d of %d recorded sheets as keyframes", len(rows), len(T))
    return motion_glb(V[rows], faces, T[rows], "rehearsal", REHEARSAL_COLOUR,
                      extras={"stringfold:motion": "rehearsal",
                              "stringfold:keyframes": "the run's schedule seconds",
                              "stringfold:recorded": int(len(T)), **(extras or {})})
