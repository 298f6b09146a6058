"""Elements that draw nothing (no segments, or zero length): skipped with one warning that
names the first few of them (an error with ``strict``).

Used by :func:`~.builder.build_pattern`, whose other warnings name elements with
:func:`listing` too.
"""
from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import numpy as np

from ..errors import PatternError

if TYPE_CHECKING:
    from .builder import Stroke

#: the warnings are the builder's (its logger, as before the move)
log = logging.getLogger(__package__ + ".builder")

__all__ = ["LIST_AT_MOST", "listing", "skip_empty"]

#: Elements named in one warning; the rest are counted.
LIST_AT_MOST = 5


def listing(refs: list) -> str:
    """The first few of ``refs``, then how many more."""
    shown = "; ".join(str(r) for r in refs[:LIST_AT_MOST])
    return shown + (f"; and {len(refs) - LIST_AT_MOST} more" if len(refs) > LIST_AT_MOST else "")


def skip_empty(strokes: list[Stroke], length: np.ndarray, zero: float, strict: bool,
               warnings: list[str]) -> np.ndarray:
    """Mask of the strokes that draw something; the others named in a warning (an error
    if strict)."""
    keep, skipped = np.ones(len(strokes), bool), []
    for k in np.flatnonzero(length <= zero):
        s = strokes[k]
        if not s.segments:
            reason = "the element draws nothing (no segments: path data of movetos only, or a shape of no size)"
        else:
            reason = "zero-length element (it draws nothing)"
        keep[k] = False
        if strict:
            raise PatternError(f"{reason} (--strict)", s.source)
        skipped.append(s.source)
    if skipped:
        n = len(skipped)
        msg = (f"skipped {n} element{'s that draw' if n != 1 else ' that draws'} nothing: "
               + listing(skipped))
        warnings.append(msg)
        log.warning("%s", msg)
    return keep
