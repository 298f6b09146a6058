"""The sweep spec (TOML) and its expansion into plan tasks.

A spec names crease patterns and the ``stringfold plan`` options to plan them with::

    patterns = ["builtin:curved-pleat?pleats=2..4", "patterns/*.svg"]

    [options]             # the same for every task
    max-angle = 90
    no-compare = true     # a flag: true adds it, false leaves it out

    [grid]                # the cartesian product of these lists
    omega = [0.01, 0.003]
    edge-length = [6.0, 8.0]

    [[cases]]             # optional: alternatives, each crossed with the grid
    threads = "per-string"
    [[cases]]
    threads = "loops"
    winches = 2

Keys are ``stringfold plan`` options without their dashes (``edge-length`` or
``edge_length``); values are what the option takes on the command line, as TOML strings,
numbers or booleans (for flags). ``output``, ``jobs`` and ``require-valid`` belong to the
sweep itself and are refused. A pattern is a file, a glob (``*``, ``?``, ``[...]``, ``**``)
or ``builtin:NAME?key=value&...`` whose values may be lists (``pleats=2,3,5``) or inclusive
ranges (``pleats=2..4``, ``amplitude=0.05..0.15:0.05``). Paths and globs are relative to
the spec file. Tasks are ``patterns x cases x grid``; each is checked as ``stringfold plan``
would check it before anything runs, so a bad spec fails at once with the file, the line
and the key (:class:`SpecError`, exit status 2).

Each task has a key: the SHA-256 of the pattern's bytes (for a built-in, its canonical
name), the ``plan`` options whose values differ from their defaults (so ``omega = 0.01`` and
the default are one task, and a new option with a default changes no key) and the
stringfold version (:mod:`.keys`; a store of an earlier stringfold, whose keys held every
option, keeps its tasks). Its plan folder is
``plans/SLUG-KEY12`` (the pattern and the task's grid and case values, then 12 hex digits
of the key).
"""
from __future__ import annotations

import argparse
import functools
import itertools
import json
import logging
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import InputError
# the key's functions re-exported (spec.task_key is where they were)
from .keys import NOT_IN_KEY, key_options, legacy_task_keys, task_key  # noqa: F401
from .spec_lines import line_of
# MAX_RANGE and expand_builtin re-exported (the tests import expand_builtin from here)
from .spec_patterns import BUILTIN, MAX_RANGE, expand_builtin, expand_patterns  # noqa: F401

log = logging.getLogger(__name__)

__all__ = ["FORBIDDEN_KEYS", "SpecError", "SweepSpec", "Task", "key_options",
           "legacy_task_keys", "load_spec", "parse_spec", "plan_namespace", "task_key"]

#: spec keys that are the sweep's own business -> why they are refused
FORBIDDEN_KEYS = {
    "output": "each task's folder is chosen by the sweep (DIR/plans/...)",
    "pattern": "name patterns in the top-level 'patterns' list",
    "jobs": "sweep tasks plan with --jobs 1 (the sweep runs one task per worker thread)",
    "require-valid": "a sweep records each plan's verdict in sweep.sqlite instead",
    "help": "not an option of a plan",
}
TOP_KEYS = ("patterns", "options", "grid", "cases")


class SpecError(InputError):
    """A sweep spec that cannot be used: ``FILE:LINE: [table] key: why`` (exit status 2)."""


class _ArgError(InputError):
    """Options ``stringfold plan`` would refuse (argparse's message); :func:`plan_namespace`
    turns it into a ValueError."""


