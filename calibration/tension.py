"""Thread tension from motor current: calibrated with known weights.

A winch holding a thread under tension T on a spool of radius r carries a torque T r,
which its motor balances with current: ``T r = kt (I - i0)``, where ``kt`` (N m / A) is
the motor's torque constant through its gearbox and ``i0`` the current it draws to hold
with no load (friction, bias). Hanging known masses m on the thread (T = m g) and reading
Present Current at each gives ``kt`` and ``i0`` by least squares; afterwards the rig reads
tension from current while it folds (thread tension is what pulls the sheet, and what can
tear it).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .errors import CalibrationError

__all__ = ["FLAT_CURRENT_A", "G", "TensionFit", "fit_tension"]

#: Standard gravity (m/s^2).
G = 9.80665
#: Currents spread less than this over the masses (A) are flat: the load does not reach
#: the motor (a fit would divide by nothing); a fifth of the XM430's 2.69 mA unit.
FLAT_CURRENT_A = 0.0005


@dataclass(frozen=True)
class TensionFit:
    """Current -> tension of one winch.

    Attributes
    ----------
    kt_nm_per_a : float
        Torque constant seen at the spool (N m per A).
    i0_a : float
        Holding current with no load (A).
    radius_mm : float
        Spool radius used in the fit (mm).
    rms_n : float
        Residual tension of the fit over the weights (N).
    """

    kt_nm_per_a: float
    i0_a: float
    radius_mm: float
    rms_n: float

    def tension_n(self, current_a) -> np.ndarray:
        """Thread tension (N) at a present current (A); 0 where the model says slack."""
        r_m = self.radius_mm / 1000
        t = self.kt_nm_per_a * (np.asarray(current_a, dtype=float) - self.i0_a) / r_m
        return np.maximum(t, 0.0)

    def current_for(self, tension_n) -> np.ndarray:
        """Current (A) that holds a tension (N): for a current limit."""
        r_m = self.radius_mm / 1000
        return self.i0_a + np.asarray(tension_n, dtype=float) * r_m / self.kt_nm_per_a

    def to_dict(self) -> dict:
        return {"units": {"torque": "N m", "current": "A", "length": "mm", "tension": "N"},
                **asdict(self)}


def fit_tension(masses_kg, currents_a, radius_mm: float) -> TensionFit:
    """Fit ``kt`` and ``i0`` to currents read while holding known masses.

    Parameters
    ----------
    masses_kg : (k,) float
        Masses hung on the thread (kg), at least two different ones (0 allowed).
    currents_a : (k,) float
        Present current while holding each, in the reeling-in sense (A).
    radius_mm : float

    Raises
    ------
    CalibrationError
        Fewer than two different masses, currents that do not change with the load
        (spread under :data:`FLAT_CURRENT_A`) or that fall as it grows.
    """
    m = np.asarray(masses_kg, dtype=float).ravel()
    i = np.asarray(currents_a, dtype=float).ravel()
    if m.shape != i.shape or len(m) < 2 or np.ptp(m) <= 0:
        raise CalibrationError("give currents for at least two different masses")
    if not radius_mm > 0:
        raise CalibrationError("the spool radius must be positive")
    if not (np.isfinite(m).all() and np.isfinite(i).all()) or (m < 0).any():
        raise CalibrationError("masses must be non-negative numbers and currents finite")
    if np.ptp(i) < FLAT_CURRENT_A:
        raise CalibrationError(
            f"the current stayed at {1000 * np.mean(i):.1f} mA from {m.min():g} to "
            f"{m.max():g} kg: the load does not reach the motor. Check that the thread is "
            "wound on the spool and the mass hangs free from it (on 'stringfold sim-bus', "
            "whose shafts turn freely, rehearse with --load hanging:GRAMS)")
    torque = m * G * radius_mm / 1000
    # torque = kt * i - kt * i0: a line in i
    slope, intercept = np.polyfit(i, torque, 1)
    if not slope > 0:
        raise CalibrationError("the current does not grow with the load: is the thread on the "
                               "spool the reeling-in way, and the motor holding?")
    kt = float(slope)
    i0 = float(-intercept / slope)
    rms = float(np.sqrt(np.mean((kt * (i - i0) / (radius_mm / 1000) - m * G) ** 2)))
    return TensionFit(kt, i0, float(radius_mm), rms)
