"""The ``patterns`` list of a sweep spec: files, globs and ``builtin:NAME?key=value&...``
whose values may be lists (``pleats=2,3,5``) or inclusive ranges (``pleats=2..4``,
``amplitude=0.05..0.15:0.05``), expanded into the patterns of the tasks.
"""
from __future__ import annotations

import glob
import hashlib
import itertools
import math
import re
from pathlib import Path

from ..errors import InputError
from .spec_lines import line_of, line_of_text

__all__ = ["BUILTIN", "MAX_RANGE", "expand_builtin", "expand_patterns"]

BUILTIN = "builtin:"
_NUM = r"[-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?"
_RANGE = re.compile(rf"\s*({_NUM})\.\.({_NUM})(?::({_NUM}))?\s*")
MAX_RANGE = 10000


def _format_range(values: list[float], texts: tuple[str, ...]) -> list[str]:
    integral = all("." not in t and "e" not in t.lower() for t in texts if t)
    if integral:
        return [str(int(round(v))) for v in values]
    return [repr(round(v, 12)) for v in values]


def _values(text: str) -> list[str]:
    """``2..4`` -> 2, 3, 4; ``0.1..0.3:0.1``; ``2,3,5``; ``x`` -> [x]."""
    if ".." in text:
        m = _RANGE.fullmatch(text)
        if not m:
            raise ValueError(f"{text!r} is not a range A..B or A..B:STEP")
        a, b = float(m.group(1)), float(m.group(2))
        step = float(m.group(3)) if m.group(3) else 1.0
        if not step > 0 or b < a:
            raise ValueError(f"range {text!r}: needs A <= B and a positive step")
        n = int(math.floor((b - a) / step + 1e-9)) + 1
        if n > MAX_RANGE:
            raise ValueError(f"range {text!r} has {n} values (at most {MAX_RANGE})")
        return _format_range([a + i * step for i in range(n)], m.groups(""))
    parts = [p.strip() for p in text.split(",")]
    if any(not p for p in parts):
        raise ValueError(f"{text!r}: an empty value in the list")
    return parts


def expand_builtin(entry: str) -> list[str]:
    """The ``builtin:`` specs of one entry whose values may be lists or ranges, in order.

    Raises
    ------
    ValueError
        A key without ``=``, an empty value, a malformed range.
    """
    name, _, query = entry[len(BUILTIN):].partition("?")
    if not query:
        return [BUILTIN + name]
    choices = []
    for part in query.split("&"):
        if not part:
            continue
        k, eq, v = part.partition("=")
        if not eq or not k:
            raise ValueError(f"{part!r}: expected key=value")
        choices.append([(k, x) for x in _values(v)])
    return [BUILTIN + name + "?" + "&".join(f"{k}={x}" for k, x in combo)
            for combo in itertools.product(*choices)]


def expand_patterns(raw, where, base: Path) -> list[tuple[str, str, bytes | None]]:
    """``[(pattern, sha256, bytes or None)]``: files resolved, globs and ranges expanded;
    ``where`` (the spec's ``_Where``) makes the :class:`~.spec.SpecError` s."""
    from ..patterns.builtins import read_builtin_strokes

    if isinstance(raw, str):
        raw = [raw]
    if not isinstance(raw, list) or not raw or not all(isinstance(p, str) for p in raw):
        raise where.error("expected a non-empty list of strings (files, globs, builtin:...)",
                          key="patterns")
    out = []
    for entry in raw:
        line = line_of_text(where.text, entry) or line_of(where.text, None, "patterns")
        if entry.startswith(BUILTIN):
            try:
                specs = expand_builtin(entry)
            except ValueError as exc:
                raise where.error(f"{entry!r}: {exc}", key="patterns", line=line) from None
            for s in specs:
                try:
                    read_builtin_strokes(s)
                except InputError as exc:
                    raise where.error(f"{s!r}: {exc.reason}", key="patterns", line=line) from None
                out.append((s, hashlib.sha256(s.encode()).hexdigest(), None))
            continue
        pattern = Path(entry).expanduser()
        full = pattern if pattern.is_absolute() else base / pattern
        if glob.has_magic(entry):
            files = sorted(Path(p) for p in glob.glob(str(full), recursive=True))
            files = [p for p in files if p.is_file()]
            if not files:
                raise where.error(f"{entry!r} (relative to {base}) matches no file",
                                  key="patterns", line=line)
        else:
            if not full.is_file():
                what = "is a folder (use a glob such as DIR/*.svg)" if full.is_dir() else "no such file"
                raise where.error(f"{entry!r}: {what} ({full})", key="patterns", line=line)
            files = [full]
        for p in files:
            data = p.read_bytes()
            out.append((str(p.resolve()), hashlib.sha256(data).hexdigest(), data))
    return out
