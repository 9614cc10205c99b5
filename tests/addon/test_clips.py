"""Reference local actions from the scene: an existing Action read back as joints, BVH picks checked,
history deletion that spares the user's Actions."""
from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
import addon_utils  # noqa: E402

pytestmark = pytest.mark.bpy
MODULE = "guidedmotion_addon"


@pytest.fixture()
def addon():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    mod = addon_utils.enable(MODULE, default_set=True, handle_error=lambda e: (_ for _ in ()).throw(e))
    yield mod
    addon_utils.disable(MODULE, default_set=True)


@pytest.fixture(scope="module")
def ref_joints(hml3d_ref):
    files = sorted((hml3d_ref / "new_joints").glob("*.npy"))
    return np.load(files[0], allow_pickle=False).astype(np.float32)[:60]


def _n_keys(action):
    from blender_ops.keyframes import action_fcurves

    return sum(len(fc.keyframe_points) for fc in action_fcurves(action))


@pytest.mark.parametrize("scene_fps, tol_max, tol_mean", [(20, 1e-4, 1e-5), (30, 0.05, 0.005)])
def test_action_to_joints_round_trip(addon, ref_joints, scene_fps, tol_max, tol_mean):
    from blender_ops.armature import create_smpl_armature
    from blender_ops.retarget import apply_motion

    bpy.context.scene.render.fps = scene_fps  # read at the scene's rate, resampled to the model's 20 fps
    rig = create_smpl_armature("User rig", joints=ref_joints)
    action = apply_motion(rig, ref_joints, fps=20, action_name="user walk").action
    keys_before, n_objects = _n_keys(action), len(bpy.data.objects)

    joints = addon.clips.action_joints(action, rig)

    assert joints.dtype == np.float32 and joints.shape == ref_joints.shape
    err = np.linalg.norm(joints - ref_joints, axis=-1)  # metres, HumanML3D axes
    assert err.max() < tol_max and err.mean() < tol_mean, (err.max(), err.mean())
    assert len(bpy.data.objects) == n_objects and rig.animation_data.action == action  # nothing left over
    assert _n_keys(action) == keys_before


def test_action_reference_needs_a_matching_rig(addon):
    from blender_ops.armature import create_smpl_armature

    data = bpy.data.armatures.new("odd")
    odd = bpy.data.objects.new("odd", data)
    bpy.context.scene.collection.objects.link(odd)
    bpy.context.view_layer.objects.active = odd
    bpy.ops.object.mode_set(mode="EDIT")
    bone = data.edit_bones.new("tentacle")
    bone.tail = (0, 0, 1)
    bpy.ops.object.mode_set(mode="OBJECT")
    action = bpy.data.actions.new("wiggle")
    with pytest.raises(addon.errors.UserError, match="'odd' has no bone for pelvis"):
        addon.clips.action_joints(action, odd)
    with pytest.raises(addon.errors.UserError, match="Pick the armature"):
        addon.clips.action_joints(action, None)
    rig = create_smpl_armature()
    with pytest.raises(addon.errors.UserError, match="single frame"):
        addon.clips.action_joints(action, rig)


def test_collect_references_checks_the_picks(addon, tmp_path):
    settings = bpy.context.scene.guidedmotion
    addon.generation.fill_actions(settings, "a person waves then bows", [
        {"verb": "wave", "text": "waves", "weight": 0.5}, {"verb": "bow", "text": "bows", "weight": 0.5}])
    assert addon.clips.collect_references(settings) == {}
    settings.actions[1].clip_source = "BVH"
    with pytest.raises(addon.errors.UserError, match="Action 'bows': BVH file not found \\(none picked\\)"):
        addon.clips.collect_references(settings)
    clip = tmp_path / "bow.bvh"
    clip.write_text("HIERARCHY\n")
    settings.actions[1].clip_path = str(clip)
    assert addon.clips.collect_references(settings) == {1: ("bvh", str(clip))}
    settings.actions[1].enabled = False  # a switched-off action needs no reference
    assert addon.clips.collect_references(settings) == {}
    settings.actions[0].clip_source = "ACTION"
    with pytest.raises(addon.errors.UserError, match="pick the Action to use"):
        addon.clips.collect_references(settings)


def test_deleting_takes_spares_user_actions(addon):
    from blender_ops.armature import create_smpl_armature

    settings = bpy.context.scene.guidedmotion
    rig = create_smpl_armature()
    mine = bpy.data.actions.new("GM take")
    mine[addon.history.TAKE_TAG] = 1
    users = bpy.data.actions.new("the user's own")
    users.use_fake_user = True
    for action in (mine, users):
        take = settings.takes.add()
        take.name, take.action, take.target = action.name, action, rig
    addon.history.assign_action(rig, mine)
    addon.history.delete_take(settings, 0)
    assert "GM take" not in bpy.data.actions and rig.animation_data.action is None
    addon.history.delete_take(settings, 0)
    assert "the user's own" in bpy.data.actions and len(settings.takes) == 0
