"""The add-on registers, unregisters and registers again, leaving nothing behind; no torch needed."""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

bpy = pytest.importorskip("bpy")
import addon_utils  # noqa: E402  (ships with bpy)

pytestmark = pytest.mark.bpy
MODULE = "guidedmotion_addon"


def _raise(exc):
    raise exc


def _enable():
    mod = addon_utils.enable(MODULE, default_set=True, handle_error=_raise)
    assert mod is not None
    return mod


def _disable():
    addon_utils.disable(MODULE, default_set=True, handle_error=_raise)


def _ours_registered(mod) -> list[str]:
    return [cls.__name__ for cls in mod._CLASSES if cls.is_registered]


def _handlers_ours() -> list[str]:
    found = []
    for name in dir(bpy.app.handlers):
        handlers = getattr(bpy.app.handlers, name)
        if isinstance(handlers, list):
            found += [f"{name}:{fn.__name__}" for fn in handlers if getattr(fn, "__module__", "").startswith(MODULE)]
    return found


def test_enable_disable_enable_leaves_nothing_behind():
    path_before = list(sys.path)
    mod = _enable()
    try:
        assert len(_ours_registered(mod)) == len(mod._CLASSES)
        assert hasattr(bpy.types.Scene, "guidedmotion")
        assert bpy.context.scene.guidedmotion.steps_preset == "DRAFT"
        assert MODULE in bpy.context.preferences.addons
        assert _handlers_ours() == ["load_pre:_on_load_pre"]
        assert "guidedmotion" in dir(bpy.ops)
    finally:
        _disable()
    assert _ours_registered(mod) == []
    assert not hasattr(bpy.types.Scene, "guidedmotion")
    assert MODULE not in bpy.context.preferences.addons
    assert _handlers_ours() == []
    assert "guidedmotion" not in dir(bpy.ops)
    assert sys.path == path_before  # the add-on never changes it (a policy warning in Blender)

    mod = _enable()  # and once more: classes, properties and handler come back exactly once
    try:
        assert len(_ours_registered(mod)) == len(mod._CLASSES)
        assert _handlers_ours() == ["load_pre:_on_load_pre"]
        bpy.context.scene.guidedmotion.prompt = "a person jumps"
        assert bpy.context.scene.guidedmotion.prompt == "a person jumps"
    finally:
        _disable()


def test_preferences_defaults_and_backend_reset():
    mod = _enable()
    try:
        prefs = bpy.context.preferences.addons[MODULE].preferences
        assert (prefs.backend, prefs.device, prefs.worker_python, prefs.model_dir) == ("AUTO", "AUTO", "", "")
        config = mod.session.config_from_context(bpy.context)
        assert config == mod.session.BackendConfig(kind="auto", python=None, model_dir=None, device="auto")
        prefs.backend, prefs.device, prefs.worker_python = "WORKER", "CPU", sys.executable
        config = mod.session.config_from_context(bpy.context)
        assert (config.kind, config.device, config.python) == ("worker", "cpu", sys.executable)
        prefs.check_report = "stale"
        prefs.backend = "INPROCESS"  # any change drops the live backend and the old check
        assert prefs.check_report == ""
    finally:
        _disable()


def test_check_reports_a_wrong_worker_python(tmp_path):
    _enable()
    try:
        prefs = bpy.context.preferences.addons[MODULE].preferences
        prefs.backend, prefs.worker_python = "WORKER", str(tmp_path / "no" / "python")
        with pytest.raises(RuntimeError, match="Worker Python not found"):
            bpy.ops.guidedmotion.check_backend()
        assert not prefs.check_ok
        assert "Worker Python not found" in prefs.check_report
        prefs.worker_python = str(tmp_path)  # a folder, not an executable
        with pytest.raises(RuntimeError, match="not an executable file"):
            bpy.ops.guidedmotion.check_backend()
        prefs.worker_python, prefs.model_dir = sys.executable, str(tmp_path / "missing-model")
        with pytest.raises(RuntimeError, match="Model folder not found"):
            bpy.ops.guidedmotion.check_backend()
    finally:
        _disable()


def test_registers_in_a_python_without_torch(tmp_path):
    """Blender's own Python has no torch: registering and drawing must not import it."""
    code = (
        "import sys; sys.modules['torch'] = None\n"
        "import bpy, addon_utils\n"
        f"m = addon_utils.enable({MODULE!r}, default_set=True, handle_error=lambda e: (_ for _ in ()).throw(e))\n"
        "assert m is not None and hasattr(bpy.types.Scene, 'guidedmotion')\n"
        "addon_utils.disable('guidedmotion_addon', default_set=True)\n"
        "print('ok', [k for k, v in sys.modules.items() if v is not None and k.split('.')[0] in ('torch', 'core')])\n"
    )
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                          cwd=os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "ok []" in proc.stdout  # neither torch nor the core was imported
