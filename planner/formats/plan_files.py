"""``plan.json`` ("schema": "stringfold.plan/1") and ``plan.npz``: a plan on disk.

``plan.json`` (JSON Schema: ``planner/formats/schemas/plan.json``, shipped in the package). Lengths
in mm, times in s, angles in degrees; ``u`` positions are on the flat sheet (x right, y up
from its lower-left corner), 3D points in the frame of the target motion (the flat sheet in
z = 0, one face pinned). Fold progress ``t`` runs from 0 (flat) to 1 (the last target pose).

- ``source``, ``units``, ``stringfold_version``;
- ``inputs``: how the pattern was loaded and meshed (``pattern`` spec, ``width``,
  ``scale``, ``epsilon``, ``merge_tol``, ``strict``, ``frame``, ``edge_length``,
  ``min_angle_deg``, ``import_limits`` when a limit was given), so the sheet can be rebuilt;
  ``hole_margin_mm`` when given (the report's near-edge hole flag);
- ``pattern``: the crease pattern summary (sheet size, creases, ...);
- ``mesh``: face/vertex counts and edge lengths;
- ``precreasing``: the sheet model the strings pull (weak creases, rest angle) and why;
- ``options``: every option of the run;
- ``motion``: the target motion's poses, stop reason, strain and fold angle;
- ``actuation_points``: ``{"id", "u", "kind"}`` of the chosen round (holes are a subset);
  kinds ``endpoint``, ``intersection``, ``sample`` (on creases), ``panel``, ``boundary``,
  and ``anchor``: a hole of the base plate that anchor strings run to, after the points of
  the sheet, with ``hole`` (``H1``, ...) and ``xyz_mm`` (``u`` is its x, y);
- ``anchors``: ``mode`` (``below``, ``grid``), ``spacing_mm`` and the ``holes``
  (``id``, ``xyz_mm``, ``grid``) of the chosen round's anchor strings, or null;
- ``candidates``: counts per round;
- ``rounds``: the Fig. 6 loop, per round its omega, solution ids and whether one passed;
- ``solutions``: every evaluated solution: ``strings`` (``name``, ``points``, ``u``, ``v``,
  lengths), ``loops`` (``name``, ``points`` in threading order, ``strings``, ``closed``,
  ``thread_path_mm``, ``side``: ``front`` or ``back``), ``objective``, ``gap``, ``validation`` (``hausdorff_rel`` per
  scheduled time, ``hausdorff_rel_max``, ``threshold``, ``accepted``, ``max_strain``),
  ``props``;
- ``chosen``: the id of the chosen solution, ``validated`` whether it passed;
- ``anchor_mm`` (the anchor of the side most chosen threads run on), ``side`` (``front``,
  ``back`` or ``both``: each thread on its own side), ``side_anchors_mm`` (``front`` and
  ``back``: the anchor beyond each side, that a thread of the side runs to);
- ``material``: the sheet's material (``name``, ``youngs_modulus_pa``, ``thickness_mm``,
  ``poisson_ratio``, ``bending_stiffness_n_mm``, ``source``; :mod:`planner.sim.material`),
  also named in ``options.sim.material``; a plan.json without it is of the default
  material (``paper-160gsm``);
- ``schedule``: the chosen per-loop schedule: ``kind``, ``loops`` (names), ``winch``,
  ``t``, ``time_s``, ``length_mm`` (rows per time, one column per loop), ``rate_mm_s``,
  ``tension_n`` (rows like ``length_mm``: each thread's tension in N in the simulation of
  the schedule, in the sheet's material; :func:`planner.plan.simulation.schedule_tensions`)
  and ``peak_tension_n`` (per loop, N);
- ``comparisons``: ``uniform`` (the paper's pull), ``uniform_props`` and ``shared_winch``
  (null since the winch search; kept for older readers): their validation figures and props;
- ``winches``: the winch search (:mod:`~stringfold.planner.plan.winch_search`): ``asked``
  (``auto``, ``per-thread`` or N), ``threads``, ``chosen`` (winches the schedule uses),
  ``tried``: per grouping ``winches``, ``winch`` (per thread, from 1),
  ``hausdorff_rel_max``, ``validated``, and the per-thread schedule's row;
- ``schedule_per_thread``: the chosen threads' one-winch-per-thread schedule (as
  ``schedule``), the reference, when a grouping onto fewer winches was chosen, else null;
- ``diagnosis``: why a plan that is not validated misses its target (``lagging_creases``,
  ``unspanned_creases``, ``pull_residual``, ``free_residual``, ``needs_compression``,
  ``suggestions``, ``words``), null for a validated plan;
- ``seconds``: per stage; ``files``: what else the folder holds.

``plan.npz`` holds the arrays the other files are made from (mesh, target and simulated
poses): see :data:`NPZ_KEYS`. :func:`read_plan` loads both back into a :class:`PlanRecord`,
which writes the same ``plan.json`` again.
"""
from __future__ import annotations