class _RaisingParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors raise instead of printing and exiting."""

    def error(self, message):
        raise _ArgError(message)

    def exit(self, status=0, message=None):
        raise _ArgError(message or f"exit {status}")


@functools.lru_cache(maxsize=1)
def _plan_parser() -> argparse.ArgumentParser:
    """The ``stringfold plan`` parser itself (its register function), raising on errors."""
    from ..commands.plan_commands import register_plan

    top = _RaisingParser(prog="stringfold", add_help=False)
    sub = top.add_subparsers(dest="command")
    register_plan(sub)
    return sub.choices["plan"]


def plan_namespace(pattern: str, argv: list[str] | tuple, output: str = "-") -> argparse.Namespace:
    """The ``argparse.Namespace`` that ``stringfold plan PATTERN -o OUTPUT ARGV...`` gets.

    Parameters
    ----------
    pattern : str
        The PATTERN argument.
    argv : sequence of str
        The options, as on the command line.
    output : str
        The ``-o`` folder (the sweep writes folders itself; only its type matters).

    Raises
    ------
    ValueError
        When ``stringfold plan`` would refuse the options (argparse's message).
    """
    try:
        return _plan_parser().parse_args([pattern, "-o", output, *argv])
    except _ArgError as exc:
        raise ValueError(str(exc)) from None


@dataclass
class Task:
    """One plan of a sweep.

    Attributes
    ----------
    key : str
        :func:`task_key` (64 hex digits).
    pattern : str
        The PATTERN of ``stringfold plan``: an absolute path or a canonical ``builtin:``.
    pattern_sha256 : str
        SHA-256 of the file's bytes (of the ``builtin:`` text for a built-in).
    options : dict
        The spec's values for this task (``[options]``, the case, the grid point), by key.
    argv : tuple of str
        ``stringfold plan`` options for them, with ``--jobs 1``.
    folder : str
        The plan folder, relative to the sweep's folder (``plans/SLUG-KEY12``).
    legacy_keys : tuple of str
        The keys an earlier stringfold gave the same task (:func:`legacy_task_keys`).
    """

    key: str
    pattern: str
    pattern_sha256: str
    options: dict
    argv: tuple
    folder: str
    legacy_keys: tuple = ()

    def command(self, output: str | Path | None = None) -> list[str]:
        """The ``stringfold plan`` command line that makes the same plan."""
        out = str(output) if output is not None else self.folder
        return ["stringfold", "plan", self.pattern, "-o", out, *self.argv]

    @property
    def is_builtin(self) -> bool:
        return self.pattern.startswith(BUILTIN)


@dataclass
class SweepSpec:
    """A loaded spec: where it is, its text and its tasks (in spec order)."""

    path: Path
    text: str
    tasks: list[Task] = field(default_factory=list)
    duplicates: int = 0  # tasks the expansion made twice (same key), planned once


class _Where:
    """Builds :class:`SpecError` s that name the spec file and line."""

    def __init__(self, path: Path, text: str):
        self.path, self.text = path, text

    def error(self, message: str, table: str | None = None, key: str | None = None,
              index: int | None = None, line: int | None = None) -> SpecError:
        if line is None:
            line = line_of(self.text, table, key, index) if (key or table) else None
        where = f"{self.path}:{line}" if line else str(self.path)
        label = f"[{table}]" if index is None else f"[[{table}]] #{index + 1}"
        what = (f"{label} {key}" if table and key else label if table else key)
        return SpecError(f"{what}: {message}" if what else message, where)


# ----------------------------------------------------------------------------- options

def _option_action(key: str):
    parser = _plan_parser()
    return parser._option_string_actions.get("--" + key)


def _known_keys() -> list[str]:
    parser = _plan_parser()
    return sorted(s[2:] for s in parser._option_string_actions if s.startswith("--"))


def _argv_of(key: str, value, action) -> list[str]:
    """The command-line words of ``key = value``; ValueError when the type does not fit."""
    flag = "--" + key
    if isinstance(action, argparse._StoreTrueAction):
        if not isinstance(value, bool):
            raise ValueError(f"is a flag: give true or false, not {value!r}")
        return [flag] if value else []
    if isinstance(value, bool) or isinstance(value, (list, dict)):
        raise ValueError(f"expected a string or a number, not {value!r}"
                         + (" (lists go in [grid])" if isinstance(value, list) else ""))
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"{value!r} is not finite")
    return [flag, str(value)]


def _check_table(table: dict, name: str, where: _Where, index: int | None = None,
                 lists: bool = False) -> dict[str, list]:
    """``{key: [values]}`` of a table of plan options, each value checked alone."""
    import difflib

    if not isinstance(table, dict):
        raise where.error("expected a table of `stringfold plan` options", key=name)
    out = {}
    for raw_key, raw in table.items():
        key = raw_key.replace("_", "-")

        def err(msg, _k=raw_key):
            return where.error(msg, table=name, key=_k, index=index)

        if key in FORBIDDEN_KEYS:
            raise err(f"not allowed in a sweep: {FORBIDDEN_KEYS[key]}")
        action = _option_action(key)
        if action is None:
            close = difflib.get_close_matches(key, _known_keys(), n=3)
            raise err("not a `stringfold plan` option"
                      + (f" (did you mean {', '.join(close)}?)" if close else
                         " (see stringfold plan --help)"))
        if lists:
            values = raw if isinstance(raw, list) else [raw]
            if not values:
                raise err("an empty list: the grid would have no task")
        else:
            values = [raw]
        from ..commands.plan_commands import plan_options_from_args
        from ..commands.plan_inputs import check_plan_inputs

        for v in values:
            try:
                words = _argv_of(key, v, action)
                ns = plan_namespace("builtin:straight-crease", words)
                plan_options_from_args(ns).check(str(where.path))
                check_plan_inputs(ns)  # import limits, hole margin
            except ValueError as exc:  # PatternError is a ValueError too
                msg = exc.reason if isinstance(exc, InputError) else str(exc)
                raise err(msg + (f" (value {json.dumps(v)})" if len(values) > 1 else "")) from None
        out[key] = values
    return out


def parse_spec(text: str, path: str | Path = "sweep.toml") -> SweepSpec:
    """Parse and expand a spec's text; relative paths are relative to ``path``'s folder.

    Parameters
    ----------
    text : str
        The TOML.
    path : str or Path
        Where it is (names it in errors; the base of relative paths and globs).

    Returns
    -------
    SweepSpec
        With its tasks in spec order (patterns, then cases, then the grid, the last grid key
        varying fastest), each once.

    Raises
    ------
    SpecError
        Invalid TOML, an unknown key, a value ``stringfold plan`` refuses, a pattern that
        does not exist or matches nothing.
    """
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10: the sweep extra brings tomli
        try:
            import tomli as tomllib
        except ModuleNotFoundError:
            raise SpecError("reading a spec on Python 3.10 needs tomli: pip install "
                            "'stringfold[sweep]'", str(path)) from None

    from ..commands.plan_commands import plan_options_from_args
    from ..commands.plan_inputs import check_plan_inputs

    path = Path(path)
    where = _Where(path, text)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"invalid TOML: {exc}", str(path)) from None
    for k in doc:
        if k not in TOP_KEYS:
            raise where.error(f"unknown key; a spec has {', '.join(TOP_KEYS)}", key=k)
    if "patterns" not in doc:
        raise SpecError("no 'patterns' list: name at least one pattern", str(path))
    patterns = expand_patterns(doc["patterns"], where, path.parent.resolve())
    fixed = _check_table(doc.get("options", {}), "options", where)
    grid = _check_table(doc.get("grid", {}), "grid", where, lists=True)
    cases_raw = doc.get("cases", [{}])
    if isinstance(cases_raw, dict):
        cases_raw = [cases_raw]
    if not isinstance(cases_raw, list) or not cases_raw:
        raise where.error("expected [[cases]] tables", key="cases")
    cases = [_check_table(c, "cases", where, index=i) for i, c in enumerate(cases_raw)]
    for key in grid:
        if key in fixed:
            raise where.error("set in [options] too: give it in one place", table="grid", key=key)
    for i, c in enumerate(cases):
        for key in c:
            if key in fixed or key in grid:
                raise where.error(f"set in [{'options' if key in fixed else 'grid'}] too: "
                                  "give it in one place", table="cases", key=key, index=i)

    combos = []
    grid_keys = list(grid)
    for i, case in enumerate(cases):
        for point in itertools.product(*(grid[k] for k in grid_keys)):
            chosen = {**{k: v[0] for k, v in case.items()}, **dict(zip(grid_keys, point))}
            values = {**{k: v[0] for k, v in fixed.items()}, **chosen}
            argv = [w for k, v in values.items() for w in _argv_of(k, v, _option_action(k))]
            argv += ["--jobs", "1"]
            try:
                ns = plan_namespace("builtin:straight-crease", argv)
                plan_options_from_args(ns).check(str(path))
                check_plan_inputs(ns)
            except ValueError as exc:  # PatternError is a ValueError
                named = ", ".join(f"{k} = {json.dumps(v)}" for k, v in values.items()) or "the defaults"
                msg = exc.reason if isinstance(exc, InputError) else str(exc)
                table = "cases" if len(cases) > 1 else ("grid" if grid else "options")
                raise where.error(f"{msg} (with {named})", table=table,
                                  index=i if table == "cases" else None) from None
            combos.append((values, chosen, argv, ns))

    spec = SweepSpec(path=path, text=text)
    seen = set()
    for pattern, sha, _ in patterns:
        for values, chosen, argv, ns in combos:
            key = task_key(sha, ns)
            if key in seen:
                spec.duplicates += 1
                continue
            seen.add(key)
            spec.tasks.append(Task(key=key, pattern=pattern, pattern_sha256=sha,
                                   options=dict(values), argv=tuple(argv),
                                   folder=f"plans/{_slug(pattern, chosen)}-{key[:12]}",
                                   legacy_keys=legacy_task_keys(sha, ns)))
    if spec.duplicates:
        log.warning("%s: %d task(s) are the same plan as another (same pattern bytes and "
                    "options), planned once", path, spec.duplicates)
    return spec


def load_spec(path: str | Path) -> SweepSpec:
    """:func:`parse_spec` of a file.

    Raises
    ------
    SpecError
        No such file, not UTF-8, or whatever :func:`parse_spec` raises.
    """
    path = Path(path)
    try:
        text = path.read_text("utf-8")
    except FileNotFoundError:
        raise SpecError("no such file", str(path)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(f"cannot read the spec: {exc}", str(path)) from None
    return parse_spec(text, path)


def _slug(pattern: str, chosen: dict) -> str:
    if pattern.startswith(BUILTIN):
        name, _, query = pattern[len(BUILTIN):].partition("?")
        head = "_".join([name] + [q.replace("=", "-") for q in query.split("&") if q])
    else:
        head = Path(pattern).stem
    parts = [head] + [k if v is True else f"{k}-{v}" for k, v in chosen.items() if v is not False]
    slug = re.sub(r"[^A-Za-z0-9._-]+", "-", "_".join(parts)).strip("-.")
    return slug[:80] or "plan"
