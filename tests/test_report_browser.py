"""report.html as the operator sees it: rendered in headless Chromium (issue 15).

The page, made from the small plan in ``tests/data/plan_small``, must load without console
errors, uncaught exceptions or failed loads, fetch nothing but its own data URIs, and show
every figure (each ``<img id="fig-KEY">`` of ``report.FIGURES`` decoded, with a size on
the page) and its tables. Chromium is the Debian package ``chromium`` (``.ci/run`` installs
it when absent); where it is not installed, the browser tests skip and say so (one that is
installed but does not start fails in CI, skips elsewhere). The DevTools client is
``tests/headless_chromium.py`` (standard library only). The page's
content (consecutive hole numbers, holes near the edge flagged, labels clear of each other,
anchor wording, strain labels, hidden curves) is checked without the browser.
"""
from __future__ import annotations

import itertools
import os
import re
from pathlib import Path

import numpy as np
import pytest

from stringfold.planner.formats import report, report_figures as figures, report_layout as layout
from stringfold.planner.formats.plan_files import read_plan

from headless_chromium import Chromium, DevToolsError, find_chromium

PLAN = Path(__file__).parent / "data" / "plan_small"

PROBE = """(() => {
  const figs = [...document.querySelectorAll("img[id^='fig-']")].map(i => {
    const r = i.getBoundingClientRect();
    return {id: i.id, complete: i.complete, w: i.naturalWidth, h: i.naturalHeight,
            shown_w: r.width, shown_h: r.height, src: i.src.slice(0, 22)};
  });
  const tables = [...document.querySelectorAll("table")].map(t => t.rows.length);
  return {figs, tables, images: document.images.length, title: document.title,
          h2: [...document.querySelectorAll("h2")].map(h => h.textContent)};
})()"""


@pytest.fixture(scope="module")
def record():
    return read_plan(PLAN)


@pytest.fixture(scope="module")
def page(record, tmp_path_factory):
    """report.html of the small plan, with one extra section as the demo adds, on disk."""
    text = report.report_html(record, [("Rehearsal on the emulated rig", "<p>rehearsed</p>")])
    path = tmp_path_factory.mktemp("report") / "report.html"
    path.write_text(text, encoding="utf-8")
    return path, text


@pytest.fixture(scope="module")
def browser():
    exe = find_chromium()
    if exe is None:
        pytest.skip("headless Chromium not installed (Debian: apt-get install -y chromium; "
                    ".ci/run installs it; or set CHROMIUM to its path)")
    try:
        with Chromium(exe) as b:
            yield b
    except DevToolsError as exc:  # installed but does not start (missing libraries ...)
        if os.environ.get("CI"):
            pytest.fail(f"headless Chromium at {exe} does not start: {exc}")
        pytest.skip(f"headless Chromium at {exe} does not start here: {exc}")


def test_the_harness_sees_console_errors_exceptions_and_failed_loads(browser, tmp_path):
    bad = tmp_path / "bad.html"
    bad.write_text("<!DOCTYPE html><html><body><img src='missing.png'>"
                   "<script>console.error('boom'); undefinedFunction();</script></body></html>")
    seen = browser.load(bad.as_uri())
    text = "\n".join(seen.errors)
    assert "console.error: boom" in text
    assert "undefinedFunction" in text
    assert "ERR_FILE_NOT_FOUND" in text and "missing.png" in text


def test_report_loads_in_chromium_without_errors_and_shows_every_figure(browser, page, record):
    path, _ = page
    seen = browser.load(path.as_uri(), PROBE)
    assert seen.errors == []
    assert seen.exceptions == []
    fetched = [u for u in seen.requests if not u.startswith(("data:", "file:"))]
    assert fetched == []  # self-contained: no network
    r = seen.result
    figs = {f["id"]: f for f in r["figs"]}
    assert set(figs) == {f"fig-{key}" for key in report.FIGURES}
    assert r["images"] == len(report.FIGURES)
    for f in figs.values():
        assert f["complete"] and f["w"] > 100 and f["h"] > 100, f
        assert f["shown_w"] > 100 and f["shown_h"] > 50, f
        assert f["src"].startswith("data:image/png;base64")
    assert "Rehearsal on the emulated rig" in r["h2"]
    holes = record.holes
    # the thread colour table, the holes to punch, one row per thread / hole (+ header)
    assert len(record.solution["loops"]) + 1 in r["tables"]
    assert len(holes) + 1 in r["tables"]


def test_holes_are_numbered_consecutively_and_name_their_plan_json_point(page, record):
    _, text = page
    rows = layout.hole_rows(record)
    assert [r["label"] for r in rows] == [f"P{k}" for k in range(1, len(rows) + 1)]
    ids = [h["id"] for h in record.holes]
    assert [r["id"] for r in rows] == ids and ids != list(range(len(ids)))  # plan.json skips
    for r in rows:
        assert f"<td class='l'>{r['label']}</td>" in text
        assert f"actuation_points[{r['id']}]" in text
    assert f"P{len(rows) + 1}<" not in text


