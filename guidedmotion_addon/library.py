"""The local action library in the UI (paper §3.1: local actions taken from a repository of clips):
scan a folder of BVH files, search it by text, preview a clip, use it as an action's reference."""
from __future__ import annotations

import os

import bpy
from bpy.props import BoolProperty, IntProperty, StringProperty

from . import library_index
from .errors import UserError, report_failure

PREVIEW_TAG = "guidedmotion_preview"
_INDEX: dict[str, list[library_index.Clip]] = {}  # folder -> clips, so a search does not rescan
_MATCHES: dict[tuple[str, str], tuple[int, list[library_index.Clip]]] = {}  # (folder, verb) -> (id of index, clips)
MAX_OFFERS = 3


def library_folder(settings) -> str:
    return bpy.path.abspath(settings.library_dir).rstrip("/\\") if settings.library_dir else ""


def index_for(settings, rescan: bool = False) -> list[library_index.Clip]:
    folder = library_folder(settings)
    if rescan or folder not in _INDEX:
        try:
            _INDEX[folder] = library_index.scan(folder)
        except (FileNotFoundError, ValueError) as exc:
            raise UserError(str(exc)) from None
    return _INDEX[folder]


def clips_for_verb(settings, verb: str, limit: int = MAX_OFFERS) -> list[library_index.Clip] | None:
    """The library's clips whose names/labels match `verb`, best first; None while the folder is
    not scanned (the panel calls this on every redraw, so it never scans: the Scan button does)."""
    folder = library_folder(settings)
    clips = _INDEX.get(folder) if folder else None
    if clips is None:
        return None
    key = (folder, verb)
    cached = _MATCHES.get(key)
    if cached is None or cached[0] != id(clips):
        cached = (id(clips), [c for c, _score in library_index.rank(verb, clips)])
        _MATCHES[key] = cached
    return cached[1][:limit]


def show_clips(settings, ranked):
    settings.clips.clear()
    for clip, score in ranked:
        item = settings.clips.add()
        item.name, item.path, item.labels, item.score = clip.name, clip.path, clip.labels, score
    settings.active_clip = 0


def search_by_name(settings) -> int:
    clips = index_for(settings)
    query = settings.library_query.strip()
    ranked = library_index.rank(query, clips) if query else [(c, 0.0) for c in clips]
    show_clips(settings, ranked)
    return len(ranked)


def semantic_search_job(context):
    """A job ranking the clips by the text encoder's similarity to the query (through the backend)."""
    from .generation import backend_config
    from .jobs import SLOT
    from .session import SESSION

    settings = context.scene.guidedmotion
    query = settings.library_query.strip()
    if not query:
        raise UserError("Type what to search for, e.g. 'bow politely' or 'walk happily'")
    clips = index_for(settings)
    config = backend_config(context)

    def work(progress, cancel):
        backend = SESSION.get(config)
        encode = getattr(backend, "encode_sentences", None)
        if encode is None:
            return None  # this backend has no text encoder entry: fall back to names
        progress("encode", 0, 1)
        vectors = encode([query] + [c.sentence for c in clips])
        import numpy as np

        v = np.asarray(vectors, dtype=np.float32)
        v /= np.linalg.norm(v, axis=1, keepdims=True) + 1e-8
        return (v[1:] @ v[0]).tolist()

    return SLOT.start("search", work, {"query": query, "folder": library_folder(settings)})


def finish_search(context, job):
    from .jobs import DONE, SLOT

    settings = context.scene.guidedmotion
    ctx, state = SLOT.context, job.state
    SLOT.clear()
    settings.busy, settings.progress = False, 0.0
    if state != DONE:
        if job.error is not None:
            settings.error = report_failure(job.error, job.traceback)
        return state
    clips = _INDEX.get(ctx["folder"], [])
    if job.result is None:
        settings.status = "The backend has no text encoder search: matched clip names instead"
        ranked = library_index.rank(ctx["query"], clips)
    else:
        ranked = library_index.rank(ctx["query"], clips, similarity=job.result)[:200]
        settings.status = f"{len(ranked)} clip(s) by meaning"
    show_clips(settings, ranked)
    return state


class GUIDEDMOTION_OT_library_scan(bpy.types.Operator):
    """List the BVH clips of the library folder"""

    bl_idname = "guidedmotion.library_scan"
    bl_label = "Scan Library"

    def execute(self, context):
        settings = context.scene.guidedmotion
        try:
            index_for(settings, rescan=True)
            n = search_by_name(settings)
        except UserError as exc:
            settings.error = str(exc)
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        settings.error = ""
        self.report({"INFO"}, f"{n} clip(s)")
        return {"FINISHED"}


