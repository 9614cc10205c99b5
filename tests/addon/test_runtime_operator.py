"""bpy.ops.guidedmotion.install_runtime and what hangs on it, in the bpy wheel: the panel and the
preferences offer Set up runtime while there is none, the first press measures and shows the download,
Install installs (real pip, tiny wheels from a folder pip's own settings name), a second run does
nothing, Cancel leaves nothing behind, Blender's online access is respected, the worker then runs on
Blender's Python with the runtime (Worker Python: Automatic), and Check and the first Parse say so; with
the Runtime Python preference set, the runtime is installed with that interpreter and the worker runs on
it, and a changed Runtime Python asks for Set up runtime again."""
from __future__ import annotations

import os
import shutil
import sys
import time
import venv
from pathlib import Path

import pytest

bpy = pytest.importorskip("bpy")
import addon_utils  # noqa: E402

from tests.addon.test_panel import RecordingLayout, draw, labels, ops  # noqa: E402
from tests.addon.tiny_wheels import Index, make_wheel  # noqa: E402
from tests.conftest import TORCH_HERE  # noqa: E402

pytestmark = pytest.mark.bpy
MODULE = "guidedmotion_addon"


@pytest.fixture()
def gm(tmp_path, monkeypatch):
    wheels = tmp_path / "wheels"
    make_wheel(wheels, "gmtiny_a", "1.0", requires=["gmtiny-b>=1"])
    make_wheel(wheels, "gmtiny_b", "1.2")
    req = tmp_path / "req.txt"
    req.write_text("gmtiny-a\n")
    for var in [v for v in os.environ if v.startswith("PIP_")]:
        monkeypatch.delenv(var)
    # pip's own settings point at the wheels (the add-on passes no --find-links); the plan is ours
    monkeypatch.setenv("PIP_CONFIG_FILE", os.devnull)
    monkeypatch.setenv("PIP_NO_INDEX", "1")
    monkeypatch.setenv("PIP_FIND_LINKS", str(wheels))
    monkeypatch.setenv("PIP_NO_CACHE_DIR", "1")
    monkeypatch.setenv("GUIDEDMOTION_RUNTIME", str(tmp_path / "runtime"))
    monkeypatch.setenv("GUIDEDMOTION_RUNTIME_REQUIREMENTS", str(req))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    mod = addon_utils.enable(MODULE, default_set=True, handle_error=lambda e: (_ for _ in ()).throw(e))
    mod.setup_runtime.SETUP.estimate, mod.setup_runtime.SETUP.error = None, ""
    prefs = bpy.context.preferences.addons[MODULE].preferences
    prefs.backend = "WORKER"  # as in a Blender whose Python has no torch
    yield mod, prefs, bpy.context.scene.guidedmotion, tmp_path
    mod.jobs.SLOT.cancel(wait=30)
    mod.jobs.SLOT.clear()
    mod.session.SESSION.close()
    addon_utils.disable(MODULE, default_set=True)


def _prefs_log(mod, prefs):
    log: list = []
    mod.preferences.draw_preferences(prefs, RecordingLayout(log), bpy.context)
    return log


def test_set_up_runtime_installs_and_the_worker_uses_it(gm):
    mod, prefs, settings, tmp = gm
    config = mod.session.config_from_context(bpy.context)
    assert config.python is None and config.runtime is None
    button, = ops(draw("GUIDEDMOTION_PT_generate"), "guidedmotion.install_runtime")
    assert button[1].effective("enabled") and button[4].values == {}
    assert len(ops(_prefs_log(mod, prefs), "guidedmotion.install_runtime")) == 1
    assert "Runtime: not set up (torch and the model's other packages for Blender's Python)" in \
        " ".join(labels(_prefs_log(mod, prefs)))

    assert bpy.ops.guidedmotion.install_runtime() == {"FINISHED"}
    packages = tmp / "runtime" / "packages"
    assert settings.status == "Runtime set up: 2 packages; the model runs on it from the next Parse"
    assert not settings.busy and settings.error == "" and (packages / mod.runtime.STAMP).is_file()
    assert sorted(p.name for p in (tmp / "runtime").iterdir()) == ["packages"]

    config = mod.session.config_from_context(bpy.context)
    assert config.python is None and config.runtime == str(packages)
    backend = mod.session.SESSION.get(config)  # built, not started
    assert backend.python == Path(sys.executable) and backend.paths == (packages,)
    assert ops(draw("GUIDEDMOTION_PT_generate"), "guidedmotion.install_runtime") == []  # none needed now
    prefs_labels = labels(_prefs_log(mod, prefs))
    assert "Runtime: 2 packages" in prefs_labels and "Automatic: Blender's Python with the runtime" in prefs_labels

    shutil.rmtree(tmp / "wheels")  # a second run that ran pip would fail now
    assert bpy.ops.guidedmotion.install_runtime() == {"FINISHED"}
    assert settings.status == "The runtime is set up already (2 packages): nothing to do"

    prefs.worker_python = sys.executable  # the manual path stays: no runtime for a Worker Python that is set
    config = mod.session.config_from_context(bpy.context)
    assert config.python == sys.executable and config.runtime is None


