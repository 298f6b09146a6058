"""Contraction schedules: per loop, shared winch, uniform; timing and CSV."""
from __future__ import annotations

import csv
import io

import numpy as np
import pytest

from stringfold.planner.formats.schedule_csv import schedule_csv
from stringfold.planner.plan.schedules import per_loop_schedule, shared_winch_schedule, uniform_schedule

T = np.linspace(0, 1, 11)
# Three loops: two that reel in alike (by 30 mm and 33 mm), one that hardly moves.
TARGET = np.stack([300 - 30 * T**1.5, 250 - 33 * T**1.5, 200 - 2 * T], axis=1)


def test_per_loop_follows_the_target_at_the_speed_limit():
    s = per_loop_schedule(T, TARGET, max_speed=5.0)
    assert np.array_equal(s.lengths, TARGET)
    assert np.abs(s.rates).max() == pytest.approx(5.0, rel=1e-9)
    assert s.time_s[0] == 0 and np.all(np.diff(s.time_s) > 0)
    d = per_loop_schedule(T, TARGET, duration=60.0)
    assert d.time_s[-1] == pytest.approx(60.0)
    with pytest.raises(ValueError):
        per_loop_schedule(T, TARGET, duration=1.0, max_speed=1.0)


def test_shared_winch_groups_alike_loops_and_reels_them_together():
    s = shared_winch_schedule(T, TARGET, 2, duration=10.0)
    assert s.winch[0] == s.winch[1] != s.winch[2]
    reel = s.lengths[0] - s.lengths
    assert np.allclose(reel[:, 0], reel[:, 1])  # one spool, one reel-in length
    assert np.allclose(reel[:, 0], 0.5 * (30 + 33) * T**1.5)
    assert np.allclose(s.lengths[:, 2], TARGET[:, 2])  # alone on its winch
    one = shared_winch_schedule(T, TARGET, 1, duration=10.0)
    assert len(set(one.winch.tolist())) == 1


def test_uniform_pull_shortens_every_loop_by_the_same_fraction():
    s = uniform_schedule(T, TARGET, step_fraction=0.01, max_speed=2.0)
    frac = 1 - s.lengths / s.lengths[0]
    assert np.allclose(frac, frac[:, :1])
    assert np.allclose(np.diff(frac[:, 0])[:-1], 0.01)
    mean_needed = ((TARGET[0] - TARGET[-1]) / TARGET[0]).mean()
    assert frac[-1, 0] == pytest.approx(mean_needed)
    assert s.t[0] == 0 and s.t[-1] == pytest.approx(1.0) and np.all(np.diff(s.t) >= 0)
    assert np.abs(s.rates).max() == pytest.approx(2.0, rel=1e-9)


def test_csv_has_a_row_per_time_and_loop():
    s = per_loop_schedule(T, TARGET, duration=20.0)
    rows = list(csv.reader(io.StringIO(schedule_csv(s.time_s, s.lengths, s.rates).decode())))
    assert rows[0][:4] == ["time_s", "loop", "length_mm", "rate_mm_s"]
    assert len(rows) == 1 + len(T) * 3
    last = rows[-1]
    assert float(last[0]) == pytest.approx(20.0) and last[1] == "L3"
    assert float(last[2]) == pytest.approx(TARGET[-1, 2], abs=1e-4)
