"""Design sweeps: many patterns and ``stringfold plan`` options planned at once, on Dask.

A sweep spec (TOML, :mod:`.spec`) names crease patterns (files, globs, ``builtin:`` with key
ranges) and a grid of ``stringfold plan`` options; it expands into plan tasks, each with a
key (a hash of the pattern's bytes, the options and the stringfold version). The runner
(:mod:`.runner`) plans the tasks not yet done on ``dask.distributed`` (a ``LocalCluster`` by
default, or an existing scheduler), one task per worker thread with the plan's own process
pool switched off, and stores every result as it arrives (:mod:`.store`): the plan folder,
written as ``stringfold plan`` writes it, and one row of ``sweep.sqlite``. :mod:`.report`
makes ``sweep.html``.

Only :mod:`.runner` imports Dask, and only when a sweep runs, so the spec, the store and the
report work without the ``sweep`` extra.

=====================  ===========================================================
module                 contents
=====================  ===========================================================
:mod:`.spec`           :class:`SweepSpec`, :class:`Task`, :func:`load_spec`
:mod:`.task`           :func:`run_plan_task`, what a worker runs for one task
:mod:`.store`          :class:`SweepStore`: ``sweep.sqlite`` and the plan folders
:mod:`.runner`         :func:`run_sweep` on ``dask.distributed``
:mod:`.report`         :func:`sweep_html`
=====================  ===========================================================
"""
from __future__ import annotations

import importlib

_API = {
    "SpecError": ".spec", "SweepSpec": ".spec", "Task": ".spec", "load_spec": ".spec",
    "parse_spec": ".spec", "plan_namespace": ".spec",
    "run_plan_task": ".task",
    "SweepStore": ".store",
    "run_sweep": ".runner", "SweepResult": ".runner",
    "sweep_html": ".report",
}

__all__ = sorted(_API)


def __getattr__(name):
    if name in _API:
        return getattr(importlib.import_module(_API[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