def test_a_runtime_python_runs_the_worker_and_a_change_of_it_asks_for_set_up_again(gm):
    mod, prefs, settings, tmp = gm
    venv.EnvBuilder(with_pip=False).create(tmp / "py")  # another interpreter (pip: the wheel ensurepip carries)
    python = str(tmp / "py" / ("Scripts/python.exe" if os.name == "nt" else "bin/python"))
    prefs.runtime_python = python
    assert len(ops(draw("GUIDEDMOTION_PT_generate"), "guidedmotion.install_runtime")) == 1
    assert bpy.ops.guidedmotion.install_runtime() == {"FINISHED"}, settings.error
    packages = tmp / "runtime" / "packages"
    stamp = mod.runtime.Runtime(packages.parent).stamp()
    assert stamp["python_path"] == python and stamp["blender_python"] is False

    config = mod.session.config_from_context(bpy.context)
    assert config.python is None and config.runtime == str(packages) and config.runtime_python == python
    backend = mod.session.SESSION.get(config)  # built, not started
    assert backend.python == Path(python) and backend.paths == (packages,)
    assert ops(draw("GUIDEDMOTION_PT_generate"), "guidedmotion.install_runtime") == []
    log = _prefs_log(mod, prefs)
    assert f"Automatic: {python} with the runtime" in labels(log)
    assert mod.setup_runtime.runtime_line(prefs) == (f"Runtime: 2 packages on {python}", True)
    assert mod.setup_runtime.describe(config, python) == f"2 packages in {packages}, on {python}"

    prefs.runtime_python = ""  # back to Blender's own Python: that runtime's modules are not for it
    assert not mod.session.SESSION.live
    config = mod.session.config_from_context(bpy.context)
    assert config.runtime is None and config.runtime_python is None
    assert len(ops(draw("GUIDEDMOTION_PT_generate"), "guidedmotion.install_runtime")) == 1
    line, ready = mod.setup_runtime.runtime_line(prefs)
    assert not ready and line.startswith(f"Runtime: made for the Runtime Python {python} (Python ")
    here = f"{sys.version_info.major}.{sys.version_info.minor}"
    assert line.endswith(f"not this Blender's Python {here}: press Set up runtime")
    assert line.replace(" ", "") in "".join(labels(_prefs_log(mod, prefs))).replace(" ", "")  # wrapped
    assert mod.setup_runtime.describe(config) == line[len("Runtime: "):]

    prefs.runtime_python = str(tmp / "nowhere" / "python3")
    with pytest.raises(RuntimeError, match=r"Runtime Python .*nowhere.python3 not found: set Edit › Preferences › "
                                           r"Add-ons › GuidedMotion › Runtime Python to a Python 3\.10 to 3\.13"):
        bpy.ops.guidedmotion.install_runtime()
    assert settings.error.startswith("Runtime Python ") and not settings.busy
    assert mod.runtime.Runtime(packages.parent).stamp() == stamp  # nothing was changed


def test_the_first_press_shows_the_size_then_install_downloads(gm):
    mod, prefs, settings, tmp = gm
    from guidedmotion_addon.driver import run_to_end

    job = mod.setup_runtime.start_setup(bpy.context, go=False)
    assert settings.busy and mod.jobs.SLOT.kind == "runtime"
    assert run_to_end(bpy.context, job, timeout=120) == "DONE"
    est = mod.setup_runtime.SETUP.estimate
    assert est is not None and [f["name"] for f in est.files] == ["gmtiny_a", "gmtiny_b"]
    assert settings.status == f"Set up runtime: {est.text()}; press Install to download it"
    assert est.text().startswith("2 packages, 2 kB to download")
    assert not (tmp / "runtime" / "packages").exists()  # measured, nothing installed
    log = draw("GUIDEDMOTION_PT_generate")
    install, = ops(log, "guidedmotion.install_runtime")
    assert install[3]["text"] == "Install" and install[4].values == {"confirm": True}
    assert f"To download: {est.text()}" in " ".join(labels(log))

    job = mod.setup_runtime.start_setup(bpy.context, go=True)
    assert run_to_end(bpy.context, job, timeout=120) == "DONE"
    assert settings.status.startswith("Runtime set up: 2 packages") and mod.setup_runtime.SETUP.estimate is None


