"""The inverse of the retarget: an armature's animation read back as the model's 22 joints.

`read_joints(obj, frame_end)` evaluates the rig at 20 fps from `frame_start` to `frame_end` (scene
frames; the playhead for "Continue from playhead") and returns each mapped bone's head, in the
SMPL-22 order of the rig's mapping (the one the retarget uses, blender_ops.take_solver.resolve_bones),
as HumanML3D coordinates: Y up, relative to the object's origin, divided by the same leg-length scale
solve_take applies the other way (`scale`, which the caller passes back to solve_take so that the
frames it read come out where they were). For the add-on's own SMPL-22 armature this is exact: its
bone heads are the joints.
"""
from __future__ import annotations

import bpy
import numpy as np

from .errors import TargetError
from .markers import scene_fps
from .retarget import _armature_of, capture_rig
from .skeleton import FPS, JOINT_INDEX, JOINT_NAMES, N_JOINTS, reference_offsets, to_hml
from .take_solver import _world, leg_length, resolve_bones


def reference_leg() -> float:
    """The hip-knee-ankle length of the SMPL-22 reference skeleton the model's joints follow (metres)."""
    offsets = np.asarray(reference_offsets(), dtype=np.float64)
    from .skeleton import PARENTS

    heads = np.zeros_like(offsets)
    for j, p in enumerate(PARENTS):
        heads[j] = offsets[j] + (heads[p] if p >= 0 else 0.0)
    return float(leg_length(heads, JOINT_INDEX))


def read_scale(snapshot, joint_to_bone) -> float:
    """The rig's leg length (world units) over the reference skeleton's: what solve_take's scale is
    for a take of reference proportions."""
    index = {j: snapshot.rest.names.index(b) for j, b in joint_to_bone.items()}
    tgt = leg_length(_world(snapshot.rest.rest_head, np.asarray(snapshot.matrix_world)), index)
    ref = reference_leg()
    return float(tgt / ref) if tgt and ref and tgt > 0.05 and ref > 0.05 else 1.0


def read_joints(target, frame_end: float, *, frame_start: int | None = None, scene=None, mapping="auto",
                fps: float = FPS, scale: float | None = None) -> tuple[np.ndarray, float]:
    """((T, 22, 3) float32 joints, the scale used) of `target`'s animation from `frame_start`
    (default scene.frame_start) to `frame_end` (scene frames, included) at `fps`.

    Raises TargetError when the rig does not map all 22 joints (the model continues whole bodies) or
    the range holds fewer than 2 model frames. The scene's current frame is put back afterwards."""
    obj = _armature_of(target)
    scene = scene or bpy.context.scene
    snapshot = capture_rig(obj, reference="rest", scene=scene)
    joint_to_bone, _ = resolve_bones(snapshot, mapping)
    missing = [j for j in JOINT_NAMES if j not in joint_to_bone]
    if missing:
        raise TargetError(f"{obj.name!r} maps {N_JOINTS - len(missing)} of {N_JOINTS} joints (no bone for "
                          f"{', '.join(missing[:6])}{' ...' if len(missing) > 6 else ''}): continuing a motion needs "
                          "every joint; pick a Bone Mapping that covers them")
    start = scene.frame_start if frame_start is None else int(frame_start)
    step = scene_fps(scene) / float(fps)
    n = int(np.floor((float(frame_end) - start) / step + 1e-6)) + 1
    if n < 2:
        raise TargetError(f"the playhead (frame {frame_end:g}) is less than 2 model frames after the start "
                          f"(frame {start}): move it later, so there is motion to continue from")
    if scale is None:
        scale = read_scale(snapshot, joint_to_bone)
    bones = [obj.pose.bones[joint_to_bone[j]] for j in JOINT_NAMES]
    origin = np.asarray(snapshot.matrix_world, dtype=np.float64)[:3, 3]
    out = np.empty((n, N_JOINTS, 3), dtype=np.float64)
    keep = (scene.frame_current, scene.frame_subframe)
    try:
        for t in range(n):
            f = start + t * step
            whole = int(np.floor(f + 1e-9))
            scene.frame_set(whole, subframe=float(max(0.0, f - whole)))
            world = np.array(obj.matrix_world, dtype=np.float64)
            heads = np.array([tuple(b.head) for b in bones], dtype=np.float64)  # armature space, posed
            out[t] = _world(heads, world)
    finally:
        scene.frame_set(keep[0], subframe=keep[1])
    joints = to_hml((out - origin) / scale)
    if not np.isfinite(joints).all():
        raise TargetError(f"{obj.name!r}'s animation evaluates to NaN or infinite bone positions; fix its keys")
    return joints.astype(np.float32), float(scale)
