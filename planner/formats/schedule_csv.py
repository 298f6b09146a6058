"""``schedule.csv``: a contraction schedule as a table for people and spreadsheets.

One row per scheduled time and thread ("long" format: one line per (time, thread), time
major, as pandas' ``read_csv`` and spreadsheets' pivot tables take it). Columns:

===============  =====  ===================================================================
column           unit   meaning
===============  =====  ===================================================================
time_s           s      the scheduled time (from the start of the fold)
loop                    the thread's name, ``L1``, ``L2``, ... as in ``plan.json``
                        (``schedule.loops``, ``solutions[].loops[].name``) and the report
length_mm        mm     the **pulled length** at that time: the sum of the thread's
                        strings, each straight from hole to hole (a string to a base-plate
                        hole included), the part the winch shortens (``plan.json``
                        ``schedule.length_mm``). The legs from the end holes to the anchor
                        are not in it; it is not the thread to cut.
rate_mm_s        mm/s   how fast that length changes (negative while reeling in;
                        ``plan.json`` ``schedule.rate_mm_s``)
cut_length_mm    mm     the thread to **cut** for this loop: its whole path on the flat
                        sheet with its legs to the anchor or base-plate hole
                        (``plan.json`` ``thread_path_mm``) plus :data:`TIE_ALLOWANCE_MM` to
                        tie it and wind it on the spool; the same on every row of a thread.
                        Written when the cut lengths are known (a plan's schedule.csv).
===============  =====  ===================================================================
"""
from __future__ import annotations

import csv
import io
import logging

import numpy as np

__all__ = ["COLUMNS", "TIE_ALLOWANCE_MM", "plan_schedule_csv", "schedule_csv"]

logger = logging.getLogger(__name__)

#: the columns of a plan's schedule.csv, in order (see the module docstring)
COLUMNS = ("time_s", "loop", "length_mm", "rate_mm_s", "cut_length_mm")

#: thread added to a loop's path for tying it and winding it on the spool (mm); the
#: report's rigging steps say the same
TIE_ALLOWANCE_MM = 100.0


def schedule_csv(time_s: np.ndarray, lengths: np.ndarray, rates: np.ndarray,
                 names: list[str] | None = None,
                 cut_length_mm: np.ndarray | None = None) -> bytes:
    """The CSV of a schedule.

    Parameters
    ----------
    time_s : (k,) float
        Scheduled times, s.
    lengths, rates : (k, q) float
        Pulled length per thread (mm) and its rate (mm/s).
    names : list of q str, optional
        The threads' names (default ``L1`` .. ``Lq``).
    cut_length_mm : (q,) float, optional
        Thread to cut per loop, mm (the ``cut_length_mm`` column; omitted when None).
    """
    L, R = np.asarray(lengths, dtype=float), np.asarray(rates, dtype=float)
    q = L.shape[1] if L.ndim == 2 else 0
    names = [f"L{j + 1}" for j in range(q)] if names is None else list(names)
    if len(names) != q:
        raise ValueError(f"{len(names)} names for {q} threads")
    header = list(COLUMNS[:4])
    if cut_length_mm is not None:
        cut = np.asarray(cut_length_mm, dtype=float)
        if cut.shape != (q,):
            raise ValueError(f"cut_length_mm must be ({q},), got {cut.shape}")
        header.append("cut_length_mm")
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for ts, row_l, row_r in zip(time_s, L, R):
        for j, (length, rate) in enumerate(zip(row_l, row_r)):
            row = [f"{ts:.4f}", names[j], f"{length:.4f}", f"{rate:.5f}"]
            if cut_length_mm is not None:
                row.append(f"{cut[j]:.1f}")
            w.writerow(row)
    return buf.getvalue().encode()


def plan_schedule_csv(record) -> bytes:
    """The CSV of a plan record's chosen schedule, with the figures of ``plan.json``: its
    ``schedule`` (names, times, lengths, rates) and each thread's ``thread_path_mm`` plus
    :data:`TIE_ALLOWANCE_MM` as the cut length."""
    s = record.doc["schedule"]
    path = {lp["name"]: lp["thread_path_mm"] for lp in record.solution["loops"]}
    cut = np.array([path[name] + TIE_ALLOWANCE_MM for name in s["loops"]], dtype=float)
    return schedule_csv(s["time_s"], s["length_mm"], s["rate_mm_s"], s["loops"], cut)
