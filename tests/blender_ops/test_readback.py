"""blender_ops.readback: a rig's animation read back as the model's 22 joints (the inverse of the
retarget), exact on the SMPL-22 armature, on a moved object, at other scene rates, and what
solve_take makes of the frames it read (they land where they were)."""
from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_ops.armature import create_smpl_armature  # noqa: E402
from blender_ops.errors import TargetError  # noqa: E402
from blender_ops.evaluate import bone_heads_world  # noqa: E402
from blender_ops.readback import read_joints, reference_leg  # noqa: E402
from blender_ops.retarget import apply_motion, capture_rig, write_take  # noqa: E402
from blender_ops.skeleton import JOINT_NAMES  # noqa: E402
from blender_ops.take_solver import solve_take  # noqa: E402

pytestmark = pytest.mark.bpy


def test_smpl_armature_reads_back_its_take(scene, joints):
    take = joints[:40]
    arm = create_smpl_armature(joints=take)
    apply_motion(arm, take)
    scene.frame_set(7)
    got, scale = read_joints(arm, frame_end=scene.frame_start + 39)
    assert scene.frame_current == 7  # the playhead is put back
    assert got.shape == (40, 22, 3) and got.dtype == np.float32
    np.testing.assert_allclose(got * scale, take, atol=2e-3)  # exact up to the solve's float32 keys
    assert scale == pytest.approx(float(np.median(np.linalg.norm(take[:, 4] - take[:, 1], axis=-1)
                                                  + np.linalg.norm(take[:, 7] - take[:, 4], axis=-1)))
                                  / reference_leg(), rel=0.05)
    # the playhead between: frames up to it (20 fps here: one model frame per scene frame)
    part, _ = read_joints(arm, frame_end=scene.frame_start + 10)
    assert len(part) == 11
    np.testing.assert_allclose(part, got[:11], atol=1e-6)


def test_moved_object_and_another_frame_rate(scene, joints):
    scene.render.fps = 30
    take = joints[:30]
    arm = create_smpl_armature(joints=take)
    arm.location = (2.0, -1.0, 0.0)
    apply_motion(arm, take)  # keyed at 30 fps: 45 scene frames for 30 model frames
    got, scale = read_joints(arm, frame_end=scene.frame_start + 42)
    assert len(got) == 29  # 42 scene frames = 28 model frames after the first
    # relative to the object's origin; between the scene's keys Blender interpolates the resampled
    # rotations, a few centimetres off the model's frames at the fastest joints
    np.testing.assert_allclose(got * scale, take[:29], atol=0.04)
    assert np.median(np.abs(got * scale - take[:29])) < 2e-3
    # solve_take with the same scale puts the frames read back where they were in the world
    again = solve_take(capture_rig(arm, scene=scene), got, scale=scale)
    arm2 = create_smpl_armature(joints=take)
    arm2.location = arm.location
    write_take(arm2, solve_take(capture_rig(arm2, scene=scene), got, scale=scale))
    frames = [scene.frame_start + i * 3 for i in range(5)]
    np.testing.assert_allclose(bone_heads_world(arm2, JOINT_NAMES, frames),
                               bone_heads_world(arm, JOINT_NAMES, frames), atol=3e-3)
    assert again.scale == pytest.approx(scale)


def test_refusals(scene, joints):
    arm = create_smpl_armature(joints=joints[:20])
    apply_motion(arm, joints[:20])
    with pytest.raises(TargetError, match="less than 2 model frames"):
        read_joints(arm, frame_end=scene.frame_start)
    bpy.ops.object.select_all(action="DESELECT")
    data = bpy.data.armatures.new("Stick")
    stick = bpy.data.objects.new("Stick", data)
    scene.collection.objects.link(stick)
    from blender_ops.armature import edit_mode

    with edit_mode(stick) as a:
        for name, z in (("Hips", 1.0), ("Spine", 1.2), ("Head", 1.6)):
            b = a.edit_bones.new(name)
            b.head, b.tail = (0, 0, z), (0, 0, z + 0.1)
    with pytest.raises(TargetError, match="continuing a motion needs every joint"):
        read_joints(stick, frame_end=10)
    with pytest.raises(ValueError, match="scale must be a positive number"):
        solve_take(capture_rig(arm, scene=scene), joints[:20], scale=0.0)
