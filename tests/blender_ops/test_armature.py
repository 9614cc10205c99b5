"""SMPL-22 armature and the FK check: keyed armatures replay real motions to <= 1 cm (Blender's own evaluation)."""
from __future__ import annotations

import tarfile

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_ops.armature import create_smpl_armature, default_offsets, rest_offsets_from_motion  # noqa: E402
from blender_ops.evaluate import bone_heads_world  # noqa: E402
from blender_ops.retarget import apply_motion  # noqa: E402
from blender_ops.skeleton import JOINT_NAMES, PARENTS, to_blender, to_hml  # noqa: E402

pytestmark = pytest.mark.bpy


@pytest.fixture(scope="module")
def bandai_joints(bandai_src):
    from core.motion.bvh import load_bvh_text

    with tarfile.open(bandai_src / "bandai-namco.tar.xz", "r:xz") as tar:
        for member in tar:
            if member.name.endswith(".bvh"):
                return load_bvh_text(tar.extractfile(member).read().decode(), member.name).joints
    pytest.fail("no BVH in the Bandai-Namco archive")


def test_axis_change_is_a_rotation_and_round_trips():
    p = np.random.default_rng(0).normal(size=(5, 3))
    b = to_blender(p)
    np.testing.assert_allclose(to_hml(b), p, atol=1e-12)
    np.testing.assert_allclose(b[:, 1], -p[:, 2])  # HumanML3D forward (+Z) is Blender's -Y
    np.testing.assert_allclose(b[:, 2], p[:, 1])  # up


def test_armature_layout(scene):
    obj = create_smpl_armature("SMPL22")
    bones = obj.data.bones
    assert sorted(b.name for b in bones) == sorted(JOINT_NAMES)
    for j, name in enumerate(JOINT_NAMES):
        bone = bones[name]
        assert (bone.parent.name if bone.parent else None) == (JOINT_NAMES[PARENTS[j]] if PARENTS[j] >= 0 else None)
        assert bone.length > 0.02
    # bones point at their child; the chain children of multi-child joints are spine1 and neck
    for name, child in [("left_knee", "left_ankle"), ("pelvis", "spine1"), ("spine3", "neck"), ("left_elbow", "left_wrist")]:
        np.testing.assert_allclose(bones[name].tail_local, bones[child].head_local, atol=1e-5)
    # feet on the floor, character facing -Y with its left on +X, bone Z axes forward or up
    heads = np.array([b.head_local for b in bones])
    assert heads[:, 2].min() == pytest.approx(0.0, abs=1e-6)
    assert bones["left_hip"].head_local.x > 0 > bones["right_hip"].head_local.x
    assert bones["left_foot"].head_local.y < bones["left_ankle"].head_local.y
    for b in bones:
        z = np.array(b.matrix_local)[:3, 2]
        assert z[1] < -0.5 or z[2] > 0.5, (b.name, z)
    assert obj.pose.bones["left_elbow"].rotation_mode == "QUATERNION"


def test_default_hip_and_collar_directions_match_the_dataset(ref_joints):
    fitted = rest_offsets_from_motion(ref_joints)
    np.testing.assert_allclose(default_offsets(), fitted, atol=1e-3)


def _fk_error(scene, obj, joints, take, step=3):
    frames = list(range(take.frame_start, take.frame_end + 1, step))
    heads = bone_heads_world(obj, JOINT_NAMES, frames, scene)
    want = to_blender(joints)[[f - take.frame_start for f in frames]] * take.scale
    return np.linalg.norm(heads - want, axis=-1)


@pytest.mark.parametrize("fit", [False, True], ids=["default-rest", "fitted-rest"])
def test_fk_replays_humanml3d_motion(scene, ref_joints, fit):
    obj = create_smpl_armature("SMPL22", joints=ref_joints if fit else None)
    take = apply_motion(obj, ref_joints, action_name="ref take")
    assert (take.frame_start, take.frame_end) == (1, len(ref_joints))
    assert take.unmapped_bones == [] and take.missing_joints == []
    err = _fk_error(scene, obj, ref_joints, take)
    assert err.max() <= 0.01, f"max FK error {err.max():.4f} m at joint {JOINT_NAMES[err.max(0).argmax()]}"


def test_fk_replays_bandai_motion(scene, bandai_joints):
    obj = create_smpl_armature("Bandai", joints=bandai_joints)
    take = apply_motion(obj, bandai_joints, action_name="bandai take")
    err = _fk_error(scene, obj, bandai_joints, take)
    assert err.max() <= 0.01, f"max FK error {err.max():.4f} m"


def test_fk_after_resampling_to_30_fps(scene, ref_joints):
    scene.render.fps = 30
    obj = create_smpl_armature("SMPL22", joints=ref_joints)
    take = apply_motion(obj, ref_joints, fps=20, action_name="30fps")
    assert take.frame_end - take.frame_start + 1 == round((len(ref_joints) - 1) * 1.5) + 1
    # every third 30 fps frame is an original 20 fps frame
    frames = list(range(take.frame_start, take.frame_end + 1, 3))
    heads = bone_heads_world(obj, JOINT_NAMES, frames, scene)
    want = to_blender(ref_joints)[[(f - take.frame_start) * 2 // 3 for f in frames]]
    assert np.linalg.norm(heads - want, axis=-1).max() <= 0.01


def test_fk_follows_a_moved_and_rotated_armature(scene, ref_joints):
    obj = create_smpl_armature("SMPL22", joints=ref_joints)
    obj.location = (2.0, -1.0, 0.0)
    obj.rotation_euler = (0.0, 0.0, 0.7)
    take = apply_motion(obj, ref_joints, action_name="moved")
    heads = bone_heads_world(obj, JOINT_NAMES, [take.frame_start + 40], scene)[0]
    # the motion keeps world axes and starts from the object's origin
    want = to_blender(ref_joints[40]) + np.array([2.0, -1.0, 0.0])
    assert np.linalg.norm(heads - want, axis=-1).max() <= 0.01
