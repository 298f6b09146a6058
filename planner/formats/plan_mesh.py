"""The sheet of a plan read back from its folder, made again from how it was loaded."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..errors import PatternError

__all__ = ["rebuild_plan_mesh"]


def rebuild_plan_mesh(record):
    """The CreaseMesh of a :class:`~.plan_files.PlanRecord`, re-made from its ``inputs``
    and checked against its ``plan.npz``.

    Raises
    ------
    PatternError
        When the pattern cannot be read any more or gives another mesh.
    """
    from ..mesh.meshing import mesh_pattern
    from ..patterns.loading import load_pattern

    inp = dict(record.doc["inputs"])
    spec = inp.pop("pattern")
    edge_length, min_angle = inp.pop("edge_length"), inp.pop("min_angle_deg")
    keys = ("width", "scale", "epsilon", "merge_tol", "strict", "frame")
    kw = {k: inp[k] for k in keys if inp.get(k) is not None}
    if inp.get("import_limits"):  # imported with other limits (those left out: the defaults)
        from ..patterns.limits import DEFAULT_LIMITS

        try:
            kw["limits"] = replace(DEFAULT_LIMITS, **inp["import_limits"])
        except TypeError as exc:  # an unknown limit name
            raise PatternError(f"field inputs/import_limits: {exc}", spec) from None
    pattern = load_pattern(spec, **kw)
    mesh = mesh_pattern(pattern, edge_length, min_angle)
    if inp.get("remesh"):  # a --remesh plan: the remeshed sheet, from its record
        from ..mesh.adaptive import remesh_from_record

        mesh = remesh_from_record(pattern, mesh, inp["remesh"])
    z = record.arrays
    same = (mesh.faces.shape == z["faces"].shape and np.array_equal(mesh.faces, z["faces"])
            and np.allclose(mesh.vertices, z["rest_vertices"], atol=1e-6))
    if not same:
        raise PatternError("the pattern no longer gives the plan's mesh (was the file changed "
                           "since the plan was made?)", spec)
    return mesh
