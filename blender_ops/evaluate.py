"""Read back what Blender itself evaluates: posed bone heads in world space, frame by frame."""
from __future__ import annotations

import bpy
import numpy as np


def bone_heads_world(obj: bpy.types.Object, bones: list[str], frames, scene=None) -> np.ndarray:
    """(len(frames), len(bones), 3) world positions of bone heads after Blender's pose evaluation."""
    scene = scene or bpy.context.scene
    current = scene.frame_current
    out = np.empty((len(frames), len(bones), 3))
    try:
        for i, f in enumerate(frames):
            scene.frame_set(int(f))
            ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
            world = np.array(ev.matrix_world)
            heads = np.array([ev.pose.bones[b].head for b in bones])
            out[i] = heads @ world[:3, :3].T + world[:3, 3]
    finally:
        scene.frame_set(current)
    return out
