"""Issue 40 item 6 in the add-on (real in-process backend, random-weight model): takes up to 60 s
with a marker per action past 196 frames, Loop and In Place, Continue from Playhead (a new Action:
the frames up to the playhead and the new ones; the armature's Action untouched; a refusal leaves
the scene as it was) and Redo of one action (a new take, the earlier one kept in the History)."""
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
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 20, 1.0
    settings = scene.guidedmotion
    settings.steps_preset = "DRAFT"
    settings.prompt, settings.seed = PROMPT, 3
    settings.duration_unit = "SECONDS"
    yield addon, settings
    addon.jobs.SLOT.cancel(wait=30)
    addon.jobs.SLOT.clear()


def run(addon, job):
    assert addon.driver.run_to_end(bpy.context, job, timeout=600) == "DONE", bpy.context.scene.guidedmotion.error


def heads(obj, frames):
    from blender_ops.evaluate import bone_heads_world
    from blender_ops.skeleton import JOINT_NAMES

    return bone_heads_world(obj, JOINT_NAMES, frames)


def scene_state():
    scene = bpy.context.scene
    return (sorted(o.name for o in bpy.data.objects), sorted(a.name for a in bpy.data.actions),
            sorted((m.name, m.frame) for m in scene.timeline_markers), scene.frame_end,
            len(scene.guidedmotion.takes))


def test_long_take_loop_and_in_place(gm):
    addon, settings = gm
    settings.seconds = 15.0  # 300 model frames: window by window
    settings.loop = True
    run(addon, addon.generation.start_generate(bpy.context))
    take = settings.takes[-1]
    assert take.n_frames == 300 and take.loop and not take.in_place
    scene = bpy.context.scene
    names = {m.name: m.frame for m in scene.timeline_markers}
    assert names["GM: walk"] == scene.frame_start and names["GM: jump"] > scene.frame_start + 100, names
    assert scene.frame_end == scene.frame_start + 299
    arm = take.target
    first, last = heads(arm, [scene.frame_start, scene.frame_end])
    # the pose comes back (facing may differ: compare the distances between the joints)
    dist = lambda p: np.linalg.norm(p[:, None] - p[None], axis=-1)  # noqa: E731
    np.testing.assert_allclose(dist(last), dist(first), atol=0.03)
    settings.loop, settings.in_place, settings.seconds = False, True, 4.0
    run(addon, addon.generation.start_generate(bpy.context))
    take = settings.takes[-1]
    assert take.in_place and not take.loop
    pelvis = heads(arm, range(scene.frame_start, scene.frame_start + 80, 8))[:, 0]
    assert np.linalg.norm(pelvis[:, :2] - pelvis[0, :2], axis=1).max() < 0.08


def test_continue_from_playhead(gm):
    addon, settings = gm
    settings.seconds = 3.0
    run(addon, addon.generation.start_generate(bpy.context))
    first = settings.takes[-1]
    arm, user_action = first.target, first.action
    scene = bpy.context.scene
    before_keys = {(fc.data_path, fc.array_index): [tuple(k.co) for k in fc.keyframe_points]
                   for fc in _fcurves(user_action)}
    playhead = scene.frame_start + 40
    scene.frame_set(playhead)
    was = heads(arm, range(scene.frame_start, playhead + 1))
    settings.seconds = 4.0
    run(addon, addon.generation.start_generate(bpy.context, continue_take=True))
    take = settings.takes[-1]
    assert take.continued and take.action != user_action and arm.animation_data.action == take.action
    assert take.n_frames == 40 + 80  # the 40 frames before the playhead, then the 4 s take from its pose
    assert {(fc.data_path, fc.array_index): [tuple(k.co) for k in fc.keyframe_points]
            for fc in _fcurves(user_action)} == before_keys  # the armature's Action untouched
    now = heads(arm, range(scene.frame_start, playhead + 1))
    np.testing.assert_allclose(now, was, atol=5e-3)  # the earlier frames, where they were
    markers = {m.name: m.frame for m in scene.timeline_markers}
    assert markers["GM: walk"] == playhead  # the new take's actions start at the playhead
    # Redo on a continued take keeps those frames too
    run(addon, addon.generation.start_redo(bpy.context, 1))
    redo = settings.takes[-1]
    assert redo.continued and len(settings.takes) == 3
    np.testing.assert_allclose(heads(arm, range(scene.frame_start, playhead + 1)), was, atol=5e-3)


def test_continue_refusals_leave_the_scene(gm):
    addon, settings = gm
    from guidedmotion_addon.errors import UserError

    settings.seconds = 3.0
    run(addon, addon.generation.start_generate(bpy.context))
    scene = bpy.context.scene
    state = scene_state()
    settings.loop = True
    with pytest.raises(UserError, match="Loop cannot be combined with Continue"):
        addon.generation.start_generate(bpy.context, continue_take=True)
    settings.loop = False
    scene.frame_set(scene.frame_start)
    with pytest.raises(UserError, match="less than 2 model frames"):
        addon.generation.start_generate(bpy.context, continue_take=True)
    bare = bpy.data.objects.new("Bare", bpy.data.armatures.new("Bare"))
    scene.collection.objects.link(bare)
    from blender_ops.errors import TargetError

    with pytest.raises((UserError, TargetError), match="has no bones"):
        addon.generation.start_generate(bpy.context, continue_take=True, armature="Bare")
    bpy.data.objects.remove(bare)
    from blender_ops.armature import create_smpl_armature

    still = create_smpl_armature(name="Still")  # bones, but no Action
    with pytest.raises(UserError, match="'Still' has no animation to continue"):
        addon.generation.start_generate(bpy.context, continue_take=True, armature="Still")
    bpy.data.objects.remove(still)
    assert scene_state() == state
    # the operator says so and changes nothing
    settings.loop = True
    scene.frame_set(scene.frame_start + 20)
    with pytest.raises(RuntimeError, match="Loop cannot be combined"):  # bpy.ops raises the report
        bpy.ops.guidedmotion.continue_take()
    assert "Loop cannot be combined" in settings.error and scene_state() == state


def test_redo_one_action(gm):
    addon, settings = gm
    settings.seconds = 4.0
    run(addon, addon.generation.start_generate(bpy.context))
    first = settings.takes[-1]
    arm = first.target
    scene = bpy.context.scene
    (s0, e0), (s1, e1) = __import__("json").loads(first.action_ranges)
    frames = range(scene.frame_start, scene.frame_start + 80)
    was = heads(arm, frames)
    assert bpy.ops.guidedmotion.redo_action(index=1) == {"FINISHED"}, settings.error
    redo = settings.takes[-1]
    assert len(settings.takes) == 2 and redo.action != first.action and first.action.name in bpy.data.actions
    assert "redo 2" in redo.label
    now = heads(arm, frames)
    keep = max(0, s1 - 10)
    np.testing.assert_allclose(now[:keep], was[:keep], atol=5e-3)  # action 1 (walk) as it was
    assert np.abs(now[e1 - 10:] - was[e1 - 10:]).max() > 1e-3
    # the session forgot the take (a reload): Redo makes it again from its recorded request
    addon.generation.HELD.clear()
    settings.active_take = 0
    run(addon, addon.generation.start_redo(bpy.context, 1))
    np.testing.assert_allclose(heads(arm, frames), now, atol=5e-3)  # same seed rule, same redo
    with pytest.raises(addon.errors.UserError, match="no action 3 to redo"):
        addon.generation.start_redo(bpy.context, 2)


def _fcurves(action):
    from blender_ops.keyframes import action_fcurves

    return action_fcurves(action)
