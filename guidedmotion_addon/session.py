"""The backend the add-on talks to, built lazily from the preferences and kept between calls.

`blender_ops.backend` (and through it torch and the core) is imported only when a job first needs
it, so the add-on registers in a Blender whose Python has no torch.
"""
from __future__ import annotations

import os
import threading
from dataclasses import dataclass

from .runtime import ready_runtime

ADDON_ID = __package__

_KINDS = {"AUTO": "auto", "INPROCESS": "inprocess", "WORKER": "worker"}
_DEVICES = {"AUTO": "auto", "CPU": "cpu", "CUDA": "cuda"}


@dataclass(frozen=True)
class BackendConfig:
    kind: str = "auto"
    python: str | None = None
    model_dir: str | None = None
    device: str = "auto"
    runtime: str | None = None  # the Set up runtime's packages folder, for an automatic worker Python
    runtime_python: str | None = None  # the interpreter that runtime was set up with (None: Blender's own)


def addon_prefs(context):
    """The add-on's preferences, or None when it was registered without the add-on system."""
    addon = context.preferences.addons.get(ADDON_ID)
    return addon.preferences if addon is not None else None


def runtime_python(prefs) -> str | None:
    """The Runtime Python preference as an absolute path; None when empty (Blender's own Python)."""
    if prefs is None or not prefs.runtime_python.strip():
        return None
    import bpy

    return bpy.path.abspath(prefs.runtime_python.strip())


def _runtime(prefs) -> dict:
    found = ready_runtime(runtime_python(prefs))
    return {"runtime": found[0], "runtime_python": found[1]} if found else {}


def config_from_context(context) -> BackendConfig:
    """Read on the main thread; the config (plain data) then travels to the job thread."""
    prefs = addon_prefs(context)
    if prefs is None:  # registered by a script: the same environment variables the batch CLI reads
        python = os.environ.get("GUIDEDMOTION_PYTHON") or None
        return BackendConfig(
            kind=os.environ.get("GUIDEDMOTION_BACKEND", "auto"),
            python=python,
            model_dir=os.environ.get("GUIDEDMOTION_MODEL") or None,
            device=os.environ.get("GUIDEDMOTION_DEVICE", "auto"),
            **({} if python else _runtime(None)),
        )
    import bpy

    python = bpy.path.abspath(prefs.worker_python) if prefs.worker_python.strip() else None
    return BackendConfig(
        kind=_KINDS[prefs.backend],
        python=python,
        model_dir=bpy.path.abspath(prefs.model_dir) if prefs.model_dir.strip() else None,
        device=_DEVICES[prefs.device],
        **({} if python else _runtime(prefs)),  # Worker Python empty: Automatic
    )


class BackendSession:
    """One live backend per configuration; a preferences change closes the old one."""

    def __init__(self):
        self._lock = threading.Lock()
        self._config: BackendConfig | None = None
        self._backend = None

    def get(self, config: BackendConfig):
        with self._lock:
            if self._backend is not None and self._config == config:
                return self._backend
            self._close_locked()
            from blender_ops.backend import get_backend  # heavy: torch for in-process, a process for worker

            self._backend = get_backend(
                kind=config.kind, python=config.python, model_dir=config.model_dir, device=config.device,
                runtime=config.runtime, runtime_python=config.runtime_python,
            )
            self._config = config
            return self._backend

    @property
    def live(self) -> bool:
        return self._backend is not None

    def close(self):
        with self._lock:
            self._close_locked()

    def _close_locked(self):
        backend, self._backend, self._config = self._backend, None, None
        if backend is not None:
            try:
                backend.close()
            except Exception:  # a dead worker cannot be closed twice; nothing left to free
                pass


SESSION = BackendSession()
