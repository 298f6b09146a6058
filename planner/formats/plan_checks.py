"""What a plan must mean before its files are written again (``stringfold export``).

:func:`~stringfold.planner.formats.plan_files.read_plan` checks that ``plan.json`` has the
schema's shape; an edited plan can still say something no winch can do: a negative thread
length, times that go back, rates that do not follow from the lengths. :func:`check_plan`
finds the first such field and raises :class:`~stringfold.planner.errors.PatternError`
naming it (``field schedule/length_mm/3/0 (L1 at 1.442 s): ...``), so
:func:`~stringfold.planner.formats.plan_folder.export_plan` writes nothing from it.

Checked, in this order (lengths mm, times s, rates mm/s):

- ``schedule/time_s``: finite, from 0 on, strictly increasing (one row per instant);
- ``schedule/t``: finite, never decreasing;
- ``schedule/loops``: each a thread of the chosen solution (``solutions/N/loops/Q/name``);
- ``schedule/winch``: whole numbers from 1;
- ``schedule/length_mm``: finite and >= 0;
- ``schedule/rate_mm_s``: finite and the lengths' time derivative as the planner computes
  it (``numpy.gradient`` of ``length_mm`` over ``time_s``) within
  :func:`rate_tolerance`;
- ``schedule/tension_n``, ``schedule/peak_tension_n`` (when present): finite and >= 0;
- the chosen solution's ``loops/Q/thread_path_mm`` and ``strings/S/length_flat_mm``,
  ``length_final_mm``: finite and >= 0;
- ``plan.npz`` (when present): as many simulated rows as the schedule, at its times
  (``simulated_time_s`` within 1 ms of ``time_s``), one pulled length per thread.
"""
from __future__ import annotations

import logging
import math

import numpy as np

from ..errors import PatternError

__all__ = ["check_plan", "rate_tolerance"]

logger = logging.getLogger(__name__)


def rate_tolerance(rates: np.ndarray, time_s: np.ndarray) -> np.ndarray:
    """How far a stored rate may be from the one its lengths give (mm/s).

    ``plan.json`` keeps lengths to 1e-4 mm and rates to 1e-5 mm/s: a rate recomputed from
    rounded lengths is off by up to about ``1e-4 / dt`` mm/s. Allowed: ``1e-3 + 1e-3 |rate|
    + 2e-4 / min(dt)``.

    Parameters
    ----------
    rates : (k, q) float
        Stored rates, mm/s.
    time_s : (k,) float
        Scheduled times, s (strictly increasing).
    """
    dt = np.diff(np.asarray(time_s, dtype=float))
    rounding = 2e-4 / float(dt.min()) if dt.size else 0.0
    return 1e-3 + 1e-3 * np.abs(rates) + rounding


def _array(value, field: str, where: str, ndim: int) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise PatternError(f"field {field}: not numbers", where) from None
    if a.ndim != ndim:
        raise PatternError(f"field {field}: expected {ndim} dimension(s), got {a.ndim}", where)
    return a


def _first_bad(mask: np.ndarray) -> tuple[int, ...] | None:
    bad = np.argwhere(mask)
    return None if len(bad) == 0 else tuple(int(i) for i in bad[0])


def _cell(field: str, idx: tuple[int, ...], names: list[str], times: np.ndarray) -> str:
    """``schedule/length_mm/3/0 (L1 at 1.442 s)``."""
    path = "/".join([field, *map(str, idx)])
    if len(idx) == 2 and idx[1] < len(names) and idx[0] < len(times):
        return f"{path} ({names[idx[1]]} at {times[idx[0]]:.3f} s)"
    return path


def _non_negative(a: np.ndarray, field: str, where: str, names: list[str], times: np.ndarray,
                  unit: str) -> None:
    idx = _first_bad(~np.isfinite(a))
    if idx is not None:
        raise PatternError(f"field {_cell(field, idx, names, times)}: {a[idx]} is not a finite "
                           "number", where)
    idx = _first_bad(a < 0)
    if idx is not None:
        raise PatternError(f"field {_cell(field, idx, names, times)}: {a[idx]:g} {unit}; it "
                           "must not be negative", where)


