"""The panels' draw code on a recording layout (a stand-in for Blender's UI layout that logs each
call and checks every property, operator, list and icon it is given against Blender's RNA)."""
from __future__ import annotations

import threading
from types import SimpleNamespace

import pytest

bpy = pytest.importorskip("bpy")
import addon_utils  # noqa: E402

pytestmark = pytest.mark.bpy
MODULE = "guidedmotion_addon"
ICONS = set(bpy.types.UILayout.bl_rna.functions["label"].parameters["icon"].enum_items.keys())


class OperatorProps:
    def __init__(self, idname: str):
        mod, name = idname.split(".")
        rna = getattr(getattr(bpy.ops, mod), name).get_rna_type()  # KeyError: no such operator
        object.__setattr__(self, "_names", set(rna.properties.keys()))
        object.__setattr__(self, "values", {})
        object.__setattr__(self, "idname", idname)

    def __setattr__(self, key, value):
        assert key in self._names, f"{self.idname} has no property {key!r}"
        self.values[key] = value


class RecordingLayout:
    def __init__(self, log: list, parent=None):
        self.__dict__.update(log=log, parent=parent, enabled=True, active=True, alert=False)

    def __setattr__(self, key, value):  # enabled, active, alert, scale_y, ...
        self.__dict__[key] = value

    def effective(self, flag: str) -> bool:
        """enabled/active hold only when every parent agrees; alert when any parent sets it."""
        node = self
        if flag == "alert":
            while node is not None:
                if node.__dict__.get("alert"):
                    return True
                node = node.parent
            return False
        while node is not None:
            if not node.__dict__.get(flag, True):
                return False
            node = node.parent
        return True

    def _child(self, **_kw):
        return RecordingLayout(self.log, self)

    row = column = box = split = grid_flow = column_flow = _child

    def _icon(self, kw):
        assert kw.get("icon", "NONE") in ICONS, f"unknown icon {kw.get('icon')}"

    def prop(self, data, prop, **kw):
        assert prop in data.bl_rna.properties, f"{data.bl_rna.identifier} has no property {prop!r}"
        self._icon(kw)
        self.log.append(("prop", self, data, prop, kw))

    def operator(self, idname, **kw):
        self._icon(kw)
        props = OperatorProps(idname)
        self.log.append(("operator", self, idname, kw, props))
        return props

    def label(self, text="", **kw):
        self._icon(kw)
        self.log.append(("label", self, text, kw))

    def progress(self, factor=0.0, type="BAR", text=""):
        self.log.append(("progress", self, factor, text))

    def template_list(self, listtype, list_id, data, propname, active_data, active_propname, **kw):
        assert getattr(bpy.types, listtype).is_registered
        assert propname in data.bl_rna.properties and active_propname in active_data.bl_rna.properties
        self.log.append(("template_list", self, listtype, propname))

    def separator(self, **_kw):
        pass


def draw(panel_name: str):
    mod = __import__(MODULE)
    log: list = []
    panel = getattr(mod.panels, panel_name)
    panel.draw(SimpleNamespace(layout=RecordingLayout(log)), bpy.context)
    return log


def ops(log, idname):
    return [e for e in log if e[0] == "operator" and e[2] == idname]


def labels(log):
    return [e[2] for e in log if e[0] == "label"]


@pytest.fixture()
def addon():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    mod = addon_utils.enable(MODULE, default_set=True, handle_error=lambda e: (_ for _ in ()).throw(e))
    yield mod
    addon_utils.disable(MODULE, default_set=True)


