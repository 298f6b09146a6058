"""Contraction schedules: how long every thread is at every moment of the fold.

Three kinds, all tables of time (s), per-loop thread length (mm) and rate (mm/s, negative
while reeling in):

* ``per-loop`` (beyond the paper): one winch per loop, each loop follows its own thread
  length along the target motion, so no props are needed;
* ``shared-winch``: loops are grouped onto fewer winches by how alike their reel-in
  profiles are (shortening over time in mm, Ward's clustering); a winch reels all its
  loops in by the same length, their group's mean;
* ``uniform`` (the paper's pull): every loop is shortened by the same fraction of its
  initial length per step until the mean fraction the target needs is reached.

Time comes from a ``duration`` or from a maximum thread speed: the schedule is stretched
until its fastest loop moves at exactly that speed. A schedule says nothing about whether
it folds the sheet: it is checked by simulating it (:mod:`stringfold.planner.plan.validation`); its CSV is
:mod:`stringfold.planner.formats.schedule_csv`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Schedule", "per_loop_schedule", "shared_winch_schedule", "uniform_schedule"]


@dataclass
class Schedule:
    """A contraction schedule.

    Attributes
    ----------
    kind : str
    t : (k,) float
        Fold progress each row stands for (for uniform pulls: the progress at which the
        target has the same mean shortening).
    time_s : (k,) float
    lengths : (k, q) float
        Thread length per loop (mm).
    winch : (q,) int
        Winch of every loop.
    """

    kind: str
    t: np.ndarray
    time_s: np.ndarray
    lengths: np.ndarray
    winch: np.ndarray

    @property
    def rates(self) -> np.ndarray:
        """(k, q) float: thread speed per loop (mm/s), negative while reeling in."""
        if len(self.time_s) < 2:
            return np.zeros_like(self.lengths)
        return np.gradient(self.lengths, self.time_s, axis=0)


def _timing(t: np.ndarray, lengths: np.ndarray, duration: float | None, max_speed: float | None):
    """Seconds for each row from a duration or a maximum thread speed (mm/s)."""
    if (duration is None) == (max_speed is None):
        raise ValueError("give exactly one of duration and max_speed")
    if duration is not None:
        if not duration > 0:
            raise ValueError("duration must be positive")
        span = t[-1] - t[0]
        return (t - t[0]) / (span if span > 0 else 1.0) * duration
    if not max_speed > 0:
        raise ValueError("max_speed must be positive")
    per_t = np.abs(np.gradient(lengths, t, axis=0)).max() if len(t) > 1 else 0.0
    return (t - t[0]) * per_t / max_speed


def per_loop_schedule(t, target_lengths, *, duration=None, max_speed=None) -> Schedule:
    """Each loop follows its target thread length (``target_lengths`` (k, q) at ``t``)."""
    t = np.asarray(t, dtype=float)
    L = np.asarray(target_lengths, dtype=float)
    return Schedule("per-loop", t, _timing(t, L, duration, max_speed), L.copy(),
                    np.arange(L.shape[1]))


def shared_winch_schedule(t, target_lengths, winches: int, *, duration=None, max_speed=None,
                          sides=None) -> Schedule:
    """Loops grouped onto ``winches`` winches by matching reel-in profiles.

    One spool reels all its threads in by the same length, so threads share a winch when
    their shortening over time (mm, not its shape: two threads of one shape but different
    depth cannot share a spool) is alike: Ward's agglomerative clustering of the
    shortening profiles (deterministic), cut at ``winches`` groups; each winch reels its
    group's mean.

    ``sides`` ((q,) str, optional): the side of the sheet each thread runs on. A spool
    sits beyond one side, so threads of different sides never share a winch: there are at
    least as many winches as sides (``winches`` is raised to that), and Ward's clustering
    sees the sides as far apart (it merges across them last, never within the cut).
    """
    from scipy.cluster.hierarchy import fcluster, linkage

    t = np.asarray(t, dtype=float)
    L = np.asarray(target_lengths, dtype=float)
    q = L.shape[1]
    shortening = L[0] - L  # (k, q) reeled in so far, mm
    features = shortening.T
    n_sides = 1
    if sides is not None and q:
        _, side_id = np.unique(np.asarray(sides, dtype=str), return_inverse=True)
        n_sides = int(side_id.max()) + 1
        if n_sides > 1:  # far beyond any two profiles' distance
            spread = float(np.abs(shortening).max()) + 1.0
            far = 1e3 * spread * np.sqrt(len(shortening)) * q
            features = np.c_[features, far * side_id.ravel()]
    k = max(n_sides, 1, min(int(winches), q))
    if k == q or q == 1:
        label = np.arange(q)
    elif k == 1:
        label = np.zeros(q, dtype=int)
    else:
        tree = linkage(features, method="ward")
        _, raw = np.unique(fcluster(tree, k, criterion="maxclust"), return_inverse=True)
        raw = raw.ravel()
        # winches numbered by their first thread, so the grouping reads L1's winch first
        _, first = np.unique(raw, return_index=True)
        order = np.argsort(first)
        label = np.argsort(order)[raw]
    lengths = np.empty_like(L)
    for g in range(int(label.max()) + 1):
        members = label == g
        reel = shortening[:, members].mean(axis=1)
        lengths[:, members] = L[0, members] - reel[:, None]
    return Schedule("shared-winch", t, _timing(t, lengths, duration, max_speed), lengths, label)


def uniform_schedule(t_target, target_lengths, *, step_fraction: float = 0.01, duration=None,
                     max_speed=None) -> Schedule:
    """The paper's pull: all loops shortened by ``step_fraction`` of their initial length
    per step, until the target's mean shortening fraction at its last time is reached.

    Rows are matched to fold progress by the target's mean shortening fraction.
    """
    t_target = np.asarray(t_target, dtype=float)
    L = np.asarray(target_lengths, dtype=float)
    L0 = L[0]
    frac_target = ((L0 - L) / L0).mean(axis=1)  # mean fraction reeled in, per target row
    final = max(float(frac_target[-1]), 0.0)
    steps = max(1, int(np.ceil(final / step_fraction - 1e-12)))
    frac = np.minimum(np.arange(steps + 1) * step_fraction, final)
    lengths = L0[None, :] * (1 - frac[:, None])
    order = np.argsort(frac_target, kind="stable")
    t = np.interp(frac, frac_target[order], t_target[order])
    return Schedule("uniform", t, _timing(t if t[-1] > t[0] else np.arange(len(t), dtype=float),
                                          lengths, duration, max_speed), lengths, np.arange(L.shape[1]))