def check_plan(record, where: str = "plan.json") -> None:
    """Raise :class:`PatternError` naming the first field of a plan that makes no sense.

    Parameters
    ----------
    record : PlanRecord
        The plan (:func:`~stringfold.planner.formats.plan_files.read_plan`), whose
        ``doc`` already follows the schema.
    where : str
        The file named in the error (the plan's ``plan.json``).

    Raises
    ------
    PatternError
        ``field <path>: <what is wrong>`` for the first offending field (module
        docstring's order).
    """
    d = record.doc
    s = d["schedule"]
    names = list(s["loops"])
    T = _array(s["time_s"], "schedule/time_s", where, 1)
    if not np.all(np.isfinite(T)):
        raise PatternError(f"field schedule/time_s/{_first_bad(~np.isfinite(T))[0]}: not a "
                           "finite number", where)
    if len(T) and T[0] < 0:
        raise PatternError(f"field schedule/time_s/0: {T[0]:g} s; the schedule starts at 0 s or "
                           "later", where)
    back = _first_bad(np.diff(T) <= 0)
    if back is not None:
        i = back[0] + 1
        raise PatternError(f"field schedule/time_s/{i}: {T[i]:g} s after {T[i - 1]:g} s; times "
                           "must increase", where)
    t = _array(s["t"], "schedule/t", where, 1)
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
        i = _first_bad(~np.isfinite(t))
        i = i[0] if i is not None else _first_bad(np.diff(t) < 0)[0] + 1
        raise PatternError(f"field schedule/t/{i}: fold progress must be finite and never "
                           "decrease", where)
    sol_index = d["chosen"]
    sol = d["solutions"][sol_index]
    known = [lp["name"] for lp in sol["loops"]]
    for q, name in enumerate(names):
        if name not in known:
            raise PatternError(f"field schedule/loops/{q}: {name!r} is no thread of the chosen "
                               f"solution (solutions/{sol_index}/loops: {', '.join(known)})", where)
    for q, w in enumerate(s["winch"]):
        if not (isinstance(w, (int, float)) and float(w).is_integer() and w >= 1):
            raise PatternError(f"field schedule/winch/{q}: {w!r}; winches are numbered from 1",
                               where)
    L = _array(s["length_mm"], "schedule/length_mm", where, 2)
    _non_negative(L, "schedule/length_mm", where, names, T, "mm")
    R = _array(s["rate_mm_s"], "schedule/rate_mm_s", where, 2)
    idx = _first_bad(~np.isfinite(R))
    if idx is not None:
        raise PatternError(f"field {_cell('schedule/rate_mm_s', idx, names, T)}: not a finite "
                           "number", where)
    if len(T) >= 2:
        expected = np.gradient(L, T, axis=0)
        idx = _first_bad(np.abs(R - expected) > rate_tolerance(R, T))
        if idx is not None:
            raise PatternError(
                f"field {_cell('schedule/rate_mm_s', idx, names, T)}: {R[idx]:g} mm/s but the "
                f"lengths (schedule/length_mm) change at {expected[idx]:.5f} mm/s there; rates "
                "must follow from the lengths", where)
    for key, ndim in (("tension_n", 2), ("peak_tension_n", 1)):
        if s.get(key) is not None:
            _non_negative(_array(s[key], f"schedule/{key}", where, ndim), f"schedule/{key}",
                          where, names, T, "N")
    base = f"solutions/{sol_index}"
    for q, lp in enumerate(sol["loops"]):
        v = lp.get("thread_path_mm")
        if v is not None and not (math.isfinite(v) and v >= 0):
            raise PatternError(f"field {base}/loops/{q}/thread_path_mm: {v!r} mm; a thread's "
                               "path must be a non-negative length", where)
    for j, st in enumerate(sol["strings"]):
        for key in ("length_flat_mm", "length_final_mm"):
            v = st.get(key)
            if v is not None and not (math.isfinite(v) and v >= 0):
                raise PatternError(f"field {base}/strings/{j}/{key}: {v!r} mm; a string's "
                                   "length must not be negative", where)
    z = record.arrays
    if z and "simulated_time_s" in z:
        sim_t = np.asarray(z["simulated_time_s"], dtype=float)
        if sim_t.shape != T.shape or not np.allclose(sim_t, T, atol=1e-3, rtol=0):
            raise PatternError("field schedule/time_s: plan.npz's simulated rows "
                               f"({len(sim_t)}, simulated_time_s) are not at the schedule's "
                               f"{len(T)} times: the schedule was edited after it was "
                               "simulated", where)
        lengths = np.asarray(z.get("simulated_lengths_mm", np.zeros((len(T), len(names)))))
        if lengths.ndim != 2 or lengths.shape[1] != len(names):
            raise PatternError(f"field schedule/loops: {len(names)} threads but plan.npz's "
                               "simulated_lengths_mm has "
                               f"{lengths.shape[1] if lengths.ndim == 2 else '?'}", where)
    logger.debug("%s: the plan's semantics check out", where)
