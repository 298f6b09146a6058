"""SVG features: colours, transforms, curves, styles, units, y axis."""
from __future__ import annotations

import math

import numpy as np
import pytest

from stringfold.planner import PatternError, load_pattern
from stringfold.planner.patterns.svg import classify_colour, parse_colour


@pytest.mark.parametrize("text, letter", [
    ("#000", "B"), ("#000000", "B"), ("black", "B"), ("rgb(0, 0, 0)", "B"),
    ("#F00", "M"), ("#ff0000", "M"), ("red", "M"), ("rgb(255,0,0)", "M"),
    ("#00f", "V"), ("Blue", "V"), ("#0f0", "C"), ("green", "C"), ("#ff0", "F"),
    ("#f0f", "U"), ("magenta", "U"),
    # svgelements' colour model: HSL, alpha, CSS 4 forms, percentages, other names
    ("hsl(0,100%,50%)", "M"), ("hsl(240deg 100% 50%)", "V"), ("#ff0000ff", "M"),
    ("#f00f", "M"), ("rgba(0,0,255,0.5)", "V"), ("rgb(0 0 255 / 50%)", "V"),
    ("rgb(100%,0%,0%)", "M"), ("lime", "C"), ("#ff00", "F"), ("Fuchsia", "U"),
])
def test_colours(text, letter):
    assert classify_colour(text).value == letter


@pytest.mark.parametrize("text", ["#123456", "orange", "rgb(1,2,3)", "url(#g)", "#ff000",
                                  "darkred", "bogus", "rgb(10%,0,0)", "rgb(255,0,0",
                                  "hsl(0,100,50)", "none", "transparent"])
def test_unknown_colours(text):
    # svgelements reads unknown text as black: it must not become a boundary here.
    assert classify_colour(text) is None


def test_parse_colour_alpha_as_written():
    assert parse_colour("rgba(255,0,0,0.5)") == (255, 0, 0, 0.5)
    assert parse_colour("#ff000080") == (255, 0, 0, pytest.approx(128 / 255))
    assert parse_colour("darkred") == (139, 0, 0, 1.0)
    assert parse_colour("green") == (0, 255, 0, 1.0)  # Origami Simulator's green


def test_colour_alpha_scales_the_fold_angle(write_svg):
    p = load_pattern(write_svg(
        '<line x1="0" y1="30" x2="100" y2="30" stroke="rgba(0,0,255,0.5)"/>'
        '<line x1="0" y1="60" x2="100" y2="60" stroke="hsla(0,100%,50%,0.25)" '
        'stroke-opacity="0.5"/>'))
    angles = sorted(round(math.degrees(c.fold_angle), 6) for c in p.creases if c.assignment.folds)
    assert angles == [-22.5, 90.0]


def test_unknown_colour_names_its_rgb_and_the_nearest(write_svg):
    p = load_pattern(write_svg('<line id="d" x1="0" y1="50" x2="100" y2="50" stroke="darkred"/>'))
    (w,) = p.warnings
    assert "'darkred' (rgb(139,0,0); nearest: red = mountain, 1x" in w and "<line id='d'>" in w


def test_y_axis_flipped_so_the_pattern_reads_as_drawn(write_svg):
    # A valley line near the top of the drawing (small SVG y) is near the top (large y).
    p = load_pattern(write_svg('<line x1="0" y1="10" x2="100" y2="10" stroke="blue"/>'))
    (crease,) = [c for c in p.creases if c.assignment.value == "V"]
    assert np.allclose(p.crease_points(crease)[:, 1], 90.0)


def test_units_from_width_and_viewbox(write_svg):
    head = '<svg xmlns="http://www.w3.org/2000/svg" width="20cm" height="20cm" viewBox="0 0 100 100">'
    p = load_pattern(write_svg("", head=head))
    assert p.bbox[2] == pytest.approx(200.0)
    q = load_pattern(write_svg("", head='<svg xmlns="http://www.w3.org/2000/svg">'))
    assert q.bbox[2] == pytest.approx(100 * 25.4 / 96)  # px at 96 per inch
    assert load_pattern(write_svg(""), width=50).bbox[2] == pytest.approx(50)
    assert load_pattern(write_svg(""), scale=2).bbox[2] == pytest.approx(200)


