"""stringfold's planner: crease patterns, meshes, folding motions and string plans.

Pure geometry and numerics: imports none of ``stringfold.rig``, ``stringfold.firmware_sim``
or ``stringfold.calibration``. Lengths are millimetres and angles radians throughout.

The subpackages follow the paper's pipeline, and :mod:`.formats` holds every file::

    patterns/  crease patterns: model, SVG and FOLD import, built-ins, noding
    mesh/      crease-conforming triangle meshes
    sim/       the PriMo prism model, contact, the energy terms, the solver
    motion/    the target folding motion
    strings/   actuation points, candidates, modes, sparse selection, symmetry
    plan/      loops, string-driven simulation, validation, schedules, the pipeline
    formats/   FOLD, glTF, plan JSON/NPZ, CSV, SVG, the report; the atomic writer
    commands/  the planner's CLI commands

The public API is the names below, imported from ``stringfold.planner``; the other packages
use only these. They are loaded on first use (module ``__getattr__``), so importing the
package costs nothing but the error classes.
"""
from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from .errors import (EXIT_BAD_INPUT, EXIT_ERROR, EXIT_FAULT, EXIT_INTERRUPTED, EXIT_OK,
                     EXIT_VERDICT, InputError, PatternError, StringfoldError)

# public name -> module (relative to this package) that defines it
_API: dict[str, str] = {
    # patterns
    "Assignment": ".patterns.model", "Crease": ".patterns.model",
    "CreasePattern": ".patterns.model", "SourceRef": ".patterns.model",
    "load_pattern": ".patterns.loading", "save_pattern_fold": ".patterns.loading",
    # mesh
    "CreaseMesh": ".mesh.meshing", "mesh_pattern": ".mesh.meshing",
    # motion
    "FoldSettings": ".motion.folding", "FoldingMotion": ".motion.folding",
    "fold_motion": ".motion.folding",
    # strings
    "StringOptions": ".strings.planning", "StringPlan": ".strings.planning",
    "plan_strings": ".strings.planning",
    # plan
    "Loop": ".plan.loops", "Schedule": ".plan.schedules",
    "SimSettings": ".plan.simulation", "StringDrivenSheet": ".plan.simulation",
    "Material": ".sim.material", "MATERIALS": ".sim.material",
    "DEFAULT_MATERIAL": ".sim.material", "get_material": ".sim.material",
    "Plan": ".plan.pipeline", "PlanOptions": ".plan.options", "make_plan": ".plan.pipeline",
    "align_rigidly": ".sim.alignment", "hausdorff_rel": ".sim.alignment",
    "rigid_fit": ".sim.alignment",
    # files
    "PlanRecord": ".formats.plan_files", "read_plan": ".formats.plan_files",
    "save_plan": ".formats.plan_folder", "export_plan": ".formats.plan_folder",
    "EXPORT_FORMATS": ".formats.plan_folder",
    "save_motion": ".formats.motion_files", "load_motion": ".formats.motion_files",
    "export_mesh": ".formats.mesh_files", "pattern_to_fold": ".formats.fold",
    "strings_document": ".formats.strings_files", "strings_json": ".formats.strings_files",
    "strings_svg": ".formats.strings_files",
    "report_html": ".formats.report", "draw_sheet": ".formats.report",
    "png_data_uri": ".formats.report", "rehearsal_glb": ".formats.gltf",
    "write_bytes_atomic": ".formats.atomic", "write_files": ".formats.atomic",
    "write_json_atomic": ".formats.atomic", "write_text_atomic": ".formats.atomic",
    # the command line (for the other packages' commands)
    "configure_logging": ".cli", "run_command": ".cli",
    "StageProgress": ".commands.plan_commands", "print_plan_summary": ".commands.plan_commands",
    "format_inspect": ".commands.pattern_commands",
}

__all__ = sorted([*_API, "EXIT_BAD_INPUT", "EXIT_ERROR", "EXIT_FAULT", "EXIT_INTERRUPTED",
                  "EXIT_OK", "EXIT_VERDICT", "InputError", "PatternError", "StringfoldError"])


def __getattr__(name: str):
    try:
        module = _API[name]
    except KeyError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module, __name__), name)
    globals()[name] = value  # the next look-up does not come here
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_API))


if TYPE_CHECKING:  # for type checkers and IDEs; at run time the names load lazily
    from .cli import configure_logging, run_command
    from .commands.pattern_commands import format_inspect
    from .commands.plan_commands import StageProgress, print_plan_summary
    from .formats.atomic import write_bytes_atomic, write_files, write_json_atomic, write_text_atomic
    from .formats.fold import pattern_to_fold
    from .formats.mesh_files import export_mesh
    from .formats.motion_files import load_motion, save_motion
    from .formats.plan_files import PlanRecord, read_plan
    from .formats.plan_folder import EXPORT_FORMATS, export_plan, save_plan
    from .formats.report import draw_sheet, png_data_uri, report_html
    from .formats.strings_files import strings_document, strings_json, strings_svg
    from .mesh.meshing import CreaseMesh, mesh_pattern
    from .motion.folding import FoldingMotion, FoldSettings, fold_motion
    from .patterns.loading import load_pattern, save_pattern_fold
    from .patterns.model import Assignment, Crease, CreasePattern, SourceRef
    from .plan.loops import Loop
    from .plan.options import PlanOptions
    from .plan.pipeline import Plan, make_plan
    from .plan.schedules import Schedule
    from .plan.simulation import SimSettings, StringDrivenSheet
    from .sim.alignment import align_rigidly, hausdorff_rel, rigid_fit
    from .strings.planning import StringOptions, StringPlan, plan_strings
