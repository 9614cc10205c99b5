"""Retargeting onto rigs made the way users get them: Blender's own BVH and FBX importers.

- an iClone / Character Creator BVH (CC_Base_* bones, every bone's frame with X along the bone, so
  the zero-rotation bind pose Blender's importer makes the rest lays each chain out straight; the
  T-pose is frame 1);
- a Mixamo armature through FBX with Maya-style bone axes (bones point sideways in Blender);
- an Unreal mannequin in A-pose through FBX.
The motion is a real Bandai-Namco clip of the built dataset; each rig is laid out with that clip's
own bone lengths, so Blender's evaluation of the take must put every joint where the clip has it.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_ops.evaluate import bone_heads_world  # noqa: E402
from blender_ops.retarget import apply_motion  # noqa: E402
from blender_ops.skeleton import JOINT_NAMES, to_blender  # noqa: E402
from tests.fixtures.rig_builders import (a_pose, bind_pose_bvh, build_armature, cc_layout, fbx_round_trip,  # noqa: E402
                                         import_bvh, mixamo_layout, smpl_tpose, unreal_layout)

pytestmark = pytest.mark.bpy
ROOT = Path(__file__).resolve().parents[2]
CLIP = "Mdataset-1_walk_normal_001"
HEAD, PELVIS = JOINT_NAMES.index("head"), JOINT_NAMES.index("pelvis")


@pytest.fixture(scope="module")
def clip():
    path = ROOT / ".cache" / "datasets" / "bandai" / "new_joints" / f"{CLIP}.npy"
    if not path.is_file():
        pytest.fail(f"{path} missing: build the dataset (python -m core.data build-bandai ...)")
    return np.load(path, allow_pickle=False).astype(np.float32)


def _follow(scene, obj, take, joints, skip=()):
    """Per-joint world errors (frames, joints) of Blender's evaluation against the scaled clip, on
    the scene frames that fall on clip frames."""
    fps = scene.render.fps / scene.render.fps_base
    frames, src = [], []
    for f in range(take.frame_start, take.frame_end + 1, 3):
        t = (f - take.frame_start) * 20.0 / fps
        if abs(t - round(t)) < 1e-6:
            frames.append(f)
            src.append(round(t))
    names = [j for j in JOINT_NAMES if j not in skip]
    got = bone_heads_world(obj, [take.mapping[j] for j in names], frames, scene)
    want = to_blender(joints[src])[:, [JOINT_NAMES.index(j) for j in names]] * take.scale
    return np.linalg.norm(got - want, axis=-1), got


def _standing(scene, obj, take):
    got = bone_heads_world(obj, [take.mapping["head"], take.mapping["pelvis"]],
                           range(take.frame_start, take.frame_end + 1, 4), scene)
    return float((got[:, 0, 2] - got[:, 1, 2]).min()) / take.scale


@pytest.fixture
def cc_bvh(tmp_path, clip):
    return bind_pose_bvh(cc_layout(smpl_tpose(1.05, clip)), tmp_path / "iclone_cc.bvh")


def test_iclone_bvh_bind_pose_gives_a_standing_correctly_placed_character(scene, clip, cc_bvh):
    scene.render.fps = 30
    rig = import_bvh(cc_bvh, scale=0.01)
    # the importer's rest is the bind pose: the body lies along X, head at hip height
    rest = {b.name: np.array(b.head_local) for b in rig.data.bones}
    assert abs(rest["CC_Base_Head"][2] - rest["CC_Base_Hip"][2]) < 0.05
    take = apply_motion(rig, clip, action_name="walk")
    assert take.preset == "cc" and take.missing_joints == [] and take.reference == "frame 1 of 'iclone_cc'"
    assert {"CC_Base_BoneRoot", "CC_Base_Pelvis", "CC_Base_NeckTwist02"} <= set(take.held_bones)
    assert take.scale == pytest.approx(1.05, rel=1e-3)
    err, got = _follow(scene, rig, take, clip)
    assert err.max() < 0.01, f"max error {err.max():.4f} m at {JOINT_NAMES[err.max(0).argmax()]}"
    assert _standing(scene, rig, take) > 0.45  # the clip's head is ~0.6 m above its pelvis
    # the take travels where the clip goes (the root motion lands on the free BoneRoot)
    assert np.linalg.norm(got[-1, PELVIS, :2] - got[0, PELVIS, :2]) > 1.0
    # the next take on the same rig solves from the same T-pose, not from the take now playing
    again = apply_motion(rig, clip[::-1].copy(), action_name="walk back")
    assert again.reference == take.reference and again.previous_action == take.action
    err, _ = _follow(scene, rig, again, clip[::-1])
    assert err.max() < 0.01


def test_bind_pose_with_the_rest_as_reference_still_stands(scene, clip, cc_bvh):
    rig = import_bvh(cc_bvh, scale=0.01)
    take = apply_motion(rig, clip, action_name="walk", reference="rest")
    assert take.reference == "rest"
    err, _ = _follow(scene, rig, take, clip)
    # the bind pose's hip and collar layout differs from a body's: the limbs hanging off them are
    # off by up to ~15 cm, the spine is exact and the body stands
    spine = [JOINT_NAMES.index(j) for j in ("pelvis", "spine1", "spine2", "spine3", "neck", "head")]
    assert err[:, spine].max() < 0.01 and err.max() < 0.2
    assert _standing(scene, rig, take) > 0.45


def test_bvh_with_positions_on_every_joint_in_centimetres(scene, clip, tmp_path):
    """Some exporters key every joint's position: Blender then connects no bone. Imported at 1
    unit per cm, the rig is 100 times the clip's size and the take scales with it."""
    path = bind_pose_bvh(cc_layout(smpl_tpose(1.0, clip)), tmp_path / "cc_cm.bvh", all_positions=True, roll_seed=3)
    rig = import_bvh(path, scale=1.0)
    assert not any(b.use_connect for b in rig.data.bones)
    take = apply_motion(rig, clip, action_name="walk")
    assert take.scale == pytest.approx(100.0, rel=1e-3)
    err, _ = _follow(scene, rig, take, clip)
    assert err.max() < 1.0  # 1 cm in metres of the clip


