"""The history of takes: put an earlier take back on its armature, delete takes the add-on made."""
from __future__ import annotations

import json

import bpy
from bpy.props import IntProperty

TAKE_TAG = "guidedmotion_take"


def assign_action(obj, action, slot: str = ""):
    """Make `action` the object's active Action (on Blender 4.4+ the slot named `slot` when it has
    one, else the first suitable slot)."""
    ad = obj.animation_data or obj.animation_data_create()
    ad.action = action
    if action is None or not hasattr(ad, "action_slot"):
        return
    chosen = next((s for s in getattr(action, "slots", []) if slot and s.identifier == slot), None)
    if chosen is not None:
        ad.action_slot = chosen
    elif ad.action_slot is None:
        slots = list(getattr(ad, "action_suitable_slots", []) or [])
        if slots:
            ad.action_slot = slots[0]


def playing(obj):
    """(the object's active Action or None, its slot's identifier or "")."""
    ad = getattr(obj, "animation_data", None)
    if ad is None:
        return None, ""
    slot = getattr(ad, "action_slot", None)
    return ad.action, (slot.identifier if slot is not None else "")


def assign_take(take, scene=None) -> bool:
    """Put the take's Action back on its armature (and, with Timeline Markers on, its markers)."""
    if take.action is None or take.target is None:
        return False
    assign_action(take.target, take.action)
    scene = scene if scene is not None else bpy.context.scene
    settings = getattr(scene, "guidedmotion", None)
    if settings is not None and settings.add_markers and take.markers:
        from blender_ops.markers import place_markers

        place_markers(scene, json.loads(take.markers))
    return True


def delete_take(settings, index: int):
    """Drop a take from the history; its Action goes too when the add-on made it and nothing else uses it.

    An armature still playing the take gets back the Action it had before the take (the user's own,
    or the take before), not None. A later take that had replaced this one now records that Action as
    its previous one, so deleting takes in any order walks back to what the user had."""
    take = settings.takes[index]
    action, target = take.action, take.target
    previous, previous_slot = take.previous_action, take.previous_slot
    if action is not None:
        for other in settings.takes:
            if other.previous_action == action and other.as_pointer() != take.as_pointer():
                other.previous_action, other.previous_slot = previous, previous_slot
    settings.takes.remove(index)
    if action is not None and action.get(TAKE_TAG) is not None:
        if target is not None and target.animation_data and target.animation_data.action == action:
            assign_action(target, previous, previous_slot)  # None when the rig had no Action before
        action.use_fake_user = False  # set by blender_ops when a newer take replaced it
        if action.users == 0:  # nothing else (another take, an NLA strip, a user's object) holds it
            bpy.data.actions.remove(action)
    # Raw write: the index's update would put another take on the armature, which a delete must not do.
    settings["active_take"] = max(0, min(settings.active_take, len(settings.takes) - 1))


def _chosen_take(op, settings) -> int | None:
    """The operator's take index (its `index`, else the list's active row), or None after reporting."""
    index = op.index if op.index >= 0 else settings.active_take
    if not 0 <= index < len(settings.takes):
        op.report({"ERROR"}, "No take selected: pick one in the history list")
        return None
    return index


class GUIDEDMOTION_OT_take_assign(bpy.types.Operator):
    """Put this take's Action back on its armature"""

    bl_idname = "guidedmotion.take_assign"
    bl_label = "Use Take"
    bl_options = {"REGISTER", "UNDO"}

    index: IntProperty(default=-1)

    def execute(self, context):
        settings = context.scene.guidedmotion
        index = _chosen_take(self, settings)
        if index is None:
            return {"CANCELLED"}
        if not assign_take(settings.takes[index], context.scene):
            self.report({"ERROR"}, "This take's Action or armature was deleted: delete the take from the history")
            return {"CANCELLED"}
        return {"FINISHED"}


class GUIDEDMOTION_OT_take_delete(bpy.types.Operator):
    """Delete the selected take (and its Action, which only the add-on made)"""

    bl_idname = "guidedmotion.take_delete"
    bl_label = "Delete Take"
    bl_options = {"REGISTER", "UNDO"}

    index: IntProperty(default=-1)

    def execute(self, context):
        settings = context.scene.guidedmotion
        index = _chosen_take(self, settings)
        if index is None:
            return {"CANCELLED"}
        delete_take(settings, index)
        return {"FINISHED"}


CLASSES = (GUIDEDMOTION_OT_take_assign, GUIDEDMOTION_OT_take_delete)
