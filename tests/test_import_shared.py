"""Every third-party pattern loads, with the creases the file holds."""
from __future__ import annotations

import json
import math
from collections import Counter

import numpy as np
import pytest

from stringfold.planner import load_pattern

# Crease polylines per assignment, counted from each file by hand: a path with several
# subpaths draws several creases, a rect draws four sides, a curve (also one drawn in
# pieces that continue smoothly, as in the Huffman tower) is one crease; black lines
# inside the sheet (curvedcrease2) are read as flat F creases.
SVG_EXPECTED = {
    # 5 curved paths (3 red, 2 blue) and a rect
    "Curved_wavy_pleats.svg": {"M": 3, "V": 2, "B": 4},
    # red path with two subpaths, blue path with one, boundary path of four sides
    "SimpleFolds_simpleVertex.svg": {"M": 2, "V": 1, "B": 4},
    # two red diagonals, two blue lines (opacity 0.5), a rect
    "Bases_waterbombBase.svg": {"M": 2, "V": 2, "B": 4},
    # one red and one blue segment path, ten yellow lines, a rect
    "Bistable_curvedPleatSimple.svg": {"M": 1, "V": 1, "F": 10, "B": 4},
    # 137 red and 150 blue subpaths, a 28-piece boundary making four sides
    "Tessellations_miura-ori.svg": {"M": 137, "V": 150, "B": 4},
    # four blue polylines of pieces; 45 black segments inside the sheet become 21 F lines
    "Curved_curvedcrease2.svg": {"V": 4, "F": 21, "B": 4},
    # pre-split curves: one blue wave, 46 red curves and lines, 284 yellow facet lines,
    # 13 magenta pieces on two lines, 12 black pieces on four sides
    "Curved_huffmanTower.svg": {"M": 46, "V": 1, "F": 284, "U": 2, "B": 4},
}


@pytest.mark.parametrize("name", sorted(SVG_EXPECTED))
def test_svg_counts(shared_patterns, name):
    p = load_pattern(shared_patterns / "origamisimulator" / name)
    assert p.counts_by_assignment() == SVG_EXPECTED[name]


def test_wavy_pleats_square_sheet(shared_patterns):
    p = load_pattern(shared_patterns / "origamisimulator" / "Curved_wavy_pleats.svg")
    x0, y0, x1, y1 = p.bbox
    assert (x0, y0) == (0.0, 0.0)
    # 425.2 px at 96 px per inch
    assert x1 == pytest.approx(425.2 * 25.4 / 96, rel=1e-6)
    assert y1 == pytest.approx(x1, rel=1e-6)
    assert p.area == pytest.approx(x1 * y1, rel=1e-9)
    # Origami Simulator: opacity 1 -> 180 degrees, mountain negative.
    for c in p.creases:
        if c.assignment.value == "M":
            assert c.fold_angle == pytest.approx(-math.pi)
        elif c.assignment.value == "V":
            assert c.fold_angle == pytest.approx(math.pi)


def test_opacity_sets_target_angle(shared_patterns):
    p = load_pattern(shared_patterns / "origamisimulator" / "Bases_waterbombBase.svg")
    angles = sorted(round(math.degrees(c.fold_angle)) for c in p.creases if c.assignment.folds)
    assert angles == [-180, -180, 90, 90]
    h = load_pattern(shared_patterns / "origamisimulator" / "Curved_huffmanTower.svg")
    v = [math.degrees(c.fold_angle) for c in h.creases if c.assignment.value == "V"]
    assert v == [pytest.approx(54.0)]  # opacity 0.3
    hinge = [c.fold_angle for c in h.creases if c.assignment.value == "U"]
    assert hinge and all(a is None for a in hinge)
    facets = [c.fold_angle for c in h.creases if c.assignment.value == "F"]
    assert all(a == 0.0 for a in facets)


FOLD_FILES = ["crane-cp-bmvfcj.fold", "diagonal-cp.fold", "simple.fold", "square-twist.fold"]