def test_core_reads_the_same_bvh_with_the_same_table(cc_bvh, clip):
    from core.motion.bvh import load_bvh
    from core.motion.rigs import PRESETS

    m = load_bvh(cc_bvh)
    assert m.rig == "cc" and m.synthesised == [] and m.scale == 0.01
    layout = smpl_tpose(1.05, clip)
    np.testing.assert_allclose(m.joints[0], np.stack([layout[j] for j in JOINT_NAMES]), atol=1e-4)
    assert PRESETS["cc"]["pelvis"][0] == "ccbasehip"


def test_mixamo_through_fbx_with_maya_bone_axes(scene, clip, tmp_path):
    rig = build_armature(mixamo_layout(smpl_tpose(1.1, clip)), "Armature")
    rig = fbx_round_trip(rig, tmp_path / "mixamo.fbx", primary_bone_axis="X", secondary_bone_axis="-Y")
    scene = bpy.context.scene
    scene.render.fps = 24
    take = apply_motion(rig, clip, action_name="walk")
    assert take.preset == "mixamo" and take.reference == "rest" and take.held_bones == []
    assert sorted(take.unmapped_bones) == ["mixamorig:HeadTop_End", "mixamorig:LeftHandIndex1"]
    err, _ = _follow(scene, rig, take, clip)
    assert err.max() < 0.01, f"max error {err.max():.4f} m at {JOINT_NAMES[err.max(0).argmax()]}"
    assert _standing(scene, rig, take) > 0.45


def test_unreal_mannequin_in_a_pose_through_fbx(scene, clip, tmp_path):
    rig = build_armature(unreal_layout(a_pose(smpl_tpose(0.95, clip))), "SK_Mannequin")
    rig = fbx_round_trip(rig, tmp_path / "manny.fbx")
    scene = bpy.context.scene
    take = apply_motion(rig, clip, action_name="walk")
    assert take.preset == "unreal" and take.reference == "rest"
    assert take.mapping["spine3"] == "spine_05" and "spine_04" in take.held_bones
    # spine_02 sits between the clip's spine1 and spine2: only that joint may differ
    err, _ = _follow(scene, rig, take, clip, skip=("spine2",))
    assert err.max() < 0.01, f"max error {err.max():.4f} m"
    assert _standing(scene, rig, take) > 0.45
