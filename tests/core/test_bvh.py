"""BVH in/out: real Bandai-Namco clips streamed from the archive, a hand-written Mixamo file, bad files."""
from __future__ import annotations

import subprocess
import sys
import tarfile
import textwrap
from pathlib import Path

import numpy as np
import pytest

from core.motion.bvh import BVHError, Motion, bvh_text, load_bvh, load_bvh_text, save_bvh
from core.motion.bvh_parse import parse_bvh, world_positions
from core.motion.features import joints_to_features
from core.motion.rigs import normalize_name
from core.motion.skeleton import JOINT_NAMES, REFERENCE_BONE_LENGTHS, bone_lengths

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "motion"
J = {n: i for i, n in enumerate(JOINT_NAMES)}


@pytest.fixture(scope="module")
def bandai_clips(bandai_src) -> dict[str, str]:
    """The first two BVH members of the archive (streaming stops there: well under a second)."""
    clips = {}
    with tarfile.open(bandai_src / "bandai-namco.tar.xz", mode="r:xz") as tar:
        for member in tar:
            if member.isfile() and member.name.endswith(".bvh"):
                clips[member.name] = tar.extractfile(member).read().decode("utf-8")
                if len(clips) == 2:
                    break
    assert len(clips) == 2
    return clips


@pytest.fixture(scope="module")
def bandai_motions(bandai_clips) -> dict[str, Motion]:
    return {name: load_bvh_text(text, name) for name, text in bandai_clips.items()}


def test_bandai_rig_maps_to_a_plausible_body(bandai_clips, bandai_motions):
    for name, m in bandai_motions.items():
        assert m.rig == "bandai" and m.scale == 0.01 and m.synthesised == ["spine3"]
        assert m.fps == 20 and m.source_fps == 30.0 and m.name == name
        assert m.joints.shape[1:] == (22, 3) and m.joints.dtype == np.float32
        n30 = parse_bvh(bandai_clips[name], name).frames.shape[0]
        assert len(m.joints) == int(np.floor((n30 - 1) / 30 * 20 + 1e-6)) + 1
        first = m.joints[0]
        assert 1.25 < first[J["head"], 1] < 1.7  # head joint (base of the skull) of a 1.6-1.8 m actor
        assert 0.8 < first[J["pelvis"], 1] < 1.05
        feet = m.joints[:, [J["left_foot"], J["right_foot"]], 1]
        assert -0.02 < feet.min() < 0.08  # toes touch the floor at some point
        assert first[J["left_hip"], 0] > first[J["right_hip"], 0]  # left = +X, facing +Z
        assert np.mean(first[[J["left_foot"], J["right_foot"]], 2]) > np.mean(
            first[[J["left_ankle"], J["right_ankle"]], 2]
        )  # toes ahead of the ankles
        assert np.allclose(
            m.joints[:, J["spine3"]], 0.5 * (m.joints[:, J["spine2"]] + m.joints[:, J["neck"]]), atol=1e-6
        )