def test_holes_nearer_the_edge_than_the_margin_are_flagged(page, record):
    _, text = page
    rows = layout.hole_rows(record)
    # the crease ends on the sheet's outline are on the edge; the two inner points 37.5 mm in
    assert [round(r["edge_mm"], 1) for r in rows] == [0.0, 0.0, 0.0, 0.0, 37.5, 37.5]
    assert [r["near_edge"] for r in rows] == [True] * 4 + [False] * 2
    assert "4 of 6 holes lie closer than 2 mm to the sheet's edge</b> (P1, P2, P3, P4)" in text
    wide = layout.hole_rows(record, margin_mm=40.0)  # the margin is configurable
    assert all(r["near_edge"] for r in wide)


def test_edge_distance_reaches_inner_boundaries():
    a = np.array([[0.0, 0.0], [10.0, 0.0]])
    b = np.array([[10.0, 0.0], [10.0, 10.0]])
    d = layout.edge_distance(np.array([[5.0, 2.0], [12.0, 5.0], [-3.0, -4.0]]), a, b)
    np.testing.assert_allclose(d, [2.0, 2.0, 5.0])


def test_pattern_labels_do_not_overlap(record):
    fig, placer = figures.pattern_figure(record)
    try:
        n = len(record.holes) + len(record.solution["loops"])
        assert len(placer.boxes) == n
        for a, b in itertools.combinations(placer.boxes, 2):
            assert not layout.LabelPlacer.overlaps(a, [b]), (a, b)
        for box in placer.boxes:
            assert not layout.LabelPlacer.overlaps(box, placer.obstacles)
    finally:
        layout.mpl_pyplot().close(fig)


def test_anchor_and_strain_wording(page, record):
    _, text = page
    x, y, z = record.doc["anchor_mm"]
    assert z > 0 and record.doc["side"] == "front"
    assert f"Anchor: ({x:.1f}, {y:.1f}, {z:.1f}) mm" in text
    assert "<b>in front of the printed side</b>" in text
    assert "below the folded model" not in text
    assert "max strain of the target motion" in text
    assert "max strain, simulated sheet" in text
    assert text.count(report.STRAIN_MEANS) >= 2
    assert not re.search(r"(?<!motion )strain at most", text)


def test_a_target_motion_folded_again_adaptively_says_why(record):
    import copy

    again = copy.copy(record)
    again.doc = copy.deepcopy(record.doc)
    why = "the uniform motion's last step was 5.8 times its median step"
    again.doc["motion"].update(steps="adaptive", last_pose_jump=5.8, why=why)
    text = report.report_html(again)
    assert f"{again.doc['motion']['stop_reason']}; {why}" in text.replace("&#x27;", "'")
    assert why not in report.report_html(record).replace("&#x27;", "'")


def test_curves_hidden_under_another_are_named():
    t = np.linspace(0, 1, 5)
    curves = [("chosen", t, t), ("uniform", t, t ** 2), ("props", t, t ** 2 + 1e-4)]
    assert figures.hidden_curves(curves) == [("uniform", "props", "")]
    x = np.linspace(0, 1, 21)  # coincide up to t = 0.6 on other sample times, then part
    a = ("uniform", x, np.where(x <= 0.6, x, 0.6 + 2 * (x - 0.6)))
    b = ("props", x[::2], np.where(x[::2] <= 0.6, x[::2], 0.6 - (x[::2] - 0.6)))
    assert figures.hidden_curves([a, b]) == [("uniform", "props", "t 0.00-0.60")]
    assert figures.hidden_curves([a, ("far", x, x + 1)]) == []


def test_many_threads_get_distinct_colours_and_one_schedule_panel_each():
    for n in (5, 10, 12, 25):
        assert len(set(layout.thread_colours(n))) == n
    fig, axes, panels = figures.thread_panels(12, "time (s)", "length (mm)")
    try:
        assert len(panels) == 12 and sum(a.get_visible() for a in axes.ravel()) == 12
        assert all(a.get_xlabel() for a in panels[-5:])  # under the lowest panel of each column
    finally:
        layout.mpl_pyplot().close(fig)


def test_scale_bar_lengths():
    assert [figures.nice_length(x) for x in (67.5, 9.9, 250.0, 1.0)] == [50.0, 5.0, 200.0, 1.0]


def test_crowded_labels_move_apart_with_leader_lines():
    plt = layout.mpl_pyplot()
    fig, ax = plt.subplots(figsize=(4, 4))
    try:
        ax.set_xlim(0, 100)
        ax.set_ylim(0, 100)
        placer = layout.LabelPlacer(fig, ax)
        placer.block([50, 50], 6.0)
        for q in range(12):  # twelve labels that all want the same spot
            placer.place(f"L{q + 1}", [[50, 50]], owner=f"L{q + 1}", fontsize=8)
        assert len(placer.boxes) == 12 and placer.leaders >= 11
        for a, b in itertools.combinations(placer.boxes, 2):
            assert not layout.LabelPlacer.overlaps(a, [b]), (a, b)
        assert not any(layout.LabelPlacer.overlaps(b, placer.obstacles) for b in placer.boxes)
    finally:
        plt.close(fig)


def test_open_threads_leave_the_sheet_at_both_ends_towards_the_anchor(record):
    legs = figures.thread_legs(record)
    anchor = np.asarray(record.doc["anchor_mm"], float)
    assert len(legs) == len(record.solution["loops"])
    for lp, ends in zip(record.solution["loops"], legs):
        assert not lp["closed"]
        assert [p for p, _ in ends] == [lp["points"][0], lp["points"][-1]]
        for _, end in ends:
            np.testing.assert_array_equal(end, anchor)
