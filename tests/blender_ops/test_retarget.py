"""Retargeting onto rigs built here: Mixamo names (FBX-style Y-up, cm, 0.01 scale) and a Rigify metarig
(A-pose arms, extra bones); presets, name matching, unmapped bones, bad targets."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_ops.armature import create_smpl_armature, default_offsets, edit_mode, rest_heads  # noqa: E402
from blender_ops.errors import MotionError, TargetError  # noqa: E402
from blender_ops.evaluate import bone_heads_world  # noqa: E402
from blender_ops import keyframes  # noqa: E402
from blender_ops.retarget import apply_motion  # noqa: E402
from blender_ops.rig_presets import RIG_TABLE, name_key, resolve_mapping  # noqa: E402
from blender_ops.skeleton import JOINT_INDEX, JOINT_NAMES, PARENTS, to_blender, to_hml  # noqa: E402

pytestmark = pytest.mark.bpy
END_JOINTS = ["left_wrist", "right_wrist", "left_ankle", "right_ankle", "left_foot", "right_foot", "head"]


def build_rig(name: str, bones: dict[str, tuple], rolls_seed: int = 0) -> bpy.types.Object:
    """An armature from {bone: (head, tail, parent or None)} in armature space, with random rolls."""
    data = bpy.data.armatures.new(name)
    obj = bpy.data.objects.new(name, data)
    bpy.context.scene.collection.objects.link(obj)
    rng = np.random.default_rng(rolls_seed)
    with edit_mode(obj) as arm:
        made = {}
        for bone, (head, tail, parent) in bones.items():
            eb = arm.edit_bones.new(bone)
            eb.head, eb.tail = tuple(head), tuple(tail)
            eb.roll = float(rng.uniform(-math.pi, math.pi))
            if parent:
                eb.parent = made[parent]
            made[bone] = eb
    return obj


def _smpl_layout(scale: float) -> np.ndarray:
    return rest_heads(default_offsets()) * scale


def _tail(heads, j):
    kids = [c for c, p in enumerate(PARENTS) if p == j]
    c = {0: 3, 9: 12}.get(j, kids[0] if kids else None)
    if c is not None:
        return heads[c]
    return heads[j] + (heads[j] - heads[PARENTS[j]]) * 0.5


def mixamo_rig() -> bpy.types.Object:
    """Mixamo names as an FBX import leaves them: Y-up bones in cm under a 90 deg X turn, scale 0.01."""
    names = {j: RIG_TABLE["mixamo"].names[j][0] for j in JOINT_NAMES}
    heads = _smpl_layout(1.2)
    local = lambda p: 100.0 * to_hml(p)  # noqa: E731 - armature space of the imported rig
    bones = {}
    for j in range(22):
        parent = "mixamorig:" + names[JOINT_NAMES[PARENTS[j]]] if PARENTS[j] >= 0 else None
        bones["mixamorig:" + names[JOINT_NAMES[j]]] = (local(heads[j]), local(_tail(heads, j)), parent)
    top = heads[15] + np.array([0, 0, 0.2])
    bones["mixamorig:HeadTop_End"] = (local(top), local(top + [0, 0, 0.05]), "mixamorig:Head")
    bones["mixamorig:LeftHandIndex1"] = (local(_tail(heads, 20)), local(_tail(heads, 20) + [0.03, 0, 0]), "mixamorig:LeftHand")
    obj = build_rig("Mixamo", bones)
    obj.rotation_euler = (math.pi / 2, 0, 0)
    obj.scale = (0.01, 0.01, 0.01)
    return obj


def _rotate_about(p, pivot, axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    v = p - pivot
    return pivot + v * math.cos(angle) + np.cross(axis, v) * math.sin(angle) + axis * (axis @ v) * (1 - math.cos(angle))


def rigify_rig() -> bpy.types.Object:
    """A Rigify metarig: A-pose arms (35 deg down), spine.005 between neck and head, extra bones."""
    heads = _smpl_layout(0.9)
    for side, sign in (("left", 1), ("right", -1)):
        sh = JOINT_INDEX[f"{side}_shoulder"]
        for j in (f"{side}_elbow", f"{side}_wrist"):
            heads[JOINT_INDEX[j]] = _rotate_about(heads[JOINT_INDEX[j]], heads[sh], (0, sign, 0), math.radians(35))
    names = {j: RIG_TABLE["rigify"].names[j][0] for j in JOINT_NAMES}
    bones = {}
    for j in range(22):
        parent = names[JOINT_NAMES[PARENTS[j]]] if PARENTS[j] >= 0 else None
        if JOINT_NAMES[j] == "head":
            parent = "spine.005"
        bones[names[JOINT_NAMES[j]]] = (heads[j], _tail(heads, j), parent)
        if JOINT_NAMES[j] == "neck":
            mid = 0.5 * (heads[12] + heads[15])
            bones["spine.004"] = (heads[12], mid, "spine.003")
            bones["spine.005"] = (mid, heads[15], "spine.004")
    bones["pelvis.L"] = (heads[0], heads[0] + [0.1, 0, 0.05], "spine")
    bones["breast.L"] = (heads[9] + [0.1, -0.1, 0], heads[9] + [0.1, -0.2, 0], "spine.003")
    bones["heel.02.L"] = (heads[7] + [0, 0.05, -0.05], heads[7] + [0.05, 0.05, -0.05], "shin.L")
    order = sorted(bones, key=lambda b: _depth(bones, b))
    return build_rig("metarig", {b: bones[b] for b in order})


def _depth(bones, b):
    d = 0
    while bones[b][2]:
        b, d = bones[b][2], d + 1
    return d


def _check_follow(scene, obj, take, joints, origin=np.zeros(3), tol=0.015):
    frames = list(range(take.frame_start, take.frame_end + 1, 9))
    bones = [take.mapping[j] for j in END_JOINTS]
    got = bone_heads_world(obj, bones, frames, scene)
    src = to_blender(joints)[[f - take.frame_start for f in frames]][:, [JOINT_INDEX[j] for j in END_JOINTS]]
    err = np.linalg.norm(got - (origin + take.scale * src), axis=-1)
    assert err.max() <= tol, f"max error {err.max():.4f} m at {END_JOINTS[err.max(0).argmax()]}"


def test_retarget_onto_mixamo_rig(scene, joints):
    rig = mixamo_rig()
    take = apply_motion(rig, joints, action_name="walk")
    assert take.preset == "mixamo"
    assert take.scale == pytest.approx(1.2, rel=1e-3)
    assert sorted(take.unmapped_bones) == ["mixamorig:HeadTop_End", "mixamorig:LeftHandIndex1"]
    assert take.missing_joints == []
    _check_follow(scene, rig, take, joints)


def test_retarget_onto_rigify_metarig(scene, joints):
    rig = rigify_rig()
    rig.location = (1.0, 2.0, 0.0)
    take = apply_motion(rig, joints, action_name="walk")
    assert take.preset == "rigify"
    assert take.scale == pytest.approx(0.9, rel=1e-3)
    assert sorted(take.unmapped_bones) == ["breast.L", "heel.02.L", "pelvis.L"]
    assert take.held_bones == ["spine.005"] and take.reference == "rest"
    _check_follow(scene, rig, take, joints, origin=np.array([1.0, 2.0, 0.0]))
    # side bones carry no keys; spine.005, between neck and head, holds its rest pose
    paths = {fc.data_path for fc in keyframes.action_fcurves(take.action, rig)}
    assert not any("pelvis.L" in p or "breast.L" in p for p in paths)
    held = [fc for fc in keyframes.action_fcurves(take.action, rig) if "spine.005" in fc.data_path]
    assert len(held) == 4 and all(abs(k.co[1] - (1.0 if fc.array_index == 0 else 0.0)) < 1e-6
                                  for fc in held for k in fc.keyframe_points)


def test_euler_bones_get_euler_keys(scene, joints):
    rig = create_smpl_armature("Eul")
    rig.pose.bones["left_knee"].rotation_mode = "XYZ"
    take = apply_motion(rig, joints[:40], action_name="euler")
    paths = {(fc.data_path, fc.array_index) for fc in keyframes.action_fcurves(take.action, rig)}
    assert ('pose.bones["left_knee"].rotation_euler', 2) in paths
    frames = list(range(take.frame_start, take.frame_end + 1, 5))
    got = bone_heads_world(rig, ["left_ankle"], frames, scene)[:, 0]
    want = to_blender(joints[:40])[[f - 1 for f in frames], JOINT_INDEX["left_ankle"]]
    assert np.linalg.norm(got - want, axis=-1).max() <= 0.01


def test_presets_and_name_matching():
    def_names = ["DEF-" + n for n in ["spine", "spine.001", "spine.003", "thigh.L", "shin.L", "thigh.L.001", "upper_arm.R"]]
    mapping, preset = resolve_mapping(def_names)
    assert preset == "rigify_def" and mapping["left_hip"] == "DEF-thigh.L" and mapping["pelvis"] == "DEF-spine"
    cmu = ["Hips", "LHipJoint", "LeftUpLeg", "LeftLeg", "LeftFoot", "LowerBack", "Spine", "Spine1", "Neck", "Head"]
    mapping, preset = resolve_mapping(cmu)
    assert preset == "cmu" and mapping["spine1"] == "Spine" and "spine2" not in mapping
    bandai = ["joint_Root", "Hips", "Spine", "Chest", "Neck", "Head", "UpperLeg_L", "LowerLeg_L", "Foot_L", "Toes_L"]
    # the dataset build reads Chest as spine2 (core.motion.rigs): the same table here
    assert resolve_mapping(bandai) == ({"pelvis": "Hips", "spine1": "Spine", "spine2": "Chest", "neck": "Neck",
                                         "head": "Head", "left_hip": "UpperLeg_L", "left_knee": "LowerLeg_L",
                                         "left_ankle": "Foot_L", "left_foot": "Toes_L"}, "bandai")
    smplx = resolve_mapping(JOINT_NAMES + ["jaw", "left_index1"])
    assert smplx == ({j: j for j in JOINT_NAMES}, "smpl")
    assert resolve_mapping(["m_avg_Pelvis", "m_avg_L_Hip"])[0] == {"pelvis": "m_avg_Pelvis", "left_hip": "m_avg_L_Hip"}
    # fuzzy names: side markers anywhere, any separator or case
    odd = ["Pelvis", "Hip.L", "R_Hip", "LeftKnee", "knee_right", "Spine1"]
    mapping, preset = resolve_mapping(odd)
    assert preset == "names"
    assert mapping == {"pelvis": "Pelvis", "left_hip": "Hip.L", "right_hip": "R_Hip", "left_knee": "LeftKnee",
                       "right_knee": "knee_right", "spine1": "Spine1"}
    assert name_key("mixamorig1:LeftArm") == ("l", "arm")
    with pytest.raises(ValueError, match="unknown mapping preset"):
        resolve_mapping(odd, "maya")
    with pytest.raises(ValueError, match="unknown joint name"):
        resolve_mapping(odd, {"hips": "Pelvis"})


def test_custom_mapping_dict(scene, joints):
    rig = build_rig("Custom", {"root": ((0, 0, 0.9), (0, 0, 1.0), None), "leg": ((0.1, 0, 0.9), (0.1, 0, 0.5), "root"),
                               "shin": ((0.1, 0, 0.5), (0.1, 0, 0.1), "leg")})
    take = apply_motion(rig, joints[:10], action_name="c", mapping={"pelvis": "root", "left_hip": "leg", "left_knee": "shin"})
    assert take.mapping == {"pelvis": "root", "left_hip": "leg", "left_knee": "shin"}
    assert take.unmapped_bones == [] and take.preset == "custom"
    with pytest.raises(TargetError, match=r"names bone\(s\) \['thigh'\] that 'Custom' does not have"):
        apply_motion(rig, joints[:10], action_name="c", mapping={"pelvis": "root", "left_hip": "thigh"})


def _scene_state():
    return (sorted(a.name for a in bpy.data.actions), sorted(o.name for o in bpy.data.objects),
            bpy.context.scene.frame_start, bpy.context.scene.frame_end)


def test_mesh_target_is_refused_with_a_hint(scene, joints):
    rig = create_smpl_armature("Rig")
    bpy.ops.mesh.primitive_cube_add()
    cube = bpy.context.active_object
    mod = cube.modifiers.new("Armature", "ARMATURE")
    mod.object = rig
    before = _scene_state()
    with pytest.raises(TargetError, match=r"'Cube' is a mesh, not an armature.*'Rig'"):
        apply_motion(cube, joints, action_name="x")
    assert _scene_state() == before and cube.animation_data is None


def test_armature_without_mappable_bones(scene, joints):
    rig = build_rig("Props", {"Bone": ((0, 0, 0), (0, 0, 1), None), "Bone.001": ((0, 0, 1), (0, 0, 2), "Bone")})
    before = _scene_state()
    with pytest.raises(TargetError, match="no bone of 'Props' matches a body joint"):
        apply_motion(rig, joints, action_name="x")
    assert _scene_state() == before and rig.animation_data is None


@pytest.mark.parametrize("bad, message", [
    (np.zeros((0, 22, 3)), "no frames"),
    (np.zeros((10, 21, 3)), r"shape \(frames, 22, 3\)"),
    (np.full((4, 22, 3), np.nan), "NaN"),
])
def test_bad_motion(scene, bad, message):
    rig = create_smpl_armature("Rig")
    before = _scene_state()
    with pytest.raises(MotionError, match=message):
        apply_motion(rig, bad, action_name="x")
    assert _scene_state() == before


def _keys(action, obj):
    return {(fc.data_path, fc.array_index): np.array([k.co[1] for k in fc.keyframe_points])
            for fc in keyframes.action_fcurves(action, obj)}


def test_capture_solve_write_is_apply_motion_with_the_solve_off_the_main_thread(scene, joints):
    import threading

    from blender_ops.retarget import capture_rig, solve_take, write_take

    a, b = rigify_rig(), rigify_rig()
    b.name = "metarig B"
    whole = apply_motion(a, joints[:60], action_name="whole")
    snapshot = capture_rig(b)
    box = {}
    worker = threading.Thread(target=lambda: box.update(solved=solve_take(snapshot, joints[:60], fps=20)))
    worker.start()
    worker.join()
    split = write_take(b, box["solved"], "split")
    assert (split.frame_start, split.frame_end, split.mapping, split.held_bones) == \
        (whole.frame_start, whole.frame_end, whole.mapping, whole.held_bones)
    ka, kb = _keys(whole.action, a), _keys(split.action, b)
    assert ka.keys() == kb.keys()
    assert max(np.abs(ka[k] - kb[k]).max() for k in ka) == 0.0


def test_solve_take_runs_without_bpy(scene, joints, tmp_path):
    """The solve imports and runs in a Python where bpy cannot even be imported."""
    import json
    import subprocess
    import sys

    from blender_ops.retarget import capture_rig, solve_take

    snap = capture_rig(mixamo_rig())
    rest = snap.rest
    np.savez(tmp_path / "snap.npz", rest_rot=rest.rest_rot, rest_head=rest.rest_head, world=snap.matrix_world,
             joints=joints[:30])
    (tmp_path / "snap.json").write_text(json.dumps({"names": rest.names, "parents": rest.parents,
                                                    "connected": rest.connected, "modes": snap.rotation_modes}))
    code = f"""
