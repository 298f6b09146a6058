"""The key of a sweep task: which plan it is, so a store knows the tasks it has done.

A key is the SHA-256 (hex) of the pattern's hash, the ``stringfold plan`` options whose
values differ from their defaults (:func:`key_options`) and the stringfold version. An
option at its default is left out, so a new ``plan`` option with a default changes no key
and a store keeps its finished tasks, while a task giving it another value is another task.
Keys of format 1 held every option, defaults too: :func:`legacy_task_keys` finds a task's
row in a store of that time (:meth:`.store.SweepStore.sync` gives it the new key).
"""
from __future__ import annotations

import argparse
import functools
import hashlib
import json

__all__ = ["ADDED_AFTER_FORMAT_1", "NOT_IN_KEY", "key_options", "legacy_task_keys", "task_key"]

#: ``Namespace`` entries that do not change a plan (left out of the task key)
NOT_IN_KEY = ("pattern", "output", "jobs", "require_valid", "func", "command_prog", "verbose",
              "quiet")

#: ``plan`` options added since format 1 of the task key (the CLI's import limits and hole
#: margin): a format-1 key left them out, so a store of that stringfold knows its tasks by
#: the key without them (:func:`legacy_task_keys`)
ADDED_AFTER_FORMAT_1 = ("max_elements", "max_segments", "max_segment_pairs", "hole_margin")


@functools.lru_cache(maxsize=1)
def _default_options() -> dict:
    """Every ``plan`` option's value when it is not given (argparse's defaults, after their
    ``type``), by ``Namespace`` name."""
    from .spec import plan_namespace

    return vars(plan_namespace("builtin:straight-crease", []))


def key_options(ns: argparse.Namespace) -> dict:
    """The ``plan`` options of ``ns`` that enter the task key: those not at their default
    value, sorted by name (none of :data:`NOT_IN_KEY`).

    An option at its default is left out, so a new ``plan`` option with a default changes no
    key (a store keeps its tasks), while a task that gives it another value is another task.
    A change of a default value is a change of the code the key does not see (as any other
    change within a version: each row records its ``code_fingerprint``).
    """
    defaults = _default_options()
    return {k: v for k, v in sorted(vars(ns).items())
            if k not in NOT_IN_KEY and not (k in defaults and _same(v, defaults[k]))}


def _same(a, b) -> bool:
    """Equal values of one option (20 and 20.0 are; True and 1 are not)."""
    return a == b and isinstance(a, bool) == isinstance(b, bool)


def _key(pattern_sha256: str, options: dict, fmt: int) -> str:
    from stringfold import __version__

    blob = json.dumps({"pattern_sha256": pattern_sha256, "options": options,
                       "stringfold": __version__, "format": fmt},
                      sort_keys=True, default=repr, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()


def task_key(pattern_sha256: str, ns: argparse.Namespace) -> str:
    """The task's key: SHA-256 hex of the pattern hash, the plan options not at their
    defaults (:func:`key_options`) and the stringfold version (format 2)."""
    return _key(pattern_sha256, key_options(ns), 2)


def legacy_task_keys(pattern_sha256: str, ns: argparse.Namespace) -> tuple[str, ...]:
    """The keys the same task had in earlier stores (format 1: every plan option, defaults
    too), first as before the options of :data:`ADDED_AFTER_FORMAT_1` (when they are at
    their defaults), then with them; :meth:`.SweepStore.sync` gives such rows the new key.
    """
    defaults = _default_options()
    every = {k: v for k, v in sorted(vars(ns).items()) if k not in NOT_IN_KEY}
    before = {k: v for k, v in every.items()
              if not (k in ADDED_AFTER_FORMAT_1 and _same(v, defaults.get(k)))}
    keys = [_key(pattern_sha256, before, 1)]
    if before != every:
        keys.append(_key(pattern_sha256, every, 1))
    return tuple(keys)
