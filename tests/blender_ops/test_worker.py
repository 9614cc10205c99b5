"""The worker process (core.worker) and its client (blender_ops.worker_client): protocol framing,
a real worker on a random-weight model (check, parse, generate parity with in-process, progress,
cancel), and failures: missing packages, missing Python, crash, stuck worker killed."""
from __future__ import annotations

import io
import json
import os
import re
import shutil
import signal
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from blender_ops.errors import BackendError, GenerationCancelled
from blender_ops.worker_client import WorkerBackend
from core.worker import PROTOCOL, ProtocolError, encode_message, read_message

PROMPT = "a person walks forward then sits down"
FAST = dict(seed=3, n_frames=40, steps=(4, 4, 4))


# ------------------------------------------------------------------------------------ framing

def test_framing_round_trip():
    joints = np.arange(2 * 22 * 3, dtype=np.float64).reshape(2, 22, 3) / 7
    data = encode_message({"type": "result", "id": 4, "text": "süß"}, {"joints": joints, "w": np.ones(3)})
    n = int.from_bytes(data[:4], "little")  # length prefix, then that many bytes of JSON, then the arrays
    assert json.loads(data[4:4 + n])["arrays"][0] == {"name": "joints", "dtype": "<f4", "shape": [2, 22, 3], "nbytes": 528}
    assert len(data) == 4 + n + 528 + 12
    stream = io.BytesIO(data + encode_message({"type": "bye"}))
    header, arrays = read_message(stream)
    assert header == {"type": "result", "id": 4, "text": "süß"}
    assert arrays["joints"].dtype == np.float32 and arrays["joints"].shape == (2, 22, 3)
    np.testing.assert_array_equal(arrays["joints"], joints.astype(np.float32))
    assert read_message(stream) == ({"type": "bye"}, {})
    assert read_message(stream) is None  # clean end


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d[:-5], "stream ended inside array"),
    (lambda d: d[:2], "inside a message length"),
    (lambda d: (2**30).to_bytes(4, "little") + d[4:], "larger than"),
    (lambda d: (3).to_bytes(4, "little") + b"abc", "not JSON"),
])
def test_framing_rejects_broken_streams(mutate, message):
    data = encode_message({"type": "result"}, {"joints": np.zeros((3, 22, 3))})
    with pytest.raises(ProtocolError, match=message):
        read_message(io.BytesIO(mutate(data)))


def test_framing_rejects_other_dtypes():
    raw = b'{"type":"x","arrays":[{"name":"a","dtype":"<f8","shape":[1],"nbytes":8}]}'
    with pytest.raises(ProtocolError, match="only little-endian float32"):
        read_message(io.BytesIO(len(raw).to_bytes(4, "little") + raw + bytes(8)))


# ------------------------------------------------------------------------------- failures

@pytest.fixture
def fake_model(tmp_path) -> Path:
    """Enough of a model folder for the client's checks; these workers never get to load it."""
    (tmp_path / "model").mkdir()
    (tmp_path / "model" / "config.json").write_text("{}")
    return tmp_path / "model"


def _python_without_torch() -> str | None:
    for cand in ("/usr/bin/python3", shutil.which("python3")):
        if cand and os.path.exists(cand):
            probe = subprocess.run([cand, "-c", "import torch"], capture_output=True)
            if probe.returncode != 0:
                return cand
    return None


def test_missing_package_is_named(fake_model):
    python = _python_without_torch()
    if python is None:
        pytest.skip("every python3 on this machine has torch; no interpreter to show a missing package with")
    with WorkerBackend(python=python, model_dir=fake_model) as w:
        with pytest.raises(BackendError, match=rf"torch.* not installed in .*: run scripts/bootstrap.sh"):
            w.check()
        assert not w.running


def test_missing_python(fake_model, tmp_path):
    with pytest.raises(BackendError, match=r"worker Python .*nope/python not found: run scripts/bootstrap.sh"):
        WorkerBackend(python=tmp_path / "nope" / "python", model_dir=fake_model).check()


def test_missing_model_folder(tmp_path):
    with pytest.raises(BackendError, match=r"model folder .*absent not found"):
        WorkerBackend(model_dir=tmp_path / "absent")


def _script(tmp_path, name, body) -> Path:
    path = tmp_path / name
    path.write_text("#!/bin/sh\n" + body + "\n")
    path.chmod(0o755)
    return path


def test_crash_at_start_reports_exit_code_and_stderr(fake_model, tmp_path):
    python = _script(tmp_path, "crashing-python", 'echo "ImportError: libfoo.so missing" >&2; exit 7')
    with pytest.raises(BackendError, match=r"(?s)exited with code 7 .*libfoo.so missing"):
        WorkerBackend(python=python, model_dir=fake_model).check()


