"""get_backend and the in-process backend on a random-weight model in the real format."""
from __future__ import annotations

import threading

import numpy as np
import pytest

from blender_ops.backend import GenerationOutput, InProcessBackend, get_backend
from blender_ops.errors import BackendError, GenerationCancelled
from blender_ops.worker_client import WorkerBackend

PROMPT = "a person walks forward then sits down"


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory, random_model):
    return random_model(tmp_path_factory.mktemp("model") / "tiny", preset="tiny")


def test_choosing_a_backend(tmp_path):
    model_dir = tmp_path / "model"  # backends check the folder now and load it on first use
    model_dir.mkdir()
    (model_dir / "config.json").write_text("{}")
    from tests.conftest import TORCH_HERE  # "auto" runs in-process where torch imports, else in a worker

    assert isinstance(get_backend("auto", model_dir=model_dir), InProcessBackend if TORCH_HERE else WorkerBackend)
    w = get_backend("auto", python="/usr/bin/python3", model_dir=model_dir)
    assert isinstance(w, WorkerBackend) and not w.running  # the worker starts on first use
    assert isinstance(get_backend("worker", model_dir=model_dir), WorkerBackend)
    with pytest.raises(BackendError, match="unknown backend 'gpu'"):
        get_backend("gpu")
    if not TORCH_HERE:  # the in-process backend says what this Python lacks, and what to use instead
        with pytest.raises(BackendError, match="torch.* not installed in .*use the worker backend"):
            get_backend("inprocess", model_dir=model_dir)
        return
    with pytest.raises(BackendError, match=r"model folder .*missing not found"):
        get_backend("inprocess", model_dir=tmp_path / "missing")
    with pytest.raises(BackendError, match="not a model folder: config.json is missing"):
        get_backend("inprocess", model_dir=tmp_path)


@pytest.mark.slow
def test_in_process_parse_generate_cancel(model_dir):
    pytest.importorskip("torch", reason="the in-process backend needs torch in this Python")
    backend = get_backend("inprocess", model_dir=model_dir, device="cpu")
    info = backend.check()
    assert info["backend"] == "inprocess" and info["core"] is True and info["torch"]
    parsed = backend.parse(PROMPT)
    assert [a["verb"] for a in parsed["actions"]] == ["walk", "sit down"]
    assert set(parsed["actions"][0]) >= {"verb", "text", "local_description", "weight"}
    seen = []
    out = backend.generate(PROMPT, seed=2, n_frames=30, steps=(3, 3, 3), progress=lambda *a: seen.append(a))
    assert isinstance(out, GenerationOutput) and out.joints.shape == (30, 22, 3) and out.joints.dtype == np.float32
    assert out.fps == 20 and len(out.lambdas) == 2 and seen[-1] == ("specific", 3, 3)
    again = backend.generate(PROMPT, seed=2, n_frames=30, steps=(3, 3, 3))
    np.testing.assert_array_equal(out.joints, again.joints)
    stop = threading.Event()
    stop.set()
    with pytest.raises(GenerationCancelled):
        backend.generate(PROMPT, seed=2, n_frames=30, steps=(3, 3, 3), cancel=stop)
    with pytest.raises(ValueError, match="non-empty description"):
        backend.generate("   ")
    backend.close()