import sys, json
sys.modules["bpy"] = None  # any bpy import fails
sys.path.insert(0, {str(Path(__file__).resolve().parents[2])!r})
import numpy as np
from blender_ops.pose_solver import RigRest
from blender_ops.take_solver import RigSnapshot, solve_take
a = np.load({str(tmp_path / 'snap.npz')!r}, allow_pickle=False)
m = json.load(open({str(tmp_path / 'snap.json')!r}))
rest = RigRest(m["names"], m["parents"], a["rest_rot"], a["rest_head"], m["connected"])
solved = solve_take(RigSnapshot("Mixamo", rest, m["modes"], a["world"], 20.0), a["joints"], fps=20)
np.savez({str(tmp_path / 'out.npz')!r}, **{{f"{{b}}|{{p}}": v for b, p, v in solved.channels}})
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    here = solve_take(snap, joints[:30], fps=20)
    there = np.load(tmp_path / "out.npz", allow_pickle=False)
    assert sorted(there.files) == sorted(f"{b}|{p}" for b, p, _ in here.channels)
    for b, p, v in here.channels:
        np.testing.assert_array_equal(there[f"{b}|{p}"], v)


def test_write_take_refuses_a_rig_that_changed_and_leaves_the_scene(scene, joints):
    from blender_ops.retarget import capture_rig, solve_take, write_take

    rig = create_smpl_armature("Rig")
    solved = solve_take(capture_rig(rig), joints[:20], fps=20)
    rig.pose.bones["left_knee"].rotation_mode = "XYZ"
    before = _scene_state()
    with pytest.raises(TargetError, match="rotation mode of 'left_knee' changed.*generate again"):
        write_take(rig, solved, "late")
    assert _scene_state() == before and rig.animation_data is None
