"""Spool radius and thread tension calibration."""
from __future__ import annotations

import math

import numpy as np
import pytest

from stringfold.calibration.spool import fit_spool
from stringfold.calibration.tension import G, fit_tension


def test_spool_fit_recovers_radius_and_build_up():
    rng = np.random.default_rng(3)
    turns = np.array([1, 2, 4, 6, 8, 10], dtype=float)
    theta = 2 * math.pi * turns
    true_r, true_g = 9.7, 0.05
    measured = true_r * theta + true_g * theta**2 / (4 * math.pi) + rng.normal(0, 0.2, len(turns))
    fit = fit_spool(turns, measured)
    assert fit.radius_mm == pytest.approx(true_r, rel=0.01)
    assert fit.growth_mm_per_turn == pytest.approx(true_g, abs=0.02)
    assert fit.rms_mm < 0.4
    # the inverse: turns that reel a length in
    assert fit.turns_for(fit.reeled_mm(7.3)) == pytest.approx(7.3)


def test_one_measurement_fits_the_radius_only():
    fit = fit_spool([5], [2 * math.pi * 5 * 10.0])
    assert fit.radius_mm == pytest.approx(10.0) and fit.growth_mm_per_turn == 0
    assert fit.turns_for(62.83185307) == pytest.approx(1.0)


@pytest.mark.parametrize("turns, lengths, message", [
    ([], [], "at least one"),
    ([1, 2], [10.0], "as many"),
    ([1, -2], [10.0, 20.0], "positive"),
    ([1, 2], [100.0, 101.0], "radius"),
    ([1, 2], [100.0, 10.0], "do not grow with the turns"),
])
def test_spool_fit_refuses_bad_measurements(turns, lengths, message):
    with pytest.raises(ValueError, match=message):
        fit_spool(turns, lengths)


def test_tension_fit_recovers_torque_constant_and_offset():
    kt, i0, r = 1.78, 0.015, 10.0
    masses = np.array([0.0, 0.1, 0.2, 0.5, 1.0])
    currents = masses * G * r / 1000 / kt + i0
    fit = fit_tension(masses, currents, r)
    assert fit.kt_nm_per_a == pytest.approx(kt) and fit.i0_a == pytest.approx(i0)
    assert fit.tension_n(currents) == pytest.approx(masses * G, abs=1e-9)
    assert fit.current_for(5.0) == pytest.approx(i0 + 5.0 * r / 1000 / kt)
    assert fit.tension_n(0.0) == 0  # below the holding current: slack, not negative


@pytest.mark.parametrize("masses, currents, message", [
    ([0.5], [0.1], "two different"),
    ([0.5, 0.5], [0.1, 0.2], "two different"),
    ([0.1, 0.5], [0.2, 0.1], "does not grow"),
])
def test_tension_fit_refuses_bad_measurements(masses, currents, message):
    with pytest.raises(ValueError, match=message):
        fit_tension(masses, currents, 10.0)
