"""3D Viewport > Sidebar > GuidedMotion: "Generate from text" and its sub-panels.

Each panel's draw is a plain function of (layout, context) so it can be drawn on any layout.
"""
from __future__ import annotations

import math

import bpy

from . import library
from .jobs import SLOT
from .properties import MAX_TAKE_FRAMES, MIN_TAKE_FRAMES, MODEL_FPS, duration_problem, mapping_key, scene_seconds
from .wording import action_label, fit, line_width, unseen_text, wrap


def draw_runtime(layout, context, prefs=None):
    """Set up runtime: in the preferences always (`prefs` given: with its settings and what is installed),
    in the panel only while the model has no runtime to run on, a measured download waits for Install,
    or an install runs (its progress is the status box's)."""
    from . import setup_runtime
    from .session import addon_prefs, runtime_python

    busy = SLOT.busy and SLOT.kind == "runtime"
    est = setup_runtime.SETUP.estimate
    # the preferences are Blender's, not the region's: bpy.context's
    if prefs is None and not (busy or est is not None or setup_runtime.needs_setup(addon_prefs(bpy.context))):
        return
    width = line_width(context, fallback=60 if prefs is not None else 40)
    col = layout.box().column(align=True)
    if prefs is not None:
        text, ready = setup_runtime.runtime_line(prefs)
        draw_message(col, text, width, icon="CHECKMARK" if ready else "INFO")
        col.prop(prefs, "runtime_python")
        col.prop(prefs, "torch_build")
        col.prop(prefs, "index_url")
        col.prop(prefs, "use_torch_index")
    else:
        who = "the Runtime Python" if runtime_python(addon_prefs(bpy.context)) else "Blender's own Python"
        draw_message(col, f"The model needs its runtime: torch and the text models for {who}, installed into "
                          "GuidedMotion's user folder; the download size is shown first", width)
    if busy:
        if prefs is not None:  # in the panel the status box below shows it
            text = fit(context.scene.guidedmotion.status or "Working...", width - 2, 1)[0]
            if hasattr(col, "progress"):
                col.progress(factor=context.scene.guidedmotion.progress, type="BAR", text=text)
            else:
                col.label(text=text, icon="TIME")
            col.operator("guidedmotion.cancel", icon="CANCEL")
    elif est is not None:
        draw_message(col, f"To download: {est.text()}", width, icon="IMPORT")
        col.operator("guidedmotion.install_runtime", text="Install", icon="IMPORT").confirm = True
    else:
        row = col.row()
        row.enabled = not SLOT.busy
        row.operator("guidedmotion.install_runtime", icon="IMPORT")
    if prefs is not None and setup_runtime.SETUP.error and not busy:
        draw_message(col, setup_runtime.SETUP.error, width, icon="ERROR", alert=True, copy=True)


def draw_generate(layout, context):
    settings = context.scene.guidedmotion
    width = line_width(context)
    col = layout.column()
    draw_runtime(col, context)
    col.prop(settings, "prompt", text="")
    row = col.row(align=True)
    row.prop(settings, "duration_unit", text="")
    if settings.duration_unit == "AUTO":
        frames = settings.parsed_frames if settings.parsed_prompt == settings.prompt else 0
        row.label(text=f"{frames / MODEL_FPS:.1f} s from the prompt" if frames else "Length from the prompt")
    else:
        row.prop(settings, "seconds" if settings.duration_unit == "SECONDS" else "frames", text="")
    problem = _duration_problem(settings, context.scene)
    if problem:  # said, not clamped: the field keeps what was typed
        draw_message(col, problem, width, icon="ERROR", alert=True)
    row = col.row(align=True)
    row.prop(settings, "seed")
    row.operator("guidedmotion.random_seed", text="", icon="FILE_REFRESH")
    col.row(align=True).prop(settings, "steps_preset", expand=True)
    col.prop(settings, "target")
    sub = col.row()
    sub.active = settings.target is None
    sub.prop(settings, "create_armature")
    draw_rig(col, context, width)
    col.prop(settings, "foot_lock")
    row = col.row(align=True)
    row.prop(settings, "loop", toggle=True)
    row.prop(settings, "in_place", toggle=True)
    row = col.row(align=True)  # what a take may change in the scene besides the armature's Action
    row.prop(settings, "add_markers", toggle=True)
    row.prop(settings, "set_frame_range", toggle=True)
    col.prop(settings, "placement")

    busy = SLOT.busy
    row = col.row(align=True)
    row.enabled = not busy
    row.operator("guidedmotion.parse", icon="OUTLINER_DATA_GP_LAYER")
    row = col.row(align=True)
    row.scale_y = 1.4
    row.enabled = not busy
    row.operator("guidedmotion.generate", text="Generate", icon="PLAY").regenerate = False
    regen = row.row(align=True)
    regen.enabled = len(settings.takes) > 0
    regen.operator("guidedmotion.generate", text="Regenerate", icon="FILE_REFRESH").regenerate = True
    row = col.row(align=True)
    row.enabled = not busy
    row.operator("guidedmotion.continue_take", text="Continue from Playhead", icon="NEXT_KEYFRAME")
    draw_status(col, settings, busy or settings.busy, width)
    if settings.error:
        box = col.box()
        box.alert = True
        draw_message(box, settings.error, width - 2, icon="ERROR", copy=True)
    for note in settings.info.splitlines():
        draw_message(col, note, width, icon="INFO")


