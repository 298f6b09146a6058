"""The options of a plan (the ``stringfold plan`` flags), checked before any work."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..errors import PatternError
from ..mesh.remesh import RemeshSettings
from ..sim.material import MATERIALS
from ..strings.planning import StringOptions
from .sim_settings import SimSettings

__all__ = ["MOTION_STEPS", "PlanOptions", "THREADS", "WINCH_MODES"]

THREADS = ("per-string", "loops")
WINCH_MODES = ("auto", "per-thread")
#: Drive stepping of the plan's target motion (:mod:`.target_motion`).
MOTION_STEPS = ("auto", "uniform", "adaptive")


@dataclass(frozen=True)
class PlanOptions:
    """Options of :func:`make_plan` (the ``stringfold plan`` flags).

    Attributes
    ----------
    strings : StringOptions
        Selection options; ``strings.omega`` is the first round's omega.
    max_angle_deg, poses : float, int
        Drive cap and pose count of the target motion.
    motion_steps : {"auto", "uniform", "adaptive"}
        Drive stepping of the target motion (:mod:`~stringfold.planner.plan.target_motion`):
        ``uniform``, the paper's steps (one iteration per degree, ``stringfold fold``'s
        default); ``adaptive``, steps converged at every pose (``fold --adaptive``);
        ``auto`` (default), uniform unless its last pose jumps, then adaptive.
    threads : {"per-string", "loops"}
    threshold : float
        Largest accepted Hausdorff distance over the sheet diagonal.
    rounds, omega_factor : int, float
        The Fig. 6 loop: at most ``rounds`` selections, omega times ``omega_factor`` each.
    max_speed, duration : float or None
        Schedule timing, exactly one: the fastest thread's speed (mm/s) or the total (s).
    winches : "auto", "per-thread" or int
        Winches the plan drives (:mod:`~stringfold.planner.plan.winch_search`): ``auto``
        searches the fewest whose shared schedule still validates (after the per-thread
        schedule did), N groups the threads onto N winches (validated or not),
        ``per-thread`` keeps one winch per thread.
    anchor : (3,) float or None
        Anchor position (mm, the flat sheet's frame); default below the folded model.
    uniform_step : float
        The paper's pull: shortening per step as a fraction of each thread's initial length.
    prop_tolerance : float or None
        Shortfall (mm) at t = 1 that needs a prop; default 0.5% of the sheet diagonal.
    seed : int
        Seeds the loop tracing.
    jobs : int
        Processes that validate a round's solutions side by side (0: one per core; the
        results do not depend on it).
    extra_points : str
        Sampling parts added to ``strings.sampling`` from the second round on (and in the
        first when no string between crease points survives pruning): points on the panels
        and the boundary (:mod:`~stringfold.planner.strings.points`); empty: none.
    sim : SimSettings
        The precreased sheet the strings pull (weak creases, rest angle) and its material
        (``sim.material``: the tensions in newtons).
    remesh : RemeshSettings or None
        Remesh the sheet adaptively from the curvature of a pilot motion's folded pose
        (:func:`planner.mesh.adaptive.remeshed_motion`); None (default): the uniform mesh.
    """

    strings: StringOptions = field(default_factory=lambda: StringOptions(omega=0.01))
    max_angle_deg: float = 100.0
    poses: int = 21
    motion_steps: str = "auto"
    threads: str = "per-string"
    threshold: float = 0.05
    rounds: int = 3
    omega_factor: float = 0.25
    max_speed: float | None = 5.0
    duration: float | None = None
    winches: int | str = "auto"
    anchor: tuple | None = None
    uniform_step: float = 0.01
    prop_tolerance: float | None = None
    seed: int = 0
    extra_points: str = "panels:12%,boundary:8%"
    sim: SimSettings = field(default_factory=SimSettings)
    jobs: int = 0
    remesh: RemeshSettings | None = None

    def check(self, where: str) -> None:
        """Raise PatternError for options no plan can use, before any work is done."""
        self.strings.check(where)
        if self.motion_steps not in MOTION_STEPS:
            raise PatternError(f"motion steps {self.motion_steps!r}: must be one of "
                               f"{', '.join(MOTION_STEPS)}", where)
        if self.extra_points:  # the widened sampling of the later rounds must parse too
            import dataclasses

            base = self.strings.sampling.split(",")[0]
            dataclasses.replace(self.strings, sampling=f"{base},{self.extra_points}").check(where)
        if self.remesh is not None:
            self.remesh.check(where)
        problems = []
        if self.threads not in THREADS:
            problems.append(f"threads must be one of {', '.join(THREADS)}")
        if not 0 < self.threshold:
            problems.append("--threshold must be positive")
        if self.rounds < 1:
            problems.append("--rounds must be at least 1")
        if not 0 < self.omega_factor < 1:
            problems.append("--omega-factor must be in (0, 1)")
        if (self.max_speed is None) == (self.duration is None):
            problems.append("give exactly one of --max-speed and --duration")
        elif not (self.max_speed or self.duration) > 0:
            problems.append("--max-speed / --duration must be positive")
        if self.jobs < 0:
            problems.append("--jobs must be 0 (one per core) or more")
        if not (self.winches in WINCH_MODES or (isinstance(self.winches, int)
                                                 and not isinstance(self.winches, bool)
                                                 and self.winches >= 1)):
            problems.append(f"--winches must be auto, per-thread or a number of winches >= 1, "
                            f"got {self.winches!r}")
        if not 0 < self.max_angle_deg <= 180:
            problems.append(f"--max-angle must be in (0, 180] degrees, got {self.max_angle_deg}")
        if self.poses < 3:
            problems.append("--poses must be at least 3")
        if not 0 < self.uniform_step < 1:
            problems.append("--uniform-step must be in (0, 1)")
        if self.anchor is not None and (len(self.anchor) != 3
                                        or not all(math.isfinite(x) for x in self.anchor)):
            problems.append("--anchor must be three finite numbers X,Y,Z (mm)")
        if str(self.sim.material).lower() not in MATERIALS:
            problems.append(f"--material must be one of {', '.join(MATERIALS)}, got "
                            f"{self.sim.material!r}")
        if problems:
            raise PatternError("; ".join(problems), where)

    def prop_tol(self, diagonal: float) -> float:
        """Shortfall (mm) that needs a prop on a sheet of this diagonal."""
        return self.prop_tolerance if self.prop_tolerance is not None else 0.005 * diagonal

    @property
    def asked_winches(self) -> int | None:
        """``--winches N``'s N; None for ``auto`` and ``per-thread``."""
        return self.winches if isinstance(self.winches, int) else None

    @property
    def timing(self) -> dict:
        return {"max_speed": self.max_speed} if self.duration is None else {"duration": self.duration}
