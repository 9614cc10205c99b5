"""Issue 42, item 3: `bpy.ops.guidedmotion.generate_now(prompt=, seed=, seconds=, armature=)`, the
panel's Generate for scripts and background mode, waited for (real in-process backend, random-weight
model): the same keys as the panel's path, a new Action per take, bad input refused with the scene
as it was."""
from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

pytestmark = [pytest.mark.bpy, pytest.mark.inprocess]  # in-process backend: deselected where no torch
MODULE = "guidedmotion_addon"
PROMPT = "a person walks forward then jumps"


@pytest.fixture()
def gm(addon):
    bpy.ops.wm.read_homefile(use_empty=True)
    settings = bpy.context.scene.guidedmotion
    settings.steps_preset = "DRAFT"
    yield addon, settings
    addon.jobs.SLOT.cancel(wait=30)
    addon.jobs.SLOT.clear()


def keys(action):
    from blender_ops.keyframes import action_fcurves

    return {(fc.data_path, fc.array_index): np.array([tuple(k.co) for k in fc.keyframe_points])
            for fc in action_fcurves(action)}


def scene_state():
    scene = bpy.context.scene
    return (sorted(o.name for o in bpy.data.objects), sorted(a.name for a in bpy.data.actions),
            sorted(m.name for m in scene.timeline_markers), scene.frame_end, len(scene.guidedmotion.takes))


def panel_take(addon, settings, prompt, seed, seconds):
    """What the panel's Generate button writes for these settings (the job, then its finishing ticks)."""
    settings.prompt, settings.seed = prompt, seed
    settings.duration_unit, settings.seconds = "SECONDS", seconds
    job = addon.generation.start_generate(bpy.context)
    assert addon.driver.run_to_end(bpy.context, job, timeout=300) == "DONE", settings.error
    return settings.takes[-1]


def test_generate_now_writes_what_the_panels_generate_writes(gm):
    addon, settings = gm
    reference = keys(panel_take(addon, settings, PROMPT, 11, 2.5).action)
    panel_markers = sorted((m.name, m.frame) for m in bpy.context.scene.timeline_markers)

    bpy.ops.wm.read_homefile(use_empty=True)  # a fresh scene; the panel's own settings stay at their defaults
    settings = bpy.context.scene.guidedmotion
    settings.steps_preset = "DRAFT"
    assert not bpy.data.objects and not bpy.data.actions
    assert bpy.ops.guidedmotion.generate_now(prompt=PROMPT, seed=11, seconds=2.5) == {"FINISHED"}, settings.error
    take = settings.takes[0]
    rigs = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    assert rigs == [take.target] and take.target.animation_data.action == take.action
    assert (take.prompt, take.seed, take.n_frames) == (PROMPT, 11, 50)
    assert take.action.name == "GM walks forward then jumps #01" and take.action.get("guidedmotion_take") == 1
    got = keys(take.action)
    assert got.keys() == reference.keys()
    assert all(np.array_equal(got[k], reference[k]) for k in reference)  # bit for bit the panel's keys
    assert sorted((m.name, m.frame) for m in bpy.context.scene.timeline_markers) == panel_markers
    assert [a.verb for a in settings.actions] == ["walk", "jump"]  # the sliders, as Generate fills them
    assert settings.prompt == "" and settings.seed == 0  # the panel's own fields are not overwritten

    # a second call on the same rig by name: a new Action, the first one kept in the history
    rig = take.target.name
    assert bpy.ops.guidedmotion.generate_now(prompt=PROMPT, seed=11, seconds=2.5, armature=rig) == {"FINISHED"}
    assert len(settings.takes) == 2 and settings.takes[1].action != settings.takes[0].action
    assert settings.takes[1].target.name == rig and bpy.data.objects[rig].animation_data.action == settings.takes[1].action
    assert settings.takes[0].action.name in bpy.data.actions
    second = keys(settings.takes[1].action)
    assert all(np.array_equal(second[k], reference[k]) for k in reference)


def test_generate_now_uses_the_panels_settings_where_it_is_given_none(gm):
    addon, settings = gm
    settings.prompt, settings.seed, settings.duration_unit, settings.seconds = PROMPT, 4, "SECONDS", 2.0
    assert bpy.ops.guidedmotion.generate_now() == {"FINISHED"}, settings.error
    take = settings.takes[0]
    assert (take.prompt, take.seed, take.n_frames) == (PROMPT, 4, 40)


@pytest.mark.parametrize("kwargs, message", [
    (dict(prompt="the sky is blue"), "No actions found in 'the sky is blue'"),
    (dict(prompt=PROMPT, seconds=61.0), "longer than a take can be: at most 60 s"),
    (dict(prompt=PROMPT, seconds=0.5), "too short: give at least 1 s"),
    (dict(prompt=PROMPT, armature="Nobody"), "No object named 'Nobody'"),
    (dict(prompt=PROMPT, armature="Floor"), "'Floor' is a mesh, not an armature"),
    (dict(), "Type a description of the motion first"),
])
def test_bad_input_is_refused_and_the_scene_stays(gm, kwargs, message):
    addon, settings = gm
    floor = bpy.data.objects.new("Floor", bpy.data.meshes.new("Floor"))
    bpy.context.scene.collection.objects.link(floor)
    bpy.context.scene.frame_end = 123
    before = scene_state()
    with pytest.raises(RuntimeError, match=message):
        bpy.ops.guidedmotion.generate_now(**kwargs)
    assert scene_state() == before and message in settings.error and not settings.busy
    assert not addon.jobs.SLOT.busy


def test_a_failure_while_applying_leaves_the_scene_as_it_was(gm):
    """The armature named goes away while the model runs (a script's other thread, a handler): the
    take is refused with the reason and nothing is added."""
    addon, settings = gm
    from blender_ops.armature import create_smpl_armature

    rig = create_smpl_armature("Hero")
    job = addon.generation.start_generate(bpy.context, prompt=PROMPT, seed=1, seconds=2.0, armature="Hero")
    job.wait(300)
    bpy.data.objects.remove(rig)
    before = scene_state()
    assert addon.driver.run_to_end(bpy.context, job) == "FAILED"
    assert "was deleted during the generation" in settings.error and scene_state() == before
