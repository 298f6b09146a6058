"""Lines of a sweep spec: where a key, a table header or a quoted text is set, for the
``FILE:LINE`` of a :class:`~.spec.SpecError`.
"""
from __future__ import annotations

import re

__all__ = ["line_of", "line_of_text"]

_HEADER = re.compile(r"^\s*(\[\[?)\s*([A-Za-z0-9_.\"' -]+?)\s*\]\]?\s*(#.*)?$")
_KEYLINE = re.compile(r"^\s*[\"']?([A-Za-z0-9_-]+)[\"']?\s*=")


def line_of(text: str, table: str | None, key: str, index: int | None = None) -> int | None:
    """Line (from 1) where ``key`` is set in ``[table]`` (``index``-th ``[[table]]``), or of
    the header when ``key`` is None; None when not found."""
    current, seen = None, {}
    for n, line in enumerate(text.splitlines(), 1):
        m = _HEADER.match(line)
        if m:
            name = m.group(2).strip().strip("\"'")
            if m.group(1) == "[[":
                seen[name] = seen.get(name, -1) + 1
                current = (name, seen[name])
            else:
                current = (name, None)
            if key is None and name == table and (index is None or current[1] == index):
                return n
            continue
        k = _KEYLINE.match(line)
        if k and key is not None and k.group(1) == key:
            if table is None and current is None:
                return n
            if current is not None and current[0] == table and (index is None or current[1] == index):
                return n
    return None


def line_of_text(text: str, needle: str) -> int | None:
    for n, line in enumerate(text.splitlines(), 1):
        if f'"{needle}"' in line or f"'{needle}'" in line:
            return n
    return None