def test_ancestor_transforms(write_svg):
    body = ('<g transform="translate(50,0)"><g transform="scale(0.5)">'
            '<line x1="0" y1="0" x2="0" y2="200" stroke="red"/></g></g>')
    p = load_pattern(write_svg(body))
    (c,) = [c for c in p.creases if c.assignment.value == "M"]
    pts = p.crease_points(c)
    assert np.allclose(pts[:, 0], 50.0)
    assert sorted(pts[[0, -1], 1]) == pytest.approx([0.0, 100.0])


def test_bezier_sampled_at_epsilon(write_svg):
    body = '<path d="M 0 50 C 30 0, 70 100, 100 50" stroke="blue" fill="none"/>'
    p = load_pattern(write_svg(body), epsilon=2.0)
    (c,) = [c for c in p.creases if c.assignment.value == "V"]
    pts = p.crease_points(c)
    steps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    assert steps.max() <= 2.0 + 1e-9
    assert steps.min() > 1.5  # arc-length spacing, not parameter spacing
    # Samples lie on the curve: check against the Bezier formula (y flipped).
    t = np.linspace(0, 1, 2001)[:, None]
    ctrl = np.array([[0, 50], [30, 0], [70, 100], [100, 50]], float)
    curve = ((1 - t) ** 3 * ctrl[0] + 3 * (1 - t) ** 2 * t * ctrl[1]
             + 3 * (1 - t) * t**2 * ctrl[2] + t**3 * ctrl[3])
    curve[:, 1] = 100 - curve[:, 1]
    d = np.min(np.linalg.norm(pts[:, None] - curve[None], axis=2), axis=1)
    assert d.max() < 0.05


def test_arcs_circles_and_every_element_type(write_svg):
    body = """
    <path d="M 10 80 A 20 20 0 0 1 50 80" stroke="red" fill="none"/>
    <circle cx="70" cy="30" r="10" stroke="blue" fill="none"/>
    <ellipse cx="30" cy="30" rx="10" ry="5" stroke="#f0f" fill="none"/>
    <polyline points="5,5 15,5 15,15" stroke="#ff0" fill="none"/>
    <polygon points="60,60 80,60 70,75" stroke="#ff0" fill="none"/>
    <line x1="90" y1="10" x2="90" y2="90" stroke="red"/>
    """
    p = load_pattern(write_svg(body), epsilon=1.0)
    counts = p.counts_by_assignment()
    # arc + line (M), circle (V, closed), ellipse (U, closed), polyline corner -> 2 F,
    # triangle -> 3 F, four sides
    assert counts == {"M": 2, "V": 1, "F": 5, "U": 1, "B": 4}
    circle = next(c for c in p.creases if c.assignment.value == "V")
    assert circle.closed
    r = np.linalg.norm(p.crease_points(circle) - [70, 70], axis=1)
    assert np.allclose(r, 10, atol=1e-6)
    arc = next(c for c in p.creases if c.assignment.value == "M" and len(c.vertices) > 2)
    assert np.linalg.norm(p.crease_points(arc) - [30, 20], axis=1) == pytest.approx(20, abs=1e-4)


def test_css_stylesheet_and_style_attribute(write_svg):
    body = """
    <style>.mtn { stroke: #FF0000 } line.val { stroke: blue }</style>
    <line class="mtn" x1="20" y1="0" x2="20" y2="100"/>
    <line class="val" x1="40" y1="0" x2="40" y2="100"/>
    <line x1="60" y1="0" x2="60" y2="100" style="stroke:#0000ff;stroke-opacity:0.5"/>
    <g stroke="red" opacity="0.5"><line x1="80" y1="0" x2="80" y2="100"/></g>
    """
    p = load_pattern(write_svg(body))
    got = sorted((c.assignment.value, round(math.degrees(c.fold_angle)))
                 for c in p.creases if c.assignment.folds)
    assert got == [("M", -180), ("M", -90), ("V", 90), ("V", 180)]


def test_crossing_creases_split_and_share_the_intersection(write_svg):
    body = ('<line x1="0" y1="0" x2="100" y2="100" stroke="red"/>'
            '<line x1="0" y1="100" x2="100" y2="0" stroke="blue"/>')
    p = load_pattern(write_svg(body))
    assert p.counts_by_assignment() == {"M": 1, "V": 1, "B": 4}
    centre = np.flatnonzero(np.all(np.isclose(p.vertices, 50.0), axis=1))
    assert len(centre) == 1
    for c in p.creases:
        if c.assignment.folds:
            assert centre[0] in c.vertices
    assert centre[0] in p.intersections()


