"""retarget.TakeWriter: write_take in main-thread slices. The same keys as the one-shot write; nothing
the user sees changes before the last slice; a take dropped between slices leaves no Action behind
(legacy Actions on 4.2/4.3, slots and channelbags on 4.4+: run it under each bpy wheel)."""
from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_ops import keyframes  # noqa: E402
from blender_ops.armature import create_smpl_armature  # noqa: E402
from blender_ops.errors import TargetError  # noqa: E402
from blender_ops.retarget import TakeWriter, apply_motion, capture_rig, solve_take, write_take  # noqa: E402

from tests.blender_ops.test_retarget import rigify_rig  # noqa: E402

pytestmark = pytest.mark.bpy


def _curves(action, obj):
    """{(path, index): (group, co, interpolation)} of every F-curve of the take."""
    out = {}
    for fc in keyframes.action_fcurves(action, obj):
        n = len(fc.keyframe_points)
        co, interp = np.empty(2 * n, dtype=np.float32), np.empty(n, dtype=np.int32)
        fc.keyframe_points.foreach_get("co", co)
        fc.keyframe_points.foreach_get("interpolation", interp)
        out[(fc.data_path, fc.array_index)] = (fc.group.name, co, interp)
    return out


def _animation(obj):
    """What the user sees of the rig's animation, and every Action of the file."""
    ad = obj.animation_data
    slot = getattr(ad, "action_slot", None) if ad is not None else None
    return (ad.action.name if ad and ad.action else None, slot.identifier if slot is not None else None,
            sorted((a.name, a.users, a.use_fake_user) for a in bpy.data.actions),
            bpy.context.scene.frame_start, bpy.context.scene.frame_end)


def _slices(writer) -> int:
    n = 1
    while not writer.step(0.0):  # budget 0: one bone channel per slice
        n += 1
    return n


def test_sliced_writer_gives_the_one_shot_keys(scene, joints):
    a, b = rigify_rig(), rigify_rig()
    solved = solve_take(capture_rig(a), joints[:60], fps=20)
    whole = write_take(a, solved, "whole")
    writer = TakeWriter(b, solved, "sliced")
    n = _slices(writer)
    assert n == len(solved.channels) + 1  # every (bone, property) in its own slice, then the assignment
    sliced = writer.result
    assert b.animation_data.action == sliced.action and sliced.action.name == "sliced"
    assert not keyframes.LAYERED or b.animation_data.action_slot == sliced.slot
    assert (sliced.frame_start, sliced.frame_end, sliced.mapping, sliced.held_bones, sliced.unmapped_bones) == \
        (whole.frame_start, whole.frame_end, whole.mapping, whole.held_bones, whole.unmapped_bones)
    ka, kb = _curves(whole.action, a), _curves(sliced.action, b)
    assert list(ka) == list(kb)  # same curves in the same order
    for key in ka:
        assert ka[key][0] == kb[key][0]
        np.testing.assert_array_equal(ka[key][1], kb[key][1])
        np.testing.assert_array_equal(ka[key][2], kb[key][2])
    assert writer.step(0.0) and writer.result is sliced  # done stays done


def test_a_take_dropped_between_slices_leaves_the_file_as_it_was(scene, joints):
    rig = create_smpl_armature("Rig")
    first = apply_motion(rig, joints[:20], action_name="first")  # the animation the user has now
    solved = solve_take(capture_rig(rig), joints[:80], fps=20)
    before = _animation(rig)
    writer = TakeWriter(rig, solved, "second")
    for _ in range(5):
        assert not writer.step(0.0)
        assert _animation(rig)[:2] == before[:2] and _animation(rig)[3:] == before[3:]  # nothing visible yet
    partial = writer.action
    assert partial.users == 0 and len(keyframes.action_fcurves(partial)) > 0
    writer.discard()
    assert _animation(rig) == before and "second" not in bpy.data.actions  # no orphan Action
    assert rig.animation_data.action == first.action
    assert not writer.done and writer.result is None


def test_a_rig_changed_between_slices_fails_the_last_slice_cleanly(scene, joints):
    rig = create_smpl_armature("Rig")
    solved = solve_take(capture_rig(rig), joints[:20], fps=20)
    before = _animation(rig)
    writer = TakeWriter(rig, solved, "late")
    assert not writer.step(0.0)
    rig.pose.bones["left_knee"].rotation_mode = "XYZ"  # the user edits the rig while the keys go in
    with pytest.raises(TargetError, match="rotation mode of 'left_knee' changed"):
        while not writer.step(None):
            pass
    assert _animation(rig) == before and rig.animation_data is None and "late" not in bpy.data.actions


def test_an_armature_deleted_between_slices(scene, joints):
    rig = create_smpl_armature("Rig")
    solved = solve_take(capture_rig(rig), joints[:20], fps=20)
    writer = TakeWriter(rig, solved, "gone")
    assert not writer.step(0.0)
    data = rig.data
    bpy.data.objects.remove(rig, do_unlink=True)
    bpy.data.armatures.remove(data)
    with pytest.raises(TargetError, match="'Rig' or its new Action was deleted"):
        writer.step(None)
    assert "gone" not in bpy.data.actions