def test_generate_panel_fresh(addon):
    log = draw("GUIDEDMOTION_PT_generate")
    props = [e[3] for e in log if e[0] == "prop"]
    assert props[:2] == ["prompt", "duration_unit"] and "seconds" not in props and "frames" not in props
    assert "Length from the prompt" in labels(log)   # Auto: the model's length for the prompt
    settings = bpy.context.scene.guidedmotion
    assert settings.duration_unit == "AUTO" and addon.properties.model_frames(settings, bpy.context.scene) is None
    settings.duration_unit = "SECONDS"
    assert [e[3] for e in draw("GUIDEDMOTION_PT_generate") if e[0] == "prop"][:3] == ["prompt", "duration_unit", "seconds"]
    assert addon.properties.model_frames(settings, bpy.context.scene) == 120   # 6 s at 20 fps
    settings.duration_unit = "AUTO"
    settings.prompt = "a person walks forward then jumps"
    addon.generation.fill_actions(settings, settings.prompt, [{"verb": "walk", "text": "walks", "weight": 0.5}], 106)
    assert "5.3 s from the prompt" in labels(draw("GUIDEDMOTION_PT_generate"))
    settings.prompt = "a person bows"   # another prompt than the parsed one: no length shown
    assert "Length from the prompt" in labels(draw("GUIDEDMOTION_PT_generate"))
    assert {"seed", "steps_preset", "target", "create_armature"} <= set(props)
    assert len(ops(log, "guidedmotion.parse")) == 1 and len(ops(log, "guidedmotion.random_seed")) == 1
    gen, regen = ops(log, "guidedmotion.generate")
    assert gen[4].values == {"regenerate": False} and regen[4].values == {"regenerate": True}
    assert gen[1].effective("enabled") and not regen[1].effective("enabled")  # nothing to regenerate yet
    cancel, = ops(log, "guidedmotion.cancel")  # in its place while idle too, greyed: nothing moves
    assert not cancel[1].effective("enabled")


def test_duration_in_frames_warns_past_the_take_limit(addon):
    settings = bpy.context.scene.guidedmotion
    bpy.context.scene.render.fps, bpy.context.scene.render.fps_base = 24, 1.0
    settings.duration_unit, settings.frames = "FRAMES", 1500  # 62.5 s > 60 s
    log = draw("GUIDEDMOTION_PT_generate")
    assert "frames" in [e[3] for e in log if e[0] == "prop"]
    assert "1500 frames at 24 fps is 62.5 s: give 24 to 1440 frames (1 to 60 s)" in " ".join(labels(log))
    with pytest.raises(addon.errors.UserError, match="longer than a take can be: at most 60 s"):
        addon.properties.model_frames(settings, bpy.context.scene)
    settings.frames = 300  # 12.5 s: made window by window
    assert addon.properties.model_frames(settings, bpy.context.scene) == 250


def test_actions_panel_one_slider_per_action(addon):
    settings = bpy.context.scene.guidedmotion
    assert labels(draw("GUIDEDMOTION_PT_actions")) == ["Parse the prompt to see its actions"]
    settings.prompt = "a person walks forward then jumps"
    addon.generation.fill_actions(settings, "a person walks forward then jumps", [
        {"verb": "walk", "text": "walks forward", "local_description": "a person walks forward", "weight": 0.62},
        {"verb": "jump", "text": "jumps", "local_description": "a person jumps", "weight": 0.38},
    ])
    log = draw("GUIDEDMOTION_PT_actions")
    sliders = [e for e in log if e[0] == "prop" and e[3] == "lam"]
    assert [round(e[2].lam, 4) for e in sliders] == [0.62, 0.38]
    assert [e[4]["text"] for e in sliders] == ["λ (default 0.62)", "λ (default 0.38)"]
    assert all(e[4].get("slider") for e in sliders)
    assert [e[3] for e in log if e[0] == "prop" and e[3] == "enabled"] == ["enabled", "enabled"]
    assert [e[4].values["index"] for e in ops(log, "guidedmotion.resample_action")] == [0, 1]
    assert "walks forward" in labels(log) and "jumps" in labels(log)

    settings.actions[1].enabled = False  # a switched-off action greys its slider
    settings.actions[0].clip_source = "BVH"
    log = draw("GUIDEDMOTION_PT_actions")
    sliders = [e for e in log if e[0] == "prop" and e[3] == "lam"]
    assert sliders[0][1].effective("active") and not sliders[1][1].effective("active")
    assert any(e[0] == "prop" and e[3] == "clip_path" for e in log)
    assert len(ops(log, "guidedmotion.resample_action")) == 1

    settings.prompt = "a person sits down"  # a stale list says so
    assert "The prompt changed: parse again" in labels(draw("GUIDEDMOTION_PT_actions"))


