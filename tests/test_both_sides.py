"""Threads on both sides of the sheet in one plan (``--side both``, issue 14).

A thread on the front can only pull valleys (they fold towards it); mountains fold away
from it, so no front string spans them. With ``both`` every candidate is pruned by the rules
of its own side, the selection sees both sets, each thread runs to the anchor beyond its
own side, and a winch reels threads of one side only.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from stringfold.planner import load_pattern
from stringfold.planner.mesh.meshing import mesh_pattern
from stringfold.planner.plan.loops import Loop, loop_lengths, trace_loops
from stringfold.planner.plan.schedules import shared_winch_schedule
from stringfold.planner.plan.winch_search import loop_sides, winch_counts
from stringfold.planner.strings.candidates import candidate_strings
from stringfold.planner.strings.points import actuation_points


@pytest.fixture(scope="module")
def mesh():
    return mesh_pattern(load_pattern("builtin:curved-pleat", epsilon=10.0), 10.0)


def _valley_and_mountain(mesh, degrees=(0, 30, 60)):
    """Poses of the flat sheet folded about two lines: the right quarter rises to +z (a
    valley seen from the front), the left quarter falls to -z (a mountain)."""
    V0 = mesh.vertices
    lo, hi = np.percentile(V0[:, 0], [25, 75])
    poses = []
    for ang in np.radians(degrees):
        V = V0.copy()
        for mask, x0, sign in ((V0[:, 0] > hi, hi, 1.0), (V0[:, 0] < lo, lo, -1.0)):
            r = np.abs(V0[mask, 0] - x0)
            V[mask, 0] = x0 + np.sign(V0[mask, 0] - x0) * r * np.cos(ang)
            V[mask, 2] = sign * r * np.sin(ang)
        poses.append(V)
    return np.array(poses), lo, hi


def test_both_sides_pool_each_sides_survivors_pruned_by_its_own_rules(mesh):
    pts = actuation_points(mesh, "midpoints,panels:15")
    poses, lo, hi = _valley_and_mountain(mesh)
    front = candidate_strings(pts, mesh, poses, 10.0, "front")
    back = candidate_strings(pts, mesh, poses, 10.0, "back")
    both = candidate_strings(pts, mesh, poses, 10.0, "both")
    assert both.side == "both" and front.counts()["kept_back"] == 0
    counts = both.counts()
    assert counts["kept_front"] == front.kept.sum()
    # a pair kept on both sides is kept once, on the front
    assert counts["kept_back"] == (back.kept & ~front.kept).sum() > 0
    assert counts["after_pruning"] == counts["kept_front"] + counts["kept_back"]
    x = pts.position[:, 0]

    def spanning(c, side, x0):
        k = np.flatnonzero(c.kept & (c.sides == side))
        xa, xb = x[c.a[k]], x[c.b[k]]
        # ends clear of the fold line by an edge (an end on it folds with neither side)
        return int(((np.minimum(xa, xb) < x0 - 10) & (np.maximum(xa, xb) > x0 + 10)).sum())

    # front strings span the valley (right) but not the mountain (left); back ones the other way
    assert spanning(both, "front", hi) > 0 and spanning(both, "front", lo) == 0
    assert spanning(both, "back", lo) > 0 and spanning(both, "back", hi) == 0
    # "auto" still keeps one side
    assert candidate_strings(pts, mesh, poses, 10.0, "auto").side in ("front", "back")


def test_both_sides_anchor_strings_run_to_the_hole_beyond_their_side(mesh):
    pts = actuation_points(mesh, "midpoints")
    poses, _, _ = _valley_and_mountain(mesh)
    c = candidate_strings(pts, mesh, poses, 10.0, "both", anchors="below")
    holes = c.anchors.position
    assert len(holes) == 2  # one below each side
    anchored = np.flatnonzero(c.anchor & c.kept)
    assert len(anchored)
    for k in anchored:
        z = holes[c.b[k] - len(pts), 2]
        assert (z > 0) if c.sides[k] == "front" else (z < 0)


def test_the_count_cap_applies_to_the_pool(mesh):
    pts = actuation_points(mesh, "midpoints,panels:15")
    poses, _, _ = _valley_and_mountain(mesh)
    c = candidate_strings(pts, mesh, poses, 10.0, "both", max_count=20)
    assert c.kept.sum() == 20 and c.counts()["over_cap"] > 0


def test_strings_of_two_sides_are_never_traced_into_one_loop():
    pairs = np.array([[0, 1], [1, 2], [2, 3]])
    one = trace_loops(pairs)
    assert len(one) == 1 and one[0].points == [0, 1, 2, 3]
    loops = trace_loops(pairs, sides=np.array(["front", "back", "front"]))
    assert sorted((lp.side, sorted(lp.strings)) for lp in loops) == [
        ("back", [1]), ("front", [0]), ("front", [2])]


def test_each_open_thread_is_cut_to_the_anchor_of_its_side():
    V = np.array([[0.0, 0, 0], [10.0, 0, 0]])
    loops = [Loop([0, 1], [0], False, "front"), Loop([0, 1], [1], False, "back")]
    anchors = np.array([[5.0, 0, 12.0], [5.0, 0, -24.0]])
    got = loop_lengths(loops, np.arange(2), V, anchors)
    assert np.allclose(got, [10 + 2 * 13.0, 10 + 2 * np.hypot(5, 24)])
    # one anchor for all, as before
    assert np.allclose(loop_lengths(loops, np.arange(2), V, anchors[0]), 10 + 2 * 13.0)


def test_a_winch_reels_threads_of_one_side_only():
    t = np.linspace(0, 1, 5)
    reel = np.outer(t, [10.0, 10.0, 10.0, 30.0])
    L = 100.0 - reel
    sides = ["front", "back", "front", "back"]
    s = shared_winch_schedule(t, L, 2, max_speed=5.0, sides=sides)
    # the same profiles share a winch only within a side
    assert s.winch[0] == s.winch[2] and s.winch[1] == s.winch[3] and s.winch[0] != s.winch[1]
    # one winch is not enough for two sides: as many as sides
    assert s.winch.max() + 1 == 2
    assert shared_winch_schedule(t, L, 1, max_speed=5.0, sides=sides).winch.max() + 1 == 2
    three = shared_winch_schedule(t, L, 3, max_speed=5.0, sides=sides)
    assert three.winch.max() + 1 == 3
    for w in range(3):
        assert len({sides[q] for q in np.flatnonzero(three.winch == w)}) == 1
    # without sides, the two alike threads of the front and the back share
    assert shared_winch_schedule(t, L, 2, max_speed=5.0).winch[1] == 0


def test_the_winch_search_starts_at_the_number_of_sides():
    loops = [Loop([0, 1], [0], False, "front"), Loop([1, 2], [1], False, "back"),
             Loop([2, 3], [2], False, "back")]
    assert loop_sides(loops) == ["front", "back", "back"]
    assert loop_sides(loops[1:]) is None
    assert winch_counts(3, None, 2) == [2]
    assert winch_counts(5, None) == [1, 2, 3, 4]
    assert winch_counts(3, 1, 2) == [2]
    assert winch_counts(3, 2, 3) == []


def test_side_anchors_beyond_each_side_and_the_given_one_on_its_side(mesh):
    from stringfold.planner.motion.folding import FoldSettings, fold_motion
    from stringfold.planner.plan.rounds import side_anchors

    pleat = mesh_pattern(load_pattern("builtin:curved-pleat?pleats=3", epsilon=12.0), 12.0)
    motion = fold_motion(pleat, FoldSettings(poses=5))
    a = side_anchors(pleat, motion, "both")
    centre = motion.vertices[-1].mean(axis=0)
    assert a["front"][2] > centre[2] > a["back"][2]
    given = np.array([1.0, 2.0, -300.0])
    b = side_anchors(pleat, motion, "both", given)
    assert np.allclose(b["back"], given) and np.allclose(b["front"], a["front"])
    # one side: the given anchor is that side's, wherever it lies (as before)
    assert np.allclose(side_anchors(pleat, motion, "front", given)["front"], given)


@pytest.fixture(scope="module")
def both_plan(tmp_path_factory):
    """A small plan whose first round (auto: one side) misses a threshold too tight to
    meet, so it runs again with threads on both sides; written to a folder."""
    from stringfold.planner import PlanOptions, StringOptions, make_plan, save_plan

    pattern = load_pattern("builtin:curved-pleat?pleats=3", epsilon=12.0)
    plan = make_plan(pattern, PlanOptions(strings=StringOptions(omega=0.01, solutions=2),
                                          rounds=1, threshold=1e-4, winches="per-thread"),
                     edge_length=12.0, compare=False)
    folder = tmp_path_factory.mktemp("both") / "plan"
    record, _ = save_plan(plan, folder)
    return plan, record, folder


def test_auto_runs_a_missed_first_round_again_on_both_sides(both_plan):
    plan, _, folder = both_plan
    doc = json.loads((folder / "plan.json").read_text())
    assert not doc["validated"] and len(doc["rounds"]) == 2  # --rounds 1, and the retry
    one, both = doc["rounds"]
    assert one["candidates"]["side"] in ("front", "back") and both["candidates"]["side"] == "both"
    assert one["omega"] == both["omega"] and one["sampling"] == both["sampling"]
    assert both["candidates"]["kept_front"] > 0 and both["candidates"]["kept_back"] > 0
    # every thread of the retry runs on the side its string was pruned on
    sp = plan.string_plans[1]
    for res in plan.results:
        if res.round == 1:
            for lp in res.loops:
                assert {str(sp.pair_side[res.strings[k]]) for k in lp.strings} == {lp.side}


def test_a_plan_on_both_sides_says_each_threads_side_in_its_files(both_plan):
    from stringfold.planner.formats.plan_files import read_plan

    plan, record, folder = both_plan
    doc = json.loads((folder / "plan.json").read_text())
    assert doc["side"] in ("front", "back", "both")
    loops = doc["solutions"][doc["chosen"]]["loops"]
    sides = [lp["side"] for lp in loops]
    assert set(sides) <= {"front", "back"}
    assert set(doc["side_anchors_mm"]) == {"front", "back"}
    assert doc["side_anchors_mm"]["front"][2] > doc["side_anchors_mm"]["back"][2]
    for s in doc["solutions"]:
        assert all(lp["side"] in ("front", "back") for lp in s["loops"])
    back = read_plan(folder)  # checked against the schema
    assert [lp.side for lp in back.loops] == sides
    for lp, res_lp, path in zip(loops, plan.solution.loops, plan.solution.thread_path_mm):
        assert res_lp.side == lp["side"] and np.isclose(lp["thread_path_mm"], path, atol=1e-3)
    # the report's thread table has a side column and each rigging step names its side
    html = (folder / "report.html").read_text()
    assert "<th class='l'>side</th>" in html
    for lp in loops:
        assert f"<b>{lp['name']}</b> (winch " in html
        assert f"{lp['side']} side): " in html


def test_the_rigging_of_threads_on_two_sides_names_each_sides_anchor(both_plan):
    import copy

    from stringfold.planner.formats.plan_files import PlanRecord
    from stringfold.planner.formats.report import report_html

    _, record, _ = both_plan
    doc = copy.deepcopy(record.doc)
    loops = doc["solutions"][doc["chosen"]]["loops"]
    for q, lp in enumerate(loops):
        lp["side"] = "back" if q == 0 else "front"
    html = report_html(PlanRecord(doc, record.arrays))
    assert "Threads run on <b>both sides</b> of the sheet" in html
    assert f"on the <b>back</b>: {loops[0]['name']}" in html
    back = doc["side_anchors_mm"]["back"]
    assert f"Back threads: Anchor: ({back[0]:.1f}, {back[1]:.1f}, {back[2]:.1f}) mm" in html
    assert "<b>behind the printed side</b>" in html and "<b>in front of the printed side</b>" in html
    if not loops[0]["closed"]:
        assert "from the back anchor to hole" in html
