"""The SMPL-22 armature: HumanML3D rest offsets in a T-pose, bones pointing at their child.

Axis choice (kept everywhere, BVH export included): HumanML3D (x, y, z), Y up, facing +Z, becomes
Blender (x, -z, y): Z up, facing -Y, the character's left on +X. Bone rolls put each bone's local Z
axis forward (-Y), or up (+Z) for bones that themselves point forward (the feet).
"""
from __future__ import annotations

from contextlib import contextmanager

import bpy
import numpy as np

from .errors import TargetError
from .pose_solver import RigRest, triad
from .skeleton import (
    JOINT_INDEX, JOINT_NAMES, N_JOINTS, PARENTS, TWIST_PAIRS, check_joints, children, primary_child,
    reference_offsets, to_blender,
)

SKELETON_TAG = "guidedmotion_skeleton"  # custom property marking armatures made here
MIN_BONE = 0.005  # metres; shorter fitted bones are taken as collapsed

# The reference offsets put hips and collars straight out sideways, but in every HumanML3D motion
# they sit below (hips) or above (collars) the side line, rigidly. The default rest pose uses
# these directions (HumanML3D axes), read once off sample 012314 with rest_offsets_from_motion
# (tests/blender_ops/test_armature.py checks them against it), so FK replays dataset motions.
_DEFAULT_DIRECTIONS = {
    "left_hip": (0.547, -0.801, -0.243),
    "right_hip": (-0.584, -0.779, -0.228),
    "left_collar": (0.507, 0.855, -0.110),
    "right_collar": (-0.516, 0.850, -0.106),
}


def default_offsets() -> np.ndarray:
    """Rest offsets (22, 3), HumanML3D axes: reference bone lengths, T-pose limbs, real hip/collar layout."""
    offsets = reference_offsets().copy()
    for name, direction in _DEFAULT_DIRECTIONS.items():
        j = JOINT_INDEX[name]
        d = np.asarray(direction) / np.linalg.norm(direction)
        offsets[j] = d * np.linalg.norm(offsets[j])
    return offsets


def rest_offsets_from_motion(joints: np.ndarray) -> np.ndarray:
    """Rest offsets (22, 3), HumanML3D axes, fitted to a motion (T, 22, 3) so that FK can replay it.

    Bone lengths are the motion's medians. Chains keep the T-pose directions of the reference
    skeleton; the extra children of the pelvis and spine3 (hips, collars) keep the motion's own
    layout relative to their parent's aim/twist triad, since those joints move rigidly together.
    """
    joints = check_joints(joints)
    ref = reference_offsets()
    raw = ref / np.maximum(np.linalg.norm(ref, axis=-1, keepdims=True), 1e-12)
    offsets = np.zeros((N_JOINTS, 3))
    ref_len = np.linalg.norm(ref, axis=-1)
    for j in range(1, N_JOINTS):
        length = np.median(np.linalg.norm(joints[:, j] - joints[:, PARENTS[j]], axis=-1))
        # a collapsed bone (an untrained model's output) keeps the reference length
        offsets[j] = raw[j] * (length if length > MIN_BONE else ref_len[j])
    for p, pairs in TWIST_PAIRS.items():
        left, right = (JOINT_INDEX[n] for n in pairs[0])
        aim = primary_child(p)
        frames = triad(joints[:, aim] - joints[:, p], joints[:, left] - joints[:, right])
        rest = triad(raw[aim], raw[left] - raw[right])
        for c in children(p):
            local = np.median(np.einsum("tji,tj->ti", frames, joints[:, c] - joints[:, p]), axis=0)
            if c != aim and np.linalg.norm(local) > MIN_BONE:
                offsets[c] = rest @ local
    return offsets


def rest_heads(offsets: np.ndarray) -> np.ndarray:
    """Rest joint positions (22, 3) in Blender axes, feet on the floor (z = 0)."""
    heads = np.zeros((N_JOINTS, 3))
    for j in range(1, N_JOINTS):
        heads[j] = heads[PARENTS[j]] + offsets[j]
    heads = to_blender(heads)
    heads[:, 2] -= heads[:, 2].min()
    return heads


