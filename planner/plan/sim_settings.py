"""The settings of the string-driven sheet (:mod:`.simulation`), apart so that the command
line can declare its options without importing the simulation's numerics.
"""
from __future__ import annotations

from dataclasses import dataclass

from ..sim.material import DEFAULT_MATERIAL

__all__ = ["SimSettings"]


@dataclass(frozen=True)
class SimSettings:
    """Parameters of the string-driven sheet.

    ``crease_height`` and ``rest_angle_deg`` model precreasing; ``stiffness`` is the loop
    term's kappa relative to the mean prism edge weight; ``cap`` the thread excess (mm)
    beyond which the pull no longer grows (the winch's tension limit). ``material`` names
    a preset of :mod:`planner.sim.material`: it sets the forces in newtons only (the model
    is scale invariant: every shape is the same for every material).

    ``substep_ratio``: :func:`~.simulation.simulate` pulls a schedule row whose largest
    thread change is more than this many times the schedule's median row change in equal
    sub-steps of at most that size, each with ``iterations_per_step`` iterations (0: every
    row in one step). A winch reels at a bounded speed, so a row that changes a thread
    twenty times as much as the others (a target motion whose last pose catches up with
    its drive) takes twenty times as long, and the sheet follows it as it follows the
    small rows; in one step of two iterations it cannot (``builtin:sphere-strip``: 11.9%
    of the diagonal at t = 1 in one step, 6.3% in sub-steps).
    """

    crease_height: float = 0.1
    rest_angle_deg: float = 10.0
    stiffness: float = 20.0
    cap: float = 2.0
    iterations_per_step: int = 2
    substep_ratio: float = 1.5
    relax_iterations: int = 20
    contact: bool = True
    material: str = DEFAULT_MATERIAL
