"""The ``.glb`` files play as one animated sheet in metres, and pass the Khronos validator.

What a viewer does with them is re-done here: read the GLB's JSON and binary chunks, take
the one mesh and its morph targets, evaluate the animation's weights at a time (linear
interpolation, as glTF says) and add the weighted targets to the base shape. The sheet at
keyframe k must be pose k (in metres), halfway between two keyframes halfway between two
poses.

The plan is ``tests/data/plan_small`` (plan.json + plan.npz), a real plan written by
``stringfold plan`` (the conftest ``small_plan`` recipe: ``builtin:curved-pleat?pleats=3``,
``--edge-length 12``, omega 0.01, one solution, one round; 366 faces, 21 poses), kept
so these tests need no planning. Remake it with that recipe when plan.json's schema changes.

The Khronos glTF validator (npm package ``gltf-validator``) and a real viewer's loader and
animation mixer (npm package ``three``: GLTFLoader, AnimationMixer), run with Node.js, are
looked up in ``$GLTF_VALIDATOR_DIR`` (default ``~/.cache/stringfold/npm``) and installed
there with npm when absent; those tests skip, saying why, only when Node.js or npm is
missing or the install fails.
"""
from __future__ import annotations

import json
import os
import shutil
import struct
import subprocess
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import trimesh

from stringfold.planner.cli import main
from stringfold.planner.formats.gltf import MM_TO_M, motion_glb, poses_glb, progress_times, \
    rehearsal_glb
from stringfold.planner.formats.motion_files import MOTION_EXPORTERS
from stringfold.planner.formats.plan_files import read_plan
from stringfold.planner.formats.plan_folder import plan_motion_glb

PLAN = Path(__file__).parent / "data" / "plan_small"
VALIDATOR_VERSION = "2.0.0-dev.3.10"
THREE_VERSION = "0.187.0"


@pytest.fixture(scope="module")
def record():
    return read_plan(PLAN)


def read_glb(data: bytes) -> tuple[dict, bytes]:
    """The JSON and the binary chunk of a GLB (glTF 2.0 binary container)."""
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    assert magic == b"glTF" and version == 2 and length == len(data)
    js_len, js_type = struct.unpack_from("<I4s", data, 12)
    assert js_type == b"JSON"
    doc = json.loads(data[20:20 + js_len])
    bin_len, bin_type = struct.unpack_from("<I4s", data, 20 + js_len)
    assert bin_type == b"BIN\x00"
    return doc, data[28 + js_len:28 + js_len + bin_len]


def accessor(doc: dict, blob: bytes, i: int) -> np.ndarray:
    acc = doc["accessors"][i]
    view = doc["bufferViews"][acc["bufferView"]]
    dtype = {5126: "<f4", 5123: "<u2", 5125: "<u4"}[acc["componentType"]]
    width = {"SCALAR": 1, "VEC3": 3}[acc["type"]]
    a = np.frombuffer(blob, dtype, acc["count"] * width, view["byteOffset"] + acc.get("byteOffset", 0))
    return a.reshape(acc["count"], width) if width > 1 else a


def pose_at(doc: dict, blob: bytes, time_s: float) -> np.ndarray:
    """(n, 3) the mesh at ``time_s`` as a viewer plays the animation (mesh frame, m)."""
    prim = doc["meshes"][0]["primitives"][0]
    base = accessor(doc, blob, prim["attributes"]["POSITION"]).astype(float)
    deltas = [accessor(doc, blob, t["POSITION"]) for t in prim["targets"]]
    sampler = doc["animations"][0]["samplers"][0]
    times = accessor(doc, blob, sampler["input"])
    w = accessor(doc, blob, sampler["output"]).reshape(len(times), len(deltas))
    weights = [np.interp(time_s, times, w[:, k]) for k in range(len(deltas))]
    return base + sum(wk * d for wk, d in zip(weights, deltas))