@contextmanager
def edit_mode(obj: bpy.types.Object):
    """Edit an armature's bones: make it active, enter edit mode, restore the previous state."""
    view_layer = bpy.context.view_layer
    view_layer.update()  # a freshly linked object shows up in the view layer only after a sync
    if view_layer.objects.get(obj.name) is None:
        raise TargetError(f"{obj.name!r} is not in the active view layer; link it to the scene first")
    previous = view_layer.objects.active
    previous_mode = previous.mode if previous is not None else "OBJECT"
    if previous is not None and previous_mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        yield obj.data
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
        view_layer.objects.active = previous
        if previous is not None and previous_mode != "OBJECT":
            bpy.ops.object.mode_set(mode=previous_mode)


def _tail(heads: np.ndarray, j: int) -> np.ndarray:
    c = primary_child(j)
    if c is not None and np.linalg.norm(heads[c] - heads[j]) > 1e-4:
        return heads[c]
    # A leaf (head, wrists, toes): continue its parent's direction by half the parent's length.
    d = heads[j] - heads[PARENTS[j]] if PARENTS[j] >= 0 else np.array([0.0, 0.0, 0.1])
    if np.linalg.norm(d) < 1e-4:
        d = np.array([0.0, 0.0, 0.1])
    length = float(np.clip(0.5 * np.linalg.norm(d), 0.04, 0.15))
    return heads[j] + d / max(np.linalg.norm(d), 1e-9) * length


def create_smpl_armature(name: str = "SMPL22", collection=None, offsets=None, joints=None) -> bpy.types.Object:
    """A new SMPL-22 armature object linked to `collection` (default: the scene's).

    offsets: (22, 3) rest offsets in HumanML3D axes (default `default_offsets()`); or joints:
    a motion (T, 22, 3) to fit the rest pose to (see rest_offsets_from_motion), which makes the
    keyed armature replay that motion exactly.
    """
    if joints is not None:
        offsets = rest_offsets_from_motion(joints)
    offsets = default_offsets() if offsets is None else np.asarray(offsets, dtype=np.float64)
    if offsets.shape != (N_JOINTS, 3):
        raise ValueError(f"offsets must be ({N_JOINTS}, 3); got {offsets.shape}")
    heads = rest_heads(offsets)
    data = bpy.data.armatures.new(name)
    obj = bpy.data.objects.new(name, data)
    (collection or bpy.context.scene.collection).objects.link(obj)
    try:
        with edit_mode(obj) as arm:
            bones = []
            for j, joint in enumerate(JOINT_NAMES):
                eb = arm.edit_bones.new(joint)
                eb.head = heads[j].tolist()
                eb.tail = _tail(heads, j).tolist()
                direction = np.asarray(eb.tail) - np.asarray(eb.head)
                up = (0.0, 0.0, 1.0) if abs(direction[1]) > 0.7 * np.linalg.norm(direction) else (0.0, -1.0, 0.0)
                eb.align_roll(up)
                if PARENTS[j] >= 0:
                    eb.parent = bones[PARENTS[j]]
                    # chain bones start at their parent's tail; the hips and collars are offset from it
                    eb.use_connect = primary_child(PARENTS[j]) == j and (eb.head - eb.parent.tail).length < 1e-6
                bones.append(eb)
    except Exception:
        bpy.data.objects.remove(obj)
        bpy.data.armatures.remove(data)
        raise
    obj[SKELETON_TAG] = "smpl22"
    for pb in obj.pose.bones:
        pb.rotation_mode = "QUATERNION"
    return obj


def rig_rest(obj: bpy.types.Object) -> RigRest:
    """The armature's rest pose in armature space, bones ordered parents first."""
    order = []

    def visit(bone):
        order.append(bone)
        for child in bone.children:
            visit(child)

    for bone in obj.data.bones:
        if bone.parent is None:
            visit(bone)
    index = {b.name: i for i, b in enumerate(order)}
    mats = np.array([np.array(b.matrix_local) for b in order]).reshape(len(order), 4, 4)
    return RigRest(
        names=[b.name for b in order],
        parents=[index[b.parent.name] if b.parent else -1 for b in order],
        rest_rot=mats[:, :3, :3].copy(),
        rest_head=mats[:, :3, 3].copy(),
        connected=[bool(b.use_connect) for b in order],
    )