STATUS_LINES = 2  # the status box's text rows, busy or idle: the rows under it never move


def draw_status(layout, settings, busy: bool, width: int):
    """The same box busy or idle: a progress bar or the status (at most STATUS_LINES lines, the
    full text in the tooltip when cut), then Cancel, enabled only while something runs."""
    box = layout.box()
    col = box.column(align=True)
    if busy:
        text = fit(settings.status or "Working...", width - 2, 1)[0]
        if hasattr(col, "progress"):
            col.progress(factor=settings.progress, type="BAR", text=text)
        else:
            col.label(text=text, icon="TIME")
        lines = ["Esc or Cancel stops it; the scene changes only at the end"]
    else:
        lines = fit(settings.status, width - 2, STATUS_LINES) if settings.status else ["Ready"]
        if wrap(settings.status, width - 2)[STATUS_LINES:]:  # cut: the whole text on hover
            op = col.operator("guidedmotion.show_text", text=lines[0], icon="INFO", emboss=False)
            op.text = settings.status
            lines = lines[1:]
        else:
            col.label(text=lines[0], icon="INFO")
            lines = lines[1:]
    for n in range(STATUS_LINES - 1):
        col.label(text=wrap(lines[n], width - 2)[0] if n < len(lines) else "", icon="BLANK1")
    row = box.row()
    row.enabled = busy
    row.operator("guidedmotion.cancel", icon="CANCEL")


def draw_message(layout, text: str, width: int, icon: str = "INFO", alert: bool = False, copy: bool = False):
    """`text` wrapped to the sidebar's width, the icon on its first line; `copy`: a button that puts
    the whole text on the clipboard (its tooltip shows it too)."""
    col = layout.column(align=True)
    col.alert = alert
    for i, line in enumerate(wrap(text, max(width - 4, 12))):
        col.label(text=line, icon=icon if i == 0 else "BLANK1")
    if copy:
        op = col.operator("guidedmotion.show_text", text="Copy Message", icon="COPYDOWN", emboss=False)
        op.text = text


def _duration_problem(settings, scene) -> str:
    seconds = scene_seconds(settings, scene)
    if seconds is None:
        return ""
    problem = duration_problem(seconds)
    if problem and settings.duration_unit == "FRAMES":
        fps = scene.render.fps / scene.render.fps_base
        return (f"{settings.frames} frames at {fps:g} fps is {seconds:.1f} s: give "
                f"{int(math.ceil(MIN_TAKE_FRAMES / MODEL_FPS * fps))} to "
                f"{int(MAX_TAKE_FRAMES / MODEL_FPS * fps)} frames (1 to {MAX_TAKE_FRAMES / MODEL_FPS:g} s)")
    return problem


def panel_armature(context):
    """The armature a take would go on (the picked one, else the active one), or None."""
    settings = context.scene.guidedmotion
    if settings.target is not None:
        return settings.target
    view_layer = getattr(context, "view_layer", None)
    active = view_layer.objects.active if view_layer is not None else None
    return active if active is not None and active.type == "ARMATURE" else None


_RIG_LINES: dict = {}  # (armature, its bones, mapping) -> (ok, line): worked out once, not on every redraw


