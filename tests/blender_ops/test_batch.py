"""The headless batch script under the bpy wheel (`python blender_ops/batch.py ...`): bad inputs
exit non-zero with a clear message and write nothing; a real run writes the takes."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_ops import keyframes  # noqa: E402
from blender_ops.armature import edit_mode  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.bpy


from tests.conftest import TORCH_HERE  # noqa: E402  (in-process where torch imports, else the worker)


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
    (["--prompt", "a person walks", "--mapping", "no/such/map.json"], 2, "cannot read the mapping file"),
    (["--prompt", "a person walks", "--mapping", "maya"], 2, "neither a JSON file nor a rig"),
    (["--prompt", "a person walks", "--clip", "jump=no/such.bvh"], 2, "--clip jump=no/such.bvh: no/such.bvh not found"),
    (["--prompt", "a person walks", "--clip", "jump"], 2, "--clip wants VERB=FILE.bvh"),
    (["--prompt", "a person walks", "--placement", "blend"], 2, "argument --placement: invalid choice: 'blend'"),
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


def test_bad_clip_and_mapping_files(tmp_path):
    bad_clip = tmp_path / "jump.bvh"
    bad_clip.write_text("HIERARCHY\nROOT Hips\n{\n")
    r = batch("--prompt", "a person jumps", "--clip", f"jump={bad_clip}", "--out", tmp_path / "out")
    assert r.returncode == 2 and "cannot use it as a reference clip" in r.stderr and "jump.bvh" in r.stderr
    mapping = tmp_path / "map.json"
    mapping.write_text('{"hips": "Bone"}')
    r = batch("--prompt", "a person jumps", "--mapping", mapping, "--out", tmp_path / "out")
    assert r.returncode == 2 and "names unknown joint(s) ['hips']" in r.stderr
    assert not (tmp_path / "out" / "takes.json").exists()


@pytest.mark.slow
def test_batch_run_writes_every_take(tmp_path, random_model):
    model = random_model(tmp_path / "model", preset="tiny")
    prompts = tmp_path / "prompts.txt"
    prompts.write_text("# two takes\na person walks forward\n\na person juggles then waves\n")
    out = tmp_path / "out"
    r = batch("--prompts", prompts, "--frames", "30", "--steps", "3,3,3", "--seed", "5", "--lambda", "walk=1.5",
              "--model", model, "--backend", "inprocess" if TORCH_HERE else "worker", "--fps", "30", "--out", out, "--blend", "--bvh", "--png",
              timeout=900)  # a loaded machine; about 30 s otherwise
    assert r.returncode == 0, r.stderr[-3000:]
    assert "[1/2] 'a person walks forward' seed 5" in r.stdout and "specific" in r.stdout
    # the random model's vocabulary (core.models.save_random_model) has no "juggle"
    assert "warning: juggles: not in the training data; give it a reference clip with --clip juggle=FILE.bvh" \
        in r.stdout and r.stdout.count("not in the training data") == 1
    manifest = json.loads((out / "takes.json").read_text())
    takes = manifest["takes"]
    assert [t["action"] for t in takes] == ["walks forward #01", "juggles then waves #02"]
    assert takes[0]["lambdas"] == [1.5] and takes[0]["frame_end"] - takes[0]["frame_start"] + 1 == 45  # 30 @ 20 -> 30 fps
    assert [t["unseen_actions"] for t in takes] == [[], ["juggle"]]
    assert all(t["foot_lock"] is True for t in takes)  # on unless --no-foot-lock
    assert all(t["placement"] == "timed" for t in takes)  # the model's setting unless --placement
    ranges = takes[1]["action_ranges"]
    assert len(ranges) == 2 and ranges[0][0] == 0 and ranges[-1][1] == 30 and ranges[0][1] == ranges[1][0]
    first, last = takes[1]["action_frames"][0], takes[1]["action_frames"][-1]
    assert first[0] == takes[1]["frame_start"] and last[1] == takes[1]["frame_end"]  # on the take's 30 fps frames
    for t in takes:
        assert sorted(t["files"]) == ["bvh", "png"] and t["png_renderer"] == "workbench"  # the wheel renders
        assert (out / t["files"]["bvh"]).read_text().startswith("HIERARCHY")
        assert (out / t["files"]["png"]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    strip = bpy.data.images.load(str(out / takes[0]["files"]["png"]))
    assert tuple(strip.size) == (5 * 240, 320)
    px = np.empty(strip.size[0] * strip.size[1] * 4, dtype=np.float32)
    strip.pixels.foreach_get(px)
    drawn = (px.reshape(320, 5, 240, 4)[..., :3] < 0.9).any(-1).mean(axis=(0, 2))
    assert (drawn > 0.002).all(), drawn  # every tile shows the figure on the white ground
    bpy.ops.wm.open_mainfile(filepath=str(out / "takes.blend"))
    for t in takes:
        obj = bpy.data.objects[t["object"]]
        action = bpy.data.actions[t["action"]]
        assert obj.animation_data.action == action
        assert not keyframes.LAYERED or obj.animation_data.action_slot is not None  # slots exist from 4.4
        fcs = keyframes.action_fcurves(action, obj)
        assert len(fcs) == 22 * 4 + 3 and {len(fc.keyframe_points) for fc in fcs} == {45}
    # a new scene holds the takes and a camera framing them: no factory cube, light or material
    assert sorted(o.type for o in bpy.data.objects) == ["ARMATURE", "ARMATURE", "CAMERA"]
    assert bpy.context.scene.camera == bpy.data.objects["Camera"]
    assert (len(bpy.data.meshes), len(bpy.data.lights), len(bpy.data.materials), len(bpy.data.images)) == (0, 0, 0, 0)
    assert sorted(a.name for a in bpy.data.actions) == sorted(t["action"] for t in takes)
    _assert_camera_sees(bpy.data.objects["Camera"], [bpy.data.objects[t["object"]] for t in takes])


def _assert_camera_sees(cam, rigs):
    from bpy_extras.object_utils import world_to_camera_view

    from blender_ops.evaluate import bone_heads_world

    scene = bpy.context.scene
    for rig in rigs:
        start, end = (int(f) for f in rig.animation_data.action.frame_range)
        heads = bone_heads_world(rig, [b.name for b in rig.data.bones], [start, (start + end) // 2, end], scene)
        for p in heads.reshape(-1, 3):
            v = world_to_camera_view(scene, cam, __import__("mathutils").Vector(p.tolist()))
            assert 0.0 <= v.x <= 1.0 and 0.0 <= v.y <= 1.0 and v.z > 0, (rig.name, tuple(v))


def _frozen(v):
    if isinstance(v, float):
        return round(v, 6)
    if isinstance(v, set):
        return sorted(v)
    if isinstance(v, (str, int, bool)) or v is None:
        return v
    return tuple(_frozen(x) for x in v)


def _state():
    """Names and key properties of every datablock of the open file, plus selection."""
    out = {}
    for attr in dir(bpy.data):
        coll = getattr(bpy.data, attr, None)
        # all_ids (Blender 5.x) lists every datablock again under one name
        if not isinstance(coll, bpy.types.bpy_prop_collection) or attr in ("window_managers", "screens",
                                                                             "workspaces", "all_ids"):
            continue
        for idb in coll:
            props = {}
            for p in idb.bl_rna.properties:
                if p.type in {"BOOLEAN", "INT", "FLOAT", "STRING", "ENUM"} and p.identifier not in (
                        "users", "session_uid", "is_evaluated", "original", "tag", "is_runtime_data",
                        "is_missing", "name_full", "is_editmode"):
                    props[p.identifier] = _frozen(getattr(idb, p.identifier))
            if isinstance(idb, bpy.types.Object):
                props["matrix_world"] = tuple(round(x, 6) for row in idb.matrix_world for x in row)
                props["action"] = idb.animation_data.action.name if idb.animation_data and idb.animation_data.action \
                    else None
                props["selected"] = idb.select_get()
            if isinstance(idb, bpy.types.Scene):
                props["fps"] = (idb.render.fps, idb.render.fps_base, idb.render.engine, idb.render.resolution_x,
                                idb.render.filepath, idb.camera.name if idb.camera else None,
                                idb.view_layers[0].objects.active.name if idb.view_layers[0].objects.active else None)
            if isinstance(idb, bpy.types.Mesh):
                props["counts"] = (len(idb.vertices), len(idb.polygons), [m.name for m in idb.materials])
            if isinstance(idb, bpy.types.Action):
                props["keys"] = [(fc.data_path, fc.array_index, tuple(round(k.co[1], 6) for k in fc.keyframe_points))
                                 for fc in keyframes.action_fcurves(idb)]
            out[(attr, idb.name)] = props
    return out


@pytest.mark.slow
def test_batch_on_a_users_blend_adds_actions_and_changes_nothing_else(tmp_path, random_model):
    """A user's file: a character mesh with a material, a light, a camera, a rig whose bones match no
    preset (mapped with --mapping FILE.json) holding an 'Idle' Action, another object's Action."""

    from blender_ops.armature import default_offsets, rest_heads
    from blender_ops.skeleton import JOINT_NAMES, PARENTS

    bpy.ops.wm.read_factory_settings(use_empty=False)  # the factory cube, light and camera
    bpy.data.objects["Cube"].data.materials.append(bpy.data.materials.new("Skin"))
    heads = rest_heads(default_offsets())
    data = bpy.data.armatures.new("Body")
    rig = bpy.data.objects.new("Rig", data)
    bpy.context.scene.collection.objects.link(rig)
    with edit_mode(rig) as arm:
        made = []
        for j, name in enumerate(JOINT_NAMES):
            eb = arm.edit_bones.new(f"bone{j:02d}")
            eb.head, eb.tail = heads[j].tolist(), (heads[j] + [0, 0.05, 0.05]).tolist()
            if PARENTS[j] >= 0:
                eb.parent = made[PARENTS[j]]
            made.append(eb)
    rig.location = (2.0, 0.5, 0.0)
    rig.animation_data_create().action = bpy.data.actions.new("Idle")
    bpy.data.objects["Light"].animation_data_create().action = bpy.data.actions.new("Flicker")
    rig.keyframe_insert("location", frame=1)
    bpy.data.objects["Light"].keyframe_insert("location", frame=3)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end, scene.frame_current = 10, 80, 17
    bpy.data.objects["Cube"].select_set(True)
    user = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(user), copy=True)
    bpy.ops.wm.open_mainfile(filepath=str(user))
    before = _state()
    original = user.read_bytes()
    assert before[("objects", "Rig")]["action"] == "Idle"

    mapping = tmp_path / "rig.json"
    mapping.write_text(json.dumps({j: f"bone{k:02d}" for k, j in enumerate(JOINT_NAMES)}))
    model = random_model(tmp_path / "model", preset="tiny")
    from core.motion.bvh import save_bvh

    wave = save_bvh(tmp_path / "wave.bvh", np.load(ROOT / ".cache" / "datasets" / "bandai" / "new_joints" /
                                                   "Mdataset-2_wave-both-hands_active_001.npy")[:40])
    out = tmp_path / "out"
    r = batch("--scene", user, "--armature", "Rig", "--mapping", mapping, "--prompt", "a person waves",
              "--clip", f"wave={wave}", "--frames", "20", "--steps", "2,2,2", "--model", model, "--no-foot-lock",
              "--placement", "timed",
              "--backend", "inprocess" if TORCH_HERE else "worker", "--out", out, "--blend", "--bvh", "--png", timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    assert user.read_bytes() == original  # the user's file itself is never written
    (take,) = json.loads((out / "takes.json").read_text())["takes"]
    assert take["object"] == "Rig" and take["rig"] == "custom" and take["frame_start"] == 10
    assert take["png_renderer"] == "workbench" and (out / take["files"]["png"]).is_file()
    assert take["clips"] == {"wave": str(wave)} and take["unseen_actions"] == []
    assert take["foot_lock"] is False  # --no-foot-lock
    assert take["placement"] == "timed"  # --placement timed

    bpy.ops.wm.open_mainfile(filepath=str(out / "takes.blend"))
    after = _state()
    new = {k for k in after if k not in before}
    assert new == {("actions", take["action"])}, new
    assert set(before) - set(after) == set()
    for state in (before, after):  # the posed rig's bounds follow from its new pose
        for p in ("bound_box", "dimensions"):
            state[("objects", "Rig")].pop(p)
    changed = {k: {p: (before[k][p], after[k].get(p)) for p in before[k] if before[k][p] != after[k].get(p)}
               for k in before if before[k] != after[k]}
    # the rig now plays the take; Idle, which it no longer uses, is kept with a fake user
    assert changed == {("objects", "Rig"): {"action": ("Idle", take["action"])},
                       ("actions", "Idle"): {"use_fake_user": (False, True)}}, changed


def test_strip_frames_show_every_action():
    """--png's Workbench strip: first and last frame and the middle of each action's range, topped
    up evenly to five tiles (so the demo's walk, raise and bow each get one)."""
    from blender_ops.batch import strip_frames

    assert strip_frames(196, [(0, 96), (96, 125), (125, 196)]) == [0, 47, 110, 160, 195]
    assert strip_frames(196) == [0, 49, 98, 146, 195]  # no ranges: evenly spaced
    assert len(strip_frames(30, [(0, 15), (15, 30)])) == 5 and 7 in strip_frames(30, [(0, 15), (15, 30)])
    many = [(k * 30, k * 30 + 30) for k in range(6)]
    assert strip_frames(180, many) == [0] + [k * 30 + 14 for k in range(6)] + [179]  # one tile per action
    assert strip_frames(3) == [0, 1, 2] and strip_frames(1) == [0]
    with pytest.raises(ValueError, match="at least one frame"):
        strip_frames(0)
