"""Issue 42, item 6 and the warnings of item 4: messages an artist can read. Text wrapped to the
sidebar's width, first-run errors that name the preferences, expected errors (bad prompt, λ,
seconds, rig) without "Unexpected" or a traceback, the rig's mapping checked before the model runs
and shown in the panel, takes named by seed and λ, a status box that keeps its size busy or idle,
and warnings for a prompt the parser cut and for actions under 1 s. Real add-on, real in-process
backend on a random-weight tiny model."""
from __future__ import annotations

import io
import threading
from types import SimpleNamespace

import pytest

bpy = pytest.importorskip("bpy")
import addon_utils  # noqa: E402

from tests.addon.test_panel import RecordingLayout, labels, ops  # noqa: E402

pytestmark = [pytest.mark.bpy, pytest.mark.inprocess]  # in-process backend: deselected where no torch
MODULE = "guidedmotion_addon"


@pytest.fixture(scope="module")
def addon(tmp_path_factory, random_model, one_torch_thread):
    model = random_model(tmp_path_factory.mktemp("model"), preset="tiny")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    mod = addon_utils.enable(MODULE, default_set=True, handle_error=lambda e: (_ for _ in ()).throw(e))
    prefs = bpy.context.preferences.addons[MODULE].preferences
    prefs.backend, prefs.model_dir, prefs.device = "INPROCESS", str(model), "CPU"
    mod.model = model
    yield mod
    addon_utils.disable(MODULE, default_set=True)


@pytest.fixture()
def gm(addon):
    bpy.ops.wm.read_homefile(use_empty=True)
    settings = bpy.context.scene.guidedmotion
    settings.steps_preset = "DRAFT"
    yield addon, settings
    addon.jobs.SLOT.cancel(wait=30)
    addon.jobs.SLOT.clear()


def draw_generate(addon, context=None):
    log: list = []
    addon.panels.draw_generate(RecordingLayout(log), context or bpy.context)
    return log


def region_context(width: int, scale: float = 1.0):
    """bpy.context with a sidebar region of `width` pixels (the tests draw without a window)."""
    return SimpleNamespace(scene=bpy.context.scene, view_layer=bpy.context.view_layer,
                           region=SimpleNamespace(width=width),
                           preferences=SimpleNamespace(system=SimpleNamespace(ui_scale=scale)))


def backend(addon):
    from blender_ops.backend import get_backend

    return get_backend("inprocess", model_dir=str(addon.model), device="cpu")


# ---------------------------------------------------------------- wrapping

def test_text_wraps_to_the_regions_width_between_words(gm):
    addon, settings = gm
    w = addon.wording
    assert w.line_width(region_context(0)) == 40  # no region: scripts, background mode
    narrow, wide = w.line_width(region_context(250)), w.line_width(region_context(500))
    assert 25 <= narrow < wide and w.line_width(region_context(500, scale=2.0)) == narrow
    text = ("Take 3 (seed 3 · walk 0.75 wave 1.00): 4.8 s, keys in after 2.2 s; model folder not found "
            "/home/someone/a/very/long/folder/name/that/goes/on/models/default")
    lines = w.wrap(text, narrow)
    assert all(len(line) <= narrow for line in lines) and "".join(lines).replace(" ", "") == text.replace(" ", "")
    words = set(text.split())
    path_at = next(i for i, line in enumerate(lines) if line.startswith("/"))  # only a word past a line's width
    assert all(part in words for line in lines[:path_at] for part in line.split())  # is broken inside
    cut = w.fit(text, narrow, 2)
    assert len(cut) == 2 and cut[-1].endswith("…") and all(len(line) <= narrow for line in cut)

    settings.error = text
    log = draw_generate(addon, region_context(250))
    err = [e for e in log if e[0] == "label" and e[1].effective("alert")]
    assert len(err) >= 3 and all(len(e[2]) <= narrow for e in err)
    assert ops(log, "guidedmotion.show_text")[0][4].values == {"text": text}  # the whole text on hover / copy
    assert addon.operators.GUIDEDMOTION_OT_show_text.description(None, SimpleNamespace(text=text)) == text


def test_status_box_keeps_its_size_busy_or_idle(gm):
    addon, settings = gm

    def shape(log):
        """(kind, text rows before Cancel, Cancel enabled) of the generate panel."""
        i = next(n for n, e in enumerate(log) if e[0] == "operator" and e[2] == "guidedmotion.cancel")
        return i, log[i][1].effective("enabled")

    settings.status = ("Take 12 (seed 3 · walk 0.75 wave 1.00 jump 0.50 sit down 1.00): 4.8 s, keys in after "
                       "2.2 s, a status long enough to need more than two lines at this width")
    idle_at, idle_enabled = shape(draw_generate(addon))
    settings.status = ""
    empty_at, _ = shape(draw_generate(addon))
    release = threading.Event()
    addon.jobs.SLOT.start("generate", lambda progress, cancel: release.wait(10))
    try:
        settings.busy, settings.progress, settings.status = True, 0.3, "Generate: level a 5/20 (1.0 s)"
        log = draw_generate(addon)
        busy_at, busy_enabled = shape(log)
        assert [e[3] for e in log if e[0] == "progress"] == ["Generate: level a 5/20 (1.0 s)"]
    finally:
        release.set()
        addon.jobs.SLOT.job.wait(5)
        addon.jobs.SLOT.clear()
        settings.busy = False
    assert idle_at == empty_at == busy_at  # Cancel (and the Actions panel below) stay where they are
    assert busy_enabled and not idle_enabled