@pytest.mark.parametrize("name", FOLD_FILES)
def test_fold_edges_by_assignment(shared_patterns, name):
    """The pattern has the file's edges: per assignment, as many and as long."""
    path = shared_patterns / "fold" / name
    doc = json.loads(path.read_text())
    p = load_pattern(path)
    assert Counter(p.edge_assignment.tolist()) == Counter(doc["edges_assignment"])
    # Lengths per assignment, relative to the boundary's (the file has no unit).
    v = np.array(doc["vertices_coords"], float)
    e = np.array(doc["edges_vertices"])
    file_len = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)
    ours = np.linalg.norm(p.vertices[p.edges[:, 0]] - p.vertices[p.edges[:, 1]], axis=1)
    a_file = np.array(doc["edges_assignment"])
    a_ours = p.edge_assignment
    ratio = ours[a_ours == "B"].sum() / file_len[a_file == "B"].sum()
    for a in set(doc["edges_assignment"]):
        assert ours[a_ours == a].sum() == pytest.approx(ratio * file_len[a_file == a].sum(), rel=1e-9)


def test_fold_crease_counts(shared_patterns):
    """Collinear edges through a vertex where nothing else of their kind meets are one crease."""
    counts = {n: load_pattern(shared_patterns / "fold" / n).counts_by_assignment() for n in FOLD_FILES}
    assert counts["diagonal-cp.fold"] == {"V": 1, "B": 4}
    assert counts["square-twist.fold"] == {"M": 8, "V": 4, "B": 4}
    crane = counts["crane-cp-bmvfcj.fold"]
    assert set(crane) == set("BMVFCJU")
    assert crane["C"] == 1 and crane["B"] == 4


def test_fold_folded_form_is_unfolded(shared_patterns):
    p = load_pattern(shared_patterns / "fold" / "simple.fold")
    assert p.counts_by_assignment() == {"M": 2, "V": 1, "B": 3}
    assert any("unfolded" in w for w in p.warnings)
    # Unfolding keeps edge lengths: the V edge (length 2) and the B edge (sqrt 2) of the file.
    v_edge = p.edges[p.edge_assignment == "V"][0]
    b_len = np.linalg.norm(np.diff(p.vertices[p.edges[p.edge_assignment == "B"]], axis=1), axis=2)
    assert np.linalg.norm(np.diff(p.vertices[v_edge], axis=0)) / b_len.min() == pytest.approx(2 / math.sqrt(2))


def test_fold_no_unit_gets_default_width_and_warning(shared_patterns):
    p = load_pattern(shared_patterns / "fold" / "diagonal-cp.fold")
    assert p.bbox[2] == pytest.approx(200.0)
    assert any("no physical unit" in w for w in p.warnings)
    q = load_pattern(shared_patterns / "fold" / "diagonal-cp.fold", width=80)
    assert q.bbox[2] == pytest.approx(80.0)
    r = load_pattern(shared_patterns / "fold" / "diagonal-cp.fold", scale=30)
    assert r.bbox[2] == pytest.approx(30.0)


def _unnoded_crossings(p) -> int:
    import shapely

    lines = shapely.linestrings(p.vertices[p.edges])
    i, j = shapely.STRtree(lines).query(lines, predicate="intersects")
    i, j = i[i < j], j[i < j]
    shared = (p.edges[i][:, :, None] == p.edges[j][:, None, :]).any(axis=(1, 2))
    return int((~shared).sum())


@pytest.mark.parametrize("name, epsilon", [(n, None) for n in sorted(SVG_EXPECTED)]
                         + [("Curved_huffmanTower.svg", 0.5)])
def test_svg_imports_as_a_planar_graph(shared_patterns, name, epsilon):
    """Edges meet only at shared vertices. (At epsilon 0.5 mm the Huffman tower had two
    crossings left unnoded, within the merge distance of a crease's end.)"""
    p = load_pattern(shared_patterns / "origamisimulator" / name, epsilon=epsilon)
    assert _unnoded_crossings(p) == 0
