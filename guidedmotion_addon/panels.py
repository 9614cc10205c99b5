"""3D Viewport > Sidebar > GuidedMotion: "Generate from text" and its sub-panels.

Each panel's draw is a plain function of (layout, context) so it can be drawn on any layout.
"""
from __future__ import annotations

import bpy

from . import library
from .jobs import SLOT
from .properties import MAX_MODEL_FRAMES, MODEL_FPS
from .wording import action_label, unseen_text


def draw_generate(layout, context):
    settings = context.scene.guidedmotion
    col = layout.column()
    col.prop(settings, "prompt", text="")
    row = col.row(align=True)
    row.prop(settings, "duration_unit", text="")
    if settings.duration_unit == "AUTO":
        frames = settings.parsed_frames if settings.parsed_prompt == settings.prompt else 0
        row.label(text=f"{frames / MODEL_FPS:.1f} s from the prompt" if frames else "Length from the prompt")
    else:
        row.prop(settings, "seconds" if settings.duration_unit == "SECONDS" else "frames", text="")
    if settings.duration_unit == "FRAMES":
        fps = context.scene.render.fps / context.scene.render.fps_base
        if settings.frames / fps * MODEL_FPS > MAX_MODEL_FRAMES:
            col.label(text=f"At most {int(MAX_MODEL_FRAMES / MODEL_FPS * fps)} frames at {fps:g} fps", icon="ERROR")
    row = col.row(align=True)
    row.prop(settings, "seed")
    row.operator("guidedmotion.random_seed", text="", icon="FILE_REFRESH")
    col.row(align=True).prop(settings, "steps_preset", expand=True)
    col.prop(settings, "target")
    sub = col.row()
    sub.active = settings.target is None
    sub.prop(settings, "create_armature")
    col.prop(settings, "foot_lock")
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

    if busy or settings.busy:
        box = col.box()
        if hasattr(box, "progress"):
            box.progress(factor=settings.progress, type="BAR", text=settings.status or "Working...")
        else:
            box.label(text=settings.status or "Working...")
        box.operator("guidedmotion.cancel", icon="CANCEL")
    elif settings.status:
        col.label(text=settings.status, icon="INFO")
    if settings.error:
        box = col.box()
        box.alert = True
        for i, line in enumerate(_wrap(settings.error, 48)):
            box.label(text=line, icon="ERROR" if i == 0 else "BLANK1")
    if settings.info:
        col.label(text=settings.info, icon="INFO")


def _wrap(text: str, width: int) -> list[str]:
    """The sidebar does not wrap labels: split long messages into lines."""
    lines, line = [], ""
    for word in text.split():
        if line and len(line) + 1 + len(word) > width:
            lines.append(line)
            line = word
        else:
            line = f"{line} {word}".strip()
    return lines + [line] if line else lines


def draw_unseen(layout, settings, index: int, item):
    """The warning for an action the model never saw, and the library's clips that match its verb."""
    col = layout.column(align=True)
    if item.clip_source != "SAMPLED":  # the user gave it a reference already
        col.label(text=f"{action_label(item)} — not in the training data: guided by your clip", icon="INFO")
        return
    col.alert = True
    for n, line in enumerate(_wrap(unseen_text(item), 44)):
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
        body.prop(item, "lam", text=f"λ (GAT {item.gat_weight:.2f})", slider=True)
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
        col.label(text=f"Seed {take.seed}, λ {take.lambdas}, {take.seconds:.1f} s")


class GUIDEDMOTION_UL_clips(bpy.types.UIList):
    def draw_item(self, _context, layout, _data, item, _icon, _active_data, _active_prop, _index):
        row = layout.row()
        row.label(text=item.name, icon="ARMATURE_DATA")
        if item.score:
            row.label(text=f"{item.score:.2f}")


class GUIDEDMOTION_UL_takes(bpy.types.UIList):
    def draw_item(self, _context, layout, _data, item, _icon, _active_data, _active_prop, _index):
        icon = "ACTION" if item.action is not None else "ERROR"
        layout.label(text=item.action.name if item.action is not None else f"{item.name} (deleted)", icon=icon)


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
