"""Write a take (an armature and its active Action) through Blender's own exporters."""
from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path

import bpy

from .errors import ExportError

FORMATS = ("bvh", "fbx", "glb")


@contextmanager
def _only_selected(obj: bpy.types.Object):
    """Select just `obj` and make it active (exporters read the selection); restore afterwards."""
    view_layer = bpy.context.view_layer
    view_layer.update()
    if view_layer.objects.get(obj.name) is None:
        raise ExportError(f"{obj.name!r} is not in the active view layer; link it to the scene to export it")
    before = [o for o in view_layer.objects if o.select_get()]
    active = view_layer.objects.active
    if active is not None and active.mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    for o in before:
        o.select_set(False)
    obj.select_set(True)
    view_layer.objects.active = obj
    try:
        yield
    finally:
        obj.select_set(False)
        for o in before:
            if o.name in view_layer.objects:
                o.select_set(True)
        view_layer.objects.active = active


def _frame_range(obj, scene) -> tuple[int, int]:
    ad = obj.animation_data
    if ad is not None and ad.action is not None:
        start, end = ad.action.frame_range
        return int(round(start)), int(round(end))
    return scene.frame_start, scene.frame_end


def export_take(obj: bpy.types.Object, path, fmt: str | None = None) -> Path:
    """Export `obj` (an armature) with its active Action to `path` as "bvh", "fbx" or "glb".

    fmt defaults to the file's extension. Raises ExportError with the reason on failure.
    """
    path = Path(path)
    fmt = (fmt or path.suffix.lstrip(".")).lower()
    if fmt not in FORMATS:
        raise ExportError(f"unknown export format {fmt!r} for {path.name}; use one of {FORMATS}")
    if obj is None or obj.type != "ARMATURE":
        kind = "nothing" if obj is None else f"a {obj.type.lower()}"
        raise ExportError(f"export needs an armature; got {kind}")
    folder = path.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ExportError(f"cannot create the output folder {folder}: {exc.strerror}; choose a writable folder") from None
    if not os.access(folder, os.W_OK):
        raise ExportError(f"the output folder {folder} is not writable; choose another folder")
    scene = bpy.context.scene
    start, end = _frame_range(obj, scene)
    saved = scene.frame_start, scene.frame_end, scene.frame_current
    try:
        with _only_selected(obj):
            scene.frame_start, scene.frame_end = start, end
            if fmt == "bvh":
                result = bpy.ops.export_anim.bvh(filepath=str(path), check_existing=False, frame_start=start,
                                                 frame_end=end, rotate_mode="NATIVE", root_transform_only=False)
            elif fmt == "fbx":
                result = bpy.ops.export_scene.fbx(filepath=str(path), check_existing=False, use_selection=True,
                                                  object_types={"ARMATURE"}, add_leaf_bones=False, bake_anim=True,
                                                  bake_anim_use_all_actions=False, bake_anim_use_nla_strips=False)
            else:
                result = bpy.ops.export_scene.gltf(filepath=str(path), check_existing=False, export_format="GLB",
                                                   use_selection=True)
    except RuntimeError as exc:
        raise ExportError(f"Blender's {fmt.upper()} exporter failed on {path}: {exc}") from None
    finally:
        scene.frame_start, scene.frame_end = saved[0], saved[1]
        scene.frame_set(saved[2])
    if "FINISHED" not in result or not path.is_file():
        raise ExportError(f"Blender's {fmt.upper()} exporter did not write {path} (result {set(result)})")
    return path
