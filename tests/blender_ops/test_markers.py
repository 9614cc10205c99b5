"""blender_ops.markers: one timeline marker per action range, named by verb, on the scene frames
apply_motion keys (scene fps and start frame respected), replacing only our own markers."""
from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_ops import markers  # noqa: E402

pytestmark = pytest.mark.bpy


def _markers(scene):
    return sorted((m.name, m.frame) for m in scene.timeline_markers)


def test_plan_maps_model_frames_to_scene_frames():
    ranges, verbs = [(0, 57), (57, 100)], ["walk", "jump"]
    assert markers.marker_plan(ranges, verbs, frame_start=1) == [("GM: walk", 1), ("GM: jump", 58)]
    # 30 fps: model frame k lands on scene frame start + 1.5 k (nearest whole frame)
    assert markers.marker_plan(ranges, verbs, frame_start=101, dst_fps=30) == [("GM: walk", 101), ("GM: jump", 187)]
    assert markers.marker_plan(ranges, verbs, frame_start=0, dst_fps=24) == [("GM: walk", 0), ("GM: jump", 68)]
    # a gap and a repeated verb: the end of an action that no other action starts at gets a marker
    plan = markers.marker_plan([(0, 20), (30, 60), (60, 80)], ["walk", "wave", "walk"], frame_start=1, n_frames=90)
    assert plan == [("GM: walk", 1), ("GM: walk end", 21), ("GM: wave", 31), ("GM: walk 2", 61),
                    ("GM: walk 2 end", 81)]


@pytest.mark.parametrize("ranges, labels, message", [
    ([(0, 10)], ["walk", "jump"], "1 action range.* but 2 label"),
    ([(10, 5)], ["walk"], r"action 0 \('walk'\) has frame range \[10, 5\)"),
    ([(0, 50)], ["walk"], r"<= 40 \(the take's length\)"),
])
def test_bad_ranges_are_refused(ranges, labels, message):
    with pytest.raises(ValueError, match=message):
        markers.marker_plan(ranges, labels, frame_start=1, n_frames=40)


def test_replace_keeps_the_users_markers(scene):
    scene.render.fps, scene.frame_start = 24, 10
    scene.timeline_markers.new("my beat", frame=5)
    scene.timeline_markers.new("GM notes", frame=7)  # not our prefix: a user's
    markers.mark_actions(scene, [(0, 40), (40, 60)], ["walk", "sit down"], n_frames=60)
    assert _markers(scene) == [("GM notes", 7), ("GM: sit down", 58), ("GM: walk", 10), ("my beat", 5)]
    markers.mark_actions(scene, [(0, 30)], ["jump"], n_frames=30)  # a regenerate replaces ours only
    assert _markers(scene) == [("GM notes", 7), ("GM: jump", 10), ("my beat", 5)]
    with pytest.raises(ValueError):
        markers.mark_actions(scene, [(5, 2)], ["jump"])
    assert _markers(scene) == [("GM notes", 7), ("GM: jump", 10), ("my beat", 5)]  # a refusal changes nothing
    with pytest.raises(ValueError, match="must start with 'GM: '"):
        markers.place_markers(scene, [("walk", 3)])
    assert markers.clear_action_markers(scene) == 1
    assert _markers(scene) == [("GM notes", 7), ("my beat", 5)]


@pytest.mark.parametrize("fps, fps_base, frame_start", [(20, 1.0, 1), (30, 1.0, 101), (30000, 1001.0, 0)])
def test_markers_sit_on_the_frames_apply_motion_keys(scene, joints, fps, fps_base, frame_start):
    """The pose keyed at an action's marker is the model's pose at that action's first frame."""
    from blender_ops.armature import create_smpl_armature
    from blender_ops.evaluate import bone_heads_world
    from blender_ops.retarget import apply_motion
    from blender_ops.skeleton import JOINT_NAMES, to_blender

    take = joints[:80]
    scene.render.fps, scene.render.fps_base, scene.frame_start = fps, fps_base, frame_start
    rig = create_smpl_armature("Rig", joints=take)
    result = apply_motion(rig, take, fps=20, action_name="take", scene=scene)
    ranges = [(0, 23), (23, 61), (61, 80)]
    made = markers.mark_actions(scene, ranges, ["walk", "turn", "sit"], frame_start=result.frame_start,
                                n_frames=len(take))
    assert [m.name for m in made] == ["GM: walk", "GM: turn", "GM: sit"]
    scene_fps = fps / fps_base
    for marker, (start, _end) in zip(made, ranges):
        assert result.frame_start <= marker.frame <= result.frame_end
        model_time = (marker.frame - result.frame_start) * 20 / scene_fps  # in model frames
        assert abs(model_time - start) <= 0.5 * 20 / scene_fps + 1e-6  # nearest scene frame
        # and the pose keyed there is the model's pose at that time (the root, interpolated)
        pelvis = bone_heads_world(rig, [result.mapping["pelvis"]], [marker.frame], scene)[0, 0]
        src = result.scale * to_blender(take)[:, JOINT_NAMES.index("pelvis")]
        want = np.array([np.interp(model_time, np.arange(len(src)), src[:, i]) for i in range(3)])
        assert np.linalg.norm(pelvis - want) < 2e-3, (marker.name, pelvis, want)
