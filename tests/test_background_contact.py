"""The contact queries in the background thread: the same motion as in the foreground,
also where the barrier acts, and a forked child (the plan's side process) still steps."""
from __future__ import annotations

import multiprocessing

import numpy as np

from stringfold.planner import load_pattern
from stringfold.planner.mesh.meshing import mesh_pattern
from stringfold.planner.motion.folding import FoldSettings, fold_motion
from stringfold.planner.sim import background

TRIFOLD = """<svg xmlns="http://www.w3.org/2000/svg" width="100mm" height="40mm" viewBox="0 0 100 40">
<rect x="0" y="0" width="100" height="40" fill="none" stroke="#000"/>
<line x1="40" y1="0" x2="40" y2="40" stroke="blue"/>
<line x1="60" y1="0" x2="60" y2="40" stroke="blue"/>
</svg>"""


def _trifold(tmp_path):
    path = tmp_path / "trifold.svg"
    path.write_text(TRIFOLD)
    return mesh_pattern(load_pattern(path, epsilon=5.0), 5.0)


def test_background_queries_give_the_foreground_motion_bit_for_bit(tmp_path, monkeypatch):
    mesh = _trifold(tmp_path)
    monkeypatch.setenv("STRINGFOLD_BACKGROUND", "0")
    assert not background.enabled()
    alone = fold_motion(mesh, FoldSettings(poses=5))
    monkeypatch.setenv("STRINGFOLD_BACKGROUND", "1")
    beside = fold_motion(mesh, FoldSettings(poses=5))
    # the flaps meet: the barrier was in force and the line search refused steps
    assert alone.stop.by_contact and alone.metrics[-1]["min_clearance_mm"] > 0
    assert np.array_equal(alone.vertices, beside.vertices) and np.array_equal(alone.R, beside.R)
    assert (alone.iterations, alone.stop_reason) == (beside.iterations, beside.stop_reason)


def _fold_in_child(queue, mesh):
    motion = fold_motion(mesh, FoldSettings(poses=3, max_angle_deg=30))
    queue.put(motion.iterations)


def test_a_forked_child_folds_with_a_worker_of_its_own(tmp_path):
    mesh = _trifold(tmp_path)
    fold_motion(mesh, FoldSettings(poses=3, max_angle_deg=10))  # the parent's worker exists
    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    child = ctx.Process(target=_fold_in_child, args=(queue, mesh))
    child.start()
    child.join(60)
    alive = child.is_alive()
    if alive:
        child.kill()
    assert not alive, "the forked child hung on the parent's worker thread"
    assert child.exitcode == 0 and queue.get(timeout=5) > 0
