"""The formats ``stringfold export --format`` knows and the plan files each writes (a
table without imports, so registering the command costs nothing; the writers are in
:mod:`.plan_folder`)."""
from __future__ import annotations

__all__ = ["EXPORT_FORMATS"]

#: ``stringfold export --format`` -> files it writes
EXPORT_FORMATS = {"csv": ["schedule.csv"], "json": ["plan.json"], "fold": ["plan.fold"],
                  "glb": ["target.glb", "simulated.glb"], "html": ["report.html"],
                  "glb-poses": ["target_poses.glb", "simulated_poses.glb"]}
