"""The Runtime Python preference without Blender (guidedmotion_addon/runtime.py): Set up runtime with another
interpreter than the one running the add-on, as a Linux distribution's Blender needs when its Python has no
pip. Real pip installs the tiny wheels with that interpreter; the stamp names it, the runtime is ready for it
alone, the worker is chosen to run on it with the packages on its path (and imports them there), another
version gets a plan of its own, a path that is no Python is refused with where to set it, and no pip says
to set Runtime Python."""
from __future__ import annotations

import glob
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

from blender_ops.worker_client import WorkerBackend, choose_python
from tests.addon.tiny_wheels import ROOT, load_runtime, pip_env

rt = load_runtime()
HERE = f"{sys.version_info.major}.{sys.version_info.minor}"
WHERE = "Edit › Preferences › Add-ons › GuidedMotion › Runtime Python"
posix_only = pytest.mark.skipif(os.name == "nt", reason="stands in for a Python with a shell script")


@pytest.fixture(scope="module")
def venv_python(tmp_path_factory) -> str:
    """A venv of this Python made in tmp, with pip (what `python3.11 -m venv` gives): the same version,
    another interpreter."""
    folder = tmp_path_factory.mktemp("runtime-python") / "venv"
    venv.EnvBuilder(with_pip=True).create(folder)
    return str(folder / ("Scripts/python.exe" if os.name == "nt" else "bin/python"))


@pytest.fixture(scope="module")
def other_version() -> str:
    """A Python 3.10-3.13 of another version than this one, with pip (pyenv's, else one on PATH)."""
    for minor in (13, 12, 10, 11):
        tag = f"3.{minor}"
        if tag == HERE:
            continue
        found = sorted(glob.glob(os.path.expanduser(f"~/.pyenv/versions/{tag}.*/bin/python{tag}")))
        for python in filter(None, found + [shutil.which(f"python{tag}")]):
            if subprocess.run([python, "-c", "import pip"], capture_output=True).returncode == 0:
                return python
    pytest.skip(f"no Python 3.10-3.13 with pip but this {HERE} here (pyenv or PATH)")


@pytest.fixture()
def fake_model(tmp_path) -> Path:
    (tmp_path / "model").mkdir()
    (tmp_path / "model" / "config.json").write_text("{}")
    return tmp_path / "model"


def plan_for(tmp_path, *requirements: str, **kw):
    req = tmp_path / f"req-{abs(hash(requirements))}.txt"
    req.write_text("\n".join(requirements) + "\n")
    return rt.make_plan(requirements_file=req, **kw)


