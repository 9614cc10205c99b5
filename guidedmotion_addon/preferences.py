"""Add-on preferences: which backend runs the model, with which Python, on which device, from which folder."""
from __future__ import annotations

import bpy
from bpy.props import BoolProperty, EnumProperty, StringProperty

from . import checks
from .driver import one_slice
from .jobs import SLOT
from .operators import _JobOperator
from .session import ADDON_ID, SESSION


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
    row = col.row()
    row.enabled = not SLOT.busy
    row.operator("guidedmotion.check_backend", icon="CHECKMARK")
    if SLOT.busy and SLOT.kind == "check":
        col.label(text="Checking: starting the backend and loading the model...", icon="TIME")
    elif prefs.check_report:
        box = col.box()
        for line in prefs.check_report.splitlines():
            box.label(text=line, icon="CHECKMARK" if prefs.check_ok else "ERROR")


class GUIDEDMOTION_OT_check_backend(_JobOperator, bpy.types.Operator):
    """Start the configured backend and report its Python version, torch, the core and the model"""

    bl_idname = "guidedmotion.check_backend"
    bl_label = "Check"
    bl_options = {"INTERNAL"}

    def start_job(self, context):
        return checks.start_check(context)

    finish_steps = staticmethod(one_slice(checks.finish_check))


CLASSES = (GUIDEDMOTION_OT_check_backend, GUIDEDMOTION_AP_preferences)