def rig_line(obj, mapping: str) -> tuple[bool, str]:
    """(the mapping works, one line: 'Rigify metarig: 22 of 22 joints, 136 bones left alone' or what
    is wrong) for an armature under a Bone Mapping, from its bone names and tree (no scene update)."""
    bones = obj.data.bones
    names = tuple(b.name for b in bones)
    key = (obj.name, names, tuple(b.parent.name if b.parent else "" for b in bones), mapping)
    if key not in _RIG_LINES:
        _RIG_LINES[key] = _rig_line(obj.name, list(names), [names.index(p) if p else -1 for p in key[2]], mapping)
        while len(_RIG_LINES) > 32:
            _RIG_LINES.pop(next(iter(_RIG_LINES)))
    return _RIG_LINES[key]


def _rig_line(name: str, names: list[str], parents: list[int], mapping: str) -> tuple[bool, str]:
    try:
        from blender_ops.rig_presets import mapping_summary, resolve_mapping
    except Exception as exc:  # the core is not importable: Generate says what is missing
        return False, f"Bone mapping unknown ({type(exc).__name__}: {exc})"
    if not names:
        return False, f"'{name}' has no bones: pick a character rig"
    try:
        joint_to_bone, preset = resolve_mapping(names, mapping, parents)
    except ValueError as exc:
        return False, str(exc)
    if not joint_to_bone:
        return False, (f"No bone of '{name}' matches a body joint: pick its kind of rig in Bone Mapping, "
                       "or rename its bones")
    if "pelvis" not in joint_to_bone:
        return False, f"No bone of '{name}' matches the pelvis/hips: pick its kind of rig in Bone Mapping"
    return True, mapping_summary(names, joint_to_bone, preset)


def draw_rig(layout, context, width: int):
    """The Bone Mapping choice and what it gives on the armature, before anything runs."""
    settings = context.scene.guidedmotion
    obj = panel_armature(context)
    row = layout.row()
    row.active = obj is not None
    row.prop(settings, "rig_mapping", text="Bones")
    if obj is None:
        return
    ok, line = rig_line(obj, mapping_key(settings))
    draw_message(layout, line, width, icon="ARMATURE_DATA" if ok else "ERROR", alert=not ok)


def draw_unseen(layout, settings, index: int, item):
    """The warning for an action the model never saw, and the library's clips that match its verb."""
    col = layout.column(align=True)
    if item.clip_source != "SAMPLED":  # the user gave it a reference already
        col.label(text=f"{action_label(item)} — not in the training data: guided by your clip", icon="INFO")
        return
    col.alert = True
    for n, line in enumerate(wrap(unseen_text(item), line_width(bpy.context, 30))):
        col.label(text=line, icon="ERROR" if n == 0 else "BLANK1")
    offers = layout.column(align=True)
    matches = library.clips_for_verb(settings, item.verb or item.text)
    if matches is None:
        if settings.library_dir:
            offers.operator("guidedmotion.library_scan", text="Scan the library for clips", icon="VIEWZOOM")
        else:
            offers.label(text="Pick a clip folder in Local Action Library, or a BVH file", icon="BLANK1")
    elif not matches:
        offers.label(text=f"No library clip matches '{item.verb or item.text}'", icon="BLANK1")
    else:
        for clip in matches:
            op = offers.operator("guidedmotion.use_library_clip", text=clip.name, icon="ARMATURE_DATA")
            op.index, op.path = index, clip.path


def draw_actions(layout, context):
    settings = context.scene.guidedmotion
    if not len(settings.actions):
        layout.label(text="Parse the prompt to see its actions", icon="INFO")
        return
    if settings.parsed_prompt != " ".join(settings.prompt.split()):
        layout.label(text="The prompt changed: parse again", icon="ERROR")
    take = settings.takes[settings.active_take] if 0 <= settings.active_take < len(settings.takes) else None
    can_redo = take is not None and take.prompt == settings.parsed_prompt
    for i, item in enumerate(settings.actions):
        box = layout.box()
        head = box.row(align=True)
        head.prop(item, "enabled", text="")
        icon = "RADIOBUT_ON" if i == settings.active_action else "RADIOBUT_OFF"
        head.operator("guidedmotion.select_action", text="", icon=icon, emboss=False).index = i
        head.label(text=action_label(item))
        if item.known == "NO":
            draw_unseen(box, settings, i, item)
        body = box.column(align=True)
        body.active = item.enabled
        body.prop(item, "lam", text=f"λ (default {item.gat_weight:.2f})", slider=True)
        row = body.row(align=True)
        row.prop(item, "clip_source", text="")
        if item.clip_source == "SAMPLED":
            row.prop(item, "variant", text="Variant")
            row.operator("guidedmotion.resample_action", text="", icon="FILE_REFRESH").index = i
        elif item.clip_source == "BVH":
            body.prop(item, "clip_path", text="")
        else:
            body.prop(item, "clip_action", text="")
            body.prop(item, "clip_armature", text="On")
        redo = body.row(align=True)
        redo.enabled = can_redo and not SLOT.busy
        redo.operator("guidedmotion.redo_action", text="Redo", icon="RECOVER_LAST").index = i


