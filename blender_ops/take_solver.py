"""The middle of a take, without Blender: a rig snapshot + joints -> the keys to write (numpy only).

blender_ops.retarget.capture_rig reads a plain-data RigSnapshot on the main thread; solve_take
here maps the joints onto its bones, picks the reference pose, places and scales the motion,
solves the rotations, resamples to the scene's frame rate and converts each bone's rotation to
its own rotation mode. It touches no bpy data, so the add-on runs it in its worker thread; only
write_take (the Action and its foreach_set writes) goes back to the main thread.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import TargetError
from .pose_solver import (RigRest, linear_resample, quat_to_axis_angle, quat_to_euler, slerp_resample,
                          solve_pose)
from .rig_presets import resolve_mapping
from .skeleton import FPS, JOINT_INDEX, JOINT_NAMES, LEGS, check_joints, to_blender

MIN_LEG = 0.05  # metres, in the source's and the target's own units
REFERENCES = ("auto", "rest", "pose")


@dataclass
class RigSnapshot:
    """What the solve needs of an armature, copied on the main thread (no bpy objects inside)."""

    object_name: str
    rest: RigRest  # rest pose, armature space, parents first
    rotation_modes: list[str]  # per bone, as pose bones hold them
    matrix_world: np.ndarray  # (4, 4)
    scene_fps: float
    pose_rot: np.ndarray | None = None  # (B, 3, 3) armature-space rotations of a posed reference frame
    pose_label: str = ""  # where pose_rot comes from ("frame 1 of 'walk'")
    pose_action: str = ""  # the Action it was read from
    reference: str = "auto"  # "auto" | "rest" | "pose"


@dataclass
class SolvedTake:
    """Keys ready to write: per-channel arrays on the scene's frames, plus what the solve found."""

    object_name: str
    channels: list[tuple[str, str, np.ndarray]]  # (bone, property, values (n, k)) property e.g. "location"
    n_frames: int  # at scene_fps
    scene_fps: float
    rotation_modes: dict[str, str]  # of the keyed bones, as captured
    mapping: dict[str, str]  # joint -> bone
    preset: str
    scale: float  # root path scale (target leg length / source leg length)
    missing_joints: list[str]
    unmapped_bones: list[str]  # bones left alone (no keys)
    held_bones: list[str]  # bones no joint maps to, keyed with their reference pose
    reference: str  # "rest" or the posed frame used
    reference_action: str = ""
    heads_world: np.ndarray | None = field(default=None, repr=False)  # (T, B, 3) solver FK at the source fps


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


def resolve_bones(snapshot: RigSnapshot, mapping="auto") -> tuple[dict[str, str], str]:
    """{joint: bone} and the rig it came from, or TargetError saying what to do."""
    rest = snapshot.rest
    if isinstance(mapping, dict):
        absent = sorted(set(mapping.values()) - set(rest.names))
        if absent:
            raise TargetError(f"the mapping names bone(s) {absent} that {snapshot.object_name!r} does not have "
                              f"(its bones: {rest.names[:8]}{' ...' if len(rest.names) > 8 else ''}); fix the names")
    try:
        joint_to_bone, preset = resolve_mapping(rest.names, mapping, rest.parents)
    except ValueError as exc:
        raise TargetError(str(exc)) from None
    name = snapshot.object_name
    if not joint_to_bone:
        raise TargetError(
            f"no bone of {name!r} matches a body joint ({len(rest.names)} bones, e.g. {rest.names[:4]}); "
            f"rename its bones or pass mapping={{joint: bone}} (--mapping FILE.json) with joints {JOINT_NAMES}")
    if "pelvis" not in joint_to_bone:
        raise TargetError(f"no bone of {name!r} matches the pelvis/hips (matched {sorted(joint_to_bone)}); "
                          "pass mapping={'pelvis': '<root bone>', ...}")
    return joint_to_bone, preset


def _world(points: np.ndarray, world: np.ndarray) -> np.ndarray:
    return points @ world[:3, :3].T + world[:3, 3]


def is_standing(heads_world: np.ndarray, index: dict[str, int]) -> bool | None:
    """Whether a pose (B, 3), world space (Z up), stands: head well above the pelvis, pelvis well
    above the ankles. None when the pelvis, head or ankles are not mapped (no judgement)."""
    ankles = [index[a] for a in ("left_ankle", "right_ankle") if a in index]
    if "pelvis" not in index or "head" not in index or not ankles:
        return None
    leg = leg_length(heads_world, index)
    if not leg:
        return None
    z = heads_world[:, 2]
    pelvis, head = z[index["pelvis"]], z[index["head"]]
    return bool(head - pelvis > 0.3 * leg and pelvis - z[ankles].max() > 0.5 * leg)