def test_a_runtime_python_installs_the_runtime_and_the_worker_runs_on_it(tmp_path, wheels, venv_python, fake_model,
                                                                          monkeypatch):
    env = pip_env(tmp_path, PIP_NO_INDEX="1", PIP_FIND_LINKS=str(wheels))
    plan = plan_for(tmp_path, "gmtiny-a", python=venv_python)
    assert rt.pip_command(venv_python, env) == [venv_python, "-s", "-m", "pip"]  # the venv's own pip
    root = tmp_path / "runtime"
    packages = root / "packages"
    stamp = rt.install(plan, root, env=env)
    assert stamp["packages"] == {"gmtiny-a": "1.0", "gmtiny-b": "1.2"}
    assert stamp["python_path"] == venv_python and stamp["python"] == HERE and stamp["blender_python"] is False
    assert json.loads((packages / rt.STAMP).read_text())["python_path"] == venv_python
    runtime = rt.Runtime(root, venv_python)
    assert runtime.ready() and runtime.current(plan) == stamp
    assert runtime.describe() == f"2 packages in {packages}, on {venv_python}"

    # Blender's own Python (the preference emptied; here: this one) does not take it
    own = rt.Runtime(root)
    assert not own.ready() and not rt.Runtime(root, sys.executable).ready()
    assert own.current(plan_for(tmp_path, "gmtiny-a")) is None
    assert own.describe() == (f"made for the Runtime Python {venv_python} (Python {HERE} on "
                              f"{sysconfig.get_platform()}), not this Blender's Python {HERE}: press Set up runtime")

    monkeypatch.setenv("GUIDEDMOTION_RUNTIME", str(root))  # runtime_root() without Blender
    assert rt.ready_runtime(venv_python) == (str(packages), venv_python)
    assert rt.ready_runtime() is None and rt.ready_packages() is None
    assert choose_python(None, *rt.ready_runtime(venv_python)) == (Path(venv_python), (packages,), "runtime")
    worker = WorkerBackend(model_dir=fake_model, runtime=packages, runtime_python=venv_python)
    assert worker.python == Path(venv_python) and worker.source == "runtime"
    # that interpreter with the worker's environment imports the runtime's packages
    probe = "import json, sys, gmtiny_a; print(json.dumps([sys.executable, gmtiny_a.__file__]))"
    out = subprocess.run([str(worker.python), "-c", probe], env=worker.environment(), cwd=ROOT, capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    executable, module = json.loads(out.stdout)
    assert executable == venv_python and Path(module) == packages / "gmtiny_a" / "__init__.py"

    # back to Blender's own Python: installed again, with it; the venv's is then not ready
    again = rt.install(plan_for(tmp_path, "gmtiny-a"), root, env=env)
    assert "already" not in again and again["blender_python"] is True and again["python_path"] == sys.executable
    assert rt.ready_runtime() == (str(packages), None) and rt.ready_runtime(venv_python) is None
    assert rt.Runtime(root, venv_python).describe() == (
        f"made for Blender's Python (Python {HERE} on {sysconfig.get_platform()}), not the Runtime Python "
        f"{venv_python} ({HERE}): press Set up runtime")


def test_another_python_version_gets_a_runtime_of_its_own(tmp_path, wheels, other_version):
    env = pip_env(tmp_path, PIP_NO_INDEX="1", PIP_FIND_LINKS=str(wheels))
    info = rt.interpreter(other_version)
    tag = info["python"]
    assert tag != HERE and os.path.isabs(info["executable"])
    plan = plan_for(tmp_path, "gmtiny-a", python=other_version)
    assert plan.key != plan_for(tmp_path, "gmtiny-a").key  # another version, another install
    root = tmp_path / "runtime"
    stamp = rt.install(plan, root, env=env)
    # a pyenv shim names the interpreter it runs: the stamp has that one, which the worker then runs
    assert stamp["python"] == tag and stamp["python_path"] == info["executable"] and not stamp["blender_python"]
    assert rt.Runtime(root, other_version).ready() and not rt.Runtime(root).ready()
    assert f"made for the Runtime Python {info['executable']} (Python {tag} on " in rt.Runtime(root).describe()
    assert rt.make_plan("CPU", python=other_version, gpu="").key != rt.make_plan("CPU", gpu="").key


def test_the_lock_is_read_for_the_runtime_pythons_version():
    old, new = rt.locked_versions(python_version=(3, 11)), rt.locked_versions(python_version=(3, 13))
    assert old["numpy"] != new["numpy"] and old["torch"] == new["torch"]  # numpy's pin splits at 3.12
    assert rt.locked_versions() == rt.locked_versions(python_version=sys.version_info[:2])


@posix_only
@pytest.mark.parametrize("what, said", [
    ("missing", "not found"),
    ("folder", "is not an executable file"),
    ("not executable", "is not an executable file"),
    ("not a python", "is not a Python (this is not python)"),
])
def test_a_path_that_is_no_python_is_refused_saying_where_to_set_it(tmp_path, monkeypatch, what, said):
    path = tmp_path / "python3"
    if what == "folder":
        path.mkdir()
    elif what == "not executable":
        path.write_text("#!/bin/sh\nexit 0\n")
    elif what == "not a python":
        path.write_text("#!/bin/sh\necho 'this is not python' >&2\nexit 2\n")
        path.chmod(0o755)
    with pytest.raises(rt.SetupError) as err:
        rt.make_plan("CPU", python=str(path), gpu="")
    message = str(err.value)
    assert err.value.kind == "python" and message.startswith(f"Runtime Python {path} {said}")
    assert message.endswith(f": set {WHERE} to a Python 3.10 to 3.13 with pip (e.g. /usr/bin/python3.11), or "
                            "empty it for Blender's own Python")
    # a runtime there is not ready for it, and its description is that message
    root = tmp_path / "runtime"
    (root / "packages").mkdir(parents=True)
    (root / "packages" / rt.STAMP).write_text(json.dumps({"python": HERE, "platform": sysconfig.get_platform()}))
    assert rt.Runtime(root).ready() and not rt.Runtime(root, str(path)).ready()
    assert rt.Runtime(root, str(path)).describe() == message
    monkeypatch.setenv("GUIDEDMOTION_RUNTIME", str(root))
    assert rt.ready_runtime(str(path)) is None


def test_a_python_of_a_version_the_runtime_has_no_packages_for_is_refused():
    old = next(iter(sorted(glob.glob(os.path.expanduser("~/.pyenv/versions/3.9.*/bin/python3.9")))), None)
    old = old or shutil.which("python3.9")
    if old is None:
        pytest.skip("no Python 3.9 here (pyenv or PATH)")
    with pytest.raises(rt.SetupError) as err:
        rt.interpreter(old)
    assert err.value.kind == "python"
    assert str(err.value).startswith(f"Runtime Python {old} is Python 3.9, which the runtime has no packages for: set "
                                     f"{WHERE} to a Python 3.10 to 3.13")


@posix_only
def test_no_pip_says_to_set_runtime_python(tmp_path, monkeypatch):
    # answers pip_command's probe with nothing: no pip module and no pip wheel of ensurepip's
    bare = tmp_path / "python3"
    bare.write_text("#!/bin/sh\nexit 0\n")
    bare.chmod(0o755)
    with pytest.raises(rt.SetupError) as err:
        rt.pip_command(str(bare))
    assert err.value.kind == "pip"
    assert str(err.value).startswith(f"The Runtime Python ({bare}) cannot install packages: it has no pip")
    assert f"set {WHERE} to a Python that has pip, then press Set up runtime again" in str(err.value)

    monkeypatch.setattr(sys, "executable", str(bare))  # as Blender's own Python: a distribution's, without pip
    with pytest.raises(rt.SetupError) as err:
        rt.pip_command()
    assert str(err.value).startswith(f"Blender's Python ({bare}) cannot install packages: it has no pip")
    assert f"Set {WHERE} to a Python 3.10 to 3.13 that has pip (a Linux distribution's Blender: e.g. " \
           "/usr/bin/python3.11 with python3-pip) and press Set up runtime again" in str(err.value)
