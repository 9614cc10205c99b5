"""A real Blender binary: Debian trixie's blender 4.3.2 in a debootstrap chroot (scripts/blender_chroot.sh,
built once and cached). The batch script runs headless through the worker backend (Blender 4.3's
Python 3.13 has no torch); the .blend is reopened by that Blender to check the Action (4.3: legacy,
no slots) and its keyframes, and by the venv's bpy 5.0 to check both evaluate to the same pose."""
from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.blender_binary, pytest.mark.slow]

INSPECT = r'''
import bpy, json, sys
out = sys.argv[sys.argv.index("--") + 1]
bpy.ops.wm.open_mainfile(filepath=out + "/takes.blend")
takes = []
for obj in [o for o in bpy.data.objects if o.type == "ARMATURE"]:
    ad = obj.animation_data
    act = ad.action
    fcs = list(act.fcurves)
    scene = bpy.context.scene
    heads = []
    for f in (1, 10, 20, 36):
        scene.frame_set(f)
        ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
        heads.append([list(ev.matrix_world @ ev.pose.bones[b.name].head) for b in obj.data.bones])
    takes.append({"object": obj.name, "action": act.name, "has_slots": hasattr(act, "slots"),
                  "n_fcurves": len(fcs), "n_keys": sorted({len(fc.keyframe_points) for fc in fcs}),
                  "groups": len(act.groups), "bones": [b.name for b in obj.data.bones], "heads": heads,
                  "frame_range": list(act.frame_range)})
json.dump({"version": bpy.app.version_string, "takes": takes}, open(out + "/inspect.json", "w"))
'''


@pytest.fixture(scope="module")
def chroot(blender_chroot):
    return blender_chroot  # conftest: built on first use; under CI=true a missing one fails


def in_chroot(chroot, binds, *cmd, timeout=600):
    args = ["bash", str(chroot), "run"]
    for b in binds:
        args += ["--bind", str(b)]
    return subprocess.run(args + ["--", *map(str, cmd)], capture_output=True, text=True, timeout=timeout)


def test_batch_in_blender_43_through_the_worker(chroot, random_model, tmp_path):
    model = random_model(tmp_path / "model")
    out = tmp_path / "out"
    r = in_chroot(chroot, [tmp_path], "blender", "-b", "--factory-startup", "--python-exit-code", "1",
                  "--python", "blender_ops/batch.py", "--", "--prompt", "a person walks forward then sits down",
                  "--frames", "30", "--steps", "3,3,3", "--model", model, "--backend", "worker",
                  "--out", out, "--blend", "--bvh")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    assert "Blender 4.3" in r.stdout and "backend: worker" in r.stdout and "[1/1] done" in r.stdout
    assert (out / "01_a_person_walks_forward_then_sits_down.bvh").read_text().startswith("HIERARCHY")

    # a bad input in the real Blender: the message and a non-zero exit (--python-exit-code keeps it)
    bad = in_chroot(chroot, [tmp_path], "blender", "-b", "--factory-startup", "--python-exit-code", "1",
                    "--python", "blender_ops/batch.py", "--", "--prompt", "a person walks", "--frames", "0",
                    "--out", tmp_path / "bad")
    assert bad.returncode == 2 and "zero-length motion" in bad.stderr

    (tmp_path / "inspect.py").write_text(INSPECT)
    r = in_chroot(chroot, [tmp_path], "blender", "-b", "--factory-startup", "--python-exit-code", "1",
                  "--python", tmp_path / "inspect.py", "--", out)
    assert r.returncode == 0, r.stderr[-3000:]
    info = json.loads((out / "inspect.json").read_text())
    assert info["version"].startswith("4.3")
    (take,) = info["takes"]
    assert take["action"] == "walks forward then sits down #01" and not take["has_slots"]
    assert take["n_fcurves"] == 22 * 4 + 3 and take["n_keys"] == [36]  # 30 frames at 20 fps -> 24 fps
    assert take["groups"] == 22 and take["frame_range"] == [1.0, 36.0]

    # the same file in bpy 5.0 (legacy Action converted on load) poses the rig identically
    bpy = pytest.importorskip("bpy")
    bpy.ops.wm.open_mainfile(filepath=str(out / "takes.blend"))
    obj = bpy.data.objects[take["object"]]
    assert obj.animation_data.action.name == take["action"]
    from blender_ops.evaluate import bone_heads_world

    heads = bone_heads_world(obj, take["bones"], [1, 10, 20, 36])
    assert np.isfinite(heads).all() and np.abs(heads - np.array(take["heads"])).max() < 1e-4