import io
import json
from dataclasses import asdict, dataclass
from importlib import resources
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np

from ..errors import PatternError
from ..plan.loops import Loop
from ..sim.material import DEFAULT_MATERIAL, Material, get_material
from .fold import mesh_to_fold
from ..plan.schedules import Schedule
from ..plan.winch_search import winch_table
from .strings_files import string_name
from ..strings.anchors import anchor_name

__all__ = ["SCHEMA_ID", "plan_document", "plan_arrays", "plan_schema", "validate_plan_document",
           "PlanRecord", "read_plan", "loop_name", "NPZ_KEYS"]

SCHEMA_ID = "stringfold.plan/1"

#: key -> meaning of the arrays in plan.npz (mm, s)
NPZ_KEYS = {
    "rest_vertices": "(n, 3) the flat sheet",
    "faces": "(f, 3) triangles, counter-clockwise from +z",
    "edges": "(e, 2)",
    "edge_crease": "(e,) crease id, -1 inside panels",
    "edge_assignment": "(e,) FOLD assignment per edge (M V F U C B J)",
    "edge_target_deg": "(e,) target fold angle per edge",
    "target_t": "(p,) fold progress of the target poses",
    "target_vertices": "(p, n, 3)",
    "target_fold_angle_deg": "(p, e) valley positive, NaN on the boundary",
    "simulated_t": "(k,) fold progress of the scheduled rows",
    "simulated_time_s": "(k,)",
    "simulated_vertices": "(k, n, 3) the chosen schedule's simulation",
    "simulated_lengths_mm": "(k, q) pulled length per thread reached",
    "point_vertex": "(a,) mesh vertex of each actuation point; n + h for base-plate hole h",
    "anchor_positions": "(h, 3) the base-plate holes of anchor strings (mm)",
}


def loop_name(k: int) -> str:
    """Threads are numbered from 1, as on the rig (``L1``, ``L2``, ...)."""
    return f"L{k + 1}"


def _r(x, nd=6):
    return np.round(np.asarray(x, dtype=float), nd).tolist()


def _validation(v) -> dict:
    return {"hausdorff_rel": _r(v.hausdorff_rel), "hausdorff_rel_max": round(v.hausdorff_rel_max, 6),
            "threshold": v.threshold, "accepted": bool(v.accepted),
            "max_strain": round(float(v.simulated.max_rel_edge_change.max()), 6)}


def _props(props, loops_names) -> list[dict]:
    return [{"loop": loops_names[k], "length_mm": round(float(length), 4)} for k, length in props]


def _schedule(s: Schedule, names: list[str], tension_n=None) -> dict:
    out = {"kind": s.kind, "loops": names, "winch": [int(w) + 1 for w in s.winch],
           "t": _r(s.t), "time_s": _r(s.time_s, 4), "length_mm": _r(s.lengths, 4),
           "rate_mm_s": _r(s.rates, 5)}
    if tension_n is not None:
        out["tension_n"] = _r(tension_n, 4)
        out["peak_tension_n"] = _r(np.max(tension_n, axis=0), 4)
    return out


def _solution_doc(plan, k: int) -> dict:
    from ..plan.validation import with_anchors

    res = plan.results[k]
    sp = plan.string_plans[res.round]
    holes = sp.anchor_positions
    pos = np.r_[sp.points.position, holes[:, :2]]
    V = with_anchors(plan.motion.vertices, holes)
    pv = sp.point_vertex
    strings = []
    for j, (a, b) in enumerate(res.pairs.tolist()):
        strings.append({"name": string_name(j), "points": [a, b], "u": _r(pos[a], 4),
                        "v": _r(pos[b], 4),
                        "length_flat_mm": round(float(np.linalg.norm(V[0, pv[a]] - V[0, pv[b]])), 4),
                        "length_final_mm": round(float(np.linalg.norm(V[-1, pv[a]] - V[-1, pv[b]])), 4)})
    names = [loop_name(q) for q in range(len(res.loops))]
    loops = [{"name": names[q], "points": [int(p) for p in lp.points],
              "strings": [string_name(s) for s in lp.strings], "closed": bool(lp.closed),
              "thread_path_mm": round(float(res.thread_path_mm[q]), 3),
              "side": lp.side or _one_side(sp.candidates.side)}
             for q, lp in enumerate(res.loops)]
    return {"id": k, "round": res.round + 1, "index": res.index + 1, "omega": res.omega,
            "strings": strings, "loops": loops, "objective": round(res.objective, 6),
            "gap": round(res.gap, 6),
            "lower_bound": round(res.lower_bound, 6) if np.isfinite(res.lower_bound) else None,
            "validation": _validation(res.validation), "props": _props(res.props, names)}


