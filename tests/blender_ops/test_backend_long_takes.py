"""Issue 40 item 6, the backend side: start_motion, loop, in_place and edit through both backends
(in-process and the worker process) on a random-weight model in the real format."""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch", reason="the in-process backend and the worker need torch")

from blender_ops.backend import InProcessBackend  # noqa: E402
from blender_ops.backend_base import GenerationOutput  # noqa: E402
from blender_ops.errors import BackendError  # noqa: E402
from blender_ops.worker_client import WorkerBackend  # noqa: E402

PROMPT = "a person walks forward then jumps"
STEPS = (2, 2, 2)


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory, random_model):
    return random_model(tmp_path_factory.mktemp("model") / "tiny", preset="tiny")


@pytest.fixture(scope="module", params=["inprocess", "worker"])
def backend(request, model_dir, one_torch_thread):
    b = (InProcessBackend(model_dir=model_dir, device="cpu") if request.param == "inprocess"
         else WorkerBackend(model_dir=model_dir, device="cpu"))
    yield b
    b.close()


def test_start_motion_loop_in_place(backend):
    first = backend.generate(PROMPT, seed=1, n_frames=30, steps=STEPS)
    cont = backend.generate(PROMPT, seed=2, n_frames=30, steps=STEPS, start_motion=first.joints)
    assert cont.joints.shape == (30, 22, 3)
    np.testing.assert_allclose(cont.joints[0], first.joints[-1], atol=1e-4)  # frame 0 is the motion's last
    assert cont.request["start_motion"] is not None and cont.take_id
    looped = backend.generate(PROMPT, seed=3, n_frames=40, steps=STEPS, loop=True)
    assert looped.loop
    root = looped.joints[:, :1]
    np.testing.assert_allclose(looped.joints[-1] - root[-1], looped.joints[0] - root[0], atol=1e-2)
    still = backend.generate(PROMPT, seed=3, n_frames=40, steps=STEPS, in_place=True)
    assert still.in_place
    drift = np.linalg.norm((still.joints[:, 0] - still.joints[0, 0])[:, [0, 2]], axis=1).max()
    assert drift < 0.05, drift
    with pytest.raises(ValueError, match="Loop cannot be combined with continuing"):
        backend.generate(PROMPT, n_frames=30, steps=STEPS, start_motion=first.joints, loop=True)
    with pytest.raises(ValueError, match=r"\(frames, 22, 3\)"):
        backend.generate(PROMPT, n_frames=30, steps=STEPS, start_motion=np.zeros((5, 21, 3)))
    with pytest.raises(ValueError, match="at least 2 frames"):
        backend.generate(PROMPT, n_frames=30, steps=STEPS, start_motion=first.joints[:1])


def test_long_take(backend):
    out = backend.generate(PROMPT, seed=0, n_frames=260, steps=STEPS)
    assert out.joints.shape == (260, 22, 3) and len(out.action_ranges) == 2
    assert out.action_ranges[-1][1] == 260


def test_edit_keeps_the_other_action_and_survives_a_lost_take(backend):
    take = backend.generate(PROMPT, seed=4, n_frames=60, steps=STEPS)
    (s0, e0), (s1, e1) = take.action_ranges
    redo = backend.edit(take, 1, seed=9)
    assert isinstance(redo, GenerationOutput) and redo.joints.shape == take.joints.shape
    keep = max(0, s1 - 10)
    np.testing.assert_array_equal(redo.joints[:keep], take.joints[:keep])  # action 0 kept exactly
    assert not np.allclose(redo.joints[e1 - 5:], take.joints[e1 - 5:])
    assert redo.edits == [{"action": 1, "seed": 9, "lambdas": None}] and redo.request == take.request
    # the backend lost the take (a restarted worker, a new Blender session): made again, same result
    lost = GenerationOutput(joints=take.joints, lambdas=take.lambdas, actions=take.actions,
                            action_ranges=take.action_ranges, seed=take.seed, request=take.request, take_id="gone")
    again = backend.edit(lost, 1, seed=9)
    np.testing.assert_allclose(again.joints, redo.joints, atol=1e-5)
    twice = backend.edit(redo, 0, seed=5)
    assert len(twice.edits) == 2
    with pytest.raises(ValueError, match=r"has 2 action\(s\)"):
        backend.edit(take, 2)
    with pytest.raises(ValueError, match="action must be an action's index"):
        backend.edit(take, "first")
    with pytest.raises(BackendError, match="cannot be edited"):
        backend.edit(GenerationOutput(joints=take.joints, lambdas=[], take_id="gone"), 0)
