"""One backend interface, two implementations: the same generate() arguments (progress, cancel,
n_variants, variants) and the same GenerationOutput (action ranges, per-action variants, vocabulary)
from the in-process pipeline and from the worker process, on a random-weight model."""
from __future__ import annotations

import inspect
import json
import sys
import threading

import numpy as np
import pytest

from blender_ops.backend import InProcessBackend
from blender_ops.backend_base import Backend, GenerationOutput, variant_request
from blender_ops.worker_client import WorkerBackend
from core.cancel import GenerationCancelled

PROMPT = "a person walks forward then jumps"
KW = dict(seed=3, n_frames=40, steps=(3, 3, 3))


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    from core.models import save_random_model

    path = save_random_model(tmp_path_factory.mktemp("model") / "tiny", preset="tiny")
    (path / "vocabulary.json").write_text(json.dumps({"verbs": {"walk": 9}, "content": {"walk": 9}}))
    return path


@pytest.fixture(scope="module")
def inprocess(model_dir):
    backend = InProcessBackend(model_dir=model_dir, device="cpu")
    yield backend
    backend.close()


def test_one_action_key_normaliser():
    """core.lambda_args.action_key: what the pipeline, the worker, the backends and --lambda all read."""
    from core.lambda_args import action_dicts, action_key, action_keyed, action_lambda, parse_lambda_items

    assert [action_key(k) for k in (0, np.int64(2), "1", " 3 ", "-1", "walk", " sit down ")] == \
        [0, 2, 1, 3, -1, "walk", "sit down"]
    for bad in (True, None, 1.5, "", "  "):
        with pytest.raises(ValueError, match="variants: .* is neither an action index nor a verb"):
            action_key(bad, "variants")
    assert action_keyed({"0": 1, "jump": 2}, "lambdas") == {0: 1, "jump": 2} and action_keyed([1, 2], "x") == [1, 2]
    with pytest.raises(ValueError, match="lambdas must be an object"):
        action_keyed("walk", "lambdas")
    assert parse_lambda_items(["walk=1.5+0=0", " 1 = 2"]) == {"walk": 1.5, 0: 0.0, 1: 2.0}
    assert variant_request({"1": 2, "jump": 0}, None) == ({1: 2, "jump": 0}, 3)
    assert action_lambda({"lambda": 0.3, "weight": 0.9}) == 0.3 and action_lambda({"weight": 0.9}) == 0.9

    class _Action:
        verb, text, local_description, span = "walk", "walks", "a person walks", (2, 7)

    class _Graph:
        actions = [_Action()]

    assert action_dicts(_Graph(), [0.25], [True]) == [{"verb": "walk", "text": "walks", "local_description":
                                                        "a person walks", "lambda": 0.25, "weight": 0.25,
                                                        "span": [2, 7], "known": True}]


def test_both_backends_take_the_interfaces_arguments():
    want = list(inspect.signature(Backend.generate).parameters)
    assert want == ["self", "text", "lambdas", "seed", "n_frames", "steps", "local_actions", "n_variants",
                    "variants", "foot_lock", "placement", "progress", "cancel", "start_motion", "loop", "in_place"]
    for impl in (InProcessBackend, WorkerBackend):
        assert list(inspect.signature(impl.generate).parameters) == want, impl.__name__


def test_variant_requests():
    assert variant_request(None, None) == (None, 1)
    assert variant_request({1: 2}, None) == ({1: 2}, 3)  # enough variants for the one asked for
    assert variant_request({"1": 0, "jump": 4}, None) == ({1: 0, "jump": 4}, 5)  # JSON keys, verbs
    assert variant_request([0, None, 2], 4) == ({0: 0, 2: 2}, 4)
    with pytest.raises(ValueError, match="action 'jump' needs a whole variant number"):
        variant_request({"jump": 1.5}, None)
    with pytest.raises(ValueError, match="variants must be a dict"):
        variant_request("jump", None)


