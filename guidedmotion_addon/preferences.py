"""Add-on preferences: which backend runs the model, with which Python, on which device, from which folder."""
from __future__ import annotations

import os

import bpy
from bpy.props import BoolProperty, EnumProperty, StringProperty

from .session import ADDON_ID, SESSION, BackendConfig, config_from_context


def _reset_backend(self, _context):
    # A changed setting means a different backend: drop the live one (and its worker process).
    SESSION.close()
    self.check_report = ""


class GUIDEDMOTION_AP_preferences(bpy.types.AddonPreferences):
    bl_idname = ADDON_ID

    backend: EnumProperty(
        name="Backend",
        items=[
            ("AUTO", "Auto", "In-process when Blender's Python has torch and the core, else the worker"),
            ("INPROCESS", "In-process", "Run the model inside Blender's Python (needs torch there)"),
            ("WORKER", "Worker", "Run the model in a separate Python process (a venv with torch)"),
        ],
        default="AUTO",
        update=_reset_backend,
    )
    worker_python: StringProperty(
        name="Worker Python",
        description="Python executable of a virtual environment with torch and GuidedMotion's requirements",
        subtype="FILE_PATH",
        update=_reset_backend,
    )
    device: EnumProperty(
        name="Device",
        items=[("AUTO", "Auto", "CUDA when available, else CPU"), ("CPU", "CPU", ""), ("CUDA", "CUDA", "")],
        default="AUTO",
        update=_reset_backend,
    )
    model_dir: StringProperty(
        name="Model Folder",
        description="Folder with config.json, *.safetensors and normalization.safetensors (empty: models/default)",
        subtype="DIR_PATH",
        update=_reset_backend,
    )
    check_report: StringProperty(name="Check Report", options={"SKIP_SAVE"})
    check_ok: BoolProperty(name="Check Passed", options={"SKIP_SAVE"})

    def draw(self, context):
        draw_preferences(self, self.layout)


def draw_preferences(prefs, layout):
    col = layout.column()
    col.prop(prefs, "backend")
    row = col.row()
    row.active = prefs.backend != "INPROCESS"
    row.prop(prefs, "worker_python")
    col.prop(prefs, "device")
    col.prop(prefs, "model_dir")
    col.operator("guidedmotion.check_backend", icon="CHECKMARK")
    if prefs.check_report:
        box = col.box()
        for line in prefs.check_report.splitlines():
            box.label(text=line, icon="CHECKMARK" if prefs.check_ok else "ERROR")


def precheck(config: BackendConfig) -> list[str]:
    """Problems visible without starting anything (a wrong path, a missing folder)."""
    problems = []
    if config.kind == "worker" and config.python is not None:
        if not os.path.exists(config.python):
            problems.append(f"Worker Python not found: {config.python}; set Preferences > Worker Python "
                            "to the python executable of a venv with GuidedMotion's requirements")
        elif os.path.isdir(config.python) or not os.access(config.python, os.X_OK):
            problems.append(f"Worker Python is not an executable file: {config.python}; pick e.g. "
                            "<venv>/bin/python (Windows: <venv>\\Scripts\\python.exe)")
    if config.model_dir is not None and not os.path.isdir(config.model_dir):
        problems.append(f"Model folder not found: {config.model_dir}; pick the folder that holds "
                        "config.json and the .safetensors files")
    return problems


def format_check(info: dict) -> tuple[bool, list[str]]:
    """The backend's check() dict as one line per item; ok when nothing reports a problem."""
    lines, ok = [], True
    for key, value in info.items():
        if isinstance(value, dict):
            good = bool(value.get("ok", True))
            text = value.get("message") or value.get("version") or value.get("path") or ("ok" if good else "missing")
        else:
            good = value not in (None, False, "") and not (isinstance(value, str) and value.lower().startswith(("missing", "error", "not ")))
            text = value if value not in (None, False) else "missing"
        ok = ok and good
        lines.append(f"{key}: {text}")
    return ok, lines


class GUIDEDMOTION_OT_check_backend(bpy.types.Operator):
    """Start the configured backend and report its Python version, torch, the core and the model"""

    bl_idname = "guidedmotion.check_backend"
    bl_label = "Check"
    bl_options = {"INTERNAL"}

    def execute(self, context):
        from .errors import user_message

        prefs = context.preferences.addons[ADDON_ID].preferences if ADDON_ID in context.preferences.addons else None
        config = config_from_context(context)
        problems = precheck(config)
        if problems:
            return self._finish(prefs, False, problems)
        try:
            info = SESSION.get(config).check()
        except Exception as exc:
            SESSION.close()
            return self._finish(prefs, False, [user_message(exc)])
        ok, lines = format_check(info)
        return self._finish(prefs, ok, lines)

    def _finish(self, prefs, ok, lines):
        if prefs is not None:
            prefs.check_ok, prefs.check_report = ok, "\n".join(lines)
        self.report({"INFO"} if ok else {"ERROR"}, "; ".join(lines))
        return {"FINISHED"} if ok else {"CANCELLED"}


CLASSES = (GUIDEDMOTION_OT_check_backend, GUIDEDMOTION_AP_preferences)
