"""``schedule.csv``: a contraction schedule as a table for people and spreadsheets.

Columns ``time_s,loop,length_mm,rate_mm_s``: one row per scheduled time (s) and loop
(numbered from 1, loop k is ``Lk`` in plan.json and the report), the thread length on the
sheet (mm) and its rate (mm/s, negative while reeling in).
"""
from __future__ import annotations

import csv
import io

import numpy as np

__all__ = ["plan_schedule_csv", "schedule_csv"]


def schedule_csv(time_s: np.ndarray, lengths: np.ndarray, rates: np.ndarray) -> bytes:
    """The CSV of a schedule.

    Parameters
    ----------
    time_s : (k,) float
        Scheduled times, s.
    lengths, rates : (k, q) float
        Thread length per loop (mm) and its rate (mm/s).
    """
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["time_s", "loop", "length_mm", "rate_mm_s"])
    for ts, row_l, row_r in zip(time_s, lengths, rates):
        for q, (length, rate) in enumerate(zip(row_l, row_r)):
            w.writerow([f"{ts:.4f}", q + 1, f"{length:.4f}", f"{rate:.5f}"])
    return buf.getvalue().encode()


def plan_schedule_csv(record) -> bytes:
    """The CSV of a plan record's chosen schedule, with the figures of ``plan.json``."""
    s = record.doc["schedule"]
    return schedule_csv(s["time_s"], s["length_mm"], s["rate_mm_s"])