def test_long_loop_take_in_blender_43(chroot, random_model, tmp_path):
    """--seconds 15 --loop in the real binary (300 model frames: window by window, then closed): the
    take's length, its two action ranges over the whole take, and its first and last poses alike."""
    model = random_model(tmp_path / "model")
    out = tmp_path / "out"
    r = in_chroot(chroot, [tmp_path], "blender", "-b", "--factory-startup", "--python-exit-code", "1",
                  "--python", "blender_ops/batch.py", "--", "--prompt", "a person walks forward then jumps",
                  "--seconds", "15", "--loop", "--fps", "20", "--steps", "2,2,2", "--model", model,
                  "--backend", "worker", "--out", out, "--blend")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    assert "Blender 4.3" in r.stdout and "[1/1] done" in r.stdout
    (take,) = json.loads((out / "takes.json").read_text())["takes"]
    assert take["frames"] == 300 and take["loop"] and take["frame_end"] - take["frame_start"] == 299
    assert len(take["action_ranges"]) == 2 and take["action_ranges"][-1][1] == 300

    bpy = pytest.importorskip("bpy")
    bpy.ops.wm.open_mainfile(filepath=str(out / "takes.blend"))
    obj = bpy.data.objects[take["object"]]
    from blender_ops.evaluate import bone_heads_world

    first, last = bone_heads_world(obj, [b.name for b in obj.data.bones], [take["frame_start"], take["frame_end"]])
    dist = lambda p: np.linalg.norm(p[:, None] - p[None], axis=-1)  # noqa: E731  (facing may differ)
    assert np.abs(dist(first) - dist(last)).max() < 0.03


CONTINUED = r'''
import bpy, json, sys
a = sys.argv[sys.argv.index("--") + 1:]
bpy.ops.wm.open_mainfile(filepath=a[0])
obj = bpy.data.objects[a[1]]
def keys(act):
    return sorted((fc.data_path, fc.array_index, [tuple(k.co) for k in fc.keyframe_points]) for fc in act.fcurves)
json.dump({"actions": sorted(x.name for x in bpy.data.actions), "current": obj.animation_data.action.name,
           "keys": {x.name: keys(x) for x in bpy.data.actions}}, open(a[2], "w"))
'''


def test_continue_from_an_action_in_place_in_blender_43(chroot, random_model, tmp_path):
    """--continue-from ACTION --in-place in the real binary (legacy Actions): a new Action holding the
    Action's frames and the new ones; the Action continued from is left as it was."""
    model = random_model(tmp_path / "model")
    first, second = tmp_path / "first", tmp_path / "second"
    r = in_chroot(chroot, [tmp_path], "blender", "-b", "--factory-startup", "--python-exit-code", "1",
                  "--python", "blender_ops/batch.py", "--", "--prompt", "a person walks forward", "--seconds", "3",
                  "--fps", "20", "--steps", "2,2,2", "--model", model, "--backend", "worker", "--out", first, "--blend")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    (take,) = json.loads((first / "takes.json").read_text())["takes"]
    r = in_chroot(chroot, [tmp_path], "blender", "-b", "--factory-startup", "--python-exit-code", "1",
                  "--python", "blender_ops/batch.py", "--", "--scene", first / "takes.blend", "--armature",
                  take["object"], "--continue-from", take["action"], "--prompt", "a person jumps", "--seconds", "2",
                  "--in-place", "--fps", "20", "--steps", "2,2,2", "--model", model, "--backend", "worker",
                  "--out", second, "--blend")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    assert "Blender 4.3" in r.stdout and "[1/1] done" in r.stdout
    (cont,) = json.loads((second / "takes.json").read_text())["takes"]
    assert cont["continue_from"] == take["action"] and cont["in_place"]
    assert cont["frames"] == take["frames"] - 1 + 40 and cont["action_ranges"][0][0] == take["frames"] - 1

    (tmp_path / "continued.py").write_text(CONTINUED)
    seen = []
    for blend in (first / "takes.blend", second / "takes.blend"):
        r = in_chroot(chroot, [tmp_path], "blender", "-b", "--factory-startup", "--python-exit-code", "1",
                      "--python", tmp_path / "continued.py", "--", blend, take["object"], tmp_path / "seen.json")
        assert r.returncode == 0, r.stderr[-3000:]
        seen.append(json.loads((tmp_path / "seen.json").read_text()))
    assert seen[1]["current"] == cont["action"] != take["action"]
    assert seen[1]["keys"][take["action"]] == seen[0]["keys"][take["action"]]  # the user's Action untouched
