"""The batch's long-take options under the bpy wheel: --seconds, --loop, --in-place and
--continue-from ACTION (a new Action holding the Action's frames and the new take; ACTION not
changed), with clear errors for bad combinations and nothing written for them."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from tests.conftest import TORCH_HERE  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.bpy
BACKEND = "inprocess" if TORCH_HERE else "worker"


def batch(*args, timeout=600):
    return subprocess.run([sys.executable, str(ROOT / "blender_ops" / "batch.py"), "--", *map(str, args)],
                          capture_output=True, text=True, cwd=ROOT, timeout=timeout,
                          env={**__import__("os").environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"})


@pytest.fixture(scope="module")
def fake_model(tmp_path_factory):
    d = tmp_path_factory.mktemp("fake-model")
    (d / "config.json").write_text("{}")
    return d


@pytest.mark.parametrize("extra, message", [
    (["--seconds", "0.5"], "--seconds 0.5 is outside 1 to 60 s"),
    (["--seconds", "61"], "--seconds 61 is outside 1 to 60 s"),
    (["--seconds", "5", "--frames", "100"], "give --seconds or --frames, not both"),
    (["--continue-from", "Walk", "--loop", "--armature", "Rig"], "--loop cannot be combined with --continue-from"),
    (["--continue-from", "Walk"], "--continue-from 'Walk' needs --armature"),
])
def test_bad_arguments(tmp_path, fake_model, extra, message):
    r = batch("--prompt", "a person walks", "--model", fake_model, "--out", tmp_path / "out", *extra)
    assert r.returncode != 0 and message in r.stderr and "error: " in r.stderr, r.stderr
    assert not (tmp_path / "out" / "takes.json").exists()


def _fcurve_keys(action):
    from blender_ops.keyframes import action_fcurves

    return {(fc.data_path, fc.array_index): [tuple(k.co) for k in fc.keyframe_points] for fc in action_fcurves(action)}


def test_long_loop_then_continue_in_place(tmp_path, random_model):
    model = random_model(tmp_path / "model", preset="tiny")
    first = tmp_path / "first"
    r = batch("--prompt", "a person walks forward then jumps", "--seconds", "12", "--loop", "--steps", "2,2,2",
              "--fps", "20", "--model", model, "--backend", BACKEND, "--out", first, "--blend")
    assert r.returncode == 0, r.stderr
    take = json.loads((first / "takes.json").read_text())["takes"][0]
    assert take["frames"] == 240 and take["loop"] and not take["in_place"]
    assert len(take["action_ranges"]) == 2 and take["action_ranges"][-1][1] == 240

    blend = first / "takes.blend"
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    rig, walk = take["object"], take["action"]
    before = _fcurve_keys(bpy.data.actions[walk])
    second = tmp_path / "second"
    r = batch("--scene", blend, "--armature", rig, "--continue-from", walk, "--prompt", "a person jumps",
              "--seconds", "2", "--in-place", "--steps", "2,2,2", "--model", model, "--backend", BACKEND,
              "--out", second, "--blend")
    assert r.returncode == 0, r.stderr
    cont = json.loads((second / "takes.json").read_text())["takes"][0]
    assert cont["continue_from"] == walk and cont["in_place"]
    assert cont["frames"] == 239 + 40  # the Action's 240 frames (its last is the take's first), then 2 s
    assert cont["action_ranges"][0][0] == 239
    bpy.ops.wm.open_mainfile(filepath=str(second / "takes.blend"))
    assert _fcurve_keys(bpy.data.actions[walk]) == before  # the Action continued from is not changed
    obj = bpy.data.objects[rig]
    assert obj.animation_data.action.name == cont["action"] != walk
    from blender_ops.evaluate import bone_heads_world
    from blender_ops.skeleton import JOINT_NAMES

    frames = list(range(take["frame_start"], take["frame_start"] + 230, 23))
    now = bone_heads_world(obj, JOINT_NAMES, frames)
    obj.animation_data.action = bpy.data.actions[walk]
    if hasattr(obj.animation_data, "action_slot") and len(bpy.data.actions[walk].slots):
        obj.animation_data.action_slot = bpy.data.actions[walk].slots[0]
    was = bone_heads_world(obj, JOINT_NAMES, frames)
    # the continued frames are where they were (a 20 fps scene: the model's frames are the scene's;
    # at another rate the read-back samples between keys)
    np.testing.assert_allclose(now, was, atol=5e-3)

    r = batch("--scene", blend, "--armature", rig, "--continue-from", "NoSuch", "--prompt", "a person jumps",
              "--model", model, "--backend", BACKEND, "--out", tmp_path / "third")
    assert r.returncode != 0 and "--continue-from 'NoSuch': no Action of that name" in r.stderr, r.stderr
