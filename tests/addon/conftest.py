"""Fixtures shared by the add-on tests that drive the real in-process backend."""
from __future__ import annotations

import pytest

MODULE = "guidedmotion_addon"


@pytest.fixture(scope="module")
def addon(tmp_path_factory, random_model, one_torch_thread):
    """The add-on enabled in a factory-fresh bpy with the in-process backend serving a random-weight
    tiny model (one module's tests share it; a module with another set-up defines its own `addon`);
    disabled afterwards."""
    bpy = pytest.importorskip("bpy")
    import addon_utils

    model = random_model(tmp_path_factory.mktemp("model"), preset="tiny")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    mod = addon_utils.enable(MODULE, default_set=True, handle_error=lambda e: (_ for _ in ()).throw(e))
    prefs = bpy.context.preferences.addons[MODULE].preferences
    prefs.backend, prefs.model_dir, prefs.device = "INPROCESS", str(model), "CPU"
    yield mod
    addon_utils.disable(MODULE, default_set=True)


@pytest.fixture()
def wheels(tmp_path):
    """A folder of two tiny wheels, gmtiny_a 1.0 needing gmtiny_b >= 1 (tests/addon/tiny_wheels.py), for
    real pip installs in the runtime tests."""
    from tests.addon.tiny_wheels import make_wheel

    folder = tmp_path / "wheels"
    make_wheel(folder, "gmtiny_a", "1.0", requires=["gmtiny-b>=1"])
    make_wheel(folder, "gmtiny_b", "1.2")
    return folder