def test_resampling_keeps_the_pose_at_shared_instants(bandai_clips, bandai_motions):
    name, text = next(iter(bandai_clips.items()))
    bvh = parse_bvh(text, name)
    raw = world_positions(bvh) * 0.01  # 30 fps, file joints, metres
    m = bandai_motions[name]
    # 20 fps frame 2k is 30 fps frame 3k
    k = np.arange(0, len(m.joints), 2)
    assert np.abs(m.joints[k, J["left_knee"]] - raw[3 * k // 2, bvh.names.index("LowerLeg_L")]).max() < 1e-6
    # in between, interpolating rotations keeps bones rigid (interpolating positions would not)
    lengths = bone_lengths(m.joints)
    assert np.abs(lengths - lengths[0]).max() < 1e-5


def test_round_trip_load_save_load(tmp_path, bandai_motions):
    for i, m in enumerate(bandai_motions.values()):
        path = save_bvh(tmp_path / f"clip{i}.bvh", m.joints)
        back = load_bvh(path)
        assert back.rig == "smpl" and back.scale == 1.0 and back.source_fps == 20
        assert back.joints.shape == m.joints.shape
        assert np.abs(back.joints - m.joints).max() < 1e-4
        assert joints_to_features(back.joints).shape == (len(m.joints) - 1, 263)


def test_save_with_reference_offsets_uses_humanml3d_bones(tmp_path, hml3d_ref):
    joints = np.load(hml3d_ref / "new_joints" / "012314.npy", allow_pickle=False)
    exact = load_bvh(save_bvh(tmp_path / "a.bvh", joints)).joints
    assert np.abs(exact - joints).max() < 1e-4
    ref = load_bvh(save_bvh(tmp_path / "b.bvh", joints, offsets="reference")).joints
    assert np.abs(bone_lengths(ref) - REFERENCE_BONE_LENGTHS).max() < 1e-5
    assert np.abs(ref[:, 0] - joints[:, 0]).max() < 1e-5  # the root path is kept
    # chains keep their directions: the knee-to-ankle bone points the same way
    d_in = joints[:, J["left_ankle"]] - joints[:, J["left_knee"]]
    d_out = ref[:, J["left_ankle"]] - ref[:, J["left_knee"]]
    cos = (d_in * d_out).sum(-1) / np.linalg.norm(d_in, axis=-1) / np.linalg.norm(d_out, axis=-1)
    assert cos.min() > 0.99


def test_hand_written_mixamo_file_maps_by_name():
    m = load_bvh(FIXTURES / "mixamo_tiny.bvh")
    assert m.rig == "mixamo" and m.scale == 0.01 and m.synthesised == [] and m.name == "mixamo_tiny"
    expect = {  # worked out by hand from the file's offsets and channels (metres)
        (0, "pelvis"): (0, 1, 0), (0, "left_foot"): (0.09, 0.02, 0.12), (0, "head"): (0, 1.6, 0.02),
        (0, "left_wrist"): (0.66, 1.46, 0), (0, "spine3"): (0, 1.34, 0),
        (1, "left_hip"): (0.1, 0.94, -0.09), (1, "left_wrist"): (0.1, 1.46, -0.66),  # Y turn 90 deg
        (2, "left_knee"): (0.29, 0.89, -0.42), (2, "left_foot"): (0.29, 0.77, -0.92),  # hip X 90 deg
        (2, "left_elbow"): (0.36, 1.15, 0), (2, "right_wrist"): (-0.46, 1.41, 0),  # arm Z -90 deg
    }
    for (frame, joint), xyz in expect.items():
        assert np.allclose(m.joints[frame, J[joint]], xyz, atol=1e-6), (frame, joint)


@pytest.mark.parametrize(
    "rig, spelled",
    [
        ("mixamo", {"pelvis": "mixamorig:Hips", "left_hip": "mixamorig:LeftUpLeg",
                    "spine2": "mixamorig:Spine1", "left_foot": "mixamorig:LeftToeBase"}),
        ("cc", {"pelvis": "CC_Base_Pelvis", "left_hip": "CC_Base_L_Thigh", "right_hip": "CC_Base_R_Thigh",
                "spine1": "CC_Base_Waist", "spine2": "CC_Base_Spine01", "spine3": "CC_Base_Spine02",
                "neck": "CC_Base_NeckTwist01", "head": "CC_Base_Head",
                "left_collar": "CC_Base_L_Clavicle", "right_collar": "CC_Base_R_Clavicle",
                "left_shoulder": "CC_Base_L_Upperarm", "right_shoulder": "CC_Base_R_Upperarm",
                "left_elbow": "CC_Base_L_Forearm", "right_elbow": "CC_Base_R_Forearm",
                "left_wrist": "CC_Base_L_Hand", "right_wrist": "CC_Base_R_Hand",
                "left_knee": "CC_Base_L_Calf", "right_knee": "CC_Base_R_Calf",
                "left_ankle": "CC_Base_L_Foot", "right_ankle": "CC_Base_R_Foot",
                "left_foot": "CC_Base_L_ToeBase", "right_foot": "CC_Base_R_ToeBase"}),
        ("cmu", {"pelvis": "Hips", "left_hip": "LeftUpLeg", "right_hip": "RightUpLeg", "spine1": "Spine",
                 "spine2": "LowerBack", "spine3": "Spine1", "neck": "Neck", "head": "Head",
                 "left_collar": "LeftShoulder", "right_collar": "RightShoulder", "left_shoulder": "LeftArm",
                 "right_shoulder": "RightArm", "left_elbow": "LeftForeArm", "right_elbow": "RightForeArm",
                 "left_wrist": "LeftHand", "right_wrist": "RightHand", "left_knee": "LeftLeg",
                 "right_knee": "RightLeg", "left_ankle": "LeftFoot", "right_ankle": "RightFoot",
                 "left_foot": "LeftToeBase", "right_foot": "RightToeBase"}),
    ],
)
def test_presets_are_found_automatically(hml3d_ref, rig, spelled):
    joints = np.load(hml3d_ref / "new_joints" / "012314.npy", allow_pickle=False)[:20]
    from core.motion.rigs import PRESETS

    text = bvh_text(joints)
    # joints not spelled out above take the preset's own (normalised) name
    names = {n: spelled.get(n) or PRESETS[rig][n][0] for n in JOINT_NAMES}
    for smpl in JOINT_NAMES:
        text = text.replace(f"JOINT {smpl}\n", f"JOINT {names[smpl]}\n").replace(
            f"ROOT {smpl}\n", f"ROOT {names[smpl]}\n"
        )
    m = load_bvh_text(text, f"{rig}.bvh", units="m")
    assert m.rig == rig
    same = [J[n] for n in JOINT_NAMES if n not in m.synthesised]
    assert np.abs(m.joints[:, same] - joints[:, same]).max() < 1e-5
    if rig == "cmu":  # CMU's LowerBack sits at the hips: spine2 is placed between Spine and Spine1
        assert m.synthesised == ["spine2"]
        assert np.allclose(m.joints[:, J["spine2"]], 0.5 * (joints[:, J["spine1"]] + joints[:, J["spine3"]]),
                           atol=1e-5)
        assert load_bvh_text(text, "cmu.bvh").scale == pytest.approx(0.0254 / 0.45)


def test_name_normalisation():
    assert normalize_name("mixamorig:LeftUpLeg") == "leftupleg"
    assert normalize_name("Armature|mixamorig1:Left_Up-Leg") == "leftupleg"
    assert normalize_name("CC_Base_L_Thigh") == "ccbaselthigh"


def test_units_and_rig_can_be_overridden(bandai_clips):
    name, text = next(iter(bandai_clips.items()))
    cm = load_bvh_text(text, name)
    metres = load_bvh_text(text, name, units="m")
    assert metres.scale == 1.0 and np.allclose(metres.joints, cm.joints * 100, rtol=1e-5, atol=1e-4)
    assert np.allclose(load_bvh_text(text, name, units=0.01).joints, cm.joints)
    with pytest.raises(BVHError, match="no usable joint names"):
        load_bvh_text(text, name, rig={"pelvis": "Hips"})
    with pytest.raises(BVHError, match=f"{name}.*rig 'mixamo' has no usable joint names for left_hip"):
        load_bvh_text(text, name, rig="mixamo")
    with pytest.raises(BVHError, match="unknown rig"):
        load_bvh_text(text, name, rig="maya")
    with pytest.raises(BVHError, match="unknown units"):
        load_bvh_text(text, name, units="furlong")
    slow = load_bvh_text(text, name, fps=10)
    assert slow.fps == 10 and abs(len(slow.joints) - len(cm.joints) / 2) <= 1


GOOD = (FIXTURES / "mixamo_tiny.bvh").read_text()


@pytest.mark.parametrize(
    "text, reason",
    [
        (GOOD[: GOOD.index("MOTION")], "no MOTION section"),
        (GOOD[: GOOD.index("JOINT mixamorig:LeftUpLeg")] + "MOTION\nFrames: 1\nFrame Time: 0.05\n0\n", "ends early"),
        (GOOD[: -40], r"truncated: the last frame \(2\) has 55 of 72 values"),
        (GOOD[: GOOD.rindex("\n20 95")], "truncated: header says 3 frames but only 2"),
        (GOOD.replace("Frames: 3", "Frames: 0"), "zero frames"),
        (GOOD.replace("Frame Time: 0.05", "Frame Time: fast"), "not a number"),
        (GOOD.replace("Frame Time: 0.05", "Frame Time: 0"), "must be positive"),
        (GOOD.replace("OFFSET 0 -42 0", "OFFSET 0 x 0", 1), "expected a number"),
        (GOOD.replace("Zrotation Xrotation Yrotation", "Zrotation Xrotation Wrotation", 1), "unknown channel"),
        (GOOD.replace("\n10 100 0", "\n10 100"), "frame 1 has 71 values but the hierarchy declares 72"),
        (GOOD.replace("\n20 95 0", "\n20 nan 0"), "NaN"),
        ("just some text\nMOTION", "not a BVH"),
        (GOOD.replace("mixamorig:", "bone_").replace("Left", "A").replace("Right", "B")
         .replace("Hips", "Root").replace("Head", "Top"), "no usable joint names"),
    ],
)
def test_bad_files_raise_bvherror_naming_the_file(text, reason):
    with pytest.raises(BVHError, match=reason) as err:
        load_bvh_text(text, "broken_clip.bvh")
    assert isinstance(err.value, ValueError)
    assert str(err.value).startswith("broken_clip.bvh: ")


def test_load_bvh_names_the_path(tmp_path):
    path = tmp_path / "cut.bvh"
    path.write_text(GOOD[:300])
    with pytest.raises(BVHError, match=str(path)):
        load_bvh(path)


def test_save_bvh_refuses_bad_joints(tmp_path, hml3d_ref):
    collapsed = np.load(hml3d_ref / "new_joints" / "012314.npy", allow_pickle=False)[:5].copy()
    collapsed[3, J["spine1"]] = collapsed[3, J["pelvis"]]
    with pytest.raises(ValueError, match="coincide in frame 3"):
        save_bvh(tmp_path / "x.bvh", collapsed)
    with pytest.raises(ValueError, match=r"\(T, 22, 3\)"):
        save_bvh(tmp_path / "x.bvh", np.zeros((4, 24, 3)))
    with pytest.raises(ValueError, match="zero frames"):
        save_bvh(tmp_path / "x.bvh", np.zeros((0, 22, 3)))
    with pytest.raises(ValueError, match="zero length"):
        save_bvh(tmp_path / "x.bvh", np.zeros((2, 22, 3)))


@pytest.mark.bpy
def test_blender_imports_the_saved_file(tmp_path, hml3d_ref):
    """Blender's own BVH importer (bpy, in a child process) poses the armature where the joints are."""
    pytest.importorskip("bpy")
    joints = np.load(hml3d_ref / "new_joints" / "012314.npy", allow_pickle=False)[:40]
    path = save_bvh(tmp_path / "smpl.bvh", joints)
    np.save(tmp_path / "joints.npy", joints)
    script = textwrap.dedent(
        f"""
        import bpy, numpy as np
        bpy.ops.wm.read_factory_settings(use_empty=True)
        assert bpy.ops.import_anim.bvh(filepath={str(path)!r}, update_scene_fps=True) == {{"FINISHED"}}
        obj = bpy.context.active_object
        names = {JOINT_NAMES!r}
        assert obj.type == "ARMATURE" and sorted(b.name for b in obj.data.bones) == sorted(names)
        assert bpy.context.scene.render.fps == 20
        joints = np.load({str(tmp_path / "joints.npy")!r}, allow_pickle=False)
        err = 0.0
        for f in (1, 17, 40):
            bpy.context.scene.frame_set(f)
            got = np.array([list(obj.matrix_world @ obj.pose.bones[n].head) for n in names])
            want = joints[f - 1][:, [0, 2, 1]] * np.array([1, -1, 1])  # Y up -> Blender's Z up
            err = max(err, float(np.abs(got - want).max()))
        print("MAXERR", err)
        """
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    err = float(out.stdout.split("MAXERR")[-1])
    assert err < 1e-4


def test_z_up_files_are_turned_to_y_up(tmp_path, hml3d_ref):
    joints = np.load(hml3d_ref / "new_joints" / "012314.npy", allow_pickle=False)[:30]
    z_up = np.stack([joints[..., 0], -joints[..., 2], joints[..., 1]], axis=-1)  # as Blender stores it
    path = save_bvh(tmp_path / "z.bvh", z_up)
    assert np.abs(load_bvh(path, up="z").joints - joints).max() < 1e-5
    with pytest.raises(BVHError, match="up must be"):
        load_bvh(path, up="x")


@pytest.mark.parametrize("order", ["ZXY", "XYZ", "YXZ", "ZYX", "XZY", "YZX"])
def test_euler_angles_round_trip_in_every_order(order):
    from core.motion.quaternion import euler_to_matrix, matrix_to_euler

    rng = np.random.default_rng(0)
    angles = rng.uniform(-179, 179, (500, 3))
    angles[:, 1] = rng.uniform(-89, 89, 500)
    angles[:5, 1], angles[5:10, 1] = 90.0, -90.0  # gimbal lock: only the matrix must come back
    m = euler_to_matrix(angles, order)
    back = matrix_to_euler(m, order)
    assert np.abs(euler_to_matrix(back, order) - m).max() < 1e-12
    assert np.abs(back[10:] - angles[10:]).max() < 1e-9
