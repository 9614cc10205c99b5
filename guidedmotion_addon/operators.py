"""Operators of the panel. Parse, Generate, Regenerate and the library's meaning search run as jobs:
`invoke` starts one and a modal timer polls it (the UI stays live, Esc cancels); `execute` runs it
to the end (scripts, background mode, where Blender runs no modal handlers)."""
from __future__ import annotations

import random
import time
import traceback

import bpy
from bpy.props import BoolProperty, FloatProperty, IntProperty, StringProperty

from . import generation, library, log, setup_runtime
from .driver import JobDriver, generate_steps, one_slice
from .errors import report_failure
from .jobs import DONE, SLOT

POLL_SECONDS = 0.05
STATS = {"max_modal_ms": 0.0, "modal_calls": 0}  # main-thread time spent per modal tick (benchmarks)


def _redraw(context):
    screen = context.screen
    for area in (screen.areas if screen else []):
        if area.type in {"VIEW_3D", "PREFERENCES", "STATUSBAR"}:
            area.tag_redraw()


class _JobOperator:
    """Shared driving of a job; subclasses give `start_job` and `finish_steps`."""

    _timer = None
    _driver = None

    def start_job(self, context):
        raise NotImplementedError

    def finish_steps(self, context, job):
        raise NotImplementedError

    def _error(self, context, exc, traceback_text: str = ""):
        message = report_failure(exc, traceback_text)  # one line; an unexpected traceback goes to stderr
        settings = context.scene.guidedmotion
        settings.error, settings.busy, settings.progress = message, False, 0.0
        log.report_to(self)
        self.report({"ERROR"}, message)
        return {"CANCELLED"}

    def _outcome(self, context, state):
        settings = context.scene.guidedmotion
        log.report_to(self)  # what the job logged (core, blender_ops, the add-on), before its outcome
        if state == DONE and not settings.error:
            self.report({"INFO"}, settings.status)
            if settings.info:  # the take's warnings (prompt cut, short actions, the rig's mapping)
                self.report({"WARNING"}, settings.info.replace("\n", "; "))
            return {"FINISHED"}
        if settings.error:
            self.report({"ERROR"}, settings.error)
        else:
            self.report({"WARNING"}, settings.status or "Cancelled")
        return {"CANCELLED"}

    def execute(self, context):
        try:
            job = self.start_job(context)
        except Exception as exc:
            return self._error(context, exc, traceback.format_exc())
        job.wait()
        return self._outcome(context, JobDriver(job, self.finish_steps).run_out(context))

    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        try:
            self._driver = JobDriver(self.start_job(context), self.finish_steps)
        except Exception as exc:
            return self._error(context, exc, traceback.format_exc())
        wm = context.window_manager
        self._timer = wm.event_timer_add(POLL_SECONDS, window=context.window)
        wm.modal_handler_add(self)
        _redraw(context)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        t0 = time.perf_counter()
        try:
            if event.type == "ESC" and event.value == "PRESS":
                self._driver.escape()
                return {"RUNNING_MODAL"}
            if event.type != "TIMER":
                return {"PASS_THROUGH"}
            try:
                state = self._driver.tick(context)
            except Exception as exc:  # a bug must not leave the panel busy forever
                self._end(context)
                SLOT.clear()
                return self._error(context, exc, traceback.format_exc())
            if state is None:
                log.report_to(self)
                if context.workspace is not None:
                    status = context.scene.guidedmotion.status
                    context.workspace.status_text_set(f"GuidedMotion: {status}   (Esc: cancel)")
                _redraw(context)
                return {"PASS_THROUGH"}
            self._end(context)
            return self._outcome(context, state)
        finally:
            STATS["max_modal_ms"] = max(STATS["max_modal_ms"], (time.perf_counter() - t0) * 1000.0)
            STATS["modal_calls"] += 1

    def cancel(self, context):
        # Blender ends the modal (a file is loaded, the window closes): stop the job and finish at once.
        if self._driver is not None:
            self._driver.escape()
            self._driver.run_out(context)
        self._end(context)

    def _end(self, context):
        if self._timer is not None:
            context.window_manager.event_timer_remove(self._timer)
            self._timer = None
        if context.workspace is not None:
            context.workspace.status_text_set(None)
        _redraw(context)


