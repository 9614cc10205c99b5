"""Add-on preferences: which backend runs the model, with which Python, on which device, from which folder."""
from __future__ import annotations

import bpy
from bpy.props import BoolProperty, EnumProperty, StringProperty

from . import checks, setup_runtime
from .driver import one_slice
from .jobs import SLOT
from .operators import _JobOperator
from .panels import draw_runtime
from .session import ADDON_ID, SESSION


def _reset_backend(self, _context):
    # A changed setting means a different backend: drop the live one (and its worker process).
    SESSION.close()
    self.check_report = ""


def _forget_estimate(_self, _context):
    setup_runtime.SETUP.estimate = None  # measured for other settings


def _runtime_python_changed(self, context):
    # Another interpreter: another runtime (its own compiled modules) and another worker.
    _forget_estimate(self, context)
    _reset_backend(self, context)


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
        description="Python executable with torch and GuidedMotion's requirements for the worker (empty: "
                    "Automatic, Blender's own Python with the runtime of Set up runtime)",
        subtype="FILE_PATH",
        update=_reset_backend,
    )
    runtime_python: StringProperty(
        name="Runtime Python",
        description="A Python 3.10–3.13 with pip to install the runtime with and run the worker on, for Blender "
                    "builds whose Python has no pip (Linux distribution packages), e.g. /usr/bin/python3.11 "
                    "(empty: Blender's own Python)",
        subtype="FILE_PATH",
        update=_runtime_python_changed,
    )
    torch_build: EnumProperty(
        name="Torch Build",
        description="Which torch Set up runtime installs",
        items=[
            ("AUTO", "Auto", "The CUDA build where an NVIDIA GPU is found, else the CPU build"),
            ("CPU", "CPU", "The CPU build (the smaller download; the model runs on the processor)"),
            ("CUDA", "CUDA", "The CUDA build, for an NVIDIA GPU (a larger download)"),
        ],
        default="AUTO",
        update=_forget_estimate,
    )
    index_url: StringProperty(
        name="Package Index",
        description="URL of a PyPI-style index (a mirror) for Set up runtime instead of pip's own setting "
                    "(empty: pip's settings: pip.conf, PIP_INDEX_URL, PIP_FIND_LINKS)",
        update=_forget_estimate,
    )
    use_torch_index: BoolProperty(
        name="Use PyTorch Index",
        description="Also look on download.pytorch.org, where torch's CPU build for Linux and Windows (and its "
                    "CUDA build for Windows) is; off: torch only from pip's own index and find-links",
        default=True,
        update=_forget_estimate,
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
        draw_preferences(self, self.layout, context)


def draw_preferences(prefs, layout, context=None):
    col = layout.column()
    draw_runtime(col, context or bpy.context, prefs=prefs)
    col.prop(prefs, "backend")
    row = col.row()
    row.active = prefs.backend != "INPROCESS"
    row.prop(prefs, "worker_python")
    if not prefs.worker_python.strip() and prefs.backend != "INPROCESS":
        row = col.row()
        row.active = False
        row.label(text=setup_runtime.automatic_label(prefs), icon="BLANK1")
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