def _one_side(side: str) -> str:
    """A thread's side when it has none of its own: the plan's (front for ``both``)."""
    return side if side in ("front", "back") else "front"


def _version() -> str:
    try:
        return version("stringfold")
    except PackageNotFoundError:  # running from a source tree
        return "unknown"


def plan_document(plan, files: dict[str, str] | None = None) -> dict:
    """The JSON object of ``plan.json`` (see the module docstring)."""
    o = plan.options
    res = plan.solution
    sp = plan.string_plans[res.round]
    names = [loop_name(q) for q in range(len(res.loops))]
    motion = plan.motion
    worst = max(p["max_rel_edge_change"] for p in motion.metrics)
    options = asdict(o)
    options["anchor"] = None if o.anchor is None else list(o.anchor)

    def comparison(c):
        if c is None:
            return None
        return {"kind": c.schedule.kind, "winch": [int(w) + 1 for w in c.schedule.winch],
                "t": _r(c.schedule.t),
                "validation": _validation(c.validation), "props": _props(c.props, names)}

    rounds = []
    for r, s in enumerate(plan.string_plans):
        ids = [k for k, x in enumerate(plan.results) if x.round == r]
        omega = getattr(s, "omega", None) or o.strings.omega * o.omega_factor**r
        rounds.append({"round": r + 1, "omega": omega, "sampling": getattr(s, "sampling", ""),
                       "solutions": ids, "candidates": s.candidates.counts(),
                       "accepted": any(plan.results[k].validation.accepted for k in ids)})
    return {
        "schema": SCHEMA_ID,
        "source": plan.pattern.source,
        "stringfold_version": _version(),
        "units": {"length": "mm", "time": "s", "angle": "deg", "tension": "N",
                  "t": "fold progress, 0 flat .. 1 the last target pose",
                  "hausdorff_rel": "distance over the sheet diagonal"},
        "inputs": plan.inputs,
        "pattern": plan.pattern.summary(),
        "mesh": plan.mesh.summary(),
        "precreasing": {
            "crease_height": o.sim.crease_height, "rest_angle_deg": o.sim.rest_angle_deg,
            "note": "The string-driven simulation models a precreased sheet: weak creases "
                    f"(prism height {o.sim.crease_height:g} x the panels') that remember a "
                    f"{o.sim.rest_angle_deg:g}-degree rest angle in their fold direction. "
                    "Crease the sheet lightly along every crease before rigging it.",
        },
        "options": options,
        "motion": {"poses": len(motion.t), "max_angle_deg": o.max_angle_deg,
                   "stop_reason": motion.stop_reason,
                   "max_strain": round(float(worst), 6),
                   "mean_fold_deg_final": round(float(motion.metrics[-1]["mean_abs_fold_angle_deg"]), 4),
                   "seconds": round(motion.seconds, 3),
                   "steps": ("adaptive" if getattr(motion.settings, "adaptive", False)
                             else "uniform"),
                   **{k: v for k, v in getattr(plan, "motion_steps", {}).items()
                      if k in ("last_pose_jump", "why")}},
        "actuation_points": [{"id": i, "u": _r(p, 4), "kind": kd}
                             for i, (p, kd) in enumerate(zip(sp.points.position, sp.points.kind))]
        + [{"id": len(sp.points) + h, "u": _r(x[:2], 4), "kind": "anchor",
            "hole": anchor_name(h), "xyz_mm": _r(x, 4)} for h, x in enumerate(sp.anchor_positions)],
        "anchors": None if sp.anchors is None else sp.anchors.document(),
        "side": sp.candidates.side,
        "anchor_mm": _r(plan.anchor, 4),
        "side_anchors_mm": {k: _r(v, 4) for k, v in getattr(res, "side_anchors", {}).items()},
        "rounds": rounds,
        "solutions": [_solution_doc(plan, k) for k in range(len(plan.results))],
        "chosen": int(plan.chosen),
        "validated": bool(plan.validated),
        "material": get_material(o.sim.material).document(),
        "schedule": _schedule(res.schedule, names, plan.tension_n),
        "winches": winch_table(plan),
        "schedule_per_thread": (None if getattr(plan, "per_thread", None) is None
                                else _schedule(plan.per_thread.schedule, names)),
        "diagnosis": (None if getattr(plan, "diagnosis", None) is None
                      else {**plan.diagnosis.document(), "words": plan.diagnosis.words()}),
        "comparisons": {"uniform": comparison(plan.uniform),
                        "uniform_props": comparison(plan.uniform_props),
                        "shared_winch": comparison(plan.shared)},
        "seconds": {k: round(v, 3) for k, v in plan.seconds.items()},
        "files": dict(files or {}),
    }