def test_near_vertices_merged(write_svg):
    # The crease stops 0.3 px short of the corner: merged (Origami Simulator merges within
    # 3 px, here capped at a third of the sampling distance).
    body = '<line x1="0.3" y1="0" x2="100" y2="99.7" stroke="red"/>'
    p = load_pattern(write_svg(body))
    corner = np.flatnonzero(np.all(np.isclose(p.vertices, [0, 100]), axis=1))
    (m,) = [c for c in p.creases if c.assignment.value == "M"]
    assert corner[0] in m.vertices[[0, -1]]


def test_unknown_colour_warns_and_strict_fails(write_svg):
    path = write_svg('<line x1="0" y1="0" x2="100" y2="100" stroke="#123456"/>'
                     '<line x1="0" y1="50" x2="100" y2="50" stroke="orange"/>')
    p = load_pattern(path)
    assert len(p.warnings) == 1 and "#123456" in p.warnings[0] and "orange" in p.warnings[0]
    with pytest.raises(PatternError, match=r"unknown stroke colours.*#123456.*orange"):
        load_pattern(path, strict=True)


def test_builtin_patterns_are_parametric():
    assert load_pattern("builtin:curved-pleat").counts_by_assignment() == {"M": 3, "V": 2, "B": 4}
    p = load_pattern("builtin:curved-pleat?pleats=4&width=200&height=100")
    assert p.counts_by_assignment() == {"M": 2, "V": 2, "B": 4}
    assert list(p.bbox) == pytest.approx([0, 0, 200, 100])
    s = load_pattern("builtin:straight-crease?angle=60")
    (v,) = [c for c in s.creases if c.assignment.value == "V"]
    assert math.degrees(v.fold_angle) == pytest.approx(60)
    c = load_pattern("builtin:curved-crease")
    assert c.counts_by_assignment() == {"V": 1, "B": 4}
    with pytest.raises(PatternError, match="unknown built-in pattern"):
        load_pattern("builtin:nope")
    with pytest.raises(PatternError, match="unknown parameter"):
        load_pattern("builtin:curved-pleat?folds=3")


def test_inkscape_style_file(tmp_path):
    """As Inkscape saves it: mm document, a layer with a matrix transform, styles."""
    path = tmp_path / "inkscape.svg"
    path.write_text("""<?xml version="1.0" encoding="UTF-8" standalone="no"?>
<svg xmlns:inkscape="http://www.inkscape.org/namespaces/inkscape"
   xmlns:sodipodi="http://sodipodi.sourceforge.net/DTD/sodipodi-0.dtd"
   xmlns="http://www.w3.org/2000/svg" width="210mm" height="150mm" viewBox="0 0 210 150">
  <sodipodi:namedview id="base" inkscape:document-units="mm"/>
  <defs><path id="unused" d="M 0 0 L 500 500" style="stroke:#ff0000"/></defs>
  <g inkscape:label="Layer 1" inkscape:groupmode="layer" transform="matrix(1,0,0,1,10,10)">
    <rect style="fill:none;stroke:#000000;stroke-width:0.26" width="190" height="130" x="0" y="0"/>
    <path style="fill:none;stroke:#ff0000;stroke-width:0.26;stroke-opacity:0.5"
          d="m 60,0 c -20,40 20,90 0,130"/>
    <path style="fill:none;stroke:#0000ff" d="M 130,0 V 130"/>
    <text x="5" y="5" style="stroke:#ff0000">label</text>
  </g>
</svg>
""")
    p = load_pattern(path)
    assert p.counts_by_assignment() == {"M": 1, "V": 1, "B": 4}
    assert list(p.bbox) == pytest.approx([0, 0, 190, 130])
    m = next(c for c in p.creases if c.assignment.value == "M")
    assert math.degrees(m.fold_angle) == pytest.approx(-90)
    v = next(c for c in p.creases if c.assignment.value == "V")
    assert np.allclose(p.crease_points(v)[:, 0], 130)


def test_fold_with_faces_only(tmp_path):
    import json

    path = tmp_path / "faces.fold"
    path.write_text(json.dumps({
        "file_spec": 1.1, "frame_unit": "cm",
        "vertices_coords": [[0, 0], [10, 0], [10, 10], [0, 10]],
        "faces_vertices": [[0, 1, 2], [0, 2, 3]],
    }))
    p = load_pattern(path)
    assert p.counts_by_assignment() == {"U": 1, "B": 4}
    assert p.bbox[2] == pytest.approx(100.0)  # cm
    assert any("faces_vertices" in w for w in p.warnings)
