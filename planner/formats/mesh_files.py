"""Mesh files of a :class:`~stringfold.planner.mesh.meshing.CreaseMesh` (``stringfold mesh``).

The format is chosen by the file's suffix: ``.ply`` and ``.obj`` (through trimesh; mm,
faces only) and ``.fold`` (FOLD 1.2 with every crease's assignment, :func:`~.fold.mesh_to_fold`).
"""
from __future__ import annotations

from pathlib import Path

from ..errors import PatternError
from .atomic import json_bytes, write_bytes_atomic
from .fold import mesh_to_fold

__all__ = ["MESH_EXPORTERS", "export_mesh", "mesh_bytes"]


def _trimesh_bytes(mesh, file_type: str) -> bytes:
    data = mesh.to_trimesh().export(file_type=file_type)
    return data if isinstance(data, bytes) else data.encode()


#: suffix -> exporter(mesh) -> bytes
MESH_EXPORTERS = {
    ".ply": lambda mesh: _trimesh_bytes(mesh, "ply"),
    ".obj": lambda mesh: _trimesh_bytes(mesh, "obj"),
    ".fold": lambda mesh: json_bytes(mesh_to_fold(mesh)),
}


def mesh_bytes(mesh, suffix: str, where: str | None = None) -> bytes:
    """The file of ``mesh`` in the format of ``suffix`` (a key of :data:`MESH_EXPORTERS`);
    ``where`` names the file in the error for an unknown suffix."""
    try:
        exporter = MESH_EXPORTERS[suffix.lower()]
    except KeyError:
        raise PatternError(f"unknown mesh format {suffix!r}; use one of "
                           + ", ".join(MESH_EXPORTERS), where) from None
    return exporter(mesh)


def export_mesh(mesh, path: str | Path) -> Path:
    """Write a mesh, the format chosen by the suffix, whole or not at all."""
    path = Path(path)
    return write_bytes_atomic(path, mesh_bytes(mesh, path.suffix, str(path)))