def test_stuck_worker_is_killed(fake_model, tmp_path):
    python = _script(tmp_path, "stuck-python", "exec sleep 300")
    w = WorkerBackend(python=python, model_dir=fake_model, hello_timeout=1.5)
    t0 = time.monotonic()
    with pytest.raises(BackendError, match=r"longer than 2 s to start .*stuck and was killed"):
        w.check()
    assert time.monotonic() - t0 < 10
    with pytest.raises(ProcessLookupError):
        os.kill(w.last_pid, 0)


def test_garbage_on_stdout_is_reported(fake_model, tmp_path):
    python = _script(tmp_path, "chatty-python", "echo 'Welcome to my Python!'; sleep 5")
    with pytest.raises(BackendError, match="garbled message"):
        WorkerBackend(python=python, model_dir=fake_model, hello_timeout=5).check()


# ------------------------------------------------------------------------- a real worker

@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    from core.models import save_random_model

    return save_random_model(tmp_path_factory.mktemp("model") / "tiny", preset="tiny")


@pytest.fixture(scope="module")
def worker(model_dir):
    w = WorkerBackend(model_dir=model_dir, device="cpu")
    yield w
    w.close()


@pytest.mark.slow
def test_check_and_parse(worker):
    info = worker.check()
    assert info["backend"] == "worker" and info["protocol"] == PROTOCOL and info["core"] is True
    assert info["torch"] and info["python"].endswith("python") and info["model"]["device"] == "cpu"
    parsed = worker.parse(PROMPT)
    assert [a["verb"] for a in parsed["actions"]] == ["walk", "sit down"]
    assert all(0 <= a["lambda"] == a["weight"] <= 1 for a in parsed["actions"]) and parsed["graph"]["text"] == PROMPT


@pytest.mark.slow
def test_generate_matches_in_process_and_reports_progress(worker, model_dir):
    from blender_ops.backend import InProcessBackend

    progress = []
    out = worker.generate(PROMPT, progress=lambda *a: progress.append(a), **FAST)
    again = worker.generate(PROMPT, **FAST)
    assert out.joints.shape == (40, 22, 3) and out.joints.dtype == np.float32
    np.testing.assert_array_equal(out.joints, again.joints)  # same seed, same motion
    local = InProcessBackend(model_dir=model_dir, device="cpu").generate(PROMPT, **FAST)
    np.testing.assert_allclose(out.joints, local.joints, atol=1e-5)
    assert out.lambdas == pytest.approx(local.lambdas) and [a["verb"] for a in out.actions] == ["walk", "sit down"]
    levels = [p[0] for p in progress]
    assert {"motion", "action", "specific"} <= set(levels) and progress[-1] == ("specific", 4, 4)
    weighted = worker.generate(PROMPT, lambdas={"walk": 0.0}, **FAST)
    assert weighted.lambdas[0] == 0.0
    with pytest.raises(ValueError, match="lambdas"):
        worker.generate(PROMPT, lambdas=[1.0, 2.0, 3.0], **FAST)


@pytest.mark.slow
def test_cancel_stops_a_generation_and_the_worker_keeps_serving(worker):
    worker.check()  # started (whichever test runs first)
    pid_before = worker.pid
    cancel = threading.Event()

    def progress(level, step, total):
        if level == "action":
            cancel.set()

    t0 = time.monotonic()
    with pytest.raises(GenerationCancelled):
        worker.generate(PROMPT, seed=1, n_frames=196, steps=(5, 900, 900), progress=progress, cancel=cancel)
    assert time.monotonic() - t0 < 30
    assert worker.pid == pid_before and worker.generate(PROMPT, **FAST).joints.shape == (40, 22, 3)


@pytest.mark.slow
def test_crash_mid_request_then_stuck_worker(worker):
    worker.check()
    crashed_pid = worker.pid

    def kill_it(level, step, total):
        os.kill(crashed_pid, signal.SIGKILL)

    with pytest.raises(BackendError, match="killed by signal 9"):
        worker.generate(PROMPT, seed=1, n_frames=196, steps=(200, 200, 200), progress=kill_it)
    # the next request starts a fresh worker; then freeze it to play a stuck one
    assert worker.parse("a person jumps")["actions"][0]["verb"] == "jump"
    fresh = worker.pid
    assert fresh != crashed_pid
    os.kill(fresh, signal.SIGSTOP)
    worker.stall_timeout = 1.0
    try:
        with pytest.raises(BackendError, match="without a word .*stuck.*killed"):
            worker.check()
    finally:
        worker.stall_timeout = 300.0
    with pytest.raises(ProcessLookupError):
        os.kill(fresh, 0)


@pytest.mark.slow
def test_close_does_not_wait_for_a_busy_worker(model_dir):
    w = WorkerBackend(model_dir=model_dir, device="cpu")
    w.check()
    errors = []

    def long_job():
        try:
            w.generate(PROMPT, seed=1, n_frames=196, steps=(900, 900, 900))
        except BackendError as exc:
            errors.append(exc)

    job = threading.Thread(target=long_job)
    job.start()
    time.sleep(1.0)
    t0 = time.monotonic()
    w.close()  # from "the main thread" while the job thread waits on the worker
    assert time.monotonic() - t0 < 5
    job.join(30)
    assert not job.is_alive() and errors
    assert re.search("killed by signal 9|backend was closed", str(errors[0]))


