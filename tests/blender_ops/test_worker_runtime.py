"""Which Python the worker runs on: a Worker Python the user set, else the Python the add-on's runtime
was set up with (the Runtime Python, else the one running this code, Blender's own) with the runtime's
packages on its PYTHONPATH, else the checkout's .venv."""
from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

from blender_ops.backend import get_backend
from blender_ops.backend_base import ROOT
from blender_ops.errors import BackendError
from blender_ops.worker_client import WorkerBackend, choose_python, default_python
from tests.conftest import TORCH_HERE


@pytest.fixture()
def fake_model(tmp_path) -> Path:
    (tmp_path / "model").mkdir()
    (tmp_path / "model" / "config.json").write_text("{}")
    return tmp_path / "model"


def test_the_interpreter_choice(tmp_path):
    packages = tmp_path / "runtime" / "packages"
    assert choose_python() == (default_python(), (), "venv")
    assert choose_python(None, packages) == (Path(sys.executable), (packages,), "runtime")
    assert choose_python("~/py/bin/python", packages) == (Path("~/py/bin/python").expanduser(), (), "manual")
    runtime_python = "/usr/bin/python3.11"  # the Runtime Python the runtime was set up with
    assert choose_python(None, packages, runtime_python) == (Path(runtime_python), (packages,), "runtime")
    assert choose_python(None, None, runtime_python) == (default_python(), (), "venv")  # no runtime: no use for it
    assert choose_python("/opt/py/bin/python", packages, runtime_python)[2] == "manual"


def test_the_runtime_goes_on_the_workers_path_after_core(tmp_path, fake_model, monkeypatch):
    packages = tmp_path / "packages"
    packages.mkdir()
    monkeypatch.setenv("PYTHONPATH", "/somewhere/else")
    monkeypatch.setenv("PYTHONHOME", "/blender/python")
    w = get_backend("worker", model_dir=fake_model, runtime=packages)
    assert isinstance(w, WorkerBackend) and w.python == Path(sys.executable) and w.source == "runtime"
    env = w.environment()
    assert env["PYTHONPATH"].split(os.pathsep) == [str(ROOT), str(packages), "/somewhere/else"]
    assert "PYTHONHOME" not in env
    other = get_backend("worker", model_dir=fake_model, runtime=packages, runtime_python="/usr/bin/python3.11")
    assert other.python == Path("/usr/bin/python3.11") and other.environment()["PYTHONPATH"] == env["PYTHONPATH"]
    manual = WorkerBackend(python=sys.executable, model_dir=fake_model, runtime=packages)
    assert manual.environment()["PYTHONPATH"].split(os.pathsep)[:2] == [str(ROOT), "/somewhere/else"]


def test_a_runtime_folder_that_is_gone_says_set_up_runtime(tmp_path, fake_model):
    w = WorkerBackend(model_dir=fake_model, runtime=tmp_path / "gone" / "packages")
    with pytest.raises(BackendError, match=r"the runtime folder .*gone.* is gone: press Set up runtime in "
                                           r"Edit › Preferences › Add-ons › GuidedMotion"):
        w.check()
    assert not w.running
    packages = tmp_path / "packages"
    packages.mkdir()
    w = WorkerBackend(model_dir=fake_model, runtime=packages, runtime_python=tmp_path / "removed" / "python3.11")
    with pytest.raises(BackendError, match=r"the runtime's Python .*removed.python3\.11 is gone: set Runtime Python"):
        w.check()


@pytest.mark.slow
@pytest.mark.skipif(not TORCH_HERE, reason="the worker runs on this Python, which needs torch for the model")
def test_the_worker_runs_on_this_python_with_the_runtime(tmp_path_factory):
    from core.models import save_random_model

    model = save_random_model(tmp_path_factory.mktemp("model") / "tiny", preset="tiny")
    packages = tmp_path_factory.mktemp("runtime") / "packages"
    packages.mkdir()
    w = WorkerBackend(model_dir=model, device="cpu", runtime=packages)
    try:
        assert not w.warm
        info = w.check()
        assert w.warm and info["python"] == sys.executable and info["torch"] and info["model"]["device"] == "cpu"
    finally:
        w.close()
    assert not w.warm
