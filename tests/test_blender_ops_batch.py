"""The headless batch script under the bpy wheel (`python blender_ops/batch.py ...`): bad inputs
exit non-zero with a clear message and write nothing; a real run writes the takes."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

bpy = pytest.importorskip("bpy")

from blender_ops.armature import edit_mode  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.bpy


def batch(*args, timeout=300):
    return subprocess.run([sys.executable, str(ROOT / "blender_ops" / "batch.py"), "--", *map(str, args)],
                          capture_output=True, text=True, cwd=ROOT, timeout=timeout)


@pytest.fixture(scope="module")
def fake_model(tmp_path_factory):
    d = tmp_path_factory.mktemp("fake-model")
    (d / "config.json").write_text("{}")
    return d


@pytest.fixture(scope="module")
def props_blend(tmp_path_factory):
    """A .blend with a mesh ('Cube') and an armature whose bones match no joint ('Props')."""
    path = tmp_path_factory.mktemp("scene") / "props.blend"
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_cube_add()
    data = bpy.data.armatures.new("Props")
    rig = bpy.data.objects.new("Props", data)
    bpy.context.scene.collection.objects.link(rig)
    with edit_mode(rig) as arm:
        b = arm.edit_bones.new("Bone")
        b.head, b.tail = (0, 0, 0), (0, 0, 1)
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)
    return path


@pytest.mark.parametrize("extra, code, message", [
    ([], 2, "no prompt"),
    (["--prompt", "a person walks", "--frames", "0"], 2, "zero-length motion"),
    (["--prompt", "a person walks", "--steps", "50,50"], 2, "three positive step counts"),
    (["--prompt", "a person walks", "--lambda", "walk"], 2, "VERB=WEIGHT"),
])
def test_bad_arguments(tmp_path, extra, code, message):
    r = batch("--out", tmp_path / "out", *extra)
    assert r.returncode == code, r.stderr
    assert message in r.stderr and "error: " in r.stderr
    assert not (tmp_path / "out" / "takes.json").exists()


def test_unwritable_output_folder(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("in the way")
    r = batch("--prompt", "a person walks", "--out", blocker / "out")
    assert r.returncode == 2 and "cannot write to the output folder" in r.stderr


def test_missing_model(tmp_path):
    r = batch("--prompt", "a person walks", "--model", tmp_path / "nomodel", "--out", tmp_path / "out")
    assert r.returncode == 1 and "model folder" in r.stderr and "not found" in r.stderr


@pytest.mark.parametrize("target, message", [
    ("Cube", "'Cube' is a mesh, not an armature"),
    ("Props", "no bone of 'Props' matches a body joint"),
    ("Lamp", "--target 'Lamp' is not an object"),
])
def test_bad_targets(tmp_path, props_blend, fake_model, target, message):
    before = props_blend.read_bytes()
    r = batch("--prompt", "a person walks", "--scene", props_blend, "--target", target, "--model", fake_model,
              "--out", tmp_path / "out", "--blend")
    assert r.returncode != 0 and message in r.stderr, r.stderr
    assert not (tmp_path / "out" / "takes.blend").exists() and props_blend.read_bytes() == before


@pytest.mark.slow
def test_batch_run_writes_every_take(tmp_path):
    from core.models import save_random_model

    model = save_random_model(tmp_path / "model", preset="tiny")
    prompts = tmp_path / "prompts.txt"
    prompts.write_text("# two takes\na person walks forward\n\na person jumps then waves\n")
    out = tmp_path / "out"
    r = batch("--prompts", prompts, "--frames", "30", "--steps", "3,3,3", "--seed", "5", "--lambda", "walk=1.5",
              "--model", model, "--backend", "inprocess", "--fps", "30", "--out", out, "--blend", "--bvh", "--png")
    assert r.returncode == 0, r.stderr[-3000:]
    assert "[1/2] 'a person walks forward' seed 5" in r.stdout and "specific" in r.stdout
    manifest = json.loads((out / "takes.json").read_text())
    takes = manifest["takes"]
    assert [t["action"] for t in takes] == ["walks forward #01", "jumps then waves #02"]
    assert takes[0]["lambdas"] == [1.5] and takes[0]["frame_end"] - takes[0]["frame_start"] + 1 == 45  # 30 @ 20 -> 30 fps
    for t in takes:
        assert sorted(t["files"]) == ["bvh", "png"]
        assert (out / t["files"]["bvh"]).read_text().startswith("HIERARCHY")
        assert (out / t["files"]["png"]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    bpy.ops.wm.open_mainfile(filepath=str(out / "takes.blend"))
    for t in takes:
        obj = bpy.data.objects[t["object"]]
        action = bpy.data.actions[t["action"]]
        assert obj.animation_data.action == action and obj.animation_data.action_slot is not None
        fcs = action.layers[0].strips[0].channelbag(obj.animation_data.action_slot).fcurves
        assert len(fcs) == 22 * 4 + 3 and {len(fc.keyframe_points) for fc in fcs} == {45}
