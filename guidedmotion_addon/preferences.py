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
    """The backend's check() dict (blender_ops.backend) as lines for the preferences; ok when all is there."""
    info = dict(info)
    lines, ok = [], True
    python = info.pop("python_version", None)
    where = info.pop("python", None)
    backend = info.pop("backend", None)
    if python or where:
        lines.append(f"Python {python or '?'}" + (f" ({where})" if where else "") + (f", {backend} backend" if backend else ""))
    if "torch" in info:
        torch, cuda = info.pop("torch"), info.pop("cuda", None)
        ok = ok and bool(torch)
        lines.append(f"torch {torch}" + ("" if cuda is None else (", CUDA available" if cuda else ", no CUDA (CPU)"))
                     if torch else "torch: missing (pip install the project's requirements.lock there)")
    if "core" in info:
        core = info.pop("core")
        ok = ok and bool(core)
        lines.append("GuidedMotion core: importable" if core else "GuidedMotion core: missing")
    if "model" in info:
        model = info.pop("model")
        if isinstance(model, dict):
            good = bool(model.get("ok", True)) and not model.get("error")
            text = model.get("message") or model.get("error") or \
                " on ".join(str(model[k]) for k in ("model", "device") if model.get(k))
        else:
            good, text = bool(model), model or "missing"
        ok = ok and good
        lines.append(f"Model: {text}")
    for key in ("protocol", "pid", "load_seconds"):
        info.pop(key, None)
    for key, value in info.items():  # anything else the backend reports
        lines.append(f"{key}: {value}")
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
