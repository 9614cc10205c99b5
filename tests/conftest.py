"""Shared fixtures: paths to the real reference data beside the checkout, the Blender side's
environment (which Python serves the model, a random model made by it, the real Blender binary), and
the rule that with CI=true a real-Blender test that cannot run fails instead of skipping."""
from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("GM_SHARED", ROOT.parent / "shared"))
DATA = SHARED / "data"
CHROOT_SCRIPT = ROOT / "scripts" / "blender_chroot.sh"
# CI sets CI=true; there a missing Blender is a broken set-up, not a reason to skip.
CI = os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")
# torch inside this Python: the bpy 5.0 wheel in .venv has it, Blender 4.3's and bpy 5.1+'s Python 3.13 not.
TORCH_HERE = importlib.util.find_spec("torch") is not None


def cannot_run(reason: str):
    """A real-Blender test that cannot run here: skip with the reason locally, fail under CI=true."""
    if CI:
        pytest.fail(f"{reason} (CI=true: a real-Blender test that cannot run is a failure)", pytrace=False)
    pytest.skip(reason)


def pytest_configure(config):
    config.addinivalue_line("markers", "inprocess: runs the model inside Blender's Python (needs torch there); "
                            "deselected where this Python has no torch")


def pytest_report_header(config):
    bpy_line = "no bpy"
    if importlib.util.find_spec("bpy") is not None:
        from importlib.metadata import PackageNotFoundError, version
        try:
            bpy_line = f"bpy {version('bpy')}"
        except PackageNotFoundError:
            bpy_line = "bpy (Blender's own)"
    worker = "this Python" if TORCH_HERE else _worker_python_path()
    return (f"guidedmotion: {bpy_line} on Python {sys.version.split()[0]}; torch here: {'yes' if TORCH_HERE else 'no'};"
            f" worker Python: {worker}; CI={'true' if CI else 'false'}")


def pytest_collection_modifyitems(config, items):
    if TORCH_HERE:
        return
    # Blender without torch in its Python: the in-process backend is not on offer there (the add-on
    # picks the worker), so those tests do not apply, as opposed to "cannot run".
    drop = [it for it in items if it.get_closest_marker("inprocess")]
    if drop:
        config.hook.pytest_deselected(items=drop)
        items[:] = [it for it in items if not it.get_closest_marker("inprocess")]


@pytest.hookimpl(wrapper=True)
def pytest_make_collect_report(collector):
    report = yield
    # A test module that skips as a whole (importorskip("bpy")) cannot run: under CI that is a failure.
    if CI and report.skipped and isinstance(collector, pytest.Module):
        report.outcome = "failed"
        report.longrepr = f"CI=true: {collector.nodeid} cannot run here: {_skip_reason(report)}"
    return report


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    report = yield
    # Safety net for real-binary tests that skip on their own (pytest.skip in a test or its fixture).
    if CI and report.skipped and item.get_closest_marker("blender_binary") and not hasattr(report, "wasxfail"):
        report.outcome = "failed"
        report.longrepr = f"CI=true: a real-Blender test may not skip: {_skip_reason(report)}"
    return report


def _skip_reason(report) -> str:
    lr = report.longrepr
    return lr[2] if isinstance(lr, tuple) and len(lr) == 3 else str(lr)


def _worker_python_path() -> Path:
    """The Python the worker backend runs the model in when this one has no torch: GM_WORKER_PYTHON,
    else the project's .venv (what a user points the add-on's preferences at)."""
    return Path(os.environ.get("GM_WORKER_PYTHON") or ROOT / ".venv" / "bin" / "python")


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not DATA.is_dir():
        pytest.fail(f"shared data not found at {DATA}; set GM_SHARED to the shared/ folder")
    return DATA


@pytest.fixture(scope="session")
def default_pipe():
    """The shipped model (models/default) on the CPU, loaded once for the tests that judge its motion."""
    from core.pipeline import GuidedMotionPipeline

    model = ROOT / "models" / "default"
    if not (model / "manifest.json").is_file():
        pytest.fail(f"no trained model at {model}: train and export it (scripts/train_default.sh)")
    return GuidedMotionPipeline.from_pretrained(model, device="cpu")


