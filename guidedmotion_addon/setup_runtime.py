"""Set up runtime in the add-on: the job behind bpy.ops.guidedmotion.install_runtime (guidedmotion_addon/
runtime.py does the installing), what the panel and the preferences show of it, and the Check's and
Worker Python's words on the runtime in use."""
from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

from .errors import UserError, report_failure
from .jobs import CANCELLED, DONE, SLOT
from .runtime import (Estimate, Runtime, SetupError, estimate, install, make_plan, needs_network, own_python,
                      pip_command, pip_settings, ready_packages, ready_runtime, runtime_root, summary, torch_here)
from .session import SESSION, addon_prefs, runtime_python

_log = logging.getLogger(__name__)


@dataclass
class _SetupState:
    """Between the two presses of the panel: the measured download waiting for Install, the last error."""

    estimate: Estimate | None = None
    error: str = ""


SETUP = _SetupState()


def needs_setup(prefs) -> bool:
    """Whether the panel offers Set up runtime: Worker Python on Automatic (empty), no runtime for this
    Python (the Runtime Python preference, else Blender's), and no in-process backend (torch in Blender's
    own Python) to take its place."""
    if prefs is not None:
        if prefs.worker_python.strip() or prefs.backend == "INPROCESS":
            return False
        if prefs.backend == "AUTO" and torch_here():
            return False
    return ready_packages(runtime_python(prefs)) is None


def _stamped(python: str | None) -> Runtime | None:
    """The runtime folder wanted for `python` when something is installed there (ready or not)."""
    try:
        rt = Runtime(runtime_root(), python)
    except (SetupError, OSError):
        return None
    return rt if rt.stamp() is not None else None


def runtime_line(prefs) -> tuple[str, bool]:
    """The preferences' Runtime line, and whether the runtime is ready for the Runtime Python (else Blender's)."""
    python = runtime_python(prefs)
    rt = _stamped(python)
    if rt is None:
        who = "Blender's Python" if python is None else f"the Runtime Python {python}"
        return f"Runtime: not set up (torch and the model's other packages for {who})", False
    if not rt.ready():  # made for another Python: describe says which
        return f"Runtime: {rt.describe()}", False
    stamp = rt.stamp()
    return f"Runtime: {summary(stamp)}" + ("" if own_python(python) else f" on {stamp['python_path']}"), True


def describe(config, python: str | None = None) -> str:
    """The Check's runtime line for a session.BackendConfig; python: the Runtime Python preference (what
    a runtime not in use was wanted for)."""
    if config.python:
        return "not used (Worker Python is set)"
    if config.kind == "inprocess":
        return "not used (in-process backend)"
    if config.runtime:
        return Runtime(Path(config.runtime).parent, config.runtime_python).describe()
    rt = _stamped(python)
    if rt is not None:  # there, but for another Python: says which
        return rt.describe()
    from blender_ops.worker_client import default_python

    venv = default_python()
    return "not set up" + (f" (the worker uses {venv})" if venv.is_file() else ": press Set up runtime")


def automatic_label(prefs) -> str:
    """What Worker Python's Automatic (empty field) stands for now."""
    found = ready_runtime(runtime_python(prefs))
    if found is not None:
        who = found[1] or "Blender's Python"  # a Runtime Python: that interpreter runs the worker
        return f"Automatic: {who} with the runtime"
    from blender_ops.worker_client import default_python

    venv = default_python()
    if venv.is_file():
        return f"Automatic: {venv} (no runtime set up)"
    return "Automatic: no runtime yet; press Set up runtime"


def _setup(root: Path, go: bool, options: dict, online: bool, held: Estimate | None, progress, cancel) -> dict:
    plan = make_plan(**options)
    stamp = Runtime(root).current(plan)
    if stamp is not None:  # a second run: nothing to do
        return {"already": stamp}
    pip = pip_command(plan.python)
    settings = pip_settings(pip)
    if not online and needs_network(plan, settings):
        raise SetupError("offline", "Blender's online access is off: turn on Allow Online Access in Edit › "
                                    "Preferences › System › Network, then press Set up runtime again (or give pip a "
                                    "folder of wheels: PIP_FIND_LINKS with PIP_NO_INDEX=1)")
    est = held if held is not None and held.plan_key == plan.key else \
        estimate(plan, root, progress=progress, cancel=cancel, pip=pip, settings=settings)
    _log.info("Set up runtime: %s (%s)", est.text(), plan.describe())  # the size, before any download
    if not go:
        return {"estimate": est}
    return {"installed": install(plan, root, progress, cancel, estimated=est, pip=pip, settings=settings),
            "estimate": est}


def start_setup(context, go: bool):
    """A job that measures the download (go False: the panel's first press) or measures and installs."""
    import bpy

    settings = context.scene.guidedmotion
    if SLOT.busy:
        raise UserError(f"GuidedMotion is still busy ({SLOT.kind or 'writing keys'}): wait for it or press Cancel, "
                        "then press Set up runtime again")
    prefs = addon_prefs(context)
    options = {} if prefs is None else {"torch_build": prefs.torch_build, "index_url": prefs.index_url,
                                        "use_torch_index": prefs.use_torch_index, "python": runtime_python(prefs)}
    online = bool(getattr(bpy.app, "online_access", True))
    try:
        root = runtime_root(create=True)
    except SetupError as exc:
        raise UserError(str(exc)) from None
    held = SETUP.estimate if go else None
    if go:
        SESSION.close()  # a worker on the old packages lets go of them before they are replaced
    SETUP.error, settings.error = "", ""

    def work(progress, cancel):
        try:
            return _setup(root, go, options, online, held, progress, cancel)
        except SetupError as exc:
            err = UserError(str(exc))
            err.details = exc.details  # pip's last lines: the system console
            raise err from None

    job = SLOT.start("runtime", work, {"go": go, "root": str(root)})
    settings.busy, settings.progress, settings.info = True, 0.0, ""
    settings.status = "Set up runtime: measuring the download" if not go or held is None else "Set up runtime: starting"
    return job


def finish_setup(context, job):
    state = job.state
    SLOT.clear()
    settings = context.scene.guidedmotion
    settings.busy, settings.progress = False, 0.0
    result = job.result if isinstance(job.result, dict) else {}
    stamp = result.get("installed") or result.get("already")
    if stamp:
        state = DONE  # complete before a late Cancel landed: it is in use now
        SETUP.estimate = None
        if result.get("already"):
            settings.status = f"The runtime is set up already ({summary(stamp)}): nothing to do"
        else:
            settings.status = f"Runtime set up: {summary(stamp)}; the model runs on it from the next Parse"
            SESSION.close()  # the next request starts the worker on the new packages
            prefs = addon_prefs(context)
            if prefs is not None:
                prefs.check_report = ""
    elif state == DONE and result.get("estimate") is not None:
        SETUP.estimate = result["estimate"]
        settings.status = f"Set up runtime: {SETUP.estimate.text()}; press Install to download it"
    elif state == CANCELLED:
        settings.status = "Set up runtime cancelled: nothing was installed"
    else:
        settings.status = ""
        settings.error = SETUP.error = report_failure(job.error, job.traceback)
        state = "FAILED"
    return state