# ---------------------------------------------------------------- expected errors

def test_first_run_error_names_the_preferences_not_a_path(gm):
    addon, _ = gm
    from blender_ops.errors import BackendError

    exc = BackendError("model folder /opt/guidedmotion/models/default not found (no default model yet: train one "
                       "or choose a model folder; it holds config.json and *.safetensors)")
    line = addon.errors.report_failure(exc, stream=io.StringIO())
    assert "Edit › Preferences › Add-ons › GuidedMotion" in line
    assert "/opt" not in line and "train one" not in line and "Unexpected" not in line
    assert addon.errors.NO_MODEL in addon.errors.user_message(exc)


@pytest.mark.parametrize("prompt", ["🙂🙂🎉", "1234 !!! ...", "   "])
def test_a_prompt_without_words_is_refused_up_front(gm, prompt):
    addon, settings = gm
    settings.prompt = prompt
    for start in (addon.generation.start_parse, addon.generation.start_generate):
        with pytest.raises(addon.errors.UserError) as info:
            start(bpy.context)
        assert not addon.jobs.SLOT.busy  # nothing started
        stream = io.StringIO()
        line = addon.errors.report_failure(info.value, stream=stream)
        assert "Unexpected" not in line and not stream.getvalue()  # no traceback


def test_input_errors_of_the_parser_are_user_errors(gm):
    addon, _ = gm
    with backend(addon) as b:
        with pytest.raises(addon.errors.UserError, match="(?i)description is empty"):
            addon.generation.parse_prompt(b, "<b></b> <i></i>")  # markup only: core.graph.clean says so
        parsed = addon.generation.parse_prompt(b, "a person walks forward")
    assert parsed["actions"]


def test_lambda_range_is_the_backends(gm):
    addon, settings = gm
    from core.pipeline import LAMBDA_RANGE

    rna = addon.properties.GUIDEDMOTION_PG_action.bl_rna.properties["lam"]
    assert (rna.hard_min, rna.hard_max) == LAMBDA_RANGE == addon.properties.LAMBDA_RANGE
    settings.prompt = "a person walks forward then jumps"
    addon.generation.fill_actions(settings, settings.prompt, [{"verb": "walk", "text": "walks forward", "lambda": 0.5},
                                                              {"verb": "jump", "text": "jumps", "lambda": 0.5}])
    settings.actions[1].lam = 6.0
    assert settings.actions[1].lam == LAMBDA_RANGE[1]  # the field stops at the backend's maximum
    settings.actions[1]["lam"] = 6.0  # a value past it (an older file): said before the model runs
    with pytest.raises(addon.errors.UserError, match="λ of 'jumps' is 6: give 0 to 4"):
        addon.generation.start_generate(bpy.context)
    assert not addon.jobs.SLOT.busy


@pytest.mark.parametrize("seconds, message", [(0.0, "too short: give at least 1 s"),
                                              (0.5, "too short: give at least 1 s"),
                                              (60.5, "longer than a take can be: at most 60 s")])
def test_seconds_outside_the_range_are_said_not_clamped(gm, seconds, message):
    addon, settings = gm
    settings.prompt, settings.duration_unit, settings.seconds = "a person walks forward", "SECONDS", seconds
    assert settings.seconds == pytest.approx(seconds)  # kept as typed
    assert message in " ".join(labels(draw_generate(addon)))
    with pytest.raises(addon.errors.UserError, match=message):
        addon.generation.start_generate(bpy.context)
    with pytest.raises(RuntimeError, match=message):  # the operator's error report, no traceback
        bpy.ops.guidedmotion.generate_now(prompt="a person walks", seconds=max(seconds, 0.01))
    settings.seconds, settings.error = 60.0, ""  # a long take (window by window) is allowed
    assert addon.properties.model_frames(settings, bpy.context.scene) == 1200
    assert not [t for t in labels(draw_generate(addon)) if "Duration" in t]


# ---------------------------------------------------------------- the rig

def junk_rig(name="Junk"):
    """An armature whose bones name no body part."""
    from blender_ops.armature import edit_mode

    obj = bpy.data.objects.new(name, bpy.data.armatures.new(name))
    bpy.context.scene.collection.objects.link(obj)
    with edit_mode(obj):
        foo = obj.data.edit_bones.new("foo")
        foo.head, foo.tail = (0, 0, 0), (0, 0, 1)
        bar = obj.data.edit_bones.new("bar")
        bar.head, bar.tail, bar.parent = (0, 0, 1), (0, 0, 2), foo
    return obj


