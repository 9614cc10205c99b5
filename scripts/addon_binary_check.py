"""Headless check inside a real Blender with the installed extension: Parse + Generate + Regenerate
through the worker backend, printing one JSON line (GUIDEDMOTION_CHECK {...}).

    blender -b --python-exit-code 1 --python scripts/addon_binary_check.py -- --model DIR --python PY
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
import time

import addon_utils
import bpy

ADDON = "bl_ext.user_default.guidedmotion"

ap = argparse.ArgumentParser()
ap.add_argument("--model", required=True)
ap.add_argument("--python", required=True)
ap.add_argument("--prompt", default="a person walks forward then jumps")
ap.add_argument("--clips", help="a folder of BVH clips: search it, use a clip as the second action's reference")
a = ap.parse_args(sys.argv[sys.argv.index("--") + 1:])

PATH_BEFORE = list(sys.path)
if ADDON not in bpy.context.preferences.addons:
    raise SystemExit(f"{ADDON} is not enabled; installed: {[x.module for x in bpy.context.preferences.addons]}")
prefs = bpy.context.preferences.addons[ADDON].preferences
prefs.backend, prefs.worker_python, prefs.model_dir, prefs.device = "WORKER", a.python, a.model, "CPU"
settings = bpy.context.scene.guidedmotion
settings.prompt, settings.seconds, settings.steps_preset, settings.seed = a.prompt, 3.0, "DRAFT", 5
settings.duration_unit = "SECONDS"
users_before = sorted(x.name for x in bpy.data.actions)

out = {"blender": bpy.app.version_string, "python": sys.version.split()[0]}
t = time.perf_counter()
assert bpy.ops.guidedmotion.check_backend() == {"FINISHED"}, prefs.check_report
out["check"] = prefs.check_report.splitlines()
out["check_s"] = round(time.perf_counter() - t, 2)
t = time.perf_counter()
assert bpy.ops.guidedmotion.parse() == {"FINISHED"}, settings.error
out["parse_s"] = round(time.perf_counter() - t, 2)
out["actions"] = [(x.text, round(x.lam, 4)) for x in settings.actions]
t = time.perf_counter()
assert bpy.ops.guidedmotion.generate() == {"FINISHED"}, settings.error
out["generate_s"] = round(time.perf_counter() - t, 2)
settings.actions[0].lam = 0.0
t = time.perf_counter()
assert bpy.ops.guidedmotion.generate(regenerate=True) == {"FINISHED"}, settings.error
out["regenerate_s"] = round(time.perf_counter() - t, 2)
if a.clips:
    settings.library_dir = a.clips
    assert bpy.ops.guidedmotion.library_scan() == {"FINISHED"}, settings.error
    out["clips"] = len(settings.clips)
    settings.active_action = 1
    assert bpy.ops.guidedmotion.library_assign() == {"FINISHED"}
    t = time.perf_counter()
    assert bpy.ops.guidedmotion.generate(regenerate=True) == {"FINISHED"}, settings.error
    out["clip_regenerate_s"] = round(time.perf_counter() - t, 2)
    out["clip"] = settings.actions[1].clip_path.rsplit("/", 1)[-1]
takes = list(settings.takes)
rig = takes[-1].target
assert len(takes) == (3 if a.clips else 2) and takes[0].action != takes[1].action
assert rig is not None and rig.type == "ARMATURE" and rig.animation_data.action == takes[-1].action
out["takes"] = [x.action.name for x in takes]
out["armature"] = rig.name
out["frames"] = [int(v) for v in takes[-1].action.frame_range]
out["user_actions_untouched"] = all(n in bpy.data.actions for n in users_before)
# What Blender's add-on list would say now that Parse, Generate and the library imported their modules.
addon_utils._is_first_reset()
out["policy_warnings"] = addon_utils._extensions_warnings_get().get(ADDON, [])
out["top_level_ours"] = sorted(n for n in ("core", "blender_ops", "guidedmotion_addon") if n in sys.modules)
out["sys_path_added"] = [p for p in sys.path if p not in PATH_BEFORE]
ext = os.path.dirname(sys.modules[ADDON].__file__)
out["default_model"] = os.path.relpath(
    importlib.import_module(ADDON + ".blender_ops.backend_base").resolve_model_dir(None), ext)
print("GUIDEDMOTION_CHECK " + json.dumps(out))