def plan_arrays(plan) -> dict[str, np.ndarray]:
    """The arrays of ``plan.npz`` (:data:`NPZ_KEYS`)."""
    m, motion, res = plan.mesh, plan.motion, plan.solution
    sim = res.validation.simulated
    cp = mesh_to_fold(m)
    return {
        "rest_vertices": m.vertices, "faces": m.faces, "edges": m.edges,
        "edge_crease": m.edge_crease, "edge_assignment": np.array(cp["edges_assignment"], dtype="<U1"),
        "edge_target_deg": np.array(cp["edges_foldAngle"], dtype=float),
        "target_t": motion.t, "target_vertices": motion.vertices,
        "target_fold_angle_deg": motion.fold_angle_deg,
        "simulated_t": sim.t, "simulated_time_s": res.schedule.time_s,
        "simulated_vertices": sim.vertices, "simulated_lengths_mm": sim.loop_lengths,
        "point_vertex": plan.string_plans[res.round].point_vertex,
        "anchor_positions": plan.string_plans[res.round].anchor_positions,
    }


def npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def plan_schema() -> dict:
    """The JSON Schema of ``plan.json`` shipped with the package."""
    return json.loads(resources.files(__package__).joinpath("schemas/plan.json").read_text("utf-8"))


def validate_plan_document(doc: dict, where: str) -> None:
    """Raise PatternError naming the first field that does not follow the schema."""
    import jsonschema

    validator = jsonschema.Draft202012Validator(plan_schema())
    errors = sorted(validator.iter_errors(doc), key=lambda e: list(e.absolute_path))
    if errors:
        e = errors[0]
        field = "/".join(str(p) for p in e.absolute_path) or "(top level)"
        raise PatternError(f"not a stringfold plan: field {field}: {e.message}", where)
    if doc["chosen"] >= len(doc["solutions"]):
        raise PatternError(f"field chosen: {doc['chosen']} but only {len(doc['solutions'])} "
                           "solutions", where)
    s = doc["schedule"]
    rows, loops = len(s["time_s"]), len(s["loops"])
    for key in ("length_mm", "rate_mm_s", "tension_n"):
        if key not in s:
            continue
        if len(s[key]) != rows or any(len(row) != loops for row in s[key]):
            raise PatternError(f"field schedule/{key}: expected {rows} rows of {loops} loops", where)
    if len(s["t"]) != rows or len(s["winch"]) != loops:
        raise PatternError("field schedule: t, time_s and winch do not match the rows and loops",
                           where)
    if any(b < a for a, b in zip(s["time_s"], s["time_s"][1:])):
        raise PatternError("field schedule/time_s: times must not decrease", where)


