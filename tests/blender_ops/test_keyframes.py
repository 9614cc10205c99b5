"""Keyframes on the venv's bpy (5.0: layered Actions with slots), the user's Actions kept intact,
failed takes cleaned up. The 4.2/4.3 legacy path runs in tests/blender/test_batch_in_blender_binary.py
(Blender 4.3)."""
from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_ops import keyframes  # noqa: E402
from blender_ops.armature import create_smpl_armature  # noqa: E402
from blender_ops.retarget import apply_motion  # noqa: E402

pytestmark = pytest.mark.bpy


def test_write_channels_values_and_interpolation(scene):
    obj = create_smpl_armature()
    action, slot = keyframes.new_action(obj, "raw")
    frames = np.arange(5, 15, dtype=float)
    values = np.linspace(0.0, 1.0, 10)
    keyframes.write_channels(action, slot, frames, [
        keyframes.Channel('pose.bones["pelvis"].location', 2, "pelvis", values),
        keyframes.Channel('pose.bones["pelvis"].location', 0, "pelvis", -values),
    ])
    keyframes.assign(obj, action, slot)
    fcs = keyframes.action_fcurves(action, obj)
    assert [(fc.data_path, fc.array_index) for fc in fcs] == [('pose.bones["pelvis"].location', 2),
                                                              ('pose.bones["pelvis"].location', 0)]
    co = np.empty(20, dtype=np.float32)
    fcs[0].keyframe_points.foreach_get("co", co)
    np.testing.assert_allclose(co[0::2], frames)
    np.testing.assert_allclose(co[1::2], values, atol=1e-7)
    assert {k.interpolation for k in fcs[0].keyframe_points} == {"LINEAR"}
    assert fcs[0].group.name == "pelvis"
    scene.frame_set(9)
    assert obj.pose.bones["pelvis"].location.z == pytest.approx(values[4], abs=1e-6)
    with pytest.raises(ValueError, match="values for 10 frames"):
        keyframes.write_channels(action, slot, frames, [keyframes.Channel("location", 0, "x", values[:3])])


@pytest.mark.skipif(not keyframes.LAYERED, reason="layered Actions are Blender 4.4+")
def test_take_is_a_layered_action_with_its_slot_assigned(scene, joints):
    obj = create_smpl_armature()
    take = apply_motion(obj, joints, action_name="a person walks (take 1)")
    action = take.action
    assert action.name == "a person walks (take 1)" and action.is_action_layered
    assert len(action.slots) == 1 and take.slot == action.slots[0] and take.slot.target_id_type == "OBJECT"
    ad = obj.animation_data
    assert ad.action == action and ad.action_slot == take.slot
    fcs = action.layers[0].strips[0].channelbag(take.slot).fcurves
    assert len(fcs) == 22 * 4 + 3  # quaternions for all bones + root location
    assert all(len(fc.keyframe_points) == len(joints) for fc in fcs)
    assert tuple(action.frame_range) == (1.0, float(len(joints)))


def test_new_action_per_take_and_user_actions_untouched(scene, joints):
    obj = create_smpl_armature()
    # the user's own animation: a keyed Action on the rig, plus an unrelated one
    pb = obj.pose.bones["spine1"]
    for f, angle in ((1, 0.0), (10, 0.5)):
        pb.rotation_quaternion = (np.cos(angle), np.sin(angle), 0, 0)
        pb.keyframe_insert("rotation_quaternion", frame=f)
    mine = obj.animation_data.action
    mine.name = "MyIdle"
    other = bpy.data.actions.new("Unrelated")

    def snapshot(action):
        out = []
        for fc in keyframes.action_fcurves(action):
            co = np.empty(2 * len(fc.keyframe_points), dtype=np.float32)
            fc.keyframe_points.foreach_get("co", co)
            out.append((fc.data_path, fc.array_index, co.tolist()))
        return out

    before = snapshot(mine)
    t1 = apply_motion(obj, joints, action_name="walk")
    t2 = apply_motion(obj, joints[:50], action_name="walk")
    assert t1.action != t2.action and t1.action.name == "walk" and t2.action.name == "walk.001"
    assert obj.animation_data.action == t2.action and t1.previous_action == mine
    assert snapshot(mine) == before and mine.name == "MyIdle"
    assert mine.use_fake_user  # no longer assigned: kept from being dropped on save
    assert "Unrelated" in bpy.data.actions and len(keyframes.action_fcurves(other)) == 0
    assert (scene.frame_start, scene.frame_end) == (1, 50)


def test_failed_take_leaves_the_scene_as_it_was(scene, joints, monkeypatch):
    obj = create_smpl_armature()
    apply_motion(obj, joints[:20], action_name="first")
    state = (obj.animation_data.action.name, sorted(a.name for a in bpy.data.actions), scene.frame_end)

    def disk_full(*args, **kwargs):  # a failure in the middle of writing keys
        raise RuntimeError("out of memory while writing keys")

    monkeypatch.setattr(keyframes, "write_channels", disk_full)
    with pytest.raises(RuntimeError, match="out of memory"):
        apply_motion(obj, joints, action_name="second")
    assert (obj.animation_data.action.name, sorted(a.name for a in bpy.data.actions), scene.frame_end) == state
    if keyframes.LAYERED:
        assert obj.animation_data.action_slot is not None