def test_error_and_progress_are_shown(addon):
    settings = bpy.context.scene.guidedmotion
    settings.error = ("No armature to animate: pick one in Armature, make one active, "
                      "or tick 'Create SMPL-22 Armature'")
    log = draw("GUIDEDMOTION_PT_generate")
    lines = [e for e in log if e[0] == "label" and e[1].effective("alert")]
    assert " ".join(e[2] for e in lines) == settings.error
    assert lines[0][3]["icon"] == "ERROR" and all(len(e[2]) <= 40 for e in lines)  # no region here: 40 columns
    copy, = ops(log, "guidedmotion.show_text")  # the whole message on the clipboard and in the tooltip
    assert copy[4].values == {"text": settings.error}

    release = threading.Event()
    addon.jobs.SLOT.start("generate", lambda progress, cancel: release.wait(10))
    try:
        settings.progress, settings.status, settings.busy = 0.25, "Generate: level a 5/20 (1.0 s)", True
        log = draw("GUIDEDMOTION_PT_generate")
        assert [e[2:] for e in log if e[0] == "progress"] == [(0.25, "Generate: level a 5/20 (1.0 s)")]
        assert len(ops(log, "guidedmotion.cancel")) == 1
        assert not ops(log, "guidedmotion.parse")[0][1].effective("enabled")  # one job at a time
    finally:
        release.set()
        addon.jobs.SLOT.job.wait(5)
        addon.jobs.SLOT.clear()


def test_library_and_history_panels(addon):
    log = draw("GUIDEDMOTION_PT_library")
    assert ("template_list", "GUIDEDMOTION_UL_clips", "clips") in [(e[0], e[2], e[3]) for e in log if e[0] == "template_list"]
    assert {"guidedmotion.library_scan", "guidedmotion.library_search", "guidedmotion.library_search_meaning",
            "guidedmotion.library_preview", "guidedmotion.library_assign"} <= {e[2] for e in log if e[0] == "operator"}
    log = draw("GUIDEDMOTION_PT_history")
    assert [e[2] for e in log if e[0] == "template_list"] == ["GUIDEDMOTION_UL_takes"]
    use, = ops(log, "guidedmotion.take_assign")
    assert not use[1].effective("enabled")


def test_preferences_draw(addon):
    prefs = bpy.context.preferences.addons[MODULE].preferences
    prefs.check_report, prefs.check_ok = "python: 3.11.9\ntorch: missing", False
    log: list = []
    addon.preferences.draw_preferences(prefs, RecordingLayout(log))
    assert [e[3] for e in log if e[0] == "prop"] == ["runtime_python", "torch_build", "index_url",  # Set up runtime
                                                     "use_torch_index", "backend", "worker_python", "device",
                                                     "model_dir"]
    assert len(ops(log, "guidedmotion.check_backend")) == 1 and len(ops(log, "guidedmotion.install_runtime")) == 1
    assert labels(log)[-2:] == ["python: 3.11.9", "torch: missing"]