def test_in_process_output_has_ranges_vocabulary_and_local_actions(inprocess):
    seen = []
    out = inprocess.generate(PROMPT, progress=lambda *a: seen.append(a), **KW)
    assert isinstance(out, GenerationOutput) and out.joints.shape == (40, 22, 3)
    assert [a["verb"] for a in out.actions] == ["walk", "jump"]
    assert [a["known"] for a in out.actions] == [True, False]  # from the model folder's vocabulary.json
    assert [a["known"] for a in inprocess.parse(PROMPT)["actions"]] == [True, False]
    assert len(out.action_ranges) == 2 and out.action_ranges[0][0] == 0 and out.action_ranges[-1][1] == 40
    assert all(isinstance(s, int) and isinstance(e, int) and s < e for s, e in out.action_ranges)
    assert len(out.local_actions) == 2 and all(j.shape[1:] == (22, 3) for j in out.local_actions)
    assert out.variants == {} and seen and seen[-1][0] == "specific"


def test_a_variant_changes_only_its_own_action(inprocess):
    base = inprocess.generate(PROMPT, **KW)
    other = inprocess.generate(PROMPT, variants={0: 0, 1: 1}, **KW)
    assert other.variants == {0: 0, 1: 1}
    np.testing.assert_allclose(other.local_actions[0], base.local_actions[0], atol=1e-5)  # walk: the same sample
    assert other.local_actions[1].shape != base.local_actions[1].shape or \
        not np.allclose(other.local_actions[1], base.local_actions[1], atol=1e-4)  # jump: another one
    assert not np.allclose(other.joints, base.joints, atol=1e-5)
    again = inprocess.generate(PROMPT, variants={1: 1}, n_variants=2, **KW)  # by index, same seed: same take
    np.testing.assert_array_equal(again.local_actions[1], other.local_actions[1])
    with pytest.raises(ValueError, match=r"variants\[1\] \('jump'\).*0\.\.1"):
        inprocess.generate(PROMPT, variants={1: 2}, n_variants=2, **KW)
    with pytest.raises(ValueError, match="out of range"):
        inprocess.generate(PROMPT, variants={5: 0}, **KW)


def test_cancel_is_the_one_class(inprocess):
    stop = threading.Event()
    stop.set()
    with pytest.raises(GenerationCancelled):
        inprocess.generate(PROMPT, cancel=stop, **KW)
    with pytest.raises(GenerationCancelled):
        inprocess.generate(PROMPT, cancel=lambda: True, **KW)


@pytest.mark.slow
def test_the_worker_gives_what_the_in_process_backend_gives(inprocess, model_dir):
    worker = WorkerBackend(python=sys.executable, model_dir=model_dir, device="cpu")
    try:
        assert [a["known"] for a in worker.parse(PROMPT)["actions"]] == [True, False]
        for request in ({}, {"variants": {1: 1}}, {"variants": {"jump": 2}, "lambdas": [0.3, 1.5]},
                        {"foot_lock": False}, {"placement": "whole", "lambdas": [1.0, 1.0]}):
            mine, theirs = inprocess.generate(PROMPT, **request, **KW), worker.generate(PROMPT, **request, **KW)
            np.testing.assert_allclose(theirs.joints, mine.joints, atol=1e-5)
            assert theirs.placement == mine.placement == request.get("placement", "timed")
            assert theirs.action_ranges == mine.action_ranges and theirs.variants == mine.variants
            # Two processes may sum the GAT weights in another order: equal to float32 rounding.
            strip = lambda acts: [{k: v for k, v in a.items() if k not in ("lambda", "weight")} for a in acts]  # noqa: E731
            assert strip(theirs.actions) == strip(mine.actions)
            assert [a["lambda"] for a in theirs.actions] == pytest.approx([a["lambda"] for a in mine.actions], abs=1e-5)
            assert all(a["weight"] == a["lambda"] for a in theirs.actions + mine.actions)  # protocol 2's name
            assert theirs.lambdas == pytest.approx(mine.lambdas, abs=1e-5)
        with pytest.raises(ValueError, match=r"variants\[1\] \('jump'\)"):
            worker.generate(PROMPT, variants={1: 2}, n_variants=2, **KW)
        with pytest.raises(ValueError, match="placement must be one of whole, timed"):
            worker.generate(PROMPT, placement="blend", **KW)
        stop = threading.Event()
        stop.set()
        with pytest.raises(GenerationCancelled):
            worker.generate(PROMPT, cancel=stop, **KW)
    finally:
        worker.close()
