"""Does a schedule fold the sheet into the target? Simulate it and measure.

Threads are modelled as in the paper's eq. 15: what a winch controls is the sum of its
loop's string lengths; the legs from the loop's ends to the anchor are routing (through the
anchor hole under the sheet) and exert no other force. (Counting the legs as pulled length
was measured to drag the loop ends sideways: 12-23% of the diagonal off the target on the
built-in pleat, against 5% without.)

Measured on wavy pleats (1.9k faces, target to a 100-degree drive, modes on the
precreased sheet): one thread per string tracks far better than strings merged into
loops (7 strings: 7.1% as separate threads, 17% as 3 loops), and more strings help
(10 separate threads: at most 2.7% of the diagonal along the whole motion).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .loops import Loop
from .schedules import Schedule
from ..sim.alignment import hausdorff_rel
from .simulation import SimSettings, SimulatedMotion, simulate

__all__ = ["per_string_loops", "thread_segments", "target_thread_lengths", "with_anchors", "Validation",
           "validate_schedule", "find_props"]


def per_string_loops(pairs: np.ndarray) -> list[Loop]:
    """One thread per string: ``pairs`` (s, 2) actuation point ids."""
    return [Loop([int(a), int(b)], [k], False) for k, (a, b) in enumerate(np.asarray(pairs).tolist())]


def thread_segments(loops: list[Loop], point_vertex: np.ndarray) -> list[list[tuple[int, int]]]:
    """Per loop, its strings as mesh-vertex segments (the controlled length)."""
    out = []
    for lp in loops:
        v = point_vertex[lp.points]
        out.append([(int(a), int(b)) for a, b in zip(v[:-1], v[1:])])
    return out


def with_anchors(poses: np.ndarray, anchors: np.ndarray | None) -> np.ndarray:
    """(k, n + h, 3) float: the poses with the fixed holes appended as vertices n.."""
    if anchors is None or len(anchors) == 0:
        return poses
    holes = np.broadcast_to(np.asarray(anchors, float), (len(poses),) + np.shape(anchors))
    return np.concatenate([poses, holes], axis=1)


def target_thread_lengths(loops: list[Loop], point_vertex: np.ndarray, poses: np.ndarray,
                          anchors: np.ndarray | None = None) -> np.ndarray:
    """(k, q) float: each loop's string length at each pose (mm); ``anchors`` (h, 3): the
    holes anchor strings run to (ends ``n + h``)."""
    segs = thread_segments(loops, point_vertex)
    a = np.array([s[0] for th in segs for s in th])
    b = np.array([s[1] for th in segs for s in th])
    owner = np.repeat(np.arange(len(segs)), [len(th) for th in segs])
    poses = with_anchors(poses, anchors)
    d = np.linalg.norm(poses[:, a] - poses[:, b], axis=2)
    return np.stack([np.bincount(owner, weights=row, minlength=len(segs)) for row in d])


@dataclass
class Validation:
    """A simulated schedule against the target.

    ``hausdorff_rel`` (k,): distance at each scheduled time over the sheet diagonal (the
    target pose at the same fold progress); ``accepted`` when its maximum is within the
    threshold.
    """

    hausdorff_rel: np.ndarray
    threshold: float
    simulated: SimulatedMotion

    @property
    def hausdorff_rel_max(self) -> float:
        return float(self.hausdorff_rel.max())

    @property
    def accepted(self) -> bool:
        return self.hausdorff_rel_max <= self.threshold


def validate_schedule(mesh, motion, loops: list[Loop], point_vertex: np.ndarray,
                      schedule: Schedule, threshold: float = 0.05,
                      settings: SimSettings | None = None, progress=None,
                      props: list[tuple[int, float]] | None = None,
                      anchors: np.ndarray | None = None) -> Validation:
    """Simulate ``schedule`` and compare every step with the target pose of the same t.

    The target pose at a time is the motion's pose nearest in fold progress. ``props``
    ``(thread, length)`` put a spacer of that length along the thread's strings.
    ``anchors`` (h, 3): the holes of anchor strings (thread ends ``n + h``).
    """
    segments = thread_segments(loops, point_vertex)
    spacers = None
    if props:
        spacers = ([segments[k] for k, _ in props], [length for _, length in props])
    fixed = np.zeros((1, 3)) if anchors is None or len(anchors) == 0 else np.asarray(anchors, float)
    sim = simulate(mesh, segments, fixed, schedule.t, schedule.lengths, settings,
                   props=spacers, progress=progress)
    diag = mesh.pattern.diagonal
    nearest = np.abs(motion.t[None, :] - schedule.t[:, None]).argmin(axis=1)
    h = np.array([hausdorff_rel(motion.vertices[k], V, diag) for k, V in zip(nearest, sim.vertices)])
    return Validation(h, threshold, sim)


def find_props(final_target: np.ndarray, final_simulated: np.ndarray, tol: float):
    """Strings that end too short, and the prop (spacer) length that fixes each.

    Parameters
    ----------
    final_target, final_simulated : (q,) float
        Each thread's string length at t = 1 in the target and in the simulation.
    tol : float
        Shortfall (mm) that needs a prop.

    Returns
    -------
    list of (int, float)
        ``(thread, prop_length_mm)``.
    """
    short = np.flatnonzero(final_simulated < final_target - tol)
    return [(int(k), float(final_target[k])) for k in short]
