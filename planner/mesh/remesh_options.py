"""The ``--remesh`` options of ``stringfold fold`` and ``stringfold plan`` (adaptive
remeshing, :mod:`.remesh` and :mod:`.adaptive`)."""
from __future__ import annotations

import argparse

from .remesh_settings import RemeshSettings

__all__ = ["add_remesh_arguments", "remesh_settings_from_args"]


def add_remesh_arguments(p: argparse.ArgumentParser, pilot: bool = False) -> None:
    """``--remesh`` and its sizing options (``fold`` and ``plan``); with ``pilot`` also
    ``--remesh-pilot DIR`` (reuse a uniform motion)."""
    d = RemeshSettings()
    g = p.add_argument_group(
        "adaptive remeshing",
        "--remesh folds the uniform mesh of --edge-length first (the pilot), sizes the "
        "sheet's edges from the curvature of its folded pose (short where the sheet "
        "curves, long on flat panels) and near the folding creases, meshes the flat sheet "
        "again with every crease kept as edges, and computes the motion on that mesh with "
        "the pilot's absolute prism height (the same sheet). Costs the pilot motion "
        "(--time-limit applies to each motion). The "
        "mesh is isotropic (each triangle sized for the larger principal curvature) unless "
        "--remesh-anisotropic. Writes DIR/remesh.json (faces before and after, the edge "
        "lengths in mm, the field).")
    g.add_argument("--remesh", action="store_true",
                   help="remesh adaptively from the pilot motion's folded pose")
    g.add_argument("--remesh-angle", type=float, default=d.angle_deg, metavar="DEG",
                   help="largest turn of the surface normal along one edge: edge length = "
                        "angle / curvature (default %(default)s)")
    g.add_argument("--remesh-faces", type=int, metavar="N",
                   help="face budget instead of --remesh-angle: the angle that gives about N "
                        "faces")
    g.add_argument("--remesh-crease-edge", type=float, metavar="MM",
                   help="edge length at the mountain and valley creases, graded away from "
                        "them (default half of --edge-length; 0: from curvature only)")
    g.add_argument("--remesh-min-edge", type=float, metavar="MM",
                   help="shortest edge (default half of --edge-length)")
    g.add_argument("--remesh-max-edge", type=float, metavar="MM",
                   help="longest edge, on flat panels (default --edge-length: nothing coarser "
                        "than the uniform mesh; longer lets flat panels coarsen)")
    g.add_argument("--remesh-anisotropic", action="store_true",
                   help="stretch triangles along the rulings (metric splits and flips after "
                        "Triangle; the --min-angle bound no longer holds)")
    if pilot:
        g.add_argument("--remesh-pilot", metavar="DIR",
                       help="size from the motion of 'stringfold fold ... -o DIR' (the same "
                            "pattern and meshing options, no --remesh) instead of folding the "
                            "uniform mesh again")


def remesh_settings_from_args(args):
    """The RemeshSettings of ``--remesh`` (checked), or None without it."""
    if not getattr(args, "remesh", False):
        return None
    r = RemeshSettings(min_edge=args.remesh_min_edge, max_edge=args.remesh_max_edge,
                       angle_deg=args.remesh_angle, faces=args.remesh_faces,
                       crease_edge=args.remesh_crease_edge,
                       anisotropic=args.remesh_anisotropic)
    r.check(args.pattern)
    return r
