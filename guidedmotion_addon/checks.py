"""The preferences' Check: what is wrong before anything starts, and what a started backend reports."""
from __future__ import annotations

import os

from .errors import NO_MODEL, PREFERENCES, UserError, report_failure, user_message
from .jobs import DONE, SLOT
from .session import ADDON_ID, SESSION, BackendConfig, addon_prefs, config_from_context, runtime_python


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
    if config.python is None and config.runtime is None and _automatic_worker(config) and not _venv_present():
        problems.append(NO_RUNTIME)
    if config.model_dir is not None and not os.path.isdir(config.model_dir):
        problems.append(f"Model folder not found: {config.model_dir}; pick the folder that holds "
                        f"config.json and the .safetensors files in {PREFERENCES}")
    elif config.model_dir is None and config.kind != "worker" and not _default_model_present():
        problems.append(NO_MODEL)
    return problems


NO_RUNTIME = (f"No runtime for the model yet: press Set up runtime in {PREFERENCES} (it installs torch and "
              "the model's other packages for Blender's own Python), or set Worker Python there")


def _automatic_worker(config: BackendConfig) -> bool:
    """Whether the backend will be the worker on an automatic Python (not Blender's own torch)."""
    from .runtime import torch_here

    return config.kind == "worker" or (config.kind == "auto" and not torch_here())


def _venv_present() -> bool:
    """Whether the checkout's .venv is there for an automatic worker without a runtime."""
    try:
        from blender_ops.worker_client import default_python
    except Exception:  # the core is not importable here: the backend's own check says what is missing
        return True
    return default_python().is_file()


def _default_model_present() -> bool:
    """Whether the model folder used when the preferences name none is there (the in-process backend's)."""
    try:
        from blender_ops.backend_base import default_model_dir
    except Exception:  # the core is not importable here: the backend's own check says what is missing
        return True
    return default_model_dir().is_dir()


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
    runtime = info.pop("runtime", None)
    for key in ("protocol", "pid", "load_seconds"):
        info.pop(key, None)
    for key, value in info.items():  # anything else the backend reports
        lines.append(f"{key}: {value}")
    if runtime:  # the add-on's Set up runtime (guidedmotion_addon/runtime.py)
        lines.append(f"Runtime: {runtime}")
    return ok, lines


def _prefs(context):
    addon = context.preferences.addons.get(ADDON_ID)
    return addon.preferences if addon is not None else None


def _show(context, ok: bool, lines: list[str]):
    prefs = _prefs(context)
    if prefs is not None:
        prefs.check_ok, prefs.check_report = ok, "\n".join(lines)


def start_check(context):
    """A job starting the configured backend and asking it what it has (the worker: a process)."""
    config = config_from_context(context)
    problems = precheck(config)
    if problems:
        _show(context, False, problems)
        raise UserError("; ".join(problems))
    _show(context, False, [])
    from .setup_runtime import describe

    runtime = describe(config, runtime_python(addon_prefs(context)))

    def work(progress, cancel):
        return {**SESSION.get(config).check(), "runtime": runtime}

    return SLOT.start("check", work, {"config": config})


def finish_check(context, job):
    state = job.state
    SLOT.clear()
    settings = context.scene.guidedmotion
    if state == DONE:
        ok, lines = format_check(job.result)
        settings.status = "Backend check: all found" if ok else "Backend check: something is missing"
        settings.error = "" if ok else "; ".join(lines)
    else:
        SESSION.close()  # a backend that failed its check is not kept
        if job.error is None:
            ok, lines, settings.error = False, ["Check cancelled"], "Check cancelled"
        else:  # the preferences show the whole message (a worker's last lines), the panel one line
            settings.error = report_failure(job.error, job.traceback)
            ok, lines = False, user_message(job.error).strip().splitlines()
    _show(context, ok, lines)
    settings.busy = False
    return DONE if ok else "FAILED"