def test_an_action_the_model_never_saw_is_marked_and_offered_library_clips(addon, tmp_path):
    settings = bpy.context.scene.guidedmotion
    settings.prompt = "a person jumps twice then waves"
    addon.generation.fill_actions(settings, settings.prompt, [
        {"verb": "jump", "text": "jumps twice", "local_description": "a person jumps twice", "weight": 0.5,
         "known": False},
        {"verb": "wave", "text": "waves", "local_description": "a person waves", "weight": 0.5, "known": True},
    ])
    assert [a.known for a in settings.actions] == ["NO", "YES"]
    warning = "jumps twice — not in the training data: give it a reference clip"
    log = draw("GUIDEDMOTION_PT_actions")
    alerts = [e for e in log if e[0] == "label" and e[1].effective("alert")]
    assert " ".join(e[2] for e in alerts) == warning and alerts[0][3]["icon"] == "ERROR"
    assert "Pick a clip folder in Local Action Library, or a BVH file" in labels(log)  # no library yet

    for name in ["dataset-1_jump_happy_001", "dataset-1_jump_tired_002", "dataset-2_walk_normal_001"]:
        (tmp_path / f"{name}.bvh").write_text("HIERARCHY\n")
    settings.library_dir = str(tmp_path)
    scan, = ops(draw("GUIDEDMOTION_PT_actions"), "guidedmotion.library_scan")  # not scanned while drawing
    assert bpy.ops.guidedmotion.library_scan() == {"FINISHED"}
    offers = ops(draw("GUIDEDMOTION_PT_actions"), "guidedmotion.use_library_clip")
    assert [e[3]["text"] for e in offers] == ["dataset-1_jump_happy_001", "dataset-1_jump_tired_002"]
    assert all(e[4].values["index"] == 0 for e in offers)  # only the unseen action gets offers

    assert bpy.ops.guidedmotion.use_library_clip(index=0, path=offers[1][4].values["path"]) == {"FINISHED"}
    item = settings.actions[0]
    assert item.clip_source == "BVH" and item.clip_path.endswith("dataset-1_jump_tired_002.bvh")
    log = draw("GUIDEDMOTION_PT_actions")  # with a reference: a note, no alert, no offers
    assert "jumps twice — not in the training data: guided by your clip" in labels(log)
    assert not [e for e in log if e[0] == "label" and e[1].effective("alert")]
    assert not ops(log, "guidedmotion.use_library_clip")
    with pytest.raises(RuntimeError, match="Clip file not found"):
        bpy.ops.guidedmotion.use_library_clip(index=0, path=str(tmp_path / "gone.bvh"))

    addon.generation.fill_actions(settings, settings.prompt, [  # a model folder without a vocabulary
        {"verb": "jump", "text": "jumps twice", "local_description": "a person jumps twice", "weight": 0.5}])
    assert settings.actions[0].known == "UNKNOWN"
    assert "not in the training data" not in " ".join(labels(draw("GUIDEDMOTION_PT_actions")))


def test_an_unexpected_failure_shows_one_line_and_prints_the_traceback(addon, capsys):
    settings = bpy.context.scene.guidedmotion

    def broken_backend(progress, cancel):
        raise KeyError("joints")

    job = addon.jobs.SLOT.start("parse", broken_backend, {"prompt": "a person waves"})
    job.wait(5)
    assert addon.generation.finish_parse(bpy.context, job) == "FAILED"
    assert settings.error == "Unexpected KeyError: 'joints' (traceback printed to the system console)"
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and "broken_backend" in err and "KeyError: 'joints'" in err
    log = draw("GUIDEDMOTION_PT_generate")
    assert " ".join(e[2] for e in log if e[0] == "label" and e[1].effective("alert")) == settings.error


def test_the_log_reaches_the_console_and_the_operator_reports(addon, capsys):
    import logging

    addon.log.PANEL.drain()
    logging.getLogger("blender_ops.worker_client").info("worker ready\nsecond line")
    logging.getLogger("core.pipeline").warning("λ clipped")
    logging.getLogger("core.models").debug("not shown")
    addon.errors.report_failure(KeyError("joints"))  # its traceback: console only
    assert addon.log.PANEL.drain() == [("INFO", "worker ready"), ("WARNING", "λ clipped")]
    err = capsys.readouterr().err
    assert "worker ready\nsecond line\n" in err and "λ clipped" in err and "not shown" not in err
    assert "GuidedMotion: Unexpected KeyError" in err
    addon_utils.disable(MODULE, default_set=True)
    try:  # unregistered: nothing of the add-on's is left on the loggers
        # the add-on's own handlers, by class: a command line run earlier in this process keeps its
        # console handler (core.log's, of the same name), which the add-on never installs or removes
        assert not any(h is addon.log.PANEL or isinstance(h, addon.log.ConsoleHandler)
                       for n in addon.log.PACKAGES for h in logging.getLogger(n).handlers)
    finally:
        addon_utils.enable(MODULE, default_set=True)