def test_rig_mapping_shown_and_checked_before_the_model_runs(gm):
    addon, settings = gm
    from blender_ops.armature import create_smpl_armature

    items = [i[0] for i in addon.properties._mapping_items(settings, bpy.context)]
    assert items[0] == "AUTO" and {"RIGIFY", "MIXAMO", "SMPL", "NAMES"} <= set(items)

    rig = create_smpl_armature("Body")
    settings.target = rig
    log = draw_generate(addon)
    assert any(e[0] == "prop" and e[3] == "rig_mapping" for e in log)
    assert "SMPL / SMPL-X (add-on, FBX): 22 of 22 joints, 0 bones left alone" in " ".join(labels(log))

    settings.rig_mapping = "MIXAMO"  # the wrong kind of rig: said in the panel and refused before the model
    text = " ".join(labels(draw_generate(addon)))
    assert "matches a body joint" in text or "pelvis" in text

    junk = junk_rig()
    settings.target, settings.rig_mapping, settings.prompt = junk, "AUTO", "a person walks forward"
    assert "No bone of 'Junk' matches" in " ".join(labels(draw_generate(addon)))
    from blender_ops.errors import TargetError

    with pytest.raises(TargetError, match="no bone of 'Junk' matches a body joint"):
        addon.generation.start_generate(bpy.context)
    assert not addon.jobs.SLOT.busy  # refused before any job started
    assert "Unexpected" not in addon.errors.report_failure(TargetError("x"), stream=io.StringIO())


# ---------------------------------------------------------------- history names and warnings

def test_take_label_by_seed_and_lambda(gm):
    addon, _ = gm
    assert addon.wording.take_label(3, ["walk", "wave"], [0.75, 1.0]) == "seed 3 · walk 0.75 wave 1.00"
    assert addon.wording.take_label(0, [], []) == "seed 0"


def test_warnings_for_a_cut_prompt_and_short_actions(gm):
    addon, settings = gm
    w = addon.wording
    assert w.short_actions_note(2, 100) == "" and w.short_actions_note(20, 196).startswith("20 actions in 9.8 s")
    assert w.short_actions_note(2, 40, ranges=[(0, 30), (30, 40)], verbs=["walk", "wave"]) == \
        "1 action(s) got under 1 s: wave 0.5 s; give fewer actions or a longer take"
    long_prompt = " then ".join(["a person walks forward", "waves", "jumps", "sits down"] * 12)
    with backend(addon) as b:
        parsed = addon.generation.parse_prompt(b, long_prompt)
    assert parsed["graph"]["truncated"] and len(parsed["graph"]["text"].split()) == addon.properties.MAX_WORDS
    settings.prompt = long_prompt
    addon.generation.fill_actions(settings, " ".join(long_prompt.split()), parsed["actions"], parsed["frames"],
                                  parsed["graph"])
    notes = addon.generation.prompt_notes(settings, 196)
    assert notes[0].startswith("The prompt is longer than the 75 words the model reads: it stops at '…")
    assert len(settings.actions) * 20 > 196 and "under 1 s" in notes[1]


def test_a_take_is_named_by_seed_and_lambda_and_says_its_mapping(gm):
    addon, settings = gm
    from blender_ops.armature import create_smpl_armature

    settings.target = create_smpl_armature("Body")
    settings.prompt, settings.seed = "a person walks forward then jumps", 3
    settings.duration_unit, settings.seconds = "SECONDS", 1.5  # two actions in 1.5 s: each under 1 s
    job = addon.generation.start_generate(bpy.context)
    assert addon.driver.run_to_end(bpy.context, job, timeout=300) == "DONE", settings.error
    take = settings.takes[-1]
    lams = [round(x, 2) for x in __import__("json").loads(take.lambdas)]
    assert take.label == f"seed 3 · walk {lams[0]:.2f} jump {lams[1]:.2f}"
    assert settings.status.startswith(f"Take 1 (seed 3 · walk") and "1.5 s" in settings.status
    assert "Body: SMPL / SMPL-X (add-on, FBX): 22 of 22 joints, 0 bones left alone" in settings.info.splitlines()
    assert any("under 1 s" in n for n in settings.info.splitlines())
    log: list = []
    addon.panels.GUIDEDMOTION_UL_takes.draw_item(None, None, RecordingLayout(log), None, take, None, None, None, 0)
    assert labels(log) == [f"1. {take.label}"]


def test_the_add_ons_limits_are_the_cores(gm):
    addon, _ = gm
    from core.graph.clean import MAX_WORDS
    from core.pipeline import LAMBDA_RANGE, MAX_TAKE_FRAMES

    p = addon.properties
    assert (p.MAX_TAKE_FRAMES, p.MAX_WORDS, p.LAMBDA_RANGE) == (MAX_TAKE_FRAMES, MAX_WORDS, LAMBDA_RANGE)
