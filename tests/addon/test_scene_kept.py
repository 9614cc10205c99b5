"""Issue 42, item 7 "your scene as you left it": History > Delete puts the rig's previous Action
back, the scene's end frame and the timeline markers change only when their toggles ask, and undo
takes a Generate or a Delete back (real in-process backend, random-weight model)."""
from __future__ import annotations

import pytest

bpy = pytest.importorskip("bpy")

pytestmark = [pytest.mark.bpy, pytest.mark.inprocess]  # in-process backend: deselected where no torch
MODULE = "guidedmotion_addon"
PROMPT = "a person walks forward then jumps"


@pytest.fixture()
def gm(addon):
    bpy.ops.wm.read_homefile(use_empty=True)
    settings = bpy.context.scene.guidedmotion
    settings.prompt, settings.seconds, settings.duration_unit = PROMPT, 2.0, "SECONDS"
    settings.steps_preset, settings.seed = "DRAFT", 3
    yield addon, settings
    addon.jobs.SLOT.cancel(wait=30)
    addon.jobs.SLOT.clear()


def generate(addon):
    job = addon.generation.start_generate(bpy.context)
    return addon.driver.run_to_end(bpy.context, job, timeout=300)


def users_rig():
    """An armature playing the user's own keyed Action (only the rig uses it: no fake user)."""
    from blender_ops.armature import create_smpl_armature

    rig = create_smpl_armature("Hero")
    rig.pose.bones["pelvis"].keyframe_insert("location", frame=1)
    idle = rig.animation_data.action
    idle.name = "hero idle"
    assert not idle.use_fake_user and idle.users == 1
    return rig, idle


def playing(rig):
    ad = rig.animation_data
    slot = getattr(ad, "action_slot", None)
    return ad.action, (slot.identifier if slot is not None else "")


def our_markers(scene):
    return sorted((m.name, m.frame) for m in scene.timeline_markers if m.name.startswith("GM: "))


def test_delete_puts_back_the_users_action(gm):
    addon, settings = gm
    rig, idle = users_rig()
    before = playing(rig)
    settings.target = rig
    assert generate(addon) == "DONE", settings.error
    assert generate(addon) == "DONE", settings.error
    first, second = settings.takes[0].action, settings.takes[1].action
    assert settings.takes[0].previous_action == idle and settings.takes[1].previous_action == first
    assert rig.animation_data.action == second

    settings.active_take = 1
    assert bpy.ops.guidedmotion.take_delete() == {"FINISHED"}  # the take before comes back
    assert rig.animation_data.action == first and "GM walks forward then jumps #02" not in bpy.data.actions
    assert bpy.ops.guidedmotion.take_delete() == {"FINISHED"}  # then the user's own Action, on its slot
    assert playing(rig) == before and not settings.takes
    assert not [a for a in bpy.data.actions if a.get("guidedmotion_take") is not None]
    assert idle.users >= 1 and idle.name in bpy.data.actions  # kept, keys and all
    from blender_ops.keyframes import action_fcurves

    assert len(list(action_fcurves(idle))) == 3


def test_deleting_an_older_take_first_still_walks_back_to_the_users_action(gm):
    addon, settings = gm
    rig, idle = users_rig()
    settings.target = rig
    assert generate(addon) == "DONE" and generate(addon) == "DONE", settings.error
    first_name = settings.takes[0].action.name
    second = settings.takes[1].action
    assert bpy.ops.guidedmotion.take_delete(index=0) == {"FINISHED"}  # not playing: the rig keeps take 2
    assert rig.animation_data.action == second and first_name not in bpy.data.actions  # nothing holds it
    assert settings.takes[0].previous_action == idle  # take 2 now goes back to what take 1 replaced
    assert bpy.ops.guidedmotion.take_delete(index=0) == {"FINISHED"}
    assert rig.animation_data.action == idle


def test_a_created_armature_goes_back_to_no_action(gm):
    addon, settings = gm
    assert generate(addon) == "DONE", settings.error
    rig = settings.takes[0].target
    assert settings.takes[0].previous_action is None
    assert bpy.ops.guidedmotion.take_delete() == {"FINISHED"}
    assert rig.animation_data is None or rig.animation_data.action is None


def test_end_frame_and_markers_change_only_when_asked(gm):
    addon, settings = gm
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 250
    scene.timeline_markers.new("beat", frame=15)
    settings.add_markers, settings.set_frame_range = False, False
    assert generate(addon) == "DONE", settings.error
    assert (scene.frame_start, scene.frame_end) == (1, 250)
    assert sorted((m.name, m.frame) for m in scene.timeline_markers) == [("beat", 15)]
    settings.active_take = 0  # the history's Use does not bring markers either
    assert sorted((m.name, m.frame) for m in scene.timeline_markers) == [("beat", 15)]

    settings.add_markers, settings.set_frame_range = True, True  # the defaults
    assert generate(addon) == "DONE", settings.error
    take = settings.takes[1]
    fps = scene.render.fps / scene.render.fps_base
    assert scene.frame_end == 1 + round((take.n_frames - 1) * fps / 20) and our_markers(scene)
    assert ("beat", 15) in [(m.name, m.frame) for m in scene.timeline_markers]


def test_undo_takes_a_generate_and_a_delete_back(gm):
    addon, settings = gm
    scene = bpy.context.scene
    scene.frame_end = 250
    scene.timeline_markers.new("beat", frame=15)
    bpy.ops.ed.undo_push(message="before Generate")
    # undo=True: pushed as a button press pushes it (a script's call alone pushes no undo step)
    assert bpy.ops.guidedmotion.generate("EXEC_DEFAULT", True) == {"FINISHED"}, settings.error
    assert bpy.context.scene.frame_end != 250 and our_markers(bpy.context.scene)
    bpy.ops.ed.undo()
    scene = bpy.context.scene
    assert scene.frame_end == 250 and not our_markers(scene) and not scene.guidedmotion.takes
    assert [(m.name, m.frame) for m in scene.timeline_markers] == [("beat", 15)]
    assert not [a for a in bpy.data.actions if a.get("guidedmotion_take") is not None]

    assert bpy.ops.guidedmotion.generate("EXEC_DEFAULT", True) == {"FINISHED"}
    settings = bpy.context.scene.guidedmotion
    take_action, rig_name = settings.takes[0].action.name, settings.takes[0].target.name
    assert bpy.ops.guidedmotion.take_delete("EXEC_DEFAULT", True) == {"FINISHED"}
    assert take_action not in bpy.data.actions
    bpy.ops.ed.undo()
    settings = bpy.context.scene.guidedmotion
    assert len(settings.takes) == 1 and settings.takes[0].action.name == take_action
    assert bpy.data.objects[rig_name].animation_data.action.name == take_action
