"""Setup problems and backend failures: each gives a message a user can act on (in the panel and
in the operator's report) and leaves the scene as it was."""
from __future__ import annotations

import os
import shutil
import signal
import sys
import time

import pytest

bpy = pytest.importorskip("bpy")
import addon_utils  # noqa: E402

pytestmark = pytest.mark.bpy
MODULE = "guidedmotion_addon"
PROMPT = "a person walks forward then jumps"


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory, random_model):
    return random_model(tmp_path_factory.mktemp("model"), preset="tiny")


@pytest.fixture()
def gm(model_dir, worker_python):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    mod = addon_utils.enable(MODULE, default_set=True, handle_error=lambda e: (_ for _ in ()).throw(e))
    prefs = bpy.context.preferences.addons[MODULE].preferences
    prefs.worker_python, prefs.model_dir, prefs.device = str(worker_python), str(model_dir), "CPU"
    settings = bpy.context.scene.guidedmotion
    settings.prompt, settings.seconds, settings.steps_preset = PROMPT, 2.0, "DRAFT"
    settings.duration_unit = "SECONDS"
    yield mod, prefs, settings
    mod.jobs.SLOT.cancel(wait=30)
    addon_utils.disable(MODULE, default_set=True)


def snapshot():
    return sorted(o.name for o in bpy.data.objects), sorted(a.name for a in bpy.data.actions)


@pytest.mark.parametrize("kind", ["INPROCESS", pytest.param("WORKER", marks=pytest.mark.slow)])
def test_missing_and_corrupt_model_folder(gm, tmp_path, kind):
    addon, prefs, settings = gm
    if kind == "INPROCESS":
        pytest.importorskip("torch", reason="the in-process backend needs torch in this Python")
    prefs.backend = kind
    prefs.model_dir = str(tmp_path / "nowhere")
    before = snapshot()
    with pytest.raises(RuntimeError, match="Model folder not found: .*nowhere; pick the folder"):
        bpy.ops.guidedmotion.generate()
    assert settings.error.startswith("Model folder not found") and snapshot() == before

    corrupt = tmp_path / "corrupt"
    corrupt.mkdir()
    (corrupt / "config.json").write_text("{ this is not json")
    prefs.model_dir = str(corrupt)
    with pytest.raises(RuntimeError, match="cannot load the model"):
        bpy.ops.guidedmotion.generate()
    assert "cannot load the model" in settings.error and snapshot() == before
    assert len(settings.takes) == 0 and not settings.busy

    with pytest.raises(RuntimeError, match="cannot load the model"):
        bpy.ops.guidedmotion.check_backend()
    assert not prefs.check_ok and "cannot load the model" in prefs.check_report


@pytest.mark.slow
def test_check_names_missing_packages_of_the_worker_python(gm, worker_python):
    addon, prefs, settings = gm
    python = shutil.which("python3", path="/usr/bin")
    if python is None or os.path.realpath(python) == os.path.realpath(sys.executable):
        pytest.skip("needs a system python3 without the project's packages")
    prefs.backend, prefs.worker_python = "WORKER", python
    with pytest.raises(RuntimeError, match="torch.* not installed in"):
        bpy.ops.guidedmotion.check_backend()
    assert not prefs.check_ok and "torch" in prefs.check_report and "bootstrap" in prefs.check_report

    prefs.worker_python = str(worker_python)  # the project's venv: every line reports what it found
    assert bpy.ops.guidedmotion.check_backend() == {"FINISHED"}
    lines = prefs.check_report.splitlines()
    assert prefs.check_ok and lines[0].startswith("Python ") and f"({worker_python})" in lines[0]
    assert lines[1].startswith("torch 2.") and lines[2] == "GuidedMotion core: importable"
    assert lines[3].startswith("Model: ") and prefs.model_dir.rstrip("/") in lines[3]


@pytest.mark.slow
def test_worker_crash_mid_generation(gm):
    addon, prefs, settings = gm
    prefs.backend = "WORKER"
    settings.steps_preset = "FINAL"
    before = snapshot()
    job = addon.generation.start_generate(bpy.context)
    deadline = time.time() + 240
    while job.progress.step == 0 and not job.done and time.time() < deadline:
        time.sleep(0.05)
    backend = addon.session.SESSION.get(addon.session.config_from_context(bpy.context))
    assert backend.pid is not None and not job.done, settings.error
    os.kill(backend.pid, signal.SIGKILL)
    assert addon.driver.run_to_end(bpy.context, job, timeout=120) == "FAILED"
    assert "was killed by signal 9" in settings.error and "restarts on the next request" in settings.error
    assert snapshot() == before and len(settings.takes) == 0 and not settings.busy

    settings.steps_preset = "DRAFT"  # the next request starts a fresh worker
    assert bpy.ops.guidedmotion.generate() == {"FINISHED"}
    assert len(settings.takes) == 1 and settings.error == ""