def draw_library(layout, context):
    settings = context.scene.guidedmotion
    col = layout.column()
    row = col.row(align=True)
    row.prop(settings, "library_dir", text="")
    row.operator("guidedmotion.library_scan", text="", icon="FILE_REFRESH")
    row = col.row(align=True)
    row.prop(settings, "library_query", text="", icon="VIEWZOOM")
    row.operator("guidedmotion.library_search", text="", icon="SORTALPHA")
    sub = row.row(align=True)
    sub.enabled = not SLOT.busy
    sub.operator("guidedmotion.library_search_meaning", text="", icon="LIGHT")
    col.template_list("GUIDEDMOTION_UL_clips", "", settings, "clips", settings, "active_clip", rows=4)
    row = col.row(align=True)
    row.operator("guidedmotion.library_preview", icon="PLAY").remove = False
    row.operator("guidedmotion.library_preview", text="", icon="X").remove = True
    row = col.row()
    row.enabled = len(settings.actions) > 0 and len(settings.clips) > 0
    label = "Use for Action"
    if 0 <= settings.active_action < len(settings.actions):
        label = f"Use for '{action_label(settings.actions[settings.active_action])}'"
    row.operator("guidedmotion.library_assign", text=label, icon="LINKED")


def draw_history(layout, context):
    settings = context.scene.guidedmotion
    col = layout.column()
    col.template_list("GUIDEDMOTION_UL_takes", "", settings, "takes", settings, "active_take", rows=3)
    row = col.row(align=True)
    row.enabled = len(settings.takes) > 0
    row.operator("guidedmotion.take_assign", text="Use", icon="ACTION").index = -1
    row.operator("guidedmotion.take_delete", text="Delete", icon="TRASH").index = -1
    if 0 <= settings.active_take < len(settings.takes):
        take = settings.takes[settings.active_take]
        width = line_width(context)
        draw_message(col, take.prompt, width, icon="TEXT")
        draw_message(col, f"{take.label or take.name}, {take.n_frames / MODEL_FPS:.1f} s; Action "
                          f"'{take.action.name if take.action else '(deleted)'}'", width, icon="BLANK1")


class GUIDEDMOTION_UL_clips(bpy.types.UIList):
    def draw_item(self, _context, layout, _data, item, _icon, _active_data, _active_prop, _index):
        row = layout.row()
        row.label(text=item.name, icon="ARMATURE_DATA")
        if item.score:
            row.label(text=f"{item.score:.2f}")


class GUIDEDMOTION_UL_takes(bpy.types.UIList):
    def draw_item(self, _context, layout, _data, item, _icon, _active_data, _active_prop, _index):
        icon = "ACTION" if item.action is not None else "ERROR"
        text = item.label or item.name  # seed and λ tell a prompt's takes apart; older takes: the Action's name
        layout.label(text=f"{item.number}. {text}" + ("" if item.action is not None else " (deleted)"), icon=icon)


class _SidebarPanel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "GuidedMotion"


class GUIDEDMOTION_PT_generate(_SidebarPanel, bpy.types.Panel):
    bl_label = "Generate from text"

    def draw(self, context):
        draw_generate(self.layout, context)


class GUIDEDMOTION_PT_actions(_SidebarPanel, bpy.types.Panel):
    bl_label = "Actions"
    bl_parent_id = "GUIDEDMOTION_PT_generate"

    def draw(self, context):
        draw_actions(self.layout, context)


class GUIDEDMOTION_PT_library(_SidebarPanel, bpy.types.Panel):
    bl_label = "Local Action Library"
    bl_parent_id = "GUIDEDMOTION_PT_generate"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        draw_library(self.layout, context)


class GUIDEDMOTION_PT_history(_SidebarPanel, bpy.types.Panel):
    bl_label = "History"
    bl_parent_id = "GUIDEDMOTION_PT_generate"

    def draw(self, context):
        draw_history(self.layout, context)


CLASSES = (GUIDEDMOTION_UL_clips, GUIDEDMOTION_UL_takes, GUIDEDMOTION_PT_generate,
           GUIDEDMOTION_PT_actions, GUIDEDMOTION_PT_library, GUIDEDMOTION_PT_history)