def test_cancel_half_way_leaves_nothing_installed(gm, monkeypatch):
    mod, prefs, settings, tmp = gm
    from guidedmotion_addon.driver import run_to_end

    big = make_wheel(tmp / "served", "gmtiny_big", "1.0", blob=os.urandom(1_500_000))
    (tmp / "req.txt").write_text("gmtiny-big\n")
    monkeypatch.delenv("PIP_NO_INDEX")
    monkeypatch.delenv("PIP_FIND_LINKS")
    with Index([big], chunk=32 * 1024, pause=0.2) as index:  # about 9 s in full
        prefs.index_url = index.url  # the Package Index preference (a loopback mirror needs no online access)
        assert run_to_end(bpy.context, mod.setup_runtime.start_setup(bpy.context, go=False), timeout=120) == "DONE"
        assert mod.setup_runtime.SETUP.estimate.total_bytes == big.stat().st_size
        index.arm()
        job = mod.setup_runtime.start_setup(bpy.context, go=True)
        assert index.downloading.wait(60), settings.error
        assert bpy.ops.guidedmotion.cancel() == {"FINISHED"}  # the panel's Cancel
        assert run_to_end(bpy.context, job, timeout=60) == "CANCELLED"
        assert index.dropped.wait(8) and not index.sent_all.is_set()
    assert settings.status == "Set up runtime cancelled: nothing was installed" and not settings.busy
    assert list((tmp / "runtime").iterdir()) == []
    assert mod.session.config_from_context(bpy.context).runtime is None


def test_online_access_off_refuses_an_index_on_the_internet(gm, monkeypatch):
    mod, prefs, settings, tmp = gm
    if bpy.app.online_access:
        pytest.skip("this Blender has online access on")
    prefs.index_url = "https://pypi.example.org/simple"
    monkeypatch.delenv("PIP_NO_INDEX")
    with pytest.raises(RuntimeError, match=r"Blender's online access is off: turn on Allow Online Access in "
                                           r"Edit › Preferences › System › Network"):
        bpy.ops.guidedmotion.install_runtime()
    assert settings.error.startswith("Blender's online access is off") and not settings.busy
    assert not (tmp / "runtime" / "packages").exists() and mod.setup_runtime.SETUP.estimate is None


def test_no_runtime_and_no_venv_names_set_up_runtime(gm):
    mod, prefs, settings, tmp = gm
    from guidedmotion_addon.checks import NO_RUNTIME, precheck
    from guidedmotion_addon.session import BackendConfig

    problems = precheck(BackendConfig(kind="worker"))
    venv = mod.setup_runtime.automatic_label(prefs)
    if venv.startswith("Automatic: no runtime yet"):  # an installed extension: no checkout's .venv
        assert problems == [NO_RUNTIME]
    else:
        assert problems == [] and venv.endswith("(no runtime set up)")
    assert NO_RUNTIME.startswith("No runtime for the model yet: press Set up runtime in Edit › Preferences › "
                                 "Add-ons › GuidedMotion")


@pytest.mark.slow
@pytest.mark.skipif(not TORCH_HERE, reason="the worker runs on this Python (Blender's), which needs torch for the model")
def test_check_and_the_first_parse_on_the_runtime(gm, random_model, tmp_path_factory):
    mod, prefs, settings, tmp = gm
    from guidedmotion_addon.driver import run_to_end

    prefs.model_dir, prefs.device = str(random_model(tmp_path_factory.mktemp("model"), preset="tiny")), "CPU"
    assert bpy.ops.guidedmotion.install_runtime() == {"FINISHED"}
    assert bpy.ops.guidedmotion.check_backend() == {"FINISHED"}, settings.error
    lines = prefs.check_report.splitlines()
    assert prefs.check_ok and lines[0].startswith(f"Python {sys.version.split()[0]} ({sys.executable})")
    assert lines[1].startswith("torch ") and lines[3].startswith("Model: ") and lines[3].endswith(" on cpu")
    assert lines[-1] == f"Runtime: 2 packages in {tmp / 'runtime' / 'packages'}"

    mod.session.SESSION.close()  # a fresh start: the first Parse loads the model
    settings.prompt = "a person walks forward then waves"
    job = mod.generation.start_parse(bpy.context)
    seen = set()
    while not job.done:
        mod.generation.poll_job(bpy.context)
        seen.add(settings.status.split(" (")[0])
        time.sleep(0.02)
    assert "Parse: loading the model" in seen
    assert run_to_end(bpy.context, job) == "DONE" and len(settings.actions) == 2
