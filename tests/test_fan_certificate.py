"""The fan certificate of the penetration test: skipping the face pairs that meet at a
certified vertex never changes the verdict, also where fans fold through themselves."""
from __future__ import annotations

import numpy as np

from stringfold.planner import load_pattern
from stringfold.planner.mesh.meshing import mesh_pattern
from stringfold.planner.sim.collision import (PoseQueries, face_geometry, face_pair_crossings,
                                              face_planes, overlapping_faces)
from stringfold.planner.sim.fans import FanCertificate


def _crossings(V, faces, certified=None):
    p, centre, radius = face_geometry(V, faces)
    fa, fb = overlapping_faces(centre, radius)
    return face_pair_crossings(V, faces, p, fa, fb, planes=face_planes(p), certified=certified)


def _fan(k=7):
    """A closed fan of ``k`` triangles around vertex 0, with its rim."""
    ang = 2 * np.pi * np.arange(k) / k
    V = np.c_[np.r_[0.0, np.cos(ang)], np.r_[0.0, np.sin(ang)], np.zeros(k + 1)]
    faces = np.array([[0, 1 + i, 1 + (i + 1) % k] for i in range(k)])
    return V, faces


def test_a_fan_folded_through_itself_is_not_certified_and_its_crossing_is_found():
    V, faces = _fan()
    fans = FanCertificate(faces, len(V))
    assert fans.flat(V, face_planes(V[faces])[0]).all()  # flat: certified
    # Fold the rim of the fan as a pleat and push one rim vertex across the centre, through
    # the opposite faces: faces meeting only at vertex 0 now cross.
    bad = V.copy()
    bad[1:, 2] = 0.3 * (-1.0) ** np.arange(len(V) - 1)
    bad[1] = [-0.9, 0.05, 0.05]
    plain = _crossings(bad, faces)
    assert len(plain[2]) > 0
    cert = fans.flat(bad, face_planes(bad[faces])[0])
    assert not cert[0]
    assert len(_crossings(bad, faces, cert)[2]) == len(plain[2])


def test_skipping_certified_fans_keeps_every_verdict_on_random_folds():
    mesh = mesh_pattern(load_pattern("builtin:curved-pleat", epsilon=8.0), 8.0)
    faces = mesh.faces
    fans = FanCertificate(faces, len(mesh.vertices))
    rng = np.random.default_rng(11)
    certified_any, crossing, skipped_pairs = 0, 0, 0
    for k in range(60):
        V = mesh.vertices.copy()
        # pleat waves of growing amplitude plus vertex noise: smooth folds first, then
        # crumpled sheets whose fans wrap and cross
        V[:, 2] = (2 + 0.4 * k) * np.sin(V[:, 0] / rng.uniform(3, 9) + rng.uniform(0, 6))
        V += rng.normal(scale=0.1 * k, size=V.shape)
        cert = fans.flat(V, face_planes(V[faces])[0])
        certified_any += cert.sum()
        plain = _crossings(V, faces)
        fast = _crossings(V, faces, cert)
        crossing += len(plain[2]) > 0
        assert (len(plain[2]) > 0) == (len(fast[2]) > 0)
        assert sorted(zip(*plain)) == sorted(zip(*fast))  # the same crossings, each of them
        skipped_pairs += (~cert).sum()
    assert certified_any > 0 and skipped_pairs > 0
    assert 10 < crossing < 60  # both verdicts occur


def test_pose_queries_with_fans_give_the_plain_verdicts():
    mesh = mesh_pattern(load_pattern("builtin:curved-pleat", epsilon=8.0), 8.0)
    fans = FanCertificate(mesh.faces, len(mesh.vertices))
    rng = np.random.default_rng(5)
    verdicts = []
    for k in range(20):
        V = mesh.vertices + rng.normal(scale=0.15 * k, size=mesh.vertices.shape)
        a = PoseQueries(mesh.vertices, mesh.faces, mesh.edges, 1.0).penetrates(V)
        b = PoseQueries(mesh.vertices, mesh.faces, mesh.edges, 1.0, fans=fans).penetrates(V)
        assert a == b
        verdicts.append(a)
    assert any(verdicts) and not all(verdicts)
