"""Spool calibration: how much thread a winch reels in per turn.

A thread wound on a spool builds up: each turn adds a layer fraction, so the effective
radius grows with the angle wound, ``r(theta) = r0 + g * theta / (2 pi)`` (``g`` mm of
radius per turn). The thread reeled in after ``theta`` radians is the integral,

    L(theta) = r0 * theta + g * theta^2 / (4 pi),

linear in ``(r0, g)``: a least-squares fit to a few measured (turns, length) pairs gives
both. With one pair, or turns all alike, only ``r0`` can be fitted (``g`` is taken as 0).
Measuring: mark the thread at the spool, reel a whole number of turns with the winch, and
measure how far the mark moved (mm), for a few turn counts.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .errors import CalibrationError

__all__ = ["SpoolFit", "fit_spool"]


@dataclass(frozen=True)
class SpoolFit:
    """A fitted spool.

    Attributes
    ----------
    radius_mm : float
        Effective radius with no thread wound (r0).
    growth_mm_per_turn : float
        Radius gained per turn wound (g).
    rms_mm : float
        Residual of the fit over the measurements.
    measurements : int
    """

    radius_mm: float
    growth_mm_per_turn: float
    rms_mm: float
    measurements: int

    def reeled_mm(self, turns) -> np.ndarray:
        """Thread reeled in after ``turns`` turns (mm)."""
        theta = 2 * math.pi * np.asarray(turns, dtype=float)
        return self.radius_mm * theta + self.growth_mm_per_turn * theta**2 / (4 * math.pi)

    def turns_for(self, length_mm) -> np.ndarray:
        """Turns that reel in ``length_mm`` (the inverse of :meth:`reeled_mm`)."""
        L = np.asarray(length_mm, dtype=float)
        a = self.growth_mm_per_turn / (4 * math.pi)
        if abs(a) < 1e-15:
            theta = L / self.radius_mm
        else:
            theta = (-self.radius_mm + np.sqrt(self.radius_mm**2 + 4 * a * L)) / (2 * a)
        return theta / (2 * math.pi)

    def to_dict(self) -> dict:
        return {"units": {"length": "mm"}, **asdict(self)}


def fit_spool(turns, reeled_mm) -> SpoolFit:
    """Fit ``r0`` and ``g`` to measured (turns, reeled length) pairs.

    Parameters
    ----------
    turns : (k,) float
        Turns reeled, each > 0.
    reeled_mm : (k,) float
        Thread length each reeled in (mm).

    Raises
    ------
    CalibrationError
        For no measurement, non-positive turns or lengths, lengths that do not grow with
        the turns (the spool did not turn, or a measurement is not cumulative), or a fit
        that gives a
        non-positive radius (measurements that contradict each other).
    """
    n = np.asarray(turns, dtype=float).ravel()
    L = np.asarray(reeled_mm, dtype=float).ravel()
    if n.shape != L.shape or len(n) == 0:
        raise CalibrationError("give as many reeled lengths as turn counts, at least one")
    if not (np.isfinite(n).all() and np.isfinite(L).all()) or (n <= 0).any() or (L <= 0).any():
        raise CalibrationError("turns and reeled lengths must be positive numbers")
    order = np.argsort(n)
    if np.any((np.diff(n[order]) > 0) & (np.diff(L[order]) <= 0)):
        raise CalibrationError(
            "the reeled lengths do not grow with the turns ("
            + ", ".join(f"{a:g} turn{'' if a == 1 else 's'}: {b:g} mm"
                        for a, b in zip(n[order], L[order]))
            + "): measure each time from the same starting mark, in mm, the thread reeled "
            "in since the start")
    theta = 2 * math.pi * n
    if len(n) >= 2 and np.ptp(n) > 1e-9 * n.max():
        A = np.stack([theta, theta**2 / (4 * math.pi)], axis=1)
        (r0, g), *_ = np.linalg.lstsq(A, L, rcond=None)
    else:
        r0, g = float((theta @ L) / (theta @ theta)), 0.0
    r_end = r0 + g * n.max()  # the radius with the most thread wound
    if not (r0 > 0 and r_end > 0):
        raise CalibrationError(f"the measurements give a spool radius of {min(r0, r_end):.3g} mm: "
                               "check them")
    fit = SpoolFit(float(r0), float(g), 0.0, len(n))
    rms = float(np.sqrt(np.mean((fit.reeled_mm(n) - L) ** 2)))
    return SpoolFit(fit.radius_mm, fit.growth_mm_per_turn, rms, len(n))
