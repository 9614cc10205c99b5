"""Runs inside a windowed Blender (scripts/panel_screenshot.sh): sets up the GuidedMotion panel,
parses a prompt and generates one take through the worker backend with the real modal operators,
then signals the shell script to grab the screen.

    blender --python scripts/panel_screenshot_scene.py -- --model DIR --python PY --signal DIR [--prompt TEXT]

Writes DIR/ready when the panel shows the result (DIR/failed with the reason otherwise), quits
when DIR/done appears; DIR/stats.json holds timings (click to keyframes, longest timer gap).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import bpy

ADDON = "bl_ext.user_default.guidedmotion"


def args():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", required=True)
    ap.add_argument("--python", required=True)
    ap.add_argument("--signal", required=True)
    ap.add_argument("--prompt", default="a person walks forward then jumps and waves")
    ap.add_argument("--no-generate", action="store_true")
    return ap.parse_args(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else [])


A = args()
STATE = {"phase": "setup", "t0": 0.0, "last_tick": None, "max_gap": 0.0, "stats": {}}


def signal(name, text=""):
    with open(os.path.join(A.signal, name), "w") as f:
        f.write(text)


def view3d():
    win = bpy.context.window_manager.windows[0]
    area = max((a for a in win.screen.areas if a.type == "VIEW_3D"), key=lambda a: a.width * a.height)
    region = next(r for r in area.regions if r.type == "WINDOW")
    return win, area, region


def setup():
    prefs = bpy.context.preferences.addons[ADDON].preferences
    prefs.backend, prefs.worker_python, prefs.model_dir, prefs.device = "WORKER", A.python, A.model, "CPU"
    for obj in list(bpy.data.objects):
        if obj.type == "MESH":
            bpy.data.objects.remove(obj)
    win, area, _ = view3d()
    space = area.spaces.active
    space.show_region_ui = True
    space.overlay.show_floor = True
    show_tab()
    settings = bpy.context.scene.guidedmotion
    settings.prompt, settings.seconds, settings.seed, settings.steps_preset = A.prompt, 4.0, 3, "DRAFT"


def show_tab():
    """The sidebar's GuidedMotion tab (takes once the sidebar has been drawn with its tabs)."""
    _win, area, _ = view3d()
    ui = next(r for r in area.regions if r.type == "UI")
    try:
        if ui.active_panel_category != "GuidedMotion":
            ui.active_panel_category = "GuidedMotion"
            area.tag_redraw()
    except (AttributeError, TypeError, ValueError):  # read-only before Blender 4.2's sidebar tab API
        pass


def frame_armature():
    """Look at the new take's armature, mid-motion."""
    settings = bpy.context.scene.guidedmotion
    if not len(settings.takes) or settings.takes[-1].target is None:
        return
    rig = settings.takes[-1].target
    scene = bpy.context.scene
    scene.frame_set((scene.frame_start + scene.frame_end) // 2)
    _win, area, _ = view3d()
    r3d = area.spaces.active.region_3d
    r3d.view_location = (rig.location.x, rig.location.y, 0.9)
    r3d.view_distance = 4.5


def invoke(op, **kw):
    win, area, region = view3d()
    with bpy.context.temp_override(window=win, area=area, region=region):
        return op("INVOKE_DEFAULT", **kw)


def tick():
    now = time.perf_counter()
    if STATE["last_tick"] is not None and STATE["phase"] in ("parse", "generate"):
        STATE["max_gap"] = max(STATE["max_gap"], now - STATE["last_tick"])
    STATE["last_tick"] = now
    settings = bpy.context.scene.guidedmotion
    busy = settings.busy
    if STATE["phase"] != "setup":
        show_tab()
    try:
        if STATE["phase"] in ("parse", "generate") and now - STATE["t0"] > 240:
            raise RuntimeError(f"{STATE['phase']} did not finish in 240 s (status: {settings.status})")
        if STATE["phase"] == "setup":
            setup()
            STATE["phase"], STATE["t0"] = "parse", now
            invoke(bpy.ops.guidedmotion.parse)
        elif STATE["phase"] == "parse" and not busy:
            if settings.error or not len(settings.actions):
                raise RuntimeError(settings.error or "parse gave no actions")
            STATE["stats"]["parse_s"] = now - STATE["t0"]
            if A.no_generate:
                STATE["phase"] = "shown"
            else:
                settings.actions[0].lam = min(2.0, settings.actions[0].lam + 0.5)  # a slider moved by hand
                STATE["phase"], STATE["t0"] = "generate", now
                invoke(bpy.ops.guidedmotion.generate, regenerate=False)
        elif STATE["phase"] == "generate" and not busy:
            if settings.error or not len(settings.takes):
                raise RuntimeError(settings.error or "generate made no take")
            STATE["stats"]["generate_s"] = now - STATE["t0"]
            frame_armature()
            STATE["phase"] = "shown"
        elif STATE["phase"] == "shown":
            STATE["stats"]["max_timer_gap_s"] = STATE["max_gap"]
            STATE["stats"]["actions"] = [(a.text, round(a.lam, 3)) for a in settings.actions]
            STATE["stats"]["takes"] = [t.name for t in settings.takes]
            ops = sys.modules.get(ADDON + ".operators")
            if ops is not None:  # the add-on's own main-thread time per modal tick
                STATE["stats"]["max_modal_tick_ms"] = round(ops.STATS["max_modal_ms"], 1)
                STATE["stats"]["modal_ticks"] = ops.STATS["modal_calls"]
            signal("stats.json", json.dumps(STATE["stats"], indent=1))
            signal("ready")
            STATE["phase"] = "wait"
        elif STATE["phase"] == "wait" and os.path.exists(os.path.join(A.signal, "done")):
            bpy.ops.wm.quit_blender()
            return None
    except Exception as exc:
        signal("failed", f"{type(exc).__name__}: {exc}")
        bpy.ops.wm.quit_blender()
        return None
    return 0.02 if STATE["phase"] in ("parse", "generate") else 0.5


bpy.app.timers.register(tick, first_interval=2.0)