class GUIDEDMOTION_OT_library_search(bpy.types.Operator):
    """Find clips whose names, labels or captions match the search words"""

    bl_idname = "guidedmotion.library_search"
    bl_label = "Search Library"

    def execute(self, context):
        settings = context.scene.guidedmotion
        try:
            n = search_by_name(settings)
        except UserError as exc:
            settings.error = str(exc)
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        settings.error = ""
        settings.status = f"{n} clip(s) match '{settings.library_query.strip()}'"
        return {"FINISHED"}


def _active_clip(settings):
    if not 0 <= settings.active_clip < len(settings.clips):
        raise UserError("No clip selected: scan the library folder and pick a clip")
    return settings.clips[settings.active_clip]


class GUIDEDMOTION_OT_library_assign(bpy.types.Operator):
    """Use the selected clip as the selected action's local action"""

    bl_idname = "guidedmotion.library_assign"
    bl_label = "Use Clip for Action"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        settings = context.scene.guidedmotion
        try:
            clip = _active_clip(settings)
            if not 0 <= settings.active_action < len(settings.actions):
                raise UserError("No action selected: parse the prompt and pick the action the clip stands for")
        except UserError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        item = settings.actions[settings.active_action]
        item.clip_source, item.clip_path = "BVH", clip.path
        self.report({"INFO"}, f"'{item.text}' now follows {clip.name}")
        return {"FINISHED"}


class GUIDEDMOTION_OT_use_library_clip(bpy.types.Operator):
    """Use this library clip as the action's local action (a reference for what the model never saw)"""

    bl_idname = "guidedmotion.use_library_clip"
    bl_label = "Use Library Clip"
    bl_options = {"REGISTER", "UNDO", "INTERNAL"}

    index: IntProperty(default=-1)
    path: StringProperty(subtype="FILE_PATH")

    def execute(self, context):
        settings = context.scene.guidedmotion
        if not 0 <= self.index < len(settings.actions):
            self.report({"ERROR"}, "No such action: parse the prompt first")
            return {"CANCELLED"}
        if not os.path.isfile(self.path):
            self.report({"ERROR"}, f"Clip file not found: {self.path}; scan the library folder again")
            return {"CANCELLED"}
        item = settings.actions[self.index]
        item.clip_source, item.clip_path = "BVH", self.path
        self.report({"INFO"}, f"'{item.text or item.verb}' now follows {os.path.basename(self.path)}")
        return {"FINISHED"}


class GUIDEDMOTION_OT_library_preview(bpy.types.Operator):
    """Play the selected clip on a preview SMPL-22 armature"""

    bl_idname = "guidedmotion.library_preview"
    bl_label = "Preview Clip"
    bl_options = {"REGISTER", "UNDO"}

    remove: BoolProperty(name="Remove Preview", default=False)

    def execute(self, context):
        try:
            if self.remove:
                remove_preview()
                return {"FINISHED"}
            clip = _active_clip(context.scene.guidedmotion)
            preview(context, clip.path, clip.name)
        except Exception as exc:
            message = report_failure(exc)
            context.scene.guidedmotion.error = message
            self.report({"ERROR"}, message)
            return {"CANCELLED"}
        return {"FINISHED"}


def preview(context, path: str, name: str):
    """A preview armature (made once, tagged) playing the clip; the previous preview Action is dropped."""
    from blender_ops.armature import create_smpl_armature
    from blender_ops.retarget import apply_motion
    from core.motion.bvh import load_bvh

    if not os.path.isfile(path):
        raise UserError(f"Clip file not found: {path}; scan the library folder again")
    motion = load_bvh(path)
    obj = next((o for o in bpy.data.objects if o.get(PREVIEW_TAG)), None)
    if obj is None:
        obj = create_smpl_armature(name="GM Preview", collection=context.scene.collection)
        obj[PREVIEW_TAG] = True
    old = obj.animation_data.action if obj.animation_data else None
    result = apply_motion(obj, motion.joints, fps=motion.fps, action_name=f"GM preview {name}"[:60])
    result.action[PREVIEW_TAG] = True
    _drop_preview_action(old)
    return obj


def _drop_preview_action(action):
    if action is not None and action.get(PREVIEW_TAG):
        action.use_fake_user = False  # blender_ops keeps a replaced Action alive this way
        if action.users == 0:
            bpy.data.actions.remove(action)


def remove_preview():
    for obj in [o for o in bpy.data.objects if o.get(PREVIEW_TAG)]:
        action = obj.animation_data.action if obj.animation_data else None
        data = obj.data
        bpy.data.objects.remove(obj, do_unlink=True)
        _drop_preview_action(action)
        if data is not None and data.users == 0:
            bpy.data.armatures.remove(data)


CLASSES = (GUIDEDMOTION_OT_library_scan, GUIDEDMOTION_OT_library_search,
           GUIDEDMOTION_OT_library_assign, GUIDEDMOTION_OT_use_library_clip, GUIDEDMOTION_OT_library_preview)
