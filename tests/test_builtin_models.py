"""The built-in counterparts of the paper's models: builtin:apricot and builtin:sphere-strip."""
import math

import numpy as np
import pytest
import shapely

from stringfold.planner.errors import PatternError
from stringfold.planner.mesh.meshing import mesh_pattern
from stringfold.planner.motion.folding import FoldSettings, fold_motion
from stringfold.planner.patterns.builtin_sphere_strip import sphere_strip
from stringfold.planner.patterns.loading import load_pattern


def cross2(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def creases_of(pattern, letter):
    return [c for c in pattern.creases if c.assignment.value == letter]


def test_apricot_petals_and_assignments():
    p = load_pattern("builtin:apricot")
    v, m = creases_of(p, "V"), creases_of(p, "M")
    assert len(v) == len(m) == 5
    assert all(math.isclose(c.fold_angle, math.radians(90)) for c in v)
    assert all(math.isclose(c.fold_angle, -math.radians(45)) for c in m)
    # Every crease runs from edge to edge: both ends on the boundary, none closed.
    outline = p.outline
    for c in v + m:
        assert not c.closed
        for end in p.vertices[c.vertices[[0, -1]]]:
            d = np.abs(cross2(np.roll(outline, -1, 0) - outline, end - outline)) / \
                np.linalg.norm(np.roll(outline, -1, 0) - outline, axis=1)
            assert d.min() < 1e-6
    p7 = load_pattern("builtin:apricot?petals=7&angle=120&tip_angle=30")
    assert len(creases_of(p7, "V")) == len(creases_of(p7, "M")) == 7
    # The sheet is the regular heptagon of radius 100 mm.
    assert shapely.Polygon(p7.outline).area == pytest.approx(3.5 * 100.0 ** 2 * math.sin(2 * math.pi / 7))


def test_apricot_is_rotationally_symmetric():
    n = 5
    p = load_pattern(f"builtin:apricot?petals={n}")
    pts = p.vertices[:, :2]
    centre = p.outline.mean(axis=0)
    a = 2 * math.pi / n
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    turned = (pts - centre) @ rot.T + centre
    gap = np.linalg.norm(turned[:, None, :] - pts[None, :, :], axis=2).min(axis=1)
    assert gap.max() < 1e-6 * p.diagonal


@pytest.mark.parametrize("query, key", [
    ("petals=2", "petals"), ("petals=4.5", "petals"), ("depth=0.6", "depth"),
    ("bulge=0.5", "bulge"), ("tip=1", "tip"), ("angle=200", "angle"), ("radius=-3", "radius"),
])
def test_apricot_bad_keys_name_the_key_and_range(query, key):
    with pytest.raises(PatternError) as err:
        load_pattern("builtin:apricot?" + query)
    assert key in str(err.value) and ("[" in str(err.value) or "(" in str(err.value))


def test_apricot_petals_that_would_cross_are_refused():
    with pytest.raises(PatternError, match="cross"):
        load_pattern("builtin:apricot?petals=4&depth=0.45&bulge=3")
    with pytest.raises(PatternError, match="outside the sheet"):
        load_pattern("builtin:apricot?petals=3&depth=0.45&bulge=3")


def test_sphere_strip_segments_and_gores():
    p = load_pattern("builtin:sphere-strip?segments=4")
    assert len(creases_of(p, "V")) == 8 and len(creases_of(p, "M")) == 3
    assert np.allclose(p.outline.max(axis=0) - p.outline.min(axis=0), [160.0, 120.0])
    # A gore is widest at the equator and narrows like cos(latitude) towards the edges.
    left, right = sorted(creases_of(p, "V"), key=lambda c: p.vertices[c.vertices, 0].mean())[:2]
    for c in (left, right):
        xy = p.vertices[c.vertices]
        assert np.ptp(xy[:, 1]) == pytest.approx(120.0)
    lx = p.vertices[left.vertices]
    rx = p.vertices[right.vertices]
    width_mid = np.interp(60.0, rx[:, 1][np.argsort(rx[:, 1])], rx[np.argsort(rx[:, 1]), 0]) - \
        np.interp(60.0, lx[:, 1][np.argsort(lx[:, 1])], lx[np.argsort(lx[:, 1]), 0])
    width_end = rx[np.argmin(rx[:, 1]), 0] - lx[np.argmin(lx[:, 1]), 0]
    assert width_mid == pytest.approx(0.7 * 40.0, rel=1e-3)
    assert width_end == pytest.approx(0.7 * 40.0 * math.cos(math.radians(45)), rel=1e-3)


def _control_points(stroke):
    return np.array([[[s.start.x, s.start.y], [s.control1.x, s.control1.y],
                      [s.control2.x, s.control2.y], [s.end.x, s.end.y]] for s in stroke.segments])


def test_sphere_strip_warp_is_a_trapezoid_of_self_similar_segments():
    warp = 0.2
    strokes = sphere_strip(segments=5, warp=warp)
    by_name = {s.source.element: s for s in strokes}
    bottom, top = by_name["bottom edge"].segments[0], by_name["top edge"].segments[0]
    # The slanted sides are straight lines meeting at the apex on the strip's axis.
    b0, b1 = np.array([bottom.start.x, bottom.start.y]), np.array([bottom.end.x, bottom.end.y])
    t0, t1 = np.array([top.start.x, top.start.y]), np.array([top.end.x, top.end.y])
    s_ = -b0[1] / (b1[1] - b0[1]) if b1[1] != b0[1] else None
    apex_b = b0 + (b1 - b0) * (cross2(t0 - b0, t1 - t0) / cross2(b1 - b0, t1 - t0))
    assert abs(apex_b[1]) < 1e-9 and apex_b[0] < b0[0]
    assert s_ is not None
    # Each mountain is the previous one scaled by 1 + warp about the apex.
    m = [_control_points(by_name[f"mountain {k}"]) for k in range(1, 5)]
    for a, b in zip(m, m[1:]):
        assert np.allclose(b - apex_b, (1 + warp) * (a - apex_b), atol=1e-9)
    # The middle line keeps its length: segments * width.
    assert np.linalg.norm(b1 - b0) > 0
    p = load_pattern("builtin:sphere-strip?segments=5&warp=0.2")
    assert len(creases_of(p, "M")) == 4 and len(creases_of(p, "V")) == 10
    assert p.outline[:, 0].max() - p.outline[:, 0].min() == pytest.approx(200.0, rel=0.05)


@pytest.mark.parametrize("query, key", [
    ("segments=0", "segments"), ("segments=2.5", "segments"), ("warp=-0.1", "warp"),
    ("warp=1.5", "warp"), ("gore=1", "gore"), ("latitude=90", "latitude"), ("height=0", "height"),
    ("mountain=0", "mountain"),
])
def test_sphere_strip_bad_keys_name_the_key_and_range(query, key):
    with pytest.raises(PatternError) as err:
        load_pattern("builtin:sphere-strip?" + query)
    assert key in str(err.value) and "must be" in str(err.value)


def test_unknown_key_is_named():
    with pytest.raises(PatternError, match="'gores'"):
        load_pattern("builtin:sphere-strip?gores=3")


@pytest.mark.parametrize("spec, edge", [
    ("builtin:apricot", 16.0),
    ("builtin:sphere-strip?segments=3", 14.0),
    ("builtin:sphere-strip?segments=3&warp=0.2", 14.0),
])
def test_target_motion_folds_within_one_percent_strain(spec, edge):
    mesh = mesh_pattern(load_pattern(spec, epsilon=edge), edge)
    motion = fold_motion(mesh, FoldSettings(poses=3))
    assert motion.stop.value == "target_reached", motion.stop_reason
    strain = max(p["max_rel_edge_change"] for p in motion.metrics)
    assert strain <= 0.01
    # Every crease folds most of the way to its target in the last pose.
    for c in motion.metrics[-1]["creases"]:
        target = math.degrees(abs(mesh.pattern.creases[c["id"]].fold_angle))
        assert abs(c["mean_deg"]) > 0.6 * target
