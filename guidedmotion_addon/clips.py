"""Reference local actions the user picks: a BVH file or an existing Action, turned into joints."""
from __future__ import annotations

import os

import bpy

from .errors import UserError


def collect_references(settings) -> dict[int, tuple[str, object]]:
    """On the main thread: what each action uses as its local action (index -> source)."""
    refs: dict[int, tuple[str, object]] = {}
    for i, item in enumerate(settings.actions):
        if not item.enabled or item.clip_source == "SAMPLED":
            continue
        if item.clip_source == "BVH":
            path = bpy.path.abspath(item.clip_path) if item.clip_path else ""
            if not path or not os.path.isfile(path):
                raise UserError(f"Action '{item.text}': BVH file not found ({path or 'none picked'}); "
                                "pick a .bvh file or set its reference back to Sampled")
            refs[i] = ("bvh", path)
        elif item.clip_source == "ACTION":
            if item.clip_action is None:
                raise UserError(f"Action '{item.text}': pick the Action to use, or set its reference back to Sampled")
            refs[i] = ("joints", action_joints(item.clip_action, item.clip_armature))
    return refs


def load_references(refs: dict[int, tuple[str, object]]) -> dict:
    """On the job thread: read the BVH files (pure numpy in the core, no bpy)."""
    out = {}
    for i, (kind, value) in refs.items():
        if kind == "bvh":
            from core.motion.bvh import load_bvh

            out[i] = load_bvh(value).joints
        else:
            out[i] = value
    return out


def action_joints(action, armature, fps: float = 20.0):
    """Joints (T, 22, 3), HumanML3D axes, of `action` played on `armature`, at `fps`.

    Evaluated on a temporary copy of the armature object, so the user's object and Action stay as
    they are; the bones are matched to the 22 joints the way blender_ops retargets (presets/names).
    """
    import numpy as np
    from blender_ops.evaluate import bone_heads_world
    from blender_ops.pose_solver import linear_resample
    from blender_ops.rig_presets import resolve_mapping
    from blender_ops.skeleton import JOINT_NAMES, to_hml

    if armature is None or armature.type != "ARMATURE":
        raise UserError(f"Pick the armature the Action '{action.name}' plays on (the 'On' field beside it)")
    mapping, _preset = resolve_mapping([b.name for b in armature.data.bones])
    missing = [j for j in JOINT_NAMES if j not in mapping]
    if missing:
        raise UserError(f"'{armature.name}' has no bone for {', '.join(missing[:4])}"
                        f"{' ...' if len(missing) > 4 else ''}: use an SMPL-22, Mixamo, CMU or CC rig, "
                        "or export the Action as BVH and pick that file")
    scene = bpy.context.scene
    start, end = (int(round(f)) for f in action.frame_range)
    if end <= start:
        raise UserError(f"The Action '{action.name}' has a single frame: a local action needs motion")
    probe = armature.copy()  # shares the armature data; only the copy's animation changes
    scene.collection.objects.link(probe)
    try:
        from .history import assign_action

        assign_action(probe, action)
        heads = bone_heads_world(probe, [mapping[j] for j in JOINT_NAMES], range(start, end + 1), scene)
    finally:
        bpy.data.objects.remove(probe, do_unlink=True)
    scene_fps = scene.render.fps / scene.render.fps_base
    joints = to_hml(heads.reshape(len(heads), -1, 3))
    flat = linear_resample(joints.reshape(len(joints), -1), scene_fps, fps)
    return np.ascontiguousarray(flat.reshape(len(flat), len(JOINT_NAMES), 3), dtype=np.float32)
