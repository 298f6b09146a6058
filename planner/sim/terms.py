"""The contract every extra energy term of the prism model keeps (contact, threads, props).

:meth:`PrismModel.gauss_newton_step <stringfold.planner.sim.primo.PrismModel.gauss_newton_step>`
adds each term's energy to the sheet's and its Gauss-Newton model to the step's system. A
term's Hessian comes in one of two shapes, said by its :class:`Linearisation`:

* ``sparse``: COO entries in the 6f face unknowns (the contact barrier: local couplings);
* ``low_rank``: ``J^T diag(d) J`` with few rows (threads: long-range couplings), added
  through the Woodbury identity so the factorisation of the sheet gets no fill.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
import scipy.sparse as sp

__all__ = ["EnergyTerm", "Linearisation"]


@dataclass
class Linearisation:
    """A term's gradient and Gauss-Newton Hessian at a state.

    Attributes
    ----------
    grad : (6f,) float
        Gradient in the face unknowns (rotation then translation per face).
    sparse : tuple of (k,) int, (k,) int, (k,) float, optional
        Hessian entries ``(rows, cols, values)`` in the 6f unknowns (duplicates add up).
    low_rank : tuple of (r, 6f) sparse matrix and (r,) float, optional
        ``(J, d)``: the Hessian is ``J^T diag(d) J``.
    """

    grad: np.ndarray
    sparse: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    low_rank: tuple[sp.spmatrix, np.ndarray] | None = None


@runtime_checkable
class EnergyTerm(Protocol):
    """An energy term acting on the faces' rigid transforms (a ``RigidState``)."""

    def energy(self, state) -> float:
        """The term's energy at ``state`` (``inf`` where the state is not allowed)."""

    def linearise(self, state) -> Linearisation:
        """Gradient and Gauss-Newton Hessian at ``state``."""
