"""glTF 2.0 binary (``.glb``) of a sheet's poses: the one glTF writer.

One mesh node per pose (``PREFIX_NNN``), all in place, in millimetres, double-sided
with a matte material. Used for ``motion.glb`` (the target motion) and a plan's
``target.glb`` / ``simulated.glb``.
"""
from __future__ import annotations

import numpy as np

__all__ = ["SHEET_COLOUR", "SIMULATED_COLOUR", "poses_glb"]

#: base colours (RGBA, 0..255) of the target sheet and of a simulated one
SHEET_COLOUR = (230, 220, 200, 255)
SIMULATED_COLOUR = (200, 215, 235, 255)


def poses_glb(vertices: np.ndarray, faces: np.ndarray, prefix: str,
              colour: tuple[int, int, int, int] = SHEET_COLOUR) -> bytes:
    """The bytes of a ``.glb`` with one node per pose.

    Parameters
    ----------
    vertices : (p, n, 3) float
        The mesh's vertices in each of p poses, mm.
    faces : (f, 3) int
        Triangles, counter-clockwise from +z on the flat sheet.
    prefix : str
        Node names are ``f"{prefix}_{i:03d}"``.
    colour : (4,) int
        Base colour, RGBA 0..255.
    """
    import trimesh
    from trimesh.visual.material import PBRMaterial

    scene = trimesh.Scene()
    material = PBRMaterial(baseColorFactor=list(colour), doubleSided=True, metallicFactor=0.0,
                           roughnessFactor=0.9)
    for i, V in enumerate(vertices):
        tm = trimesh.Trimesh(V, faces, process=False)
        tm.visual = trimesh.visual.TextureVisuals(material=material)
        name = f"{prefix}_{i:03d}"
        scene.add_geometry(tm, node_name=name, geom_name=name)
    return scene.export(file_type="glb")
