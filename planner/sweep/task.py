"""What a worker runs for one sweep task: ``stringfold plan`` without its printing.

:func:`run_plan_task` takes the task's pattern and ``plan`` options, makes the plan exactly
as ``stringfold plan`` does (the same option parsing, loading, ``inputs``
(:func:`~stringfold.planner.commands.plan_inputs.plan_inputs`: the import limits when one
was given, ``hole_margin_mm``) and :func:`~stringfold.planner.formats.plan_folder.save_plan`), with ``--jobs 1`` and
PARDISO on one thread (``STRINGFOLD_PARDISO_THREADS``, unless the worker's environment sets
it) so that one task uses one core, and returns the folder's files as bytes with the
figures of its ``sweep.sqlite`` row. Any exception becomes a result with ``error`` set: a
failing plan is a row, never a lost sweep.

The files travel back to the client, which alone writes the sweep's folder, so workers on
other machines need no shared file system (a pattern file is sent as bytes too).
"""
from __future__ import annotations

import functools
import hashlib
import logging
import os
import platform
import tempfile
import time
import traceback
from pathlib import Path

log = logging.getLogger(__name__)

__all__ = ["code_fingerprint", "current_code_fingerprint", "plan_figures", "run_plan_task"]


def current_code_fingerprint() -> str:
    """SHA-256 (16 hex digits) of the planner's source files (``.py``, ``.json``) as they are
    on disk now."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.suffix in (".py", ".json") and "__pycache__" not in p.parts and p.is_file():
            h.update(p.relative_to(root).as_posix().encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()[:16]


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """:func:`current_code_fingerprint` as this process first saw it (cached), which for a
    worker is about the code it imported: a long-lived Dask worker keeps the fingerprint of
    the code it runs even when the files are edited later."""
    return current_code_fingerprint()


def plan_figures(doc: dict) -> dict:
    """The row figures of a ``plan.json`` document.

    Returns
    -------
    dict
        ``validated`` (bool), ``hausdorff`` (the chosen solution's worst Hausdorff distance
        over the sheet diagonal), ``strings``, ``threads``, ``winches`` (the chosen
        schedule's), ``faces``, ``rounds`` and ``chosen_omega`` (of the chosen solution's round).
    """
    sol = doc["solutions"][doc["chosen"]]
    winches = doc.get("winches") or {}
    schedule = doc.get("schedule") or {}
    chosen_round = next((r for r in doc["rounds"] if doc["chosen"] in r["solutions"]), None)
    return {
        "validated": bool(doc["validated"]),
        "hausdorff": float(sol["validation"]["hausdorff_rel_max"]),
        "strings": len(sol["strings"]),
        "threads": len(sol["loops"]),
        "winches": int(winches.get("chosen") or max(schedule.get("winch") or [0])),
        "faces": int(doc["mesh"].get("faces", 0)) if isinstance(doc.get("mesh"), dict) else None,
        "rounds": len(doc["rounds"]),
        "chosen_omega": float(chosen_round["omega"]) if chosen_round else None,
    }


def _load(ns, pattern_bytes: bytes | None):
    """The pattern as ``stringfold plan`` loads it; a file missing on this machine (or with
    other bytes) is loaded from the client's bytes, under its own name."""
    from ..commands.pattern_commands import load_from_args

    spec = ns.pattern
    if pattern_bytes is None or spec.startswith("builtin:"):
        return load_from_args(ns)
    path = Path(spec)
    try:
        same = path.is_file() and path.read_bytes() == pattern_bytes
    except OSError:
        same = False
    if same:
        return load_from_args(ns)
    import argparse

    with tempfile.TemporaryDirectory(prefix="stringfold-sweep-") as tmp:
        local = Path(tmp) / path.name
        local.write_bytes(pattern_bytes)
        pattern = load_from_args(argparse.Namespace(**{**vars(ns), "pattern": str(local)}))
    pattern.source = spec
    return pattern


def run_plan_task(key: str, pattern: str, argv: list[str] | tuple,
                  pattern_bytes: bytes | None = None) -> dict:
    """Plan one task (on a worker) and return its files and figures; never raises.

    Parameters
    ----------
    key : str
        The task key (returned as is).
    pattern : str
        ``stringfold plan``'s PATTERN: an absolute path or ``builtin:...``.
    argv : sequence of str
        ``stringfold plan`` options (``--jobs 1`` among them).
    pattern_bytes : bytes, optional
        The pattern file's bytes as the client read them (used where the path does not hold
        them, e.g. on another machine).

    Returns
    -------
    dict
        ``key``, ``ok``, ``seconds`` (wall time on the worker), ``worker`` (host and pid),
        ``started``/``finished`` (Unix times), ``code`` (this worker's
        :func:`code_fingerprint`); when ``ok``: ``files`` (name -> bytes of the
        plan folder) and ``figures`` (:func:`plan_figures`); else ``error`` (one line) and
        ``traceback``.
    """
    os.environ.setdefault("STRINGFOLD_PARDISO_THREADS", "1")
    started = time.time()
    t0 = time.perf_counter()
    out = {"key": key, "worker": f"{platform.node()}:{os.getpid()}", "started": started}
    out["code"] = code_fingerprint()
    try:
        from ..commands.plan_commands import plan_options_from_args
        from ..commands.plan_inputs import plan_inputs
        from ..formats.plan_folder import save_plan
        from ..plan.pipeline import make_plan
        from .spec import plan_namespace

        ns = plan_namespace(pattern, list(argv))
        options = plan_options_from_args(ns)
        options.check(ns.pattern)
        inputs = plan_inputs(ns)  # as `stringfold plan` records them (limits, hole margin)
        loaded = _load(ns, pattern_bytes)
        plan = make_plan(loaded, options, edge_length=ns.edge_length,
                         min_angle_deg=ns.min_angle, compare=not ns.no_compare,
                         inputs=inputs, progress=None)
        with tempfile.TemporaryDirectory(prefix="stringfold-sweep-") as tmp:
            record, paths = save_plan(plan, tmp)
            files = {p.name: p.read_bytes() for p in paths}
        out.update(ok=True, files=files, figures=plan_figures(record.doc))
    except Exception as exc:  # a failing plan is a row of the sweep, not its end
        log.info("task %s failed: %s", key[:12], exc)
        out.update(ok=False, error=f"{type(exc).__name__}: {exc}",
                   traceback=traceback.format_exc())
    out["seconds"] = time.perf_counter() - t0
    out["finished"] = time.time()
    return out
