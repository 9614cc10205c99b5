"""Parse / Generate / Regenerate / Cancel through the real backends (in-process and worker) with a
random-weight model in the real format; bad input leaves the scene as it was."""
from __future__ import annotations

import json
import sys
import time

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
import addon_utils  # noqa: E402

pytestmark = pytest.mark.bpy
MODULE = "guidedmotion_addon"
PROMPT = "a person walks forward then jumps"


VOCABULARY = {"verbs": {"walk": 120, "wave": 40}, "content": {"walk": 120, "wave": 40}}  # no "jump"


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory, random_model):
    path = random_model(tmp_path_factory.mktemp("model"), preset="tiny")
    (path / "vocabulary.json").write_text(json.dumps(VOCABULARY))  # what the model folder says it was trained on
    return path


@pytest.fixture(scope="module", params=["inprocess", pytest.param("worker", marks=pytest.mark.slow)])
def addon(request, model_dir, worker_python):
    """The add-on enabled once per backend kind (the backend then stays warm between tests)."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    mod = addon_utils.enable(MODULE, default_set=True, handle_error=lambda e: (_ for _ in ()).throw(e))
    prefs = bpy.context.preferences.addons[MODULE].preferences
    prefs.backend = {"inprocess": "INPROCESS", "worker": "WORKER"}[request.param]
    if request.param == "inprocess":
        pytest.importorskip("torch", reason="the in-process backend needs torch in this Python")
    prefs.worker_python = str(worker_python)
    prefs.model_dir = str(model_dir)
    prefs.device = "CPU"
    mod.test_kind = request.param
    yield mod
    addon_utils.disable(MODULE, default_set=True)


@pytest.fixture()
def gm(addon):
    """A clean scene with draft settings; yields (addon module, settings)."""
    bpy.ops.wm.read_homefile(use_empty=True)
    settings = bpy.context.scene.guidedmotion
    settings.prompt, settings.seconds, settings.steps_preset, settings.seed = PROMPT, 2.0, "DRAFT", 7
    settings.duration_unit = "SECONDS"
    yield addon, settings
    addon.jobs.SLOT.cancel(wait=30)
    addon.jobs.SLOT.clear()


def snapshot():
    return (sorted(o.name for o in bpy.data.objects), sorted(a.name for a in bpy.data.actions),
            sorted(m.name for m in bpy.context.scene.timeline_markers))


def parse(addon, settings):
    job = addon.generation.start_parse(bpy.context)
    assert addon.driver.run_to_end(bpy.context, job, timeout=300) == "DONE", settings.error
    return job


def generate(addon, regenerate=False):
    job = addon.generation.start_generate(bpy.context, regenerate=regenerate)
    return addon.driver.run_to_end(bpy.context, job, timeout=300)


def test_parse_fills_one_slider_per_action_with_the_gat_weights(gm):
    addon, settings = gm
    parse(addon, settings)
    config = addon.session.config_from_context(bpy.context)
    reference = addon.session.SESSION.get(config).parse(PROMPT)["actions"]
    assert [a.verb for a in settings.actions] == [a["verb"] for a in reference] == ["walk", "jump"]
    assert [a.lam for a in settings.actions] == pytest.approx([a["weight"] for a in reference], abs=1e-6)
    assert [a.gat_weight for a in settings.actions] == pytest.approx([a.lam for a in settings.actions])
    assert all(a.enabled and a.variant == 0 for a in settings.actions)
    assert settings.parsed_prompt == PROMPT and settings.error == ""


def test_auto_duration_is_the_models_length_and_regenerate_keeps_it(gm):
    """Duration Auto (the default) asks the model for the prompt's length (its length rule); the
    take records the frames it got, so a regeneration at the same seed draws the same take."""
    addon, settings = gm
    settings.duration_unit = "AUTO"
    config = addon.session.config_from_context(bpy.context)   # the backend asked directly (no torch here)
    expected = len(addon.session.SESSION.get(config).generate(PROMPT, seed=7, n_frames=None, steps=(2, 2, 2)).joints)
    assert expected != 40  # not the 2 s the fixture sets
    parse(addon, settings)
    assert settings.parsed_frames == expected   # the panel shows it beside "Auto"
    assert generate(addon) == "DONE", settings.error
    first = settings.takes[-1]
    assert first.n_frames == expected
    assert generate(addon, regenerate=True) == "DONE", settings.error
    second = settings.takes[-1]
    assert second.n_frames == expected and second.action != first.action
    from blender_ops.keyframes import action_fcurves

    a, b = (np.concatenate([[k.co[1] for k in fc.keyframe_points] for fc in action_fcurves(t.action)])
            for t in (first, second))
    assert a.shape == b.shape and np.allclose(a, b)


def test_generate_and_regenerate_make_new_actions_and_keep_history(gm):
    addon, settings = gm
    from blender_ops.armature import create_smpl_armature

    rig = create_smpl_armature("Hero")
    users = bpy.data.actions.new("hero idle (user's)")
    users.use_fake_user = True
    addon.history.assign_action(rig, users)
    settings.target = rig
    parse(addon, settings)

    assert generate(addon) == "DONE", settings.error
    assert len(settings.takes) == 1
    first = settings.takes[0]
    assert first.action.name == "GM walks forward then jumps #01" and first.action.get("guidedmotion_take") == 1
    assert rig.animation_data.action == first.action
    assert (first.prompt, first.seed, first.n_frames, json.loads(first.steps)) == (PROMPT, 7, 40, [10, 10, 20])
    assert json.loads(first.lambdas) == pytest.approx([a.lam for a in settings.actions], abs=1e-4)

    settings.actions[0].lam = 0.0  # new λ, same seed: the fast path
    settings.actions[1].lam = 1.5
    assert generate(addon, regenerate=True) == "DONE", settings.error
    assert len(settings.takes) == 2 and settings.active_take == 1
    second = settings.takes[1]
    assert second.action != first.action and second.action.name.endswith("#02")
    assert (second.seed, second.prompt) == (7, PROMPT)
    assert json.loads(second.lambdas) == pytest.approx([0.0, 1.5], abs=1e-4)
    assert rig.animation_data.action == second.action and first.action.name in bpy.data.actions

    settings.active_take = 0  # selecting a take in the history puts it back on the armature
    assert rig.animation_data.action == first.action
    assert users.name in bpy.data.actions and users.get("guidedmotion_take") is None
    assert not any(len(getattr(l, "strips", [])) for l in getattr(users, "layers", []))  # still empty


def test_generate_without_parse_creates_the_armature_and_fills_sliders(gm):
    addon, settings = gm
    before = snapshot()
    assert generate(addon) == "DONE", settings.error
    take = settings.takes[0]
    assert take.target is not None and take.target.name not in before[0]
    assert take.target.get("guidedmotion_skeleton") or take.target.type == "ARMATURE"
    assert [a.verb for a in settings.actions] == ["walk", "jump"]
    assert take.target.animation_data.action == take.action


def test_same_seed_same_motion(gm):
    addon, settings = gm
    from blender_ops.keyframes import action_fcurves

    assert generate(addon) == "DONE" and generate(addon) == "DONE", settings.error
    a, b = (settings.takes[i].action for i in (0, 1))
    va = np.concatenate([[k.co[1] for k in fc.keyframe_points] for fc in action_fcurves(a)])
    vb = np.concatenate([[k.co[1] for k in fc.keyframe_points] for fc in action_fcurves(b)])
    assert a != b and np.allclose(va, vb, atol=1e-5)


def test_lambda_pulls_choice_reaches_the_model(gm):
    """The panel's "λ Pulls": Model Default is the model folder's setting (each action's own
    stretch for this one, GuidanceConfig's default), Whole Take gives another take at the same seed and λ."""
    addon, settings = gm
    from blender_ops.keyframes import action_fcurves

    parse(addon, settings)
    for a in settings.actions:
        a.lam = 1.0
    keys = {}
    for choice in ("DEFAULT", "WHOLE", "TIMED"):
        settings.placement = choice
        assert generate(addon) == "DONE", settings.error
        act = settings.takes[-1].action
        keys[choice] = np.concatenate([[k.co[1] for k in fc.keyframe_points] for fc in action_fcurves(act)])
    assert np.allclose(keys["DEFAULT"], keys["TIMED"], atol=1e-5)
    assert not np.allclose(keys["TIMED"], keys["WHOLE"], atol=1e-4)


def test_cancel_leaves_no_action(gm):
    addon, settings = gm
    settings.steps_preset = "FINAL"
    before = snapshot()
    job = addon.generation.start_generate(bpy.context)
    addon.generation.cancel_job()
    assert addon.driver.run_to_end(bpy.context, job, timeout=300) == "CANCELLED"
    assert snapshot() == before and len(settings.takes) == 0
    assert settings.status == "Generation cancelled: nothing was changed" and not settings.busy
    assert generate(addon) == "DONE", settings.error  # the backend still works afterwards


@pytest.mark.parametrize("setup, message", [
    (lambda s: setattr(s, "prompt", "   "), "Type a description of the motion first"),
    (lambda s: setattr(s, "create_armature", False), "No armature to animate"),
    (lambda s: setattr(s, "seconds", 9.8) or setattr(s, "duration_unit", "FRAMES") or setattr(s, "frames", 2000),
     "longer than a take can be: at most 60 s"),
])
def test_bad_input_is_refused_before_starting(gm, setup, message):
    addon, settings = gm
    setup(settings)
    before = snapshot()
    with pytest.raises(RuntimeError, match=message):
        bpy.ops.guidedmotion.generate()
    assert message in settings.error and snapshot() == before and not addon.jobs.SLOT.busy


def test_prompt_without_actions(gm):
    addon, settings = gm
    settings.prompt = "the sky is blue"
    before = snapshot()
    with pytest.raises(RuntimeError, match="No actions found in 'the sky is blue'"):
        bpy.ops.guidedmotion.parse()
    with pytest.raises(RuntimeError, match="No actions found"):
        bpy.ops.guidedmotion.generate()
    assert snapshot() == before and len(settings.actions) == 0 and len(settings.takes) == 0


def test_regenerate_needs_a_take_and_matching_sliders(gm):
    addon, settings = gm
    with pytest.raises(RuntimeError, match="Nothing to regenerate yet"):
        bpy.ops.guidedmotion.generate(regenerate=True)
    assert generate(addon) == "DONE", settings.error
    settings.prompt = "a person waves"
    parse(addon, settings)
    with pytest.raises(RuntimeError, match="The λ sliders belong to another prompt"):
        bpy.ops.guidedmotion.generate(regenerate=True)
    assert len(settings.takes) == 1


def test_operator_execute_runs_parse_and_generate(gm):
    addon, settings = gm
    assert bpy.ops.guidedmotion.parse() == {"FINISHED"}
    assert len(settings.actions) == 2
    assert bpy.ops.guidedmotion.generate() == {"FINISHED"}
    assert len(settings.takes) == 1 and settings.status.startswith(f"Take 1 ({settings.takes[0].label}): ")


def test_modal_tick_driver_polls_then_applies_in_slices(gm):
    """operators.JobDriver is what the modal operator runs on each timer event."""
    addon, settings = gm
    before = snapshot()
    job = addon.generation.start_generate(bpy.context)
    driver = addon.driver.JobDriver(job, addon.driver.generate_steps)
    job.wait(300)
    assert snapshot() == before  # the scene is untouched until the finishing ticks
    results = [driver.tick(bpy.context)]
    # the armature and its mannequin body
    assert results == [None] and len(bpy.data.objects) == len(before[0]) + 2 and not bpy.data.actions
    while results[-1] is None and len(results) < 2000:  # the pose solve runs off the main thread meanwhile
        results.append(driver.tick(bpy.context))
        time.sleep(0.002)
    # armature, then (solve ticks,) keys and history: at least two ticks (how many the solve and the
    # 30 ms key slices take depends on the machine; test_keys_go_in_over_several_ticks counts them)
    assert results[-1] == "DONE" and len(results) >= 2
    assert len(settings.takes) == 1 and len(bpy.data.objects) == len(before[0]) + 2

    job = addon.generation.start_generate(bpy.context, regenerate=True)  # an armature to go on: solved in the job
    driver = addon.driver.JobDriver(job, addon.driver.generate_steps)
    job.wait(300)
    fps = bpy.context.scene.render.fps / bpy.context.scene.render.fps_base
    assert job.result["solved"] is not None and job.result["solved"].n_frames == round(39 * fps / 20) + 1
    results = [driver.tick(bpy.context)]
    while results[-1] is None and len(results) < 2000:  # keys (time-boxed slices), then the history
        results.append(driver.tick(bpy.context))
    assert results[-1] == "DONE" and len(settings.takes) == 2

    job = addon.generation.start_generate(bpy.context)
    driver = addon.driver.JobDriver(job, addon.driver.generate_steps)
    driver.escape()  # Esc
    state = None
    while state is None:
        state = driver.tick(bpy.context)
        job.wait(0.05)
    assert state == "CANCELLED" and len(settings.takes) == 2 and not addon.jobs.SLOT.busy


def _tick_to_end(driver, limit=5000):
    ticks = [driver.tick(bpy.context)]
    while ticks[-1] is None and len(ticks) < limit:
        ticks.append(driver.tick(bpy.context))
        time.sleep(0.001)
    return ticks


def test_keys_go_in_over_several_ticks_and_esc_between_them_changes_nothing(gm, monkeypatch):
    """Issue #12 "no stall": the finishing ticks write the keys a slice at a time (a budget of 0 s:
    one bone channel per tick), into an Action assigned only in the last one; Esc before then
    leaves the file as it was."""
    addon, settings = gm
    monkeypatch.setattr(addon.generation, "FINISH_SLICE_SECONDS", 0.0)
    parse(addon, settings)
    before = snapshot()
    job = addon.generation.start_generate(bpy.context)  # onto a new SMPL-22 armature
    driver = addon.driver.JobDriver(job, addon.driver.generate_steps)
    job.wait(300)
    ticks = [driver.tick(bpy.context)]
    while not bpy.data.actions and len(ticks) < 2000:  # armature, its solve, then the first slice of keys
        ticks.append(driver.tick(bpy.context))
        time.sleep(0.002)
    assert set(ticks) == {None} and [a.users for a in bpy.data.actions] == [0]  # built, not assigned
    driver.escape()  # Esc between slices
    assert driver.tick(bpy.context) == "CANCELLED"
    assert snapshot() == before and not bpy.data.armatures and not settings.takes and not settings.busy
    assert settings.status == "Generation cancelled: nothing was changed"

    assert generate(addon) == "DONE", settings.error  # a take to regenerate onto
    rig, first = settings.takes[0].target, settings.takes[0].action
    before = (snapshot(), first.users)
    job = addon.generation.start_generate(bpy.context, regenerate=True)
    driver = addon.driver.JobDriver(job, addon.driver.generate_steps)
    job.wait(300)
    assert [driver.tick(bpy.context) for _ in range(3)] == [None] * 3
    assert rig.animation_data.action == first and len(bpy.data.actions) == 2  # the new one is not assigned
    # the panel's Cancel reaches the key-writing ticks too, and nothing else may start meanwhile
    assert addon.jobs.SLOT.busy and bpy.ops.guidedmotion.cancel.poll()
    addon.generation.cancel_job()
    assert driver.tick(bpy.context) == "CANCELLED" and not addon.jobs.SLOT.busy
    assert (snapshot(), first.users) == before and rig.animation_data.action == first
    assert len(settings.takes) == 1

    job = addon.generation.start_generate(bpy.context, regenerate=True)  # the same, to the end
    driver = addon.driver.JobDriver(job, addon.driver.generate_steps)
    job.wait(300)
    ticks = _tick_to_end(driver)
    assert ticks[-1] == "DONE" and len(ticks) == len(job.result["solved"].channels) + 1  # a tick per channel
    assert len(settings.takes) == 2 and rig.animation_data.action == settings.takes[1].action


def test_library_search_by_meaning_and_a_clip_as_reference(gm, bandai_src, tmp_path):
    from blender_ops.keyframes import action_fcurves

    from tests.addon.test_library import unpack_clips

    addon, settings = gm
    names = unpack_clips(bandai_src, tmp_path, n=4)
    settings.library_dir, settings.library_query = str(tmp_path), "a person waves goodbye"
    assert bpy.ops.guidedmotion.library_search_meaning() == {"FINISHED"}, settings.error
    assert sorted(c.name for c in settings.clips) == names  # every clip ranked by the text encoder
    scores = [c.score for c in settings.clips]
    assert scores == sorted(scores, reverse=True) and len(set(scores)) > 1

    parse(addon, settings)
    assert generate(addon) == "DONE", settings.error
    settings.actions[1].clip_source, settings.actions[1].clip_path = "BVH", str(tmp_path / f"{names[0]}.bvh")
    settings.actions[1].lam = 1.0
    assert generate(addon, regenerate=True) == "DONE", settings.error
    a, b = (settings.takes[i].action for i in (0, 1))
    va = np.concatenate([[k.co[1] for k in fc.keyframe_points] for fc in action_fcurves(a)])
    vb = np.concatenate([[k.co[1] for k in fc.keyframe_points] for fc in action_fcurves(b)])
    assert va.shape == vb.shape and not np.allclose(va, vb, atol=1e-4)  # the clip guided the second take

    settings.actions[0].variant = 2  # the sampled action's variant reaches the backend; the clip's has none
    assert generate(addon, regenerate=True) == "DONE", settings.error
    assert json.loads(settings.takes[2].variants) == {"0": 2}
    vc = np.concatenate([[k.co[1] for k in fc.keyframe_points] for fc in action_fcurves(settings.takes[2].action)])
    assert not np.allclose(vb, vc, atol=1e-4)


def our_markers():
    return [(m.name, m.frame) for m in sorted(bpy.context.scene.timeline_markers, key=lambda m: (m.frame, m.name))
            if m.name.startswith("GM: ")]


def test_markers_per_action_range_on_the_takes_frames(gm):
    """Scene at 30 fps from frame 11: each action's marker sits where apply_motion keyed its first frame."""
    addon, settings = gm
    from blender_ops.markers import marker_plan

    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base, scene.frame_start = 30, 1.0, 11
    scene.timeline_markers.new("beat", frame=15)  # the user's marker: never touched
    parse(addon, settings)
    assert generate(addon) == "DONE", settings.error
    take = settings.takes[0]
    ranges = json.loads(take.action_ranges)
    assert len(ranges) == 2 and ranges[0][0] == 0 and ranges[-1][1] == take.n_frames  # they cover the take
    assert all(s < e for s, e in ranges) and all(a[1] <= b[0] for a, b in zip(ranges, ranges[1:]))
    marks = our_markers()
    assert marks == marker_plan(ranges, ["walk", "jump"], frame_start=11, dst_fps=30, n_frames=take.n_frames)
    assert marks[0] == ("GM: walk", 11) and ("GM: jump", 11 + int(ranges[1][0] * 1.5 + 0.5)) in marks
    assert scene.frame_start == 11 and scene.frame_end == 11 + round((take.n_frames - 1) * 1.5)
    assert [(m.name, m.frame) for m in scene.timeline_markers if m.name == "beat"] == [("beat", 15)]

    settings.actions[0].lam, settings.actions[1].lam = 0.0, 1.5  # regenerate: this take's markers replace ours
    assert generate(addon, regenerate=True) == "DONE", settings.error
    second = json.loads(settings.takes[1].action_ranges)
    assert our_markers() == marker_plan(second, ["walk", "jump"], frame_start=11, dst_fps=30,
                                        n_frames=settings.takes[1].n_frames)
    assert len([m for m in scene.timeline_markers if m.name == "beat"]) == 1

    settings.active_take = 0  # the history puts the first take's markers back with its Action
    assert our_markers() == marks
    settings.active_take = 1
    after = sorted((m.name, m.frame) for m in scene.timeline_markers)

    job = addon.generation.start_generate(bpy.context, regenerate=True)  # cancelled: markers as they were
    addon.generation.cancel_job()
    assert addon.driver.run_to_end(bpy.context, job, timeout=300) == "CANCELLED"
    assert sorted((m.name, m.frame) for m in scene.timeline_markers) == after

    rig = settings.takes[1].target  # failed (its armature went away meanwhile): markers as they were
    job = addon.generation.start_generate(bpy.context, regenerate=True)
    job.wait(300)
    bpy.data.objects.remove(rig, do_unlink=True)
    assert addon.driver.run_to_end(bpy.context, job, timeout=300) == "FAILED"
    assert "was deleted during the generation" in settings.error
    assert sorted((m.name, m.frame) for m in scene.timeline_markers) == after and len(settings.takes) == 2


def test_resample_changes_only_that_actions_variant_at_the_same_seed(gm):
    addon, settings = gm
    settings.actions.clear()
    with pytest.raises(RuntimeError, match="No such action: parse the prompt first"):
        bpy.ops.guidedmotion.resample_action(index=0)
    parse(addon, settings)
    assert bpy.ops.guidedmotion.resample_action(index=1) == {"FINISHED"}  # no take yet: kept for Generate
    assert [a.variant for a in settings.actions] == [0, 1] and len(settings.takes) == 0
    settings.actions[1].variant = 0

    first = addon.generation.start_generate(bpy.context)
    assert addon.driver.run_to_end(bpy.context, first, timeout=300) == "DONE", settings.error
    job = addon.generation.start_resample(bpy.context, 1)
    assert addon.driver.run_to_end(bpy.context, job, timeout=300) == "DONE", settings.error
    assert [a.variant for a in settings.actions] == [0, 1]
    a, b = settings.takes[0], settings.takes[1]
    assert (b.seed, b.prompt) == (a.seed, a.prompt) and json.loads(b.variants) == {"0": 0, "1": 1}
    old, new = first.result["output"], job.result["output"]
    if addon.test_kind == "inprocess":  # the worker's reply carries no local actions (protocol 2)
        np.testing.assert_allclose(new.local_actions[0], old.local_actions[0], atol=1e-5)  # walk: as it was
        assert new.local_actions[1].shape != old.local_actions[1].shape or \
            not np.allclose(new.local_actions[1], old.local_actions[1], atol=1e-4)  # jump: another sample
    assert new.variants == {0: 0, 1: 1} and not np.allclose(new.joints, old.joints, atol=1e-5)  # the take follows

    # through the operator (what the button runs); a regenerate that cannot start puts the variant back
    assert bpy.ops.guidedmotion.resample_action(index=0) == {"FINISHED"}
    assert [x.variant for x in settings.actions] == [1, 1] and json.loads(settings.takes[2].variants) == {"0": 1, "1": 1}
    settings.prompt = "a person waves"
    parse(addon, settings)
    with pytest.raises(RuntimeError, match="The λ sliders belong to another prompt"):
        bpy.ops.guidedmotion.resample_action(index=0)
    assert settings.actions[0].variant == 0 and len(settings.takes) == 3


def test_an_action_the_model_never_saw_is_flagged(gm):
    addon, settings = gm
    parse(addon, settings)
    assert [(a.verb, a.known) for a in settings.actions] == [("walk", "YES"), ("jump", "NO")]
    assert generate(addon) == "DONE", settings.error
    assert "jumps — not in the training data: give it a reference clip" in settings.info