class GUIDEDMOTION_OT_parse(_JobOperator, bpy.types.Operator):
    """Split the prompt into its local actions, each with a λ slider set to its GAT weight"""

    bl_idname = "guidedmotion.parse"
    bl_label = "Parse"
    bl_options = {"UNDO"}  # no redo panel: a redo would re-run the job on the main thread

    def start_job(self, context):
        return generation.start_parse(context)

    finish_steps = staticmethod(one_slice(generation.finish_parse))


class GUIDEDMOTION_OT_generate(_JobOperator, bpy.types.Operator):
    """Generate a new take from the prompt: a new Action on the armature (Esc cancels)"""

    bl_idname = "guidedmotion.generate"
    bl_label = "Generate"
    bl_options = {"UNDO"}  # no redo panel: a redo would re-run the job on the main thread

    regenerate: BoolProperty(name="Regenerate", default=False,
                             description="Same prompt and seed as the selected take, the λ sliders as they are now")

    @classmethod
    def description(cls, _context, props):
        if props.regenerate:
            return "Regenerate the selected take with the current λ sliders (same prompt and seed; fast)"
        return cls.__doc__

    def start_job(self, context):
        return generation.start_generate(context, regenerate=self.regenerate)

    finish_steps = staticmethod(generate_steps)


class GUIDEDMOTION_OT_generate_now(_JobOperator, bpy.types.Operator):
    """Generate a take and return when its keys are in (scripts, background mode): the panel's Generate, waited for"""

    bl_idname = "guidedmotion.generate_now"
    bl_label = "Generate Now"
    bl_options = {"UNDO"}

    prompt: StringProperty(name="Prompt", description="What the character does (empty: the panel's prompt)")
    seed: IntProperty(name="Seed", default=-1, min=-1, description="The take's seed (-1: the panel's seed)")
    seconds: FloatProperty(name="Seconds", default=0.0, min=0.0,
                           description="The take's length, 1 to 60 s (0: the panel's Duration, Auto by default)")
    armature: StringProperty(name="Armature", description="Name of the armature the take goes on (empty: the "
                                                         "panel's Armature, the active one, or a new SMPL-22)")

    def start_job(self, context):
        return generation.start_generate(
            context, prompt=self.prompt or None, seed=None if self.seed < 0 else self.seed,
            seconds=self.seconds or None, armature=self.armature or None)

    finish_steps = staticmethod(generate_steps)

    def invoke(self, context, _event):  # synchronous everywhere: the caller waits for the take
        return self.execute(context)


class GUIDEDMOTION_OT_continue(_JobOperator, bpy.types.Operator):
    """Continue the armature's motion from the playhead: a new Action holds its frames up to the playhead and the new take after them (the armature's Action is not changed)"""

    bl_idname = "guidedmotion.continue_take"
    bl_label = "Continue from Playhead"
    bl_options = {"UNDO"}

    def start_job(self, context):
        return generation.start_generate(context, continue_take=True)

    finish_steps = staticmethod(generate_steps)


class GUIDEDMOTION_OT_redo(_JobOperator, bpy.types.Operator):
    """Draw this action of the selected take again at a new seed, the rest of the take kept: a new take (the selected one stays in the History)"""

    bl_idname = "guidedmotion.redo_action"
    bl_label = "Redo Action"
    bl_options = {"UNDO"}

    index: IntProperty(default=-1)

    def start_job(self, context):
        return generation.start_redo(context, self.index)

    finish_steps = staticmethod(generate_steps)


class GUIDEDMOTION_OT_search_meaning(_JobOperator, bpy.types.Operator):
    """Rank the library's clips by how close their labels and captions are to the search text (text encoder)"""

    bl_idname = "guidedmotion.library_search_meaning"
    bl_label = "Search by Meaning"

    def start_job(self, context):
        return library.semantic_search_job(context)

    finish_steps = staticmethod(one_slice(library.finish_search))


