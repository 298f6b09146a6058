"""Lenient import with a record, and the import limits.

What cannot be read is an error; what can be read with a sensible guess is read, with a
warning naming the elements (an error with ``strict``): elements that draw nothing, a
pattern drawn without a boundary, crossings closer than the merge tolerance. Files larger
than the import limits are refused at once with the count. Inputs are generated here.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
import shapely

from stringfold.planner import PatternError, load_pattern
from stringfold.planner.cli import main
from stringfold.planner.patterns.limits import ImportLimits, LimitError
from stringfold.planner.patterns.noding import node_segments


def line(ident, x1, y1, x2, y2, colour="red"):
    return f'<line id="{ident}" x1="{x1}" y1="{y1}" x2="{x2}" y2="{y2}" stroke="{colour}"/>'


# -- elements that draw nothing -------------------------------------------------------

def test_moveto_only_path_is_skipped_with_a_warning_naming_it(write_svg, capsys):
    # As in a real Origami Simulator file: one stray moveto among the creases.
    path = write_svg(line("m1", 0, 50, 100, 50) + "\n" + '<path id="dot" d="M 20,20" stroke="red"/>')
    p = load_pattern(path)
    assert p.counts_by_assignment() == {"M": 1, "B": 4}
    (w,) = p.warnings
    assert w.startswith("skipped 1 element that draws nothing:") and f"{path}:4: <path id='dot'>" in w
    assert main(["inspect", str(path)]) == 0
    assert "<path id='dot'>" in capsys.readouterr().out


def test_many_empty_elements_listed_first_few_then_counted(write_svg):
    body = "".join(f'<path id="e{i}" d="M {i},{i}" stroke="blue"/>' for i in range(8))
    body += '<rect id="flat" x="5" y="5" width="0" height="10" stroke="red"/>'
    body += line("z", 30, 30, 30, 30, "blue") + line("v", 0, 40, 100, 40, "blue")
    p = load_pattern(write_svg(body))
    assert p.counts_by_assignment() == {"V": 1, "B": 4}
    (w,) = p.warnings
    assert "skipped 10 elements that draw nothing" in w and "<path id='e0'>" in w
    assert w.endswith("and 5 more")


def test_fold_edge_from_a_vertex_to_itself_is_skipped(tmp_path):
    doc = {"file_spec": 1.2, "frame_unit": "mm",
           "vertices_coords": [[0, 0], [100, 0], [100, 100], [0, 100]],
           "edges_vertices": [[0, 1], [1, 2], [2, 3], [3, 0], [0, 2], [2, 2]],
           "edges_assignment": ["B", "B", "B", "B", "V", "M"]}
    path = tmp_path / "p.fold"
    path.write_text(json.dumps(doc, indent=1))
    p = load_pattern(path)
    assert p.counts_by_assignment() == {"V": 1, "B": 4}
    assert any("edges_vertices[5]" in w and "draws nothing" in w for w in p.warnings)
    with pytest.raises(PatternError, match=r"edges_vertices\[5\]: the element draws nothing"):
        load_pattern(path, strict=True)


def test_a_file_where_nothing_draws_is_an_error(write_svg):
    with pytest.raises(PatternError, match="no crease or boundary element draws anything"):
        load_pattern(write_svg('<path d="M 1,1" stroke="red"/>', square=False))


# -- no boundary ------------------------------------------------------------------------

def test_no_boundary_outer_face_of_the_creases(write_svg):
    body = (line("s1", 0, 0, 100, 0) + line("s2", 100, 0, 100, 100) + line("s3", 100, 100, 0, 100)
            + line("s4", 0, 100, 0, 0) + line("d", 0, 0, 100, 100, "blue"))
    path = write_svg(body, square=False)
    p = load_pattern(path)
    assert p.counts_by_assignment() == {"V": 1, "B": 4}
    assert p.area == pytest.approx(100 * 100, rel=1e-5)
    (w,) = p.warnings
    assert "no sheet boundary" in w and "outer face" in w
    assert "4 elements lying on it became boundary" in w and "<line id='s3'>" in w
    # The sides are boundary creases, named by the elements that drew them.
    b = [c for c in p.creases if c.assignment.value == "B"]
    assert sorted(c.sources[0].element for c in b) == [f"<line id='s{i}'>" for i in range(1, 5)]
    assert all(c.fold_angle is None for c in b)


def test_no_boundary_convex_hull_with_a_crease_ending_on_it(write_svg):
    # Two crossing diagonals enclose no face: the outline is their convex hull. A valley
    # line ends on the hull's lower side, which is split there.
    body = line("a", 0, 0, 100, 100) + line("b", 0, 100, 100, 0) + line("t", 50, 100, 50, 50, "blue")
    p = load_pattern(write_svg(body, square=False))
    assert p.counts_by_assignment() == {"M": 2, "V": 1, "B": 4}
    assert p.area == pytest.approx(100 * 100, rel=1e-5)
    (w,) = p.warnings
    assert "convex hull" in w and "5 boundary edges added" in w
    on_side = np.flatnonzero(np.all(np.isclose(p.vertices, [50, 0], atol=1e-3), axis=1))
    assert len(on_side) == 1 and on_side[0] in p.intersections()


def test_no_boundary_creases_on_the_hull_become_boundary(write_svg):
    # A triangle with a valley line sticking out of its apex: the outer face does not hold
    # every crease, so the hull is the outline; the triangle's base lies on it.
    body = (line("base", 0, 100, 100, 100) + line("l", 0, 100, 50, 20) + line("r", 100, 100, 50, 20)
            + line("up", 50, 20, 50, 0, "blue"))
    p = load_pattern(write_svg(body, square=False))
    assert p.counts_by_assignment() == {"M": 2, "V": 1, "B": 3}
    assert p.area == pytest.approx(100 * 100 / 2, rel=1e-5)
    (w,) = p.warnings
    assert "1 element lying on it became boundary" in w and "<line id='base'>" in w
    assert "2 boundary edges added" in w


# -- crossings closer than the merge tolerance ----------------------------------------

def test_nearly_concurrent_creases_collapse_with_a_warning(write_svg):
    # Three creases drawn to meet near one point, a little apart: two of their crossings
    # merge, the third does not, so two creases share a short stretch (formerly refused
    # as "overlapping collinear creases").
    def at(ident, x, deg, colour):
        r = math.radians(deg)
        dx, dy = 30 * math.cos(r), 30 * math.sin(r)
        return line(ident, f"{x - dx:.4f}", f"{50 - dy:.4f}", f"{x + dx:.4f}", f"{50 + dy:.4f}", colour)

    p = load_pattern(write_svg(at("h", 50, 0, "red") + at("a", 50, 60, "blue") + at("b", 51, 80, "red")))
    (w,) = p.warnings
    assert "short stretch" in w and "<line id='b'> on" in w and "<line id='a'>" in w
    assert p.counts_by_assignment() == {"M": 3, "V": 1, "B": 4}


def test_creases_overlapping_along_a_line_are_still_refused(write_svg):
    body = line("a", 0, 50, 70, 50) + line("b", 30, 50, 100, 50, "blue")
    with pytest.raises(PatternError, match="overlapping collinear creases"):
        load_pattern(write_svg(body))


def test_crossing_near_an_end_shares_a_vertex():
    # b ends 0.05 past a (within the merge distance 0.1, outside the snap distance): the
    # crossing merges into b's end, and a passes through it (before, they crossed unnoded).
    p0 = np.array([[0.0, 0.0], [5.0, -5.0]])
    p1 = np.array([[10.0, 0.0], [5.0, 0.05]])
    g = node_segments(p0, p1, 0.1)
    assert len(g.vertices) == 4 and len(g.edges) == 3
    end_b = np.flatnonzero(np.all(np.isclose(g.vertices, [5.0, 0.05]), axis=1))[0]
    assert (g.edges[g.edge_segment == 0] == end_b).any()


# -- limits ---------------------------------------------------------------------------

def test_element_limit_refuses_with_the_count(write_svg, tmp_path):
    path = write_svg("".join(line(f"l{i}", 0, 10 * i + 20, 100, 10 * i + 20) for i in range(6)))
    with pytest.raises(LimitError, match=r"7 shape elements .* more than the limit of 5 "
                                         r"\(import limit max_elements\)") as info:
        load_pattern(path, limits=ImportLimits(max_elements=5))
    assert info.value.count == 7 and str(path) in str(info.value)
    # <use> instances count as they are drawn.
    used = write_svg('<defs><g id="g">' + "".join(line(f"u{i}", 0, 3 * i + 20, 100, 3 * i + 20)
                                                  for i in range(3))
                     + '</g></defs><use href="#g"/><use href="#g" y="10"/><use href="#g" y="20"/>',
                     name="use.svg")
    assert load_pattern(used).counts_by_assignment() == {"M": 9, "B": 4}
    with pytest.raises(LimitError, match="drawn"):
        load_pattern(used, limits=ImportLimits(max_elements=8))
    fold = tmp_path / "p.fold"
    fold.write_text(json.dumps({"vertices_coords": [[0, 0], [1, 0], [1, 1]],
                                "edges_vertices": [[0, 1], [1, 2], [2, 0]]}))
    with pytest.raises(LimitError, match="3 edges"):
        load_pattern(fold, limits=ImportLimits(max_elements=2))


def test_segment_limits(write_svg):
    path = write_svg('<path id="c" d="M 0,50 C 30,0 70,100 100,50" stroke="red"/>')
    load_pattern(path, epsilon=0.1, limits=ImportLimits(max_segments=2000))
    with pytest.raises(LimitError, match=r"<path id='c'>: too large to import: .* segments after "
                                         r"sampling curves"):
        # 150,000 samples: refused before they are computed
        load_pattern(path, epsilon=0.001, limits=ImportLimits(max_segments=100_000))
    pts = " ".join(f"{x},{50 + (x % 2)}" for x in range(100))
    poly = write_svg(f'<polyline points="{pts}" fill="none" stroke="blue"/>', name="poly.svg")
    with pytest.raises(LimitError, match="100 coordinate pairs in path and point data"):
        load_pattern(poly, limits=ImportLimits(max_segments=50))


def random_lines_svg(path, n, length, seed=1, boundary=True):
    """n random red/blue lines of about ``length`` (fraction of the 400 px sheet)."""
    rng = np.random.default_rng(seed)
    half = 200 * length
    c = rng.uniform(half + 1, 399 - half, (n, 2)) if length < 1 else rng.uniform(0, 400, (n, 2))
    ang = rng.uniform(0, math.pi, n)
    d = np.stack([np.cos(ang), np.sin(ang)], 1) * (half * rng.uniform(0.5, 1.0, n))[:, None]
    a, b = (c - d, c + d) if length < 1 else (c, rng.uniform(0, 400, (n, 2)))
    rows = [f'<svg xmlns="http://www.w3.org/2000/svg" width="400" height="400" viewBox="0 0 400 400">']
    if boundary:
        rows.append('<rect x="0" y="0" width="400" height="400" fill="none" stroke="#000"/>')
    rows += [line(f"l{i}", f"{a[i, 0]:.3f}", f"{a[i, 1]:.3f}", f"{b[i, 0]:.3f}", f"{b[i, 1]:.3f}",
                  "red" if i % 2 else "blue") for i in range(n)]
    path.write_text("\n".join(rows + ["</svg>"]))
    return path, a, b


def test_two_thousand_long_random_lines_are_refused_with_the_pair_count(tmp_path):
    path, a, b = random_lines_svg(tmp_path / "r.svg", 2000, length=1.0)
    lines = shapely.linestrings(np.stack([a, b], axis=1))
    i, j = shapely.STRtree(lines).query(lines)
    true_pairs = int((i < j).sum())  # about 870,000 (the boundary's four sides aside)
    with pytest.raises(LimitError, match="pairs of segments with overlapping bounding boxes") as info:
        load_pattern(path)
    assert info.value.count == pytest.approx(true_pairs, rel=0.05)
    assert "about" in str(info.value) and "max_segment_pairs" in str(info.value)


def test_two_thousand_short_random_lines_import_as_a_planar_graph(tmp_path):
    path, _, _ = random_lines_svg(tmp_path / "s.svg", 2000, length=0.1, seed=2)
    p = load_pattern(path, merge_tol=0.001)
    assert sum(p.counts_by_assignment().get(k, 0) for k in "MV") >= 2000
    # Planar: edges meet only at shared vertices.
    seg = p.vertices[p.edges]
    lines = shapely.linestrings(seg)
    i, j = shapely.STRtree(lines).query(lines, predicate="intersects")
    i, j = i[i < j], j[i < j]
    shared = (p.edges[i][:, :, None] == p.edges[j][:, None, :]).any(axis=(1, 2))
    assert shared.all(), f"{(~shared).sum()} edge pairs cross without a vertex"
