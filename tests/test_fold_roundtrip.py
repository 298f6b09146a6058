"""FOLD export and import give back the same pattern."""
from __future__ import annotations

import json

import numpy as np
import pytest

from stringfold.planner import load_pattern, save_pattern_fold


@pytest.mark.parametrize("spec", ["builtin:curved-pleat", "origamisimulator/Curved_huffmanTower.svg",
                                  "fold/crane-cp-bmvfcj.fold", "origamisimulator/Bases_waterbombBase.svg"])
def test_round_trip(tmp_path, shared_patterns, spec):
    src = spec if spec.startswith("builtin:") else shared_patterns / spec
    p = load_pattern(src)
    out = tmp_path / "p.fold"
    save_pattern_fold(p, out)
    doc = json.loads(out.read_text())
    assert doc["file_spec"] == 1.2 and doc["frame_unit"] == "mm"
    assert all(k.startswith(("file_", "frame_", "vertices_", "edges_", "faces_", "stringfold:"))
               for k in doc)
    q = load_pattern(out)
    assert q.counts_by_assignment() == p.counts_by_assignment()
    assert np.allclose(q.vertices, p.vertices, atol=1e-8)
    assert np.array_equal(q.edges, p.edges)
    assert np.array_equal(q.edge_crease, p.edge_crease)
    for a, b in zip(p.creases, q.creases):
        assert a.assignment == b.assignment and a.closed == b.closed
        assert (a.fold_angle is None) == (b.fold_angle is None)
        if a.fold_angle is not None:
            assert b.fold_angle == pytest.approx(a.fold_angle)
        assert np.array_equal(a.vertices, b.vertices)
    assert q.area == pytest.approx(p.area, rel=1e-9)