class GUIDEDMOTION_OT_install_runtime(_JobOperator, bpy.types.Operator):
    """Install torch and the model's other packages for Blender's own Python (or the Runtime Python of the preferences) into GuidedMotion's user folder (the download size is shown first; Esc or Cancel stops it, leaving nothing half-installed)"""

    bl_idname = "guidedmotion.install_runtime"
    bl_label = "Set up runtime"

    confirm: BoolProperty(name="Install", default=False, options={"SKIP_SAVE"},
                          description="Download and install now (the panel's Install, after the size was shown)")

    _install = True  # execute (scripts, background mode): measure, log the size, install

    @classmethod
    def poll(cls, _context):
        return not SLOT.busy

    def start_job(self, context):
        return setup_runtime.start_setup(context, go=self._install)

    finish_steps = staticmethod(one_slice(setup_runtime.finish_setup))

    def invoke(self, context, event):
        # The button's first press measures the download and shows it; its Install then downloads.
        self._install = self.confirm or bpy.app.background or context.window is None
        return super().invoke(context, event)


class GUIDEDMOTION_OT_cancel(bpy.types.Operator):
    """Stop the running generation (nothing is added to the scene)"""

    bl_idname = "guidedmotion.cancel"
    bl_label = "Cancel"

    @classmethod
    def poll(cls, _context):
        return SLOT.busy

    def execute(self, context):
        generation.cancel_job()
        context.scene.guidedmotion.status = "Cancelling..."
        return {"FINISHED"}


class GUIDEDMOTION_OT_random_seed(bpy.types.Operator):
    """Pick a new random seed"""

    bl_idname = "guidedmotion.random_seed"
    bl_label = "Random Seed"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        context.scene.guidedmotion.seed = random.randrange(0, 2**31 - 1)
        return {"FINISHED"}


class GUIDEDMOTION_OT_resample(_JobOperator, bpy.types.Operator):
    """Sample another variant of this local action only and regenerate the selected take with the same seed"""

    bl_idname = "guidedmotion.resample_action"
    bl_label = "Resample"
    bl_options = {"UNDO"}  # no redo panel: a redo would re-run the job on the main thread

    index: IntProperty(default=-1)

    def start_job(self, context):
        return generation.start_resample(context, self.index)

    finish_steps = staticmethod(generate_steps)

    def execute(self, context):
        try:
            job = self.start_job(context)
        except Exception as exc:
            return self._error(context, exc, traceback.format_exc())
        if job is None:  # no take yet: the new variant waits for the next Generate
            self.report({"INFO"}, context.scene.guidedmotion.status)
            return {"FINISHED"}
        job.wait()
        return self._outcome(context, JobDriver(job, self.finish_steps).run_out(context))

    def invoke(self, context, event):
        if bpy.app.background or context.window is None or not len(context.scene.guidedmotion.takes):
            return self.execute(context)
        return super().invoke(context, event)


CLASSES = (GUIDEDMOTION_OT_parse, GUIDEDMOTION_OT_generate, GUIDEDMOTION_OT_generate_now,
           GUIDEDMOTION_OT_continue, GUIDEDMOTION_OT_redo, GUIDEDMOTION_OT_search_meaning,
           GUIDEDMOTION_OT_install_runtime, GUIDEDMOTION_OT_cancel, GUIDEDMOTION_OT_random_seed,
           GUIDEDMOTION_OT_resample)


class GUIDEDMOTION_OT_select_action(bpy.types.Operator):
    """Make this the action a library clip is assigned to"""

    bl_idname = "guidedmotion.select_action"
    bl_label = "Select Action"
    bl_options = {"INTERNAL"}

    index: IntProperty(default=0)

    def execute(self, context):
        settings = context.scene.guidedmotion
        if not 0 <= self.index < len(settings.actions):
            return {"CANCELLED"}
        settings.active_action = self.index
        return {"FINISHED"}


class GUIDEDMOTION_OT_show_text(bpy.types.Operator):
    """Copy this message to the clipboard"""

    bl_idname = "guidedmotion.show_text"
    bl_label = "Message"
    bl_options = {"INTERNAL"}

    text: StringProperty(name="Text", options={"SKIP_SAVE"})

    @classmethod
    def description(cls, _context, props):
        return props.text or cls.__doc__  # the whole message, however narrow the sidebar

    def execute(self, context):
        context.window_manager.clipboard = self.text
        self.report({"INFO"}, "Message copied to the clipboard")
        return {"FINISHED"}


CLASSES = CLASSES + (GUIDEDMOTION_OT_select_action, GUIDEDMOTION_OT_show_text)