# ------------------------------------------- protocol 2 fields, spoken to the worker directly

class _RawWorker:
    """python -m core.worker on pipes, spoken to with the shared framing (no client in between)."""

    def __init__(self, model_dir):
        import sys

        root = Path(__file__).resolve().parents[2]
        env = dict(os.environ, PYTHONPATH=str(root), HF_HUB_OFFLINE="1", TRANSFORMERS_OFFLINE="1")
        self.proc = subprocess.Popen([sys.executable, "-m", "core.worker", "--model", str(model_dir), "--device", "cpu"],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                     cwd=root, env=env)
        self.hello, _ = read_message(self.proc.stdout)
        self.ready, _ = read_message(self.proc.stdout)
        self.next_id = 0

    def request(self, header, arrays=None):
        self.next_id += 1
        self.proc.stdin.write(encode_message({**header, "id": self.next_id}, arrays))
        self.proc.stdin.flush()
        while True:
            reply, arrays_in = read_message(self.proc.stdout)
            if reply["type"] != "progress":
                assert reply["id"] == self.next_id
                return reply, arrays_in

    def close(self):
        self.proc.stdin.write(encode_message({"type": "shutdown"}))
        self.proc.stdin.close()
        self.proc.wait(30)


@pytest.fixture(scope="module")
def raw_worker(model_dir):
    w = _RawWorker(model_dir)
    yield w
    w.close()


@pytest.mark.slow
def test_protocol_2_variants_ranges_known(raw_worker, model_dir, ref_joints, tmp_path):
    from core.motion.bvh import save_bvh
    from core.pipeline import GuidedMotionPipeline

    assert raw_worker.hello["protocol"] == PROTOCOL == 2 and raw_worker.ready["type"] == "ready"
    parsed, _ = raw_worker.request({"type": "parse", "text": "a person juggles then sits down"})
    assert [a["known"] for a in parsed["actions"]] == [False, True]  # the random model's vocabulary.json
    text = "a person juggles then sits down"
    assert parsed["frames"] == len(GuidedMotionPipeline.from_pretrained(model_dir, device="cpu").generate(
        text, steps=(2, 2, 2)).joints)   # the length a null n_frames gets

    req = {"type": "generate", "text": PROMPT, "seed": 3, "n_frames": 40, "steps": [4, 4, 4],
           "n_variants": 2, "variants": {"0": 1}, "lambdas": {"1": 0.8}}
    reply, arrays = raw_worker.request(req)
    assert reply["type"] == "result", reply
    assert reply["variants"] == [1, None] and reply["n_variants"] == 2
    ranges = reply["action_ranges"]
    assert len(ranges) == 2 and ranges[0][0] == 0 and ranges[1][1] == 40 and ranges[0][1] == ranges[1][0]
    assert [a["known"] for a in reply["actions"]] == [True, True]
    pipe = GuidedMotionPipeline.from_pretrained(model_dir, device="cpu")
    local = pipe.generate(PROMPT, seed=3, n_frames=40, steps=(4, 4, 4), n_variants=2, variants={0: 1},
                          lambdas={1: 0.8})
    np.testing.assert_allclose(arrays["joints"], local.joints, atol=1e-5)
    assert ranges == [list(r) for r in local.action_ranges]

    no_ranges, _ = raw_worker.request({**req, "ranges": False})
    assert no_ranges["action_ranges"] is None

    # a user clip as a .bvh path (local_paths) is the same clip as the joints sent as an array
    path = save_bvh(tmp_path / "clip.bvh", ref_joints)
    by_path, a1 = raw_worker.request({**req, "local_paths": {"0": str(path)}})
    by_array, a2 = raw_worker.request(req, {"local:0": ref_joints})
    assert by_path["type"] == by_array["type"] == "result"
    np.testing.assert_allclose(a1["joints"], a2["joints"], atol=1e-3)

    bad, _ = raw_worker.request({**req, "variants": {"1": 5}})
    assert bad["type"] == "error" and bad["kind"] == "ValueError" and "0..1" in bad["message"]
    bad, _ = raw_worker.request({**req, "lambdas": [100, 100]})
    assert bad["kind"] == "ValueError" and "allowed range is 0 to 4" in bad["message"]
    bad, _ = raw_worker.request({**req, "local_paths": {"0": str(tmp_path / "nope.bvh")}})
    assert bad["kind"] == "ValueError" and "local_actions[0] ('walk'): no BVH file" in bad["message"]
    bad, _ = raw_worker.request({**req, "local_paths": {"0": str(path)}}, {"local:0": ref_joints})
    assert bad["kind"] == "ValueError" and "one clip per action" in bad["message"]