def _pick_reference(snapshot: RigSnapshot, index: dict[str, int]) -> tuple[np.ndarray | None, str]:
    """The reference rotations (None = the rest pose) and their label."""
    rest, world = snapshot.rest, snapshot.matrix_world
    if snapshot.reference == "rest" or snapshot.pose_rot is None:
        return None, "rest"
    if snapshot.reference == "pose":
        return snapshot.pose_rot, snapshot.pose_label
    # auto: the rest pose unless it is not a standing body (a BVH bind pose) while the posed frame is
    if is_standing(_world(rest.ref_heads(rest.rest_rot), world), index) is not False:
        return None, "rest"
    if is_standing(_world(rest.ref_heads(snapshot.pose_rot), world), index):
        return snapshot.pose_rot, snapshot.pose_label
    return None, "rest"


def _rotation_channel(mode: str, quats: np.ndarray) -> tuple[str, np.ndarray]:
    if mode == "QUATERNION":
        return "rotation_quaternion", quats
    if mode == "AXIS_ANGLE":
        return "rotation_axis_angle", quat_to_axis_angle(quats)
    return "rotation_euler", quat_to_euler(quats, mode)


def solve_take(snapshot: RigSnapshot, joints, *, fps: float = FPS, mapping="auto", scale: float | None = None
               ) -> SolvedTake:
    """Keys for `joints` (T, 22, 3), metres, HumanML3D axes, at `fps` on the captured rig.

    Pure numpy: safe in a worker thread. Raises TargetError (unmappable rig) or MotionError
    (unusable joints). The motion keeps world axes and starts at the object's origin; its root
    path is scaled by leg length (target / source), or by `scale` when given (a take continuing
    frames blender_ops.readback read with that scale, so they land where they were).
    """
    joint_to_bone, preset = resolve_bones(snapshot, mapping)
    joints = check_joints(joints)
    if not fps > 0:
        raise ValueError(f"fps must be positive; got {fps}")
    rest = snapshot.rest
    bone_index = {n: i for i, n in enumerate(rest.names)}
    index = {j: bone_index[b] for j, b in joint_to_bone.items()}
    bone_of = {JOINT_INDEX[j]: b for j, b in index.items()}
    ref_rot, ref_label = _pick_reference(snapshot, index)
    solver_rest = RigRest(rest.names, rest.parents, rest.rest_rot, rest.rest_head, list(rest.connected), ref_rot)

    # Source in Blender axes, scaled by leg length, carried to the armature's own space (an
    # imported rig's axis turn and unit scale are undone, not applied to the motion).
    world = np.asarray(snapshot.matrix_world, dtype=np.float64)
    src = to_blender(joints)
    src_leg = leg_length(src, JOINT_INDEX)
    tgt_leg = leg_length(_world(rest.rest_head, world), index)
    # no scaling when either side has no usable legs (unmapped, or collapsed in the motion)
    if scale is None:
        scale = tgt_leg / src_leg if (tgt_leg and src_leg and min(tgt_leg, src_leg) > MIN_LEG) else 1.0
    elif not (np.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be a positive number; got {scale}")
    placed = world[:3, 3] + scale * src
    inv = np.linalg.inv(world)
    local = placed @ inv[:3, :3].T + inv[:3, 3]

    solution = solve_pose(solver_rest, bone_of, local)
    quats = slerp_resample(solution.quats, fps, snapshot.scene_fps)
    channels = []
    keyed = sorted(set(solution.keyed) | set(solution.held))
    modes = {}
    for b in keyed:
        name = rest.names[b]
        modes[name] = snapshot.rotation_modes[b]
        prop, values = _rotation_channel(modes[name], quats[:, b])
        channels.append((name, prop, values.astype(np.float32)))
    if solution.root_bone is not None:
        loc = linear_resample(solution.root_location, fps, snapshot.scene_fps)
        channels.append((rest.names[solution.root_bone], "location", loc.astype(np.float32)))
    touched = {c[0] for c in channels}
    mapped = set(joint_to_bone.values())
    return SolvedTake(
        object_name=snapshot.object_name, channels=channels, n_frames=len(quats), scene_fps=snapshot.scene_fps,
        rotation_modes=modes, mapping=joint_to_bone, preset=preset, scale=float(scale),
        missing_joints=[j for j in JOINT_NAMES if j not in joint_to_bone],
        unmapped_bones=[n for n in rest.names if n not in touched],
        held_bones=[n for n in rest.names if n in touched and n not in mapped],
        reference=ref_label, reference_action=snapshot.pose_action if ref_rot is not None else "",
        heads_world=_world(solution.heads, world),
    )
