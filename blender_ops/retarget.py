"""Put a motion (joints, HumanML3D axes) onto an armature as a new Action: the take.

apply_motion maps the 22 joints onto the target's bones (preset or name matching), scales the
root path by leg length, solves per-bone rotations (pose_solver), resamples to the scene's frame
rate and writes the keys (keyframes). The user's Actions are never edited; a take that fails
leaves the scene as it was.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import bpy
import numpy as np

from . import keyframes
from .armature import rig_rest
from .errors import TargetError
from .pose_solver import PoseSolution, linear_resample, slerp_resample
from .rig_presets import resolve_mapping
from .skeleton import FPS, JOINT_INDEX, JOINT_NAMES, LEGS, check_joints, to_blender

MIN_LEG = 0.05  # metres, in the source's and the target's own units


@dataclass
class TakeResult:
    action: bpy.types.Action
    unmapped_bones: list[str]  # target bones left alone (no joint maps to them)
    mapping: dict[str, str] = field(default_factory=dict)  # joint name -> bone name
    preset: str = ""
    slot: object = None  # the ActionSlot on 4.4+, None on 4.2/4.3
    frame_start: int = 1
    frame_end: int = 1
    scale: float = 1.0  # root path scale (target leg length / source leg length)
    missing_joints: list[str] = field(default_factory=list)
    previous_action: bpy.types.Action | None = None


def _armature_of(target) -> bpy.types.Object:
    if target is None:
        raise TargetError("no target object: select an armature (the character's rig)")
    if target.type == "ARMATURE":
        return target
    rigs = [m.object.name for m in getattr(target, "modifiers", []) if m.type == "ARMATURE" and m.object]
    hint = f"; it is deformed by the armature {rigs[0]!r}: select that instead" if rigs else \
        "; select an armature, or create one (blender_ops.armature.create_smpl_armature)"
    raise TargetError(f"{target.name!r} is a {target.type.lower()}, not an armature{hint}")


def check_target(target, mapping="auto"):
    """(armature object, rest pose, {joint: bone}, preset) or TargetError saying what to pick instead."""
    obj = _armature_of(target)
    rest = rig_rest(obj)
    if not rest.names:
        raise TargetError(f"the armature {obj.name!r} has no bones; pick a character rig")
    joint_to_bone, preset = resolve_mapping(rest.names, mapping)
    if not joint_to_bone:
        raise TargetError(
            f"no bone of {obj.name!r} matches a body joint ({len(rest.names)} bones, e.g. "
            f"{rest.names[:4]}); rename its bones or pass mapping={{joint: bone}} with joints {JOINT_NAMES}")
    if "pelvis" not in joint_to_bone:
        raise TargetError(f"no bone of {obj.name!r} matches the pelvis/hips (matched {sorted(joint_to_bone)}); "
                          "pass mapping={'pelvis': '<root bone>', ...}")
    return obj, rest, joint_to_bone, preset


def leg_length(points: np.ndarray, index: dict[str, int]) -> float | None:
    """Mean hip-knee-ankle length of (..., N, 3) points over the legs present; None if none."""
    legs = []
    for chain in LEGS:
        if all(n in index for n in chain):
            a, b, c = (points[..., index[n], :] for n in chain)
            legs.append(np.linalg.norm(b - a, axis=-1) + np.linalg.norm(c - b, axis=-1))
    if not legs:
        return None
    return float(np.median(np.mean(legs, axis=0)))


def _channels(obj, rest, solution: PoseSolution, quats, root_loc):
    chans = []
    for b in solution.keyed:
        name = rest.names[b]
        pb = obj.pose.bones[name]
        path = f'pose.bones["{bpy.utils.escape_identifier(name)}"]'
        mode = pb.rotation_mode
        if mode == "QUATERNION":
            for i in range(4):
                chans.append(keyframes.Channel(path + ".rotation_quaternion", i, name, quats[:, b, i]))
        else:  # an Euler order: convert with continuity (mathutils does the order maths)
            import mathutils

            eul, prev = np.empty((len(quats), 3)), None
            for t in range(len(quats)):
                e = mathutils.Quaternion(quats[t, b].tolist()).to_euler(mode, *((prev,) if prev else ()))
                eul[t], prev = e, e
            for i in range(3):
                chans.append(keyframes.Channel(path + ".rotation_euler", i, name, eul[:, i]))
    if solution.root_bone is not None:
        name = rest.names[solution.root_bone]
        path = f'pose.bones["{bpy.utils.escape_identifier(name)}"].location'
        for i in range(3):
            chans.append(keyframes.Channel(path, i, name, root_loc[:, i]))
    return chans


def apply_motion(target, joints, *, fps: float = FPS, action_name: str = "GuidedMotion", mapping="auto",
                 scene=None, frame_start: int | None = None, set_frame_range: bool = True) -> TakeResult:
    """Key `joints` (T, 22, 3), metres, HumanML3D axes, at `fps` onto the armature `target`.

    A new Action named `action_name` (Blender adds .001 on a clash) becomes the target's active
    Action; the previous one is kept (fake user) and never edited. Keys land on the scene's frames
    from `frame_start` (default: scene.frame_start), resampled to the scene's frame rate.
    Raises TargetError for a non-armature or an armature none of whose bones maps to a joint.
    """
    obj, rest, joint_to_bone, preset = check_target(target, mapping)
    joints = check_joints(joints)
    scene = scene or bpy.context.scene
    if fps <= 0:
        raise ValueError(f"fps must be positive; got {fps}")
    bone_index = {n: i for i, n in enumerate(rest.names)}
    bone_of = {JOINT_INDEX[j]: bone_index[b] for j, b in joint_to_bone.items()}

    # Source in Blender axes, scaled by leg length, carried to the armature's own space. The path
    # keeps world axes and starts at the object's origin (an imported rig's own axis turn and unit
    # scale are undone, not applied to the motion).
    bpy.context.view_layer.update()  # matrix_world after a script moved the object
    world = np.array(obj.matrix_world)
    src = to_blender(joints)
    src_leg = leg_length(src, JOINT_INDEX)
    heads_world = rest.rest_head @ world[:3, :3].T + world[:3, 3]
    tgt_leg = leg_length(heads_world, {j: bone_index[b] for j, b in joint_to_bone.items()})
    # no scaling when either side has no usable legs (unmapped, or collapsed in the motion)
    scale = tgt_leg / src_leg if (tgt_leg and src_leg and min(tgt_leg, src_leg) > MIN_LEG) else 1.0
    placed = world[:3, 3] + scale * src
    inv = np.linalg.inv(world)
    local = placed @ inv[:3, :3].T + inv[:3, 3]

    from .pose_solver import solve_pose

    solution = solve_pose(rest, bone_of, local)
    scene_fps = scene.render.fps / scene.render.fps_base
    quats = slerp_resample(solution.quats, fps, scene_fps)
    root_loc = linear_resample(solution.root_location, fps, scene_fps) if solution.root_bone is not None else None
    start = scene.frame_start if frame_start is None else int(frame_start)
    frames = start + np.arange(len(quats), dtype=np.float64)

    ad_existed = obj.animation_data is not None
    previous = obj.animation_data.action if ad_existed else None
    previous_slot = getattr(obj.animation_data, "action_slot", None) if ad_existed else None
    previous_range = (scene.frame_start, scene.frame_end)
    action, faked = None, False
    try:
        action, slot = keyframes.new_action(obj, action_name)
        keyframes.write_channels(action, slot, frames, _channels(obj, rest, solution, quats, root_loc))
        if previous is not None and previous.users <= 1 and not previous.use_fake_user:
            previous.use_fake_user = faked = True  # switching away would leave it userless: keep it
        keyframes.assign(obj, action, slot)
        if set_frame_range:
            scene.frame_start, scene.frame_end = start, int(frames[-1])
    except BaseException:
        if action is not None:
            bpy.data.actions.remove(action)
        if faked:
            previous.use_fake_user = False
        if ad_existed:
            obj.animation_data.action = previous
            if previous_slot is not None and keyframes.LAYERED:
                obj.animation_data.action_slot = previous_slot
        elif obj.animation_data is not None:
            obj.animation_data_clear()
        scene.frame_start, scene.frame_end = previous_range
        raise
    mapped = set(joint_to_bone.values())
    return TakeResult(
        action=action,
        unmapped_bones=[n for n in rest.names if n not in mapped],
        mapping=joint_to_bone,
        preset=preset,
        slot=slot,
        frame_start=start,
        frame_end=int(frames[-1]),
        scale=float(scale),
        missing_joints=[j for j in JOINT_NAMES if j not in joint_to_bone],
        previous_action=previous,
    )