def v_fold(angles_deg, size: float = 100.0, cells: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """A square sheet (mm) folded along x = size/2 to each angle: ((p, n, 3), (f, 3))."""
    g = np.linspace(0, size, cells + 1)
    X, Y = np.meshgrid(g, g)
    flat = np.c_[X.ravel(), Y.ravel(), np.zeros(X.size)]
    faces = []
    for j in range(cells):
        for i in range(cells):
            a, b = j * (cells + 1) + i, j * (cells + 1) + i + 1
            c, d = a + cells + 1, b + cells + 1
            faces += [[a, b, d], [a, d, c]]
    poses = []
    for ang in np.radians(angles_deg):
        V = flat.copy()
        right = V[:, 0] > size / 2
        dx = V[right, 0] - size / 2
        V[right, 0], V[right, 2] = size / 2 + dx * np.cos(ang), dx * np.sin(ang)
        poses.append(V)
    return np.array(poses), np.array(faces)


def test_a_motion_is_one_mesh_whose_animation_plays_the_poses_in_metres():
    V, F = v_fold([0, 30, 60, 90])
    times = np.array([0.0, 1.0, 2.5, 4.0])
    doc, blob = read_glb(motion_glb(V, F, times, "target", t=[0, 1 / 3, 2 / 3, 1]))
    assert len(doc["meshes"]) == 1 and len(doc["nodes"]) == 1 and len(doc["animations"]) == 1
    prim = doc["meshes"][0]["primitives"][0]
    assert len(prim["targets"]) == 3 and len(doc["meshes"][0]["weights"]) == 3
    channel = doc["animations"][0]["channels"][0]
    assert channel["target"] == {"node": 0, "path": "weights"}
    sampler = doc["animations"][0]["samplers"][0]
    assert sampler["interpolation"] == "LINEAR"
    np.testing.assert_allclose(accessor(doc, blob, sampler["input"]), times)
    # the bounding box is a 0.1 m sheet, not 100 (mm read as metres)
    pos = doc["accessors"][prim["attributes"]["POSITION"]]
    assert np.ptp([pos["min"], pos["max"]], axis=0).max() == pytest.approx(0.1, rel=1e-6)
    for k, ts in enumerate(times):  # keyframe k shows pose k
        np.testing.assert_allclose(pose_at(doc, blob, ts), V[k] * MM_TO_M, atol=1e-7)
    np.testing.assert_allclose(pose_at(doc, blob, 1.75), (V[1] + V[2]) / 2 * MM_TO_M, atol=1e-7)
    assert doc["animations"][0]["extras"]["stringfold:t"][-1] == 1.0
    assert doc["asset"]["extras"]["stringfold:units"] == "m"


def test_trimesh_loads_one_sheet_laid_on_the_floor():
    V, F = v_fold([0, 90])
    scene = trimesh.load(trimesh.util.wrap_as_stream(motion_glb(V, F, [0, 1], "target")),
                         file_type="glb")
    assert len(scene.geometry) == 1
    lo, hi = scene.bounds
    # y up: the flat sheet spans x and z (0.1 m each), the fold rises in +y
    assert hi[0] - lo[0] == pytest.approx(0.1, rel=1e-6)
    assert hi[2] - lo[2] == pytest.approx(0.1, rel=1e-6) and lo[1] == pytest.approx(0, abs=1e-9)


def test_motion_glb_refuses_times_that_do_not_increase():
    V, F = v_fold([0, 30, 60])
    with pytest.raises(ValueError, match="strictly increasing"):
        motion_glb(V, F, [0, 1, 1], "target")


def test_motion_glb_of_the_fold_command_keyframes_fold_progress():
    V, F = v_fold([0, 45, 90])
    motion = SimpleNamespace(vertices=V, t=np.array([0, 0.4, 1.0]),
                             mesh=SimpleNamespace(faces=F, pattern=SimpleNamespace(source="v")))
    doc, blob = read_glb(MOTION_EXPORTERS["motion.glb"][0](motion))
    sampler = doc["animations"][0]["samplers"][0]
    np.testing.assert_allclose(accessor(doc, blob, sampler["input"]),
                               progress_times(motion.t), rtol=1e-6)
    np.testing.assert_allclose(pose_at(doc, blob, 10.0), V[-1] * MM_TO_M, atol=1e-7)


def test_simulated_glb_keyframes_are_the_schedule_seconds(record):
    z = record.arrays
    doc, blob = read_glb(plan_motion_glb(record, "simulated"))
    sampler = doc["animations"][0]["samplers"][0]
    np.testing.assert_allclose(accessor(doc, blob, sampler["input"]),
                               record.doc["schedule"]["time_s"], atol=1e-4)
    k = len(z["simulated_t"]) // 2
    np.testing.assert_allclose(pose_at(doc, blob, float(z["simulated_time_s"][k])),
                               z["simulated_vertices"][k] * MM_TO_M, atol=1e-6)
    assert len(doc["meshes"][0]["primitives"][0]["targets"]) == len(z["simulated_t"]) - 1
    # target.glb plays over the same seconds, by fold progress
    tdoc, tblob = read_glb(plan_motion_glb(record, "target"))
    tin = accessor(tdoc, tblob, tdoc["animations"][0]["samplers"][0]["input"])
    assert tin[-1] == pytest.approx(record.doc["schedule"]["time_s"][-1], rel=1e-6)


def test_export_writes_animated_glbs_and_the_static_poses_on_request(tmp_path):
    out = tmp_path / "out"
    assert main(["export", str(PLAN), "--format", "glb", "--format", "glb-poses",
                 "-o", str(out)]) == 0
    for name in ("target", "simulated"):
        doc, _ = read_glb((out / f"{name}.glb").read_bytes())
        assert len(doc["meshes"]) == 1 and len(doc["animations"]) == 1
        static, _ = read_glb((out / f"{name}_poses.glb").read_bytes())
        assert len(static["meshes"]) == 21 and "animations" not in static
        assert static["nodes"][1]["name"] == f"{name}_000"


def _npm_folder(package: str, version: str) -> Path:
    """A folder whose node_modules holds ``package``, installed there with npm if needed
    (``$GLTF_VALIDATOR_DIR``, default ``~/.cache/stringfold/npm``)."""
    folder = Path(os.environ.get("GLTF_VALIDATOR_DIR",
                                 Path.home() / ".cache" / "stringfold" / "npm"))
    if (folder / "node_modules" / package / "package.json").is_file():
        return folder
    npm = shutil.which("npm")
    if npm is None:
        pytest.skip(f"npm is not installed: cannot install {package}")
    folder.mkdir(parents=True, exist_ok=True)
    try:
        run = subprocess.run([npm, "install", "--prefix", str(folder), "--no-audit", "--no-fund",
                              f"{package}@{version}"],
                             capture_output=True, text=True, timeout=180)
    except subprocess.TimeoutExpired:
        pytest.skip(f"npm install {package} took over 180 s")
    if run.returncode != 0:
        pytest.skip(f"npm install {package} failed: {run.stderr.strip()[-300:]}")
    return folder


def _node() -> str:
    node = shutil.which("node")
    if node is None:
        pytest.skip("Node.js is not installed: cannot run the Khronos glTF validator or three.js")
    return node


VALIDATE_JS = """
const v = require('gltf-validator'); const fs = require('fs');
(async () => {
  const out = [];
  for (const f of process.argv.slice(1)) {
    const r = await v.validateBytes(new Uint8Array(fs.readFileSync(f)), {maxIssues: 20});
    out.push({file: f, issues: r.issues, info: r.info});
  }
  console.log(JSON.stringify(out));
})().catch(e => { console.error(String(e)); process.exit(3); });
"""


def test_every_glb_passes_the_khronos_validator(record, tmp_path):
    node = _node()
    folder = _npm_folder("gltf-validator", VALIDATOR_VERSION)
    V, F = v_fold([0, 60, 120])
    files = {"simulated.glb": plan_motion_glb(record, "simulated"),
             "target.glb": plan_motion_glb(record, "target"),
             "motion.glb": motion_glb(V, F, [0, 2, 4], "target"),
             "rehearsal.glb": rehearsal_glb([0, 0.5, 0.5, 1.0], np.r_[V, V[-1:]], F),
             "simulated_poses.glb": poses_glb(record.arrays["simulated_vertices"],
                                              record.arrays["faces"], "simulated")}
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
    run = subprocess.run([node, "-e", VALIDATE_JS, *(str(tmp_path / n) for n in files)],
                         capture_output=True, text=True, timeout=60,
                         env={**os.environ, "NODE_PATH": str(folder / "node_modules")})
    assert run.returncode == 0, run.stderr
    reports = {Path(r["file"]).name: r for r in json.loads(run.stdout)}
    for name, r in reports.items():
        assert r["issues"]["numErrors"] == 0 and r["issues"]["numWarnings"] == 0, \
            (name, r["issues"]["messages"])
    sim = reports["simulated.glb"]["info"]
    assert sim["animationCount"] == 1 and sim["hasMorphTargets"] and sim["drawCallCount"] == 1
    assert sim["totalVertexCount"] == len(record.arrays["rest_vertices"])
    assert reports["simulated_poses.glb"]["info"]["drawCallCount"] == 21


def test_a_long_rehearsal_keeps_a_bounded_number_of_keyframes():
    V, F = v_fold(np.linspace(0, 90, 500))
    T = np.repeat(np.arange(250) * 0.01, 2)  # two sheets per instant, as a log may hold
    doc, blob = read_glb(rehearsal_glb(T, V, F, max_keyframes=40))
    times = accessor(doc, blob, doc["animations"][0]["samplers"][0]["input"])
    assert len(times) <= 40 and times[0] == 0 and times[-1] == pytest.approx(2.49)
    assert np.all(np.diff(times) > 0)
    np.testing.assert_allclose(pose_at(doc, blob, times[-1]), V[-1] * MM_TO_M, atol=1e-7)
    assert doc["meshes"][0]["name"] == "rehearsal"


PLAY_MJS = """
import fs from 'fs';
import * as THREE from 'three';
import { GLTFLoader } from 'three/examples/jsm/loaders/GLTFLoader.js';
const buf = fs.readFileSync(process.argv[2]);
const times = JSON.parse(process.argv[3]);
new GLTFLoader().parse(buf.buffer.slice(buf.byteOffset, buf.byteOffset + buf.byteLength), '',
  (gltf) => {
    const meshes = []; gltf.scene.traverse(o => { if (o.isMesh) meshes.push(o); });
    const mesh = meshes[0], clip = gltf.animations[0];
    const mixer = new THREE.AnimationMixer(gltf.scene);
    const action = mixer.clipAction(clip);
    action.setLoop(THREE.LoopOnce); action.clampWhenFinished = true; action.play();
    const pos = mesh.geometry.attributes.position, morph = mesh.geometry.morphAttributes.position;
    const frames = times.map(t => {
      mixer.setTime(t); gltf.scene.updateMatrixWorld(true);
      const v = new THREE.Vector3(), p = new THREE.Vector3(), out = [];
      for (let i = 0; i < pos.count; i++) {  // as the GPU morphs: base + sum w_k target_k
        p.fromBufferAttribute(pos, i);
        mesh.morphTargetInfluences.forEach((w, k) => {
          if (w) p.addScaledVector(v.fromBufferAttribute(morph[k], i), w); });
        out.push(p.applyMatrix4(mesh.matrixWorld).toArray());
      }
      return out;
    });
    console.log(JSON.stringify({meshes: meshes.length, animations: gltf.animations.length,
      targets: mesh.morphTargetInfluences.length, duration: clip.duration, frames}));
  }, (e) => { console.error(String(e)); process.exit(2); });
"""


def test_three_js_plays_the_simulated_fold(record, tmp_path):
    """three.js (the engine of most web glTF viewers) loads simulated.glb and its animation
    mixer shows the simulated sheet of each schedule row at that row's second, in metres,
    y up."""
    node = _node()
    folder = _npm_folder("three", THREE_VERSION)
    z = record.arrays
    glb = tmp_path / "simulated.glb"
    glb.write_bytes(plan_motion_glb(record, "simulated"))
    script = folder / "stringfold_play.mjs"  # ESM resolves 'three' from the script's folder
    script.write_text(PLAY_MJS)
    k = len(z["simulated_t"])
    rows = [0, k // 2, k - 1]
    times = [float(z["simulated_time_s"][i]) for i in rows]
    run = subprocess.run([node, str(script), str(glb), json.dumps(times)], capture_output=True,
                         text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    played = json.loads(run.stdout)
    assert played["meshes"] == 1 and played["animations"] == 1 and played["targets"] == k - 1
    assert played["duration"] == pytest.approx(times[-1], rel=1e-5)
    for i, frame in zip(rows, played["frames"]):
        x, y, zz = (z["simulated_vertices"][i] * MM_TO_M).T
        np.testing.assert_allclose(frame, np.c_[x, zz, -y], atol=1e-6)  # glTF y up
