"""Fast keyframe writing into a new Action, for Blender 4.2/4.3 and for 4.4+/5.x layered Actions.

Keys go in with `keyframe_points.add(n)` + `foreach_set("co", ...)`, one call per F-curve, instead
of one `keyframe_insert` per key (bench/bench_keyframes.py measures both).
- 4.2/4.3: legacy Actions, `action.fcurves.new(data_path, index, action_group)`.
- 4.4+/5.x: layered Actions: a slot for the object, a layer with one keyframe strip, the strip's
  channelbag for that slot; `anim_data.action_slot` must be assigned or nothing animates.
"""
from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np

LAYERED = bpy.app.version >= (4, 4, 0)
_INTERPOLATION = {"CONSTANT": 0, "LINEAR": 1, "BEZIER": 2}


@dataclass
class Channel:
    data_path: str  # e.g. 'pose.bones["spine1"].rotation_quaternion'
    index: int
    group: str  # F-curve group (the bone name), as Blender's own keying does
    values: np.ndarray  # (n,) one value per frame


def new_action(obj: bpy.types.Object, name: str):
    """A new, empty Action ready to hold keys for `obj`; returns (action, slot or None)."""
    action = bpy.data.actions.new(name)
    if not LAYERED:
        return action, None
    slot = action.slots.new(id_type="OBJECT", name=obj.name)
    layer = action.layers.new("Layer")
    layer.strips.new(type="KEYFRAME")
    return action, slot


def _fcurve_collection(action, slot):
    if not LAYERED:
        return action.fcurves, action.groups
    strip = action.layers[0].strips[0]
    bag = strip.channelbag(slot, ensure=True)
    return bag.fcurves, bag.groups


def write_channels(action, slot, frames: np.ndarray, channels: list[Channel], interpolation: str = "LINEAR") -> None:
    """Add one F-curve per channel holding a key at each of `frames`."""
    frames = np.asarray(frames, dtype=np.float32)
    n = len(frames)
    if n == 0:
        raise ValueError("no frames to key")
    fcurves, groups = _fcurve_collection(action, slot)
    group_of = {g.name: g for g in groups}
    co = np.empty(2 * n, dtype=np.float32)
    co[0::2] = frames
    interp = np.full(n, _INTERPOLATION[interpolation], dtype=np.int32)
    for ch in channels:
        values = np.asarray(ch.values, dtype=np.float32)
        if values.shape != (n,):
            raise ValueError(f"{ch.data_path}[{ch.index}]: {values.shape} values for {n} frames")
        group = group_of.get(ch.group)
        if group is None:
            group = group_of[ch.group] = groups.new(ch.group)
        fc = fcurves.new(ch.data_path, index=ch.index)
        fc.group = group
        fc.keyframe_points.add(n)
        co[1::2] = values
        fc.keyframe_points.foreach_set("co", co)
        fc.keyframe_points.foreach_set("interpolation", interp)
        fc.update()


def assign(obj: bpy.types.Object, action, slot) -> None:
    """Make `action` (and its slot on 4.4+) the object's active animation."""
    ad = obj.animation_data or obj.animation_data_create()
    ad.action = action
    if LAYERED:
        ad.action_slot = slot


def action_fcurves(action, obj: bpy.types.Object | None = None):
    """The F-curves of an Action (its first slot's channelbag on 4.4+; `obj`'s slot if given)."""
    if not LAYERED or not getattr(action, "is_action_layered", False):
        return list(getattr(action, "fcurves", []))
    slot = None
    if obj is not None and obj.animation_data and obj.animation_data.action == action:
        slot = obj.animation_data.action_slot
    if slot is None and len(action.slots):
        slot = action.slots[0]
    out = []
    for layer in action.layers:
        for strip in layer.strips:
            bag = strip.channelbag(slot) if slot is not None else None
            if bag is not None:
                out.extend(bag.fcurves)
    return out