@pytest.fixture(scope="session")
def hml3d_ref(shared_data) -> Path:
    return shared_data / "humanml3d-reference"


@pytest.fixture(scope="session")
def bandai_src(shared_data) -> Path:
    return shared_data / "bandai-namco"


@pytest.fixture(scope="module")
def ref_joints(hml3d_ref):
    """The real HumanML3D sample 012314 as joints (170, 22, 3), metres, 20 fps."""
    import numpy as np

    return np.load(hml3d_ref / "new_joints" / "012314.npy", allow_pickle=False).astype(np.float32)


@pytest.fixture
def scene():
    """A factory-empty bpy scene at 20 fps (tests that use it import bpy with importorskip)."""
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.render.fps, sc.render.fps_base = 20, 1.0
    return sc


@pytest.fixture(scope="module")
def joints(ref_joints):
    return ref_joints


@pytest.fixture(scope="session")
def bpy_version() -> tuple[int, int, int]:
    """The Blender version this test run runs against (bpy.app.version)."""
    bpy = pytest.importorskip("bpy")
    return tuple(bpy.app.version)


@pytest.fixture(scope="session")
def worker_python() -> str:
    """The Python that serves the model to the add-on's worker backend: this one where it has torch
    (.venv with the bpy 5.0 wheel), else the project's .venv (bpy 5.1+ on Python 3.13, like a
    user's Blender)."""
    if TORCH_HERE and not os.environ.get("GM_WORKER_PYTHON"):
        return sys.executable
    python = _worker_python_path()
    if not os.access(python, os.X_OK):
        cannot_run(f"worker Python {python} not found: run scripts/bootstrap.sh (or set GM_WORKER_PYTHON)")
    return str(python)


@pytest.fixture(scope="session")
def random_model(worker_python):
    """make(folder, preset="tiny") -> a random-weight model folder in the real format, written by
    core.models.save_random_model here or, where this Python has no torch, by the worker Python."""
    def make(folder, preset: str = "tiny") -> Path:
        if TORCH_HERE:
            from core.models import save_random_model

            return Path(save_random_model(folder, preset=preset))
        code = ("import sys; from core.models import save_random_model; "
                "print(save_random_model(sys.argv[1], preset=sys.argv[2]))")
        r = subprocess.run([worker_python, "-c", code, str(folder), preset], cwd=ROOT, capture_output=True,
                           text=True, timeout=300)
        assert r.returncode == 0, f"save_random_model in {worker_python} failed:\n{r.stderr[-3000:]}"
        return Path(r.stdout.strip().splitlines()[-1])

    return make


@pytest.fixture(scope="session")
def blender_chroot() -> Path:
    """scripts/blender_chroot.sh with its chroot built (Debian trixie's Blender 4.3.2): built here on
    first use (root; installs debootstrap with apt when missing), else skip, or fail under CI=true."""
    r = subprocess.run(["bash", str(CHROOT_SCRIPT), "build"], capture_output=True, text=True, timeout=1800)
    if r.returncode != 0:
        cannot_run(f"cannot build the Blender chroot here: {(r.stderr.strip().splitlines() or ['no output'])[-1]}")
    probe = subprocess.run(["bash", str(CHROOT_SCRIPT), "run", "--", "blender", "--version"], capture_output=True,
                           text=True, timeout=300)
    if probe.returncode != 0 or not probe.stdout.startswith("Blender "):
        cannot_run(f"the chroot's blender does not start: {(probe.stderr.strip() or probe.stdout.strip())[-300:]}")
    return CHROOT_SCRIPT


@pytest.fixture(scope="module")
def one_torch_thread():
    """torch on one thread for a module: on 2 shared cores two OpenMP threads fighting other jobs
    run ~20x slower than one."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