@dataclass
class PlanRecord:
    """A plan read back from its folder: the document and its arrays.

    ``loops``, ``schedule`` and ``holes`` are typed views of the chosen solution; the rig
    reads them. :meth:`document` returns the ``plan.json`` object unchanged.
    """

    doc: dict
    arrays: dict

    def document(self) -> dict:
        return self.doc

    @property
    def solution(self) -> dict:
        return self.doc["solutions"][self.doc["chosen"]]

    @property
    def loops(self) -> list[Loop]:
        names = [s["name"] for s in self.solution["strings"]]
        return [Loop(lp["points"], [names.index(s) for s in lp["strings"]], lp["closed"],
                     lp.get("side", _one_side(self.doc["side"])))
                for lp in self.solution["loops"]]

    def anchor_of(self, side: str) -> np.ndarray:
        """(3,) float: the anchor the open threads of ``side`` run to (mm); a plan.json from
        before ``side_anchors_mm``: ``anchor_mm``."""
        return np.asarray(self.doc.get("side_anchors_mm", {}).get(side, self.doc["anchor_mm"]),
                          dtype=float)

    @property
    def schedule(self) -> Schedule:
        s = self.doc["schedule"]
        return Schedule(s["kind"], np.array(s["t"]), np.array(s["time_s"]),
                        np.array(s["length_mm"]), np.array(s["winch"]) - 1)

    def rebuild_mesh(self):
        """The plan's CreaseMesh, re-made from ``inputs`` and checked against ``plan.npz``.

        Raises
        ------
        PatternError
            When the pattern cannot be read any more or gives another mesh.
        """
        from .plan_mesh import rebuild_plan_mesh

        return rebuild_plan_mesh(self)

    def thread_segments(self) -> list[list[tuple[int, int]]]:
        """Per thread of the chosen solution, its strings as mesh-vertex pairs."""
        from ..plan.validation import thread_segments

        return thread_segments(self.loops, self.arrays["point_vertex"])

    @property
    def anchor_positions(self) -> np.ndarray:
        """(h, 3) float: base-plate holes of the anchor strings (thread ends ``n + h``),
        empty when the plan has none (mm)."""
        return np.asarray(self.arrays["anchor_positions"]) if "anchor_positions" in self.arrays \
            else np.zeros((0, 3))

    @property
    def fixed_points(self) -> np.ndarray:
        """(h, 3) float: what a string-driven sheet of this plan needs as its anchors: the
        holes, or the anchor below the model when there are none."""
        holes = self.anchor_positions
        return holes if len(holes) else np.asarray(self.doc["anchor_mm"], dtype=float)[None]

    @property
    def material(self) -> Material:
        """The sheet's material: ``options.sim.material`` (a plan.json from before
        materials has none: :data:`~planner.sim.material.DEFAULT_MATERIAL`)."""
        return get_material(self.doc["options"].get("sim", {}).get("material", DEFAULT_MATERIAL))

    @property
    def peak_tension_n(self) -> list[float] | None:
        """Per thread the highest tension (N) of the plan's simulation; None in a plan.json
        from before materials."""
        return self.doc["schedule"].get("peak_tension_n")

    @property
    def holes(self) -> list[dict]:
        """Actuation points the chosen threads pass through: ``{"id", "u"}`` (mm); not the
        base-plate holes of anchor strings (see :attr:`plate_holes`)."""
        used = sorted({p for lp in self.solution["loops"] for p in lp["points"]})
        pts = self.doc["actuation_points"]
        return [{"id": i, "u": pts[i]["u"]} for i in used if pts[i]["kind"] != "anchor"]

    @property
    def plate_holes(self) -> list[dict]:
        """Base-plate holes the chosen threads run to: ``{"id", "hole", "xyz_mm"}``."""
        used = sorted({p for lp in self.solution["loops"] for p in lp["points"]})
        pts = self.doc["actuation_points"]
        return [{"id": i, "hole": pts[i]["hole"], "xyz_mm": pts[i]["xyz_mm"]}
                for i in used if pts[i]["kind"] == "anchor"]


def read_plan(folder: str | Path) -> PlanRecord:
    """Load ``plan.json`` (checked against the schema) and ``plan.npz`` from a plan folder.

    Raises
    ------
    PatternError
        A missing or malformed file, naming it (and the field or JSON line).
    """
    folder = Path(folder)
    path = folder / "plan.json"
    if not path.is_file():
        raise PatternError("no plan.json here (write one with 'stringfold plan PATTERN -o DIR')",
                           str(folder))
    try:
        doc = json.loads(path.read_text("utf-8"))
    except json.JSONDecodeError as exc:
        raise PatternError(f"malformed JSON: {exc.msg}", f"{path}:{exc.lineno}") from None
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA_ID:
        raise PatternError(f"not a stringfold plan (expected \"schema\": \"{SCHEMA_ID}\")", str(path))
    validate_plan_document(doc, str(path))
    npz = folder / "plan.npz"
    arrays = {}
    if npz.is_file():
        try:
            with np.load(npz) as z:
                arrays = {k: z[k] for k in z.files}
        except Exception as exc:  # zipfile/pickle errors of a damaged file
            raise PatternError(f"unreadable arrays: {exc}", str(npz)) from None
        missing = sorted(set(NPZ_KEYS) - set(arrays))
        if missing:
            raise PatternError(f"missing arrays {', '.join(missing)}", str(npz))
    return PlanRecord(doc, arrays)
