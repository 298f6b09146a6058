"""Profile motion of an emulated servo: piecewise constant-acceleration trajectories.

Velocity-based trapezoids (or triangles) to a goal position, and ramps to a goal
velocity, in present-position counts and seconds (:mod:`firmware_sim.motor_model`
converts the control-table units).
"""
from __future__ import annotations

import logging
import math
from typing import NamedTuple

log = logging.getLogger(__name__)

__all__ = ["Trajectory"]


class _Piece(NamedTuple):
    t0: float
    p0: float
    v0: float
    a: float
    t1: float


class Trajectory:
    """Piecewise constant-acceleration motion in present-position counts.

    After the last piece the motion continues at ``v_end`` (0 for position profiles).
    """

    def __init__(self, t: float, p: float, v: float = 0.0, profile_type: int = 0) -> None:
        self.pieces: list[_Piece] = []
        self.t_end, self.p_end, self.v_end = t, p, v
        self.profile_type = profile_type
        self.goal = p

    def _add(self, duration: float, a: float) -> None:
        if duration <= 0:
            return
        t, p, v = self.t_end, self.p_end, self.v_end
        self.pieces.append(_Piece(t, p, v, a, t + duration))
        self.t_end = t + duration
        self.p_end = p + v * duration + 0.5 * a * duration * duration
        self.v_end = v + a * duration

    def at(self, t: float) -> tuple[float, float]:
        """Position (counts) and velocity (counts/s) at time ``t``."""
        if t >= self.t_end:
            return self.p_end + self.v_end * (t - self.t_end), self.v_end
        for pc in self.pieces:
            if t < pc.t1:
                tau = max(0.0, t - pc.t0)
                return pc.p0 + pc.v0 * tau + 0.5 * pc.a * tau * tau, pc.v0 + pc.a * tau
        return self.p_end, self.v_end  # pragma: no cover

    def ongoing(self, t: float) -> bool:
        return t < self.t_end

    @classmethod
    def to_position(cls, t: float, p: float, v: float, goal: float, vmax: float,
                    amax: float) -> Trajectory:
        """A trapezoid (or triangle) from state (p, v) at ``t`` to rest at ``goal``."""
        tr = cls(t, p, v)
        tr.goal = goal
        if vmax <= 0:
            tr.v_end = 0.0
            return tr
        if math.isinf(amax):
            d = goal - p
            tr.v_end = math.copysign(vmax, d) if d else 0.0
            tr._add(abs(d) / vmax, 0.0)
            tr.v_end, tr.p_end = 0.0, goal
            tr.profile_type = 1 if d else 0
            return tr
        a = amax
        d = goal - tr.p_end
        vv = tr.v_end
        if vv and (d * vv < 0 or vv * vv / (2 * a) > abs(d) + 1e-9):
            tr._add(abs(vv) / a, -math.copysign(a, vv))  # stop first, then go back
            tr.v_end = 0.0
        d = goal - tr.p_end
        s = 1.0 if d >= 0 else -1.0
        dist = abs(d)
        u = abs(tr.v_end)
        if u > vmax:
            tr._add((u - vmax) / a, -s * a)
            tr.v_end = s * vmax
            dist = abs(goal - tr.p_end)
            u = vmax
        if dist <= 1e-12 and u == 0:
            tr.v_end, tr.p_end = 0.0, goal
            return tr
        vpk = math.sqrt(a * dist + u * u / 2)
        if vpk <= vmax:
            tr._add((vpk - u) / a, s * a)
            tr.v_end = s * vpk
            tr._add(vpk / a, -s * a)
            tr.profile_type = 2
        else:
            tr._add((vmax - u) / a, s * a)
            tr.v_end = s * vmax
            cruise = (dist - (vmax * vmax - u * u) / (2 * a) - vmax * vmax / (2 * a)) / vmax
            tr._add(max(0.0, cruise), 0.0)
            tr._add(vmax / a, -s * a)
            tr.profile_type = 3
        tr.v_end, tr.p_end = 0.0, goal
        return tr

    @classmethod
    def to_velocity(cls, t: float, p: float, v: float, v_goal: float,
                    amax: float) -> Trajectory:
        """Ramp from velocity ``v`` to ``v_goal`` at ``amax``, then keep ``v_goal``."""
        tr = cls(t, p, v)
        if not math.isinf(amax) and v_goal != v:
            tr._add(abs(v_goal - v) / amax, math.copysign(amax, v_goal - v))
        tr.v_end = v_goal
        tr.profile_type = 1
        return tr
