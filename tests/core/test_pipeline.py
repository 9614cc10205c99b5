"""GuidedMotionPipeline on a tiny random-weight model folder (core.models.save_random_model)."""
import dataclasses
import json
import threading

import numpy as np
import pytest
import torch

from core.models import save_random_model
from core.models.config import GuidanceConfig
from core.models.io import ModelFolderError, load_model, save_model, stored_keys
from core.motion.bvh import Motion, save_bvh
from core import pipeline
from core.pipeline import (LAMBDA_RANGE, ONE_ACTION_MIN_LAMBDA, SEQUENCE_MIN_LAMBDA, GenerationCancelled,
                           GenerationRequest, GuidedMotionPipeline, MotionKey, MotionResult)

TEXT = "a person walks forward then sits down slowly"
FAST = (4, 4, 4)


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    return save_random_model(tmp_path_factory.mktemp("model"), preset="tiny", seed=0)


@pytest.fixture(scope="module")
def pipe(model_dir):
    return GuidedMotionPipeline.from_pretrained(model_dir, device="cpu")


def test_folder_format(model_dir):
    names = {p.name for p in model_dir.iterdir()}
    for n in ("config.json", "normalization.safetensors", "manifest.json", "LICENSE", "gat.safetensors",
              "vae_action.safetensors", "vae_specific.safetensors",
              "denoiser_motion.safetensors", "denoiser_action.safetensors", "denoiser_specific.safetensors"):
        assert n in names
    assert "vae_motion.safetensors" not in names  # never run at generation time
    manifest = json.loads((model_dir / "manifest.json").read_text())
    assert manifest["random"] is True and set(manifest["components"]) >= {"gat", "vae_specific"}
    assert manifest["parts"]["vae_specific"] == "decoder" and manifest["parts"]["vae_motion"] == "none"
    loaded = load_model(model_dir)
    keys = stored_keys(loaded.model)
    assert "vaes.specific.head.weight" in keys and not any(k.startswith("vaes.specific.encoder.") for k in keys)
    with pytest.raises(RuntimeError, match="no specific-level VAE encoder"):
        loaded.model.encode("specific", torch.zeros(1, 8, 263), torch.ones(1, 8, dtype=torch.bool))


def test_random_model_is_seeded(tmp_path, model_dir):
    la = load_model(save_random_model(tmp_path / "a", seed=0)).model
    a, keys = la.state_dict(), stored_keys(la)
    b = load_model(model_dir).model.state_dict()
    c = load_model(save_random_model(tmp_path / "c", seed=1)).model.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in keys)
    assert any(not torch.equal(a[k], c[k]) for k in keys)


def test_parse_gives_gat_weights(pipe, model_dir, monkeypatch):
    """The sliders' defaults: a sequence's GAT weights renormalised over its actions
    (sequence_shares, the default) and mixed with equal shares (share_floor 0.5), then floored at
    SEQUENCE_MIN_LAMBDA; one action's raw, floored at ONE_ACTION_MIN_LAMBDA; generate() with no λ
    uses the same. The shares themselves are checked with the floors off."""
    with torch.inference_mode():
        raw = [float(x) for x in pipe._prompt(TEXT).gat_weights[0, :2]]
    shares = [0.5 * w / sum(raw) + 0.25 for w in raw]
    p = pipe.parse(TEXT)
    assert [a.verb for a in p.graph.actions] == ["walk", "sit down"]
    assert p.weights == pytest.approx([max(x, SEQUENCE_MIN_LAMBDA) for x in shares], rel=1e-6)
    assert all(0.5 <= w <= 0.75 for w in p.weights)
    kw = dict(seed=5, n_frames=40, steps=FAST, ranges=False)
    assert np.array_equal(pipe.generate(TEXT, **kw).joints, pipe.generate(TEXT, lambdas=p.weights, **kw).joints)
    monkeypatch.setattr(pipeline, "SEQUENCE_MIN_LAMBDA", 0.0)
    monkeypatch.setattr(pipeline, "ONE_ACTION_MIN_LAMBDA", 0.0)
    p = pipe.parse(TEXT)
    assert len(p.weights) == 2 and all(0.25 <= w <= 0.75 for w in p.weights)
    assert sum(p.weights) == pytest.approx(1.0)
    assert GuidanceConfig().share_floor == 0.5 and pipe.cfg.guidance.share_floor == 0.5
    loaded = load_model(model_dir)
    loaded.config.guidance.sequence_shares = False
    raw_pipe = GuidedMotionPipeline(loaded, pipe.text_encoder, pipe.device)
    assert raw_pipe.parse(TEXT).weights == pytest.approx(raw, rel=1e-6)
    assert sum(raw) < 1.0 and p.weights == pytest.approx(shares, rel=1e-6)
    for floor, want in ((0.0, [w / sum(raw) for w in raw]), (1.0, [0.5, 0.5])):
        m = load_model(model_dir)
        m.config.guidance.share_floor = floor
        got = GuidedMotionPipeline(m, pipe.text_encoder, pipe.device).parse(TEXT).weights
        assert got == pytest.approx(want, rel=1e-6)
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(ValueError, match="share_floor must be in"):
            GuidanceConfig(share_floor=bad)
    one = "a person walks forward"
    assert pipe.parse(one).weights == raw_pipe.parse(one).weights and pipe.parse(one).weights[0] < 1.0
    assert np.array_equal(pipe.generate(TEXT, **kw).joints, raw_pipe.generate(TEXT, lambdas=p.weights, **kw).joints)
    assert not np.array_equal(pipe.generate(TEXT, **kw).joints, raw_pipe.generate(TEXT, **kw).joints)
    with pytest.raises(ValueError, match="sequence_shares must be true or false"):
        GuidanceConfig(sequence_shares="yes")


def test_default_lambdas_have_floors_explicit_ones_are_kept(pipe, model_dir):
    """Where the GAT gives an action ~0 (the shipped model: waves, raises, turns alone; a walk
    before a wave and a bow), its default λ is the floor: 0.25 alone, 0.5 in a sequence (at most
    stretch_from). An explicit λ, 0 included, is used as given."""
    def zero_gat(**guidance):
        loaded = load_model(model_dir)
        for key, value in guidance.items():
            setattr(loaded.config.guidance, key, value)
        zp = GuidedMotionPipeline(loaded, pipe.text_encoder, pipe.device)
        real = zp.model.guiding_weights
        zp.model.guiding_weights = lambda batch: torch.zeros_like(real(batch))
        return zp

    zp = zero_gat()
    one, kw = "a person walks forward", dict(seed=1, n_frames=40, steps=FAST)
    with torch.inference_mode():
        assert float(zp._prompt(one).gat_weights[0, 0]) == 0.0
    assert ONE_ACTION_MIN_LAMBDA == 0.25 and zp.parse(one).weights == [ONE_ACTION_MIN_LAMBDA]
    default = zp.generate(one, **kw)
    off = zp.generate(one, lambdas=[0.0], **kw)
    assert default.lambdas == [0.25] and off.lambdas == [0.0]
    assert not np.array_equal(default.joints, off.joints)  # the floor pulls
    assert np.array_equal(off.joints, pipe.generate(one, lambdas=[0.0], **kw).joints)  # 0 stays unguided
    assert np.array_equal(zp.generate(one, **kw).joints, default.joints)  # deterministic
    assert SEQUENCE_MIN_LAMBDA == 0.5 and zp.parse(TEXT).weights == [0.5, 0.5]
    assert zp.generate(TEXT, lambdas={"walk": 0.0}, **kw).lambdas == [0.0, 0.5]
    assert zp.generate(TEXT, lambdas=[0.1, 0.2], **kw).lambdas == [0.1, 0.2]
    # a folder whose stretches grow from 0.3: the floor stays below, so no default lengthens one
    assert zero_gat(stretch_from=0.3).parse(TEXT).weights == [0.3, 0.3]


LAYOUT_PROMPTS = {2: TEXT, 3: "a man walks forward, then waves with his right hand, and then bows",
                  4: "a person walks forward, raises both arms, waves and then bows",
                  5: "a man walks, waves, kicks, punches and bows",
                  6: "a man walks, waves, kicks, punches, bows and turns left"}


@pytest.mark.parametrize("k", sorted(LAYOUT_PROMPTS))
def test_every_action_gets_a_second(pipe, k):
    """2-6 actions in a 196-frame take: each action's range is at least 20 frames (1 s), at the
    default λ, with one action off, and under "whole"; random weights, so the poses give the
    aligner no reason to (they would leave some action a few frames)."""
    text = LAYOUT_PROMPTS[k]
    for kw in ({}, {"lambdas": {0: 0.0}}, {"placement": "whole"}):
        r = pipe.generate(text, seed=0, n_frames=196, steps=FAST, **kw)
        assert len(r.graph.actions) == k
        ranges = r.action_ranges
        assert ranges[0][0] == 0 and ranges[-1][1] == 196 and all(a[1] == b[0] for a, b in zip(ranges, ranges[1:]))
        assert min(e - s for s, e in ranges) >= 20, (kw, ranges)


def test_more_actions_than_seconds_share_the_take_evenly(pipe):
    """6 actions in 5 s cannot each get 1 s: each gets at least 100 // 6 frames (the batch and the
    add-on say that some action got under 1 s)."""
    r = pipe.generate(LAYOUT_PROMPTS[6], seed=0, n_frames=100, steps=FAST)
    assert r.action_ranges[-1][1] == 100 and min(e - s for s, e in r.action_ranges) >= 100 // 6


def test_generate_result(pipe):
    r = pipe.generate(TEXT, seed=1, n_frames=60, steps=FAST)
    assert isinstance(r, MotionResult)
    assert r.joints.shape == (60, 22, 3) and r.joints.dtype == np.float32 and np.isfinite(r.joints).all()
    assert r.features.shape == (60, 263)
    assert r.lambdas == pytest.approx(pipe.parse(TEXT).weights)
    assert len(r.local_actions) == 2 and all(j.ndim == 3 and j.shape[1:] == (22, 3) for j in r.local_actions)
    assert r.fps == 20 and r.seed == 1 and r.text == TEXT
    assert {"text", "motion", "local", "action", "specific", "decode", "total"} <= set(r.timings)


def test_predicted_length_in_range(pipe):
    r = pipe.generate(TEXT, steps=FAST)
    assert 40 <= len(r.joints) <= 196
    assert len(r.joints) == pipe.cfg.length.predict(2, len(r.graph.specifics))
    assert pipe.parse(TEXT).n_frames == len(r.joints)   # what the panel shows for Auto


def test_same_seed_identical_other_seed_differs(pipe, model_dir):
    a = pipe.generate(TEXT, seed=3, n_frames=50, steps=FAST)
    fresh = GuidedMotionPipeline(load_model(model_dir), pipe.text_encoder, pipe.device)
    b = fresh.generate(TEXT, seed=3, n_frames=50, steps=FAST)
    c = pipe.generate(TEXT, seed=4, n_frames=50, steps=FAST)
    assert np.array_equal(a.joints, b.joints)
    assert not np.allclose(a.joints, c.joints)


def test_zero_lambda_is_exactly_unguided(pipe, model_dir):
    unguided = pipe.generate(TEXT, seed=2, n_frames=50, steps=FAST, lambdas=[0.0, 0.0], ranges=False)
    assert unguided.local_actions == [None, None]  # nothing to guide, no ranges: locals not sampled
    assert unguided.action_ranges is None
    # with ranges the local actions are sampled for the alignment only: the motion is the same
    ranged = pipe.generate(TEXT, seed=2, n_frames=50, steps=FAST, lambdas=[0.0, 0.0])
    assert ranged.local_actions[0] is not None and len(ranged.action_ranges) == 2
    assert np.array_equal(ranged.joints, unguided.joints)
    guided = pipe.generate(TEXT, seed=2, n_frames=50, steps=FAST, lambdas=[1.0, 1.0])
    assert not np.array_equal(unguided.joints, guided.joints)
    # with rho = 0 (both levels') the local actions are sampled and the guides run, but nothing may change
    loaded = load_model(model_dir)
    loaded.config.guidance.rho = loaded.config.guidance.specific_rho = 0.0
    no_rho = GuidedMotionPipeline(loaded, pipe.text_encoder, pipe.device)
    r = no_rho.generate(TEXT, seed=2, n_frames=50, steps=FAST, lambdas=[1.0, 1.0])
    assert r.local_actions[0] is not None
    assert np.array_equal(r.joints, unguided.joints)


def test_timed_placement_moves_each_action_on_its_own_tokens(pipe, model_dir):
    loaded = load_model(model_dir)
    loaded.config.guidance.placement = "timed"
    timed = GuidedMotionPipeline(loaded, pipe.text_encoder, pipe.device)
    kw = dict(seed=3, n_frames=50, steps=FAST)
    # two actions: each pulls only its own half of the take, so the take differs from "whole"
    assert not np.array_equal(timed.generate(TEXT, lambdas=[1.0, 1.0], **kw).joints,
                              pipe.generate(TEXT, lambdas=[1.0, 1.0], placement="whole", **kw).joints)
    # one action spans the take: the same motion bit for bit; lambda 0 stays exactly unguided
    one = "a person walks forward"
    assert np.array_equal(timed.generate(one, lambdas=[1.5], **kw).joints, pipe.generate(one, lambdas=[1.5], placement="whole", **kw).joints)
    assert np.array_equal(timed.generate(TEXT, lambdas=[0.0, 0.0], **kw).joints,
                          pipe.generate(TEXT, lambdas=[0.0, 0.0], **kw).joints)


def test_lambda_window_sets_how_long_an_action_pulls(pipe, model_dir):
    """lambda_window 2: λ = 2 pulls over every step, as the fixed window (0, the default) does, bit
    for bit; λ = 1 pulls over the first half only, so it differs from the fixed window's λ = 1; the
    variants of an action share its window."""
    assert GuidanceConfig().lambda_window == 0.0 and pipe.cfg.guidance.lambda_window == 0.0
    loaded = load_model(model_dir)
    loaded.config.guidance.lambda_window = 2.0
    windowed = GuidedMotionPipeline(loaded, pipe.text_encoder, pipe.device)
    fixed = pipe
    for placement in ("whole", "timed"):
        kw = dict(seed=4, n_frames=50, steps=(6, 6, 6), ranges=False, placement=placement)
        assert np.array_equal(windowed.generate(TEXT, lambdas=[2.0, 2.0], **kw).joints,
                              fixed.generate(TEXT, lambdas=[2.0, 2.0], **kw).joints)
        assert not np.array_equal(windowed.generate(TEXT, lambdas=[1.0, 1.0], **kw).joints,
                                  fixed.generate(TEXT, lambdas=[1.0, 1.0], **kw).joints)
    kw = dict(seed=4, n_frames=50, steps=(6, 6, 6), ranges=False, n_variants=2, lambdas=[2.0, 2.0])
    assert np.array_equal(windowed.generate(TEXT, **kw).joints, fixed.generate(TEXT, **kw).joints)


def test_one_action_window(pipe, model_dir):
    """one_action_window 1 (the default): a one-action prompt's λ >= 1 pulls over every step, as
    without it (0), bit for bit, and λ = 0.5 only over the first half, so it differs; a two-action
    prompt keeps lambda_window (0), so one_action_window changes none of its takes."""
    assert GuidanceConfig().one_action_window == 1.0 and pipe.cfg.guidance.one_action_window == 1.0
    loaded = load_model(model_dir)
    loaded.config.guidance.one_action_window = 0.0
    off = GuidedMotionPipeline(loaded, pipe.text_encoder, pipe.device)
    one = "a person walks forward"
    kw = dict(seed=4, n_frames=50, steps=(6, 6, 6), ranges=False)
    for lam in (1.0, 1.7):
        assert np.array_equal(pipe.generate(one, lambdas=[lam], **kw).joints, off.generate(one, lambdas=[lam], **kw).joints)
    half = pipe.generate(one, lambdas=[0.5], **kw).joints
    assert not np.array_equal(half, off.generate(one, lambdas=[0.5], **kw).joints)
    assert not np.array_equal(half, pipe.generate(one, lambdas=[0.0], **kw).joints)  # still guided
    for lams in ([0.5, 0.3], [2.0, 0.0]):
        assert np.array_equal(pipe.generate(TEXT, lambdas=lams, **kw).joints, off.generate(TEXT, lambdas=lams, **kw).joints)


def test_stretch_growth(pipe, model_dir):
    """stretch_growth 1.25 from stretch_from 0.75 (the defaults): under `timed` a λ above 0.75
    lengthens its action's stretch, so [2, 0.5] and [1, 0.5] differ from the same λ without it (0);
    every λ <= 0.75 (every default λ of a sequence), one action, and `whole` placement are the same
    takes bit for bit; the ranges follow the stretches' lengths."""
    g = pipe.cfg.guidance
    assert (GuidanceConfig().stretch_growth, GuidanceConfig().stretch_from) == (g.stretch_growth, g.stretch_from) == (1.25, 0.75)
    loaded = load_model(model_dir)
    loaded.config.guidance.stretch_growth = 0.0
    off = GuidedMotionPipeline(loaded, pipe.text_encoder, pipe.device)
    kw = dict(seed=2, n_frames=60, steps=(6, 6, 6))
    same = lambda text, lams, **k: np.array_equal(pipe.generate(text, lambdas=lams, **kw, **k).joints,  # noqa: E731
                                                   off.generate(text, lambdas=lams, **kw, **k).joints)
    for lams in ([0.5, 0.75], [0.75, 0.0], None):
        assert same(TEXT, lams)
    assert same("a person walks forward", [2.0]) and same(TEXT, [2.0, 0.5], placement="whole")
    assert not same(TEXT, [2.0, 0.5])
    assert not same(TEXT, [1.0, 0.5])
    assert not same(TEXT, [0.5, 1.5])
    with pytest.raises(ValueError, match="stretch_growth must be finite and >= 0"):
        GuidanceConfig(stretch_growth=-1.0)
    with pytest.raises(ValueError, match="stretch_from must be finite and > 0"):
        GuidanceConfig(stretch_from=0.0)


def test_in_sequence_lengths_lay_out_a_sequence(pipe, model_dir):
    """With LengthConfig.per_verb_in_sequence, each local action of a prompt of several actions
    lasts its verb's length inside a sequence (its frames, the timed stretches, the ranges), so
    the guided take differs; a verb the table lacks, a one-action prompt and λ = 0 are unchanged
    bit for bit."""
    verbs = [a.verb for a in pipe.parse(TEXT).graph.actions]
    assert len(verbs) == 2
    pipes = []
    for table in ({}, {verbs[0]: 17, verbs[1]: 29.4}, {verbs[0]: 17}):
        loaded = load_model(model_dir)
        loaded.config.guidance.placement = "timed"
        loaded.config.length.per_verb_in_sequence = table
        pipes.append(GuidedMotionPipeline(loaded, pipe.text_encoder, pipe.device))
    base, inseq, part = pipes
    kw = dict(seed=1, n_frames=50, steps=FAST)
    b, r, h = (p.generate(TEXT, lambdas=[1.0, 1.0], **kw) for p in pipes)
    alone = [len(j) for j in b.local_actions]
    assert [len(j) for j in r.local_actions] == [17, 29] != alone
    assert [len(j) for j in h.local_actions] == [17, alone[1]]
    assert not np.array_equal(r.joints, b.joints)
    one = "a person walks forward"
    assert np.array_equal(inseq.generate(one, lambdas=[1.0], **kw).joints, base.generate(one, lambdas=[1.0], **kw).joints)
    assert [len(j) for j in inseq.generate(one, **kw).local_actions] == [len(j) for j in base.generate(one, **kw).local_actions]
    assert np.array_equal(inseq.generate(TEXT, lambdas=[0.0, 0.0], **kw).joints, base.generate(TEXT, lambdas=[0.0, 0.0], **kw).joints)


def test_specific_pull_skips_turns(pipe, model_dir):
    """GuidanceConfig.specific_turns False (the default): an action whose verb is in
    LengthConfig.turn_verbs pulls at the action level only, so with only that action guided the
    take equals one with the specific pull off; another action keeps its specific pull; True (or
    an empty list, a folder from before) pulls every action at both levels."""
    assert GuidanceConfig().specific_turns is False
    text = "a person walks forward, then turns left"
    walk, turn = [a.verb for a in pipe.parse(text).graph.actions]
    assert (walk, turn) == ("walk", "turn")

    def make(turns, **guidance):
        loaded = load_model(model_dir)
        loaded.config.guidance.placement = "timed"
        loaded.config.guidance.specific_rho = 0.5
        for k, v in guidance.items():
            setattr(loaded.config.guidance, k, v)
        loaded.config.length.turn_verbs = turns
        return GuidedMotionPipeline(loaded, pipe.text_encoder, pipe.device)

    kw = dict(seed=5, n_frames=50, steps=FAST)
    skip, both, before, no_specific = make([turn]), make([turn], specific_turns=True), make([]), make([turn], specific_rho=0.0)
    take = lambda p, lams: p.generate(text, lambdas=lams, **kw).joints  # noqa: E731
    assert np.array_equal(take(skip, [0.0, 1.0]), take(no_specific, [0.0, 1.0]))
    assert not np.array_equal(take(both, [0.0, 1.0]), take(skip, [0.0, 1.0]))
    assert np.array_equal(take(both, [0.0, 1.0]), take(before, [0.0, 1.0]))
    assert np.array_equal(take(skip, [1.0, 0.0]), take(both, [1.0, 0.0]))      # the walk keeps its pull
    assert not np.array_equal(take(skip, [1.0, 0.0]), take(no_specific, [1.0, 0.0]))


def test_placement_per_call(pipe, model_dir):
    """generate(placement=) overrides the model's setting for one take only: the same motion as a
    model folder whose config says so; the result records it; a bad value is an error naming both."""
    assert GuidanceConfig().placement == "timed"  # what an export writes
    loaded = load_model(model_dir)
    loaded.config.guidance.placement = "whole"
    whole = GuidedMotionPipeline(loaded, pipe.text_encoder, pipe.device)
    kw = dict(seed=3, n_frames=50, steps=FAST, lambdas=[1.0, 1.0])
    per_call = pipe.generate(TEXT, placement="whole", **kw)
    assert per_call.placement == "whole" and pipe.generate(TEXT, **kw).placement == "timed"
    assert np.array_equal(per_call.joints, whole.generate(TEXT, **kw).joints)
    assert np.array_equal(whole.generate(TEXT, placement="timed", **kw).joints, pipe.generate(TEXT, **kw).joints)
    assert pipe.cfg.guidance.placement == "timed"  # the call left the model's setting alone
    with pytest.raises(ValueError, match=r"placement must be one of whole, timed .*got 'stretch'"):
        pipe.generate(TEXT, placement="stretch", **kw)


def test_zero_weight_switches_one_action_off(pipe, hml3d_ref):
    clip = np.load(hml3d_ref / "new_joints" / "012314.npy", allow_pickle=False)
    # `whole`: under `timed` the clip's length places action 1's stretch even at weight 0
    kw = dict(seed=5, n_frames=50, steps=FAST, placement="whole")
    a = pipe.generate(TEXT, lambdas=[0.0, 1.0], **kw)
    b = pipe.generate(TEXT, lambdas=[0.0, 1.0], local_actions={0: clip}, **kw)
    # Action 0's reference is irrelevant at weight 0. (Not bit-equal: with the clip, action 1's
    # local sample runs in a batch of one instead of two, which moves the last float bits.)
    np.testing.assert_allclose(a.joints, b.joints, atol=1e-5)
    c = pipe.generate(TEXT, lambdas=[1.0, 1.0], local_actions={0: clip}, **kw)
    d = pipe.generate(TEXT, lambdas=[1.0, 1.0], **kw)
    assert np.abs(c.joints - d.joints).max() > 100 * np.abs(a.joints - b.joints).max()
    assert len(c.local_actions[0]) == len(clip) - 1  # the user's clip, through VAE_a


def test_timed_specific_level_pull(pipe, model_dir, hml3d_ref, tmp_path):
    """GuidanceConfig.specific_rho: under `timed`, each stretch of the specific level is pulled
    toward its action's specific-level local action too; lambda 0 stays unguided, `whole` ignores
    it, and a λ-only regeneration (both reference sets cached) equals a fresh take."""
    def with_guidance(**g):
        loaded = load_model(model_dir)
        for k, v in g.items():
            setattr(loaded.config.guidance, k, v)
        return GuidedMotionPipeline(loaded, pipe.text_encoder, pipe.device)

    spec, timed = with_guidance(placement="timed", specific_rho=0.5), with_guidance(placement="timed", specific_rho=0.0)
    kw = dict(seed=3, n_frames=50, steps=FAST)
    pulled = spec.generate(TEXT, lambdas=[1.0, 1.0], **kw)
    assert not np.array_equal(pulled.joints, timed.generate(TEXT, lambdas=[1.0, 1.0], **kw).joints)
    assert np.isfinite(pulled.joints).all()
    assert np.array_equal(spec.generate(TEXT, lambdas=[0.0, 0.0], **kw).joints,
                          pipe.generate(TEXT, lambdas=[0.0, 0.0], **kw).joints)
    assert np.array_equal(spec.generate(TEXT, lambdas=[1.0, 1.0], placement="whole", **kw).joints,
                          pipe.generate(TEXT, lambdas=[1.0, 1.0], placement="whole", **kw).joints)
    one = "a person walks forward"  # one action: `timed` stays `whole` bit for bit
    assert np.array_equal(spec.generate(one, lambdas=[1.5], **kw).joints, pipe.generate(one, lambdas=[1.5], placement="whole", **kw).joints)
    # one action's λ moves the take; the other action's stretch pulls alone at λ (0, 1)
    assert not np.array_equal(spec.generate(TEXT, lambdas=[0.0, 1.0], **kw).joints,
                              timed.generate(TEXT, lambdas=[0.0, 1.0], **kw).joints)
    calls = []
    regen = spec.generate(TEXT, lambdas=[0.4, 1.3], callback=lambda lvl, i, n: calls.append(lvl), **kw)
    assert set(calls) == {"action", "specific"}
    fresh = with_guidance(placement="timed", specific_rho=0.5).generate(TEXT, lambdas=[0.4, 1.3], **kw)
    assert np.array_equal(regen.joints, fresh.joints)
    # A user's clip is its action's specific-level reference through VAE_s's encoder; a folder
    # without that encoder (the inference-only export) pulls such an action at the action level only.
    clip = np.load(hml3d_ref / "new_joints" / "012314.npy", allow_pickle=False)
    clip_kw = dict(lambdas=[1.0, 0.0], local_actions={0: clip}, **kw)
    assert spec.model.parts["vae_specific"] == "decoder"
    assert np.array_equal(spec.generate(TEXT, **clip_kw).joints, timed.generate(TEXT, **clip_kw).joints)
    loaded = load_model(model_dir)
    full_dir = save_model(tmp_path / "full", loaded.model, loaded.mean, loaded.std, license_text="test",
                          inference_only=False)
    full = load_model(full_dir)
    full.config.guidance.placement, full.config.guidance.specific_rho = "timed", 0.0
    timed_full = GuidedMotionPipeline(full, pipe.text_encoder, pipe.device)
    expected = timed_full.generate(TEXT, **clip_kw).joints
    full.config.guidance.specific_rho = 0.5
    timed_full.clear_cache()
    assert not np.array_equal(timed_full.generate(TEXT, **clip_kw).joints, expected)
    with pytest.raises(ValueError, match="specific_rho, lambda_window and one_action_window must be finite and >= 0"):
        GuidanceConfig(specific_rho=-0.1)


def test_cached_regeneration_equals_full_regeneration(pipe, model_dir):
    calls = []
    pipe.generate(TEXT, seed=6, n_frames=50, steps=FAST, lambdas=[0.3, 0.2])
    regen = pipe.generate(TEXT, seed=6, n_frames=50, steps=FAST, lambdas=[0.9, 0.1],
                          callback=lambda lvl, i, n: calls.append(lvl))
    assert set(calls) == {"action", "specific"}  # motion level and local actions came from the cache
    fresh = GuidedMotionPipeline(load_model(model_dir), pipe.text_encoder, pipe.device)
    full = fresh.generate(TEXT, seed=6, n_frames=50, steps=FAST, lambdas=[0.9, 0.1])
    assert np.array_equal(regen.joints, full.joints) and np.array_equal(regen.features, full.features)
    for x, y in zip(regen.local_actions, full.local_actions):
        assert np.array_equal(x, y)
    assert regen.action_ranges == full.action_ranges
    # the same with per-action variants: the first call picks one, the regeneration another
    pipe.generate(TEXT, seed=6, n_frames=50, steps=FAST, n_variants=3, variants={0: 2})
    calls.clear()
    regen = pipe.generate(TEXT, seed=6, n_frames=50, steps=FAST, n_variants=3, variants={1: 1}, lambdas=[0.5, 0.7],
                          callback=lambda lvl, i, n: calls.append(lvl))
    assert set(calls) == {"action", "specific"}
    full = fresh.generate(TEXT, seed=6, n_frames=50, steps=FAST, n_variants=3, variants={1: 1}, lambdas=[0.5, 0.7])
    assert np.array_equal(regen.joints, full.joints) and regen.action_ranges == full.action_ranges
    assert all(np.array_equal(x, y) for x, y in zip(regen.local_actions, full.local_actions))


def test_regenerate_reuses_the_cached_levels(pipe, model_dir):
    """regenerate(result, lambdas=...) runs the action and specific levels only (the motion level and
    the local actions come from pipe.cache, keyed by text and seed) and gives what generate gives."""
    first = pipe.generate(TEXT, seed=11, n_frames=50, steps=FAST, lambdas=[0.3, 0.2], n_variants=2)
    assert first.request == GenerationRequest(TEXT, [0.3, 0.2], 11, 50, FAST, n_variants=2)
    assert pipe.cache.holds(MotionKey(TEXT, 11, FAST[0], 2, (0, 1)))
    calls = []
    again = pipe.regenerate(first, lambdas={"walk": 1.5}, variants={1: 1}, callback=lambda lvl, i, n: calls.append(lvl))
    assert set(calls) == {"action", "specific"}
    # the new λ argument replaces the take's: an action a dict leaves out is at its default
    assert again.lambdas == [1.5, pipe.parse(TEXT).lambdas[1]] and again.variants == [None, 1]
    assert again.request.seed == 11 and again.request.n_variants == 2
    fresh = GuidedMotionPipeline(load_model(model_dir), pipe.text_encoder, pipe.device)
    full = fresh.generate(TEXT, seed=11, n_frames=50, steps=FAST, lambdas={"walk": 1.5}, n_variants=2, variants={1: 1})
    assert np.array_equal(again.joints, full.joints) and np.array_equal(again.features, full.features)
    assert again.action_ranges == full.action_ranges
    assert all(np.array_equal(x, y) for x, y in zip(again.local_actions, full.local_actions))
    # from a request; what is not given stays the take's, lambdas=None is the GAT defaults
    back = pipe.regenerate(again.request, lambdas=None, placement="whole")
    assert back.lambdas == pipe.parse(TEXT).lambdas == pipe.parse(TEXT).weights and back.variants == [None, 1]
    assert back.placement == "whole" and len(back.joints) == 50
    assert np.array_equal(pipe.regenerate(first).joints, first.joints)
    with pytest.raises(ValueError, match="regenerate takes a MotionResult"):
        pipe.regenerate(dataclasses.replace(first, request=None))
    with pytest.raises(TypeError):
        pipe.regenerate(first, seed=3)  # another seed is another take: generate


def test_callback_counts_every_step_and_cancel(pipe):
    pipe.clear_cache()
    calls = []
    pipe.generate(TEXT, seed=7, n_frames=40, steps=(2, 4, 5), callback=lambda *a: calls.append(a))
    levels = [c[0] for c in calls]
    n_local = pipe.local_action_steps((2, 4, 5))
    # `timed` (the default) with two actions: the local actions' specific level too
    assert levels == (["motion"] * 2 + ["local_action"] * n_local + ["local_specific"] * n_local
                      + ["action"] * 4 + ["specific"] * 5)
    assert calls[-1] == ("specific", 5, 5) and n_local == 2
    calls.clear()
    pipe.generate(TEXT, seed=7, n_frames=40, steps=(2, 4, 5), placement="whole", callback=lambda *a: calls.append(a))
    assert [c[0] for c in calls] == ["action"] * 4 + ["specific"] * 5  # the rest came from the cache
    seen = []
    with pytest.raises(GenerationCancelled):
        pipe.generate(TEXT, seed=8, steps=(3, 3, 3), callback=lambda *a: seen.append(a),
                      cancel=lambda: len(seen) >= 2)
    assert len(seen) == 2
    ev = threading.Event()
    ev.set()
    with pytest.raises(GenerationCancelled):
        pipe.generate(TEXT, seed=9, steps=FAST, cancel=ev)


def test_lambda_forms_and_errors(pipe):
    by_verb = pipe.generate(TEXT, seed=1, n_frames=40, steps=FAST, lambdas={"sit down": 0.0})
    by_index = pipe.generate(TEXT, seed=1, n_frames=40, steps=FAST, lambdas={1: 0.0})
    assert by_verb.lambdas == by_index.lambdas and by_verb.lambdas[1] == 0.0
    assert np.array_equal(by_verb.joints, by_index.joints)
    with pytest.raises(ValueError, match="2 action"):
        pipe.generate(TEXT, steps=FAST, lambdas=[1.0])
    with pytest.raises(ValueError, match="neither an action index nor a verb"):
        pipe.generate(TEXT, steps=FAST, lambdas={"jump": 1.0})
    with pytest.raises(ValueError, match="n_frames"):
        pipe.generate(TEXT, steps=FAST, n_frames=1201)  # past MAX_TAKE_FRAMES (500 is a long take now)
    with pytest.raises(ValueError, match="steps"):
        pipe.generate(TEXT, steps=(5, 5))
    with pytest.raises(ValueError, match="at most 1000 per level"):
        pipe.generate(TEXT, steps=(5, 2000, 5))
    with pytest.raises(ValueError, match="non-empty"):
        pipe.generate("  ")
    with pytest.raises(ValueError, match="local_actions"):
        pipe.generate(TEXT, steps=FAST, local_actions={5: np.zeros((10, 22, 3))})


def test_lambda_range(pipe):
    assert LAMBDA_RANGE == (0.0, 4.0)
    ok = pipe.generate(TEXT, seed=1, n_frames=40, steps=FAST, lambdas=[4.0, 0.0])
    assert np.isfinite(ok.joints).all() and ok.lambdas == [4.0, 0.0]
    for bad, who in (([100, 100], "'walk'"), ([1.0, -0.5], "'sit down'"), ([float("nan"), 1.0], "'walk'"),
                     ({"sit down": float("inf")}, "'sit down'"), ({0: 4.01}, "'walk'")):
        with pytest.raises(ValueError, match=rf"action \d \({who}\).*allowed range is 0 to 4"):
            pipe.generate(TEXT, steps=FAST, lambdas=bad)
    with pytest.raises(ValueError, match="must be a number from 0 to 4"):
        pipe.generate(TEXT, steps=FAST, lambdas=["strong", 1.0])


def test_guide_never_overshoots():
    """A step may close at most the whole gap between z0_hat and the references' weighted mean:
    with any weight the latent stays between the two (lambdas=[100, 100] used to give NaN)."""
    from core.diffusion.guidance import MAX_PULL, LocalActionGuide
    from core.diffusion.scheduler import predict_x0
    from core.models.config import GuidanceConfig

    g = torch.Generator().manual_seed(0)
    z_t, eps, refs = (torch.randn(1, 4, 8, generator=g) for _ in range(3))
    refs = refs[:, None]
    a_bar = 0.6
    x0 = predict_x0(z_t, eps, a_bar)
    z_prev = a_bar ** 0.5 * x0 + (1 - a_bar) ** 0.5 * eps  # a DDIM step to the same noise level
    cfg = GuidanceConfig()
    small = LocalActionGuide(refs, torch.tensor([[0.5]]), cfg)
    rho = 0.01 * a_bar
    assert float(small.step_fraction(rho, a_bar)) < MAX_PULL
    unguarded = z_prev - rho * small.gradient(z_t, eps, a_bar)
    assert torch.equal(small.apply(z_prev, z_t, eps, a_bar, 0, 50), unguarded)  # inside: bit for bit
    huge = LocalActionGuide(refs, torch.tensor([[1e4]]), cfg)
    out = huge.apply(z_prev, z_t, eps, a_bar, 0, 50)
    assert torch.isfinite(out).all()
    moved_x0 = x0 - (z_prev - out) / a_bar ** 0.5  # z0_hat after the step, same noise estimate
    torch.testing.assert_close(moved_x0, refs[:, 0], atol=1e-5, rtol=1e-5)  # lands on the target, no further
    zero = LocalActionGuide(refs, torch.tensor([[0.0]]), cfg)
    assert torch.equal(zero.apply(z_prev, z_t, eps, a_bar, 0, 50), z_prev)


def test_largest_lambda_with_few_steps_stays_finite(pipe):
    """Drafts (few steps) multiply the per-step pull by 50 / steps: the guard keeps them bounded."""
    base = pipe.generate(TEXT, seed=3, n_frames=60, steps=(2, 2, 2), lambdas=[0.0, 0.0], ranges=False)
    for placement in ("whole", "timed"):  # timed: the specific level is pulled too, behind the same guard
        r = pipe.generate(TEXT, seed=3, n_frames=60, steps=(2, 2, 2), lambdas=[4.0, 4.0], ranges=False,
                          placement=placement)
        assert np.isfinite(r.joints).all() and not np.array_equal(r.joints, base.joints)
        assert np.abs(r.features).max() < 10 * np.abs(base.features).max()


def test_non_finite_motion_is_an_error(pipe, model_dir):
    loaded = load_model(model_dir)
    with torch.no_grad():
        loaded.model.vaes["specific"].head.weight.fill_(float("inf"))  # a broken decoder
    broken = GuidedMotionPipeline(loaded, pipe.text_encoder, pipe.device)
    with pytest.raises(RuntimeError, match="decoded motion is not finite.*lambdas"):
        broken.generate(TEXT, seed=1, n_frames=40, steps=FAST)


def test_variants(pipe):
    r0 = pipe.generate(TEXT, seed=1, n_frames=40, steps=FAST, n_variants=2, variant=0)
    r1 = pipe.generate(TEXT, seed=1, n_frames=40, steps=FAST, n_variants=2, variant=1)
    rall = pipe.generate(TEXT, seed=1, n_frames=40, steps=FAST, n_variants=2)
    assert not np.array_equal(r0.local_actions[0], r1.local_actions[0])
    assert not np.array_equal(r0.joints, r1.joints) and not np.array_equal(rall.joints, r0.joints)
    assert r1.variants == [1, 1] and rall.variants == [None, None] and r1.n_variants == 2
    with pytest.raises(ValueError, match="variant"):
        pipe.generate(TEXT, steps=FAST, n_variants=2, variant=2)


def test_per_action_variants(pipe):
    kw = dict(seed=1, n_frames=40, steps=FAST, n_variants=3)
    every = pipe.generate(TEXT, variant=1, **kw)
    both = pipe.generate(TEXT, variants={0: 1, "sit down": 1}, **kw)
    assert np.array_equal(every.joints, both.joints)  # the global variant = the same i for every action
    mean = pipe.generate(TEXT, **kw)
    walk2 = pipe.generate(TEXT, variants={"walk": 2}, **kw)
    assert walk2.variants == [2, None]
    assert not np.array_equal(walk2.joints, mean.joints)
    # each action shows its own chosen variant; the other keeps the mean's (shown as variant 0)
    only0 = pipe.generate(TEXT, variant=0, **kw)
    v2 = pipe.generate(TEXT, variant=2, **kw)
    assert np.array_equal(walk2.local_actions[0], v2.local_actions[0])
    assert np.array_equal(walk2.local_actions[1], only0.local_actions[1])
    assert pipe.generate(TEXT, variants=[2, None], **kw).variants == [2, None]
    # a variant picks only its own action's reference: with action 1 off, its choice changes nothing
    off = dict(kw, lambdas=[0.6, 0.0])
    assert np.array_equal(pipe.generate(TEXT, variants={1: 2}, **off).joints, pipe.generate(TEXT, **off).joints)
    # variants overrides the global variant for the actions it lists
    mixed = pipe.generate(TEXT, variant=1, variants={0: 2}, **kw)
    assert mixed.variants == [2, 1]
    with pytest.raises(ValueError, match=r"variants\[1\] \('sit down'\).*0\.\.2 \(n_variants=3\), got 3"):
        pipe.generate(TEXT, variants={1: 3}, **kw)
    with pytest.raises(ValueError, match=r"variants: 'jump' is neither.*\['walk', 'sit down'\]"):
        pipe.generate(TEXT, variants={"jump": 0}, **kw)
    with pytest.raises(ValueError, match=r"action index 2 out of range.*\['walk', 'sit down'\]"):
        pipe.generate(TEXT, variants={2: 0}, **kw)
    with pytest.raises(ValueError, match="one per action"):
        pipe.generate(TEXT, variants=[0], **kw)
    with pytest.raises(ValueError, match="0..0"):
        pipe.generate(TEXT, seed=1, n_frames=40, steps=FAST, variants={0: 1})
    with pytest.raises(ValueError, match="n_variants must be a whole number from 1 to 16"):
        pipe.generate(TEXT, steps=FAST, n_variants=0)


def test_action_ranges(pipe):
    r = pipe.generate(TEXT, seed=2, n_frames=70, steps=FAST)
    assert len(r.action_ranges) == 2 and r.action_ranges[0][0] == 0 and r.action_ranges[-1][1] == 70
    assert r.action_ranges[0][1] == r.action_ranges[1][0] and all(s < e for s, e in r.action_ranges)
    assert all(isinstance(x, int) for rng in r.action_ranges for x in rng) and "ranges" in r.timings
    one = pipe.generate("a man jumps", seed=2, n_frames=30, steps=FAST)
    assert one.action_ranges == [(0, 30)]
    assert pipe.generate(TEXT, seed=2, n_frames=70, steps=FAST, ranges=False).action_ranges is None


def test_vocabulary_and_known(pipe, model_dir, tmp_path):
    import shutil

    assert pipe.vocabulary["verbs"]["walk"] > 0 and "source" in pipe.vocabulary
    assert pipe.parse(TEXT).known == [True, True]
    assert pipe.parse("a person juggles three balls then walks forward").known == [False, True]
    bare = tmp_path / "bare"
    shutil.copytree(model_dir, bare)
    (bare / "vocabulary.json").unlink()
    no_vocab = GuidedMotionPipeline(load_model(bare), pipe.text_encoder, pipe.device)
    assert no_vocab.vocabulary is None and no_vocab.parse(TEXT).known == [None, None]
    (bare / "vocabulary.json").write_text('{"verbs": ["walk"]}')
    with pytest.raises(ModelFolderError, match="'verbs' must be an object"):
        load_model(bare)
    (bare / "vocabulary.json").write_text('{"verbs": ')
    with pytest.raises(ModelFolderError, match="vocabulary.json is not valid JSON"):
        load_model(bare)


def test_user_clip_forms(pipe, ref_joints, tmp_path):
    kw = dict(seed=4, n_frames=40, steps=FAST, lambdas=[1.0, 0.5])
    arr = pipe.generate(TEXT, local_actions={0: ref_joints}, **kw)
    motion = pipe.generate(TEXT, local_actions={"walk": Motion(joints=ref_joints, name="012314")}, **kw)
    assert np.array_equal(arr.joints, motion.joints)  # a Motion, by verb, is the same clip
    path = save_bvh(tmp_path / "clip.bvh", ref_joints)
    from_file = pipe.generate(TEXT, local_actions={0: str(path)}, **kw)
    assert len(from_file.local_actions[0]) == len(ref_joints) - 1
    np.testing.assert_allclose(from_file.joints, arr.joints, atol=1e-3)  # BVH round trip: ~1e-5 m apart
    with pytest.raises(ValueError, match=r"local_actions\[1\] \('sit down'\): joints must be \(T, 22, 3\).*\(30, 24, 3\)"):
        pipe.generate(TEXT, local_actions={1: np.zeros((30, 24, 3))}, **kw)
    with pytest.raises(ValueError, match=r"local_actions\[0\] \('walk'\): no BVH file at .*missing.bvh"):
        pipe.generate(TEXT, local_actions={0: str(tmp_path / "missing.bvh")}, **kw)
    (tmp_path / "broken.bvh").write_text("HIERARCHY\nROOT Hips\n{\n")
    with pytest.raises(ValueError, match=r"local_actions\[0\] \('walk'\): cannot load .*broken.bvh"):
        pipe.generate(TEXT, local_actions={0: tmp_path / "broken.bvh"}, **kw)
    with pytest.raises(ValueError, match=r"local_actions\[0\] \('walk'\): the clip runs at 30"):
        pipe.generate(TEXT, local_actions={0: Motion(joints=ref_joints, fps=30)}, **kw)
    with pytest.raises(ValueError, match=r"local_actions\[0\] \('walk'\): the clip has NaN"):
        pipe.generate(TEXT, local_actions={0: np.full((10, 22, 3), np.nan)}, **kw)
    with pytest.raises(ValueError, match=r"local_actions\[0\] \('walk'\): .*zero length"):
        pipe.generate(TEXT, local_actions={0: np.zeros((10, 22, 3))}, **kw)
    with pytest.raises(ValueError, match="local_actions: 'jump' is neither"):
        pipe.generate(TEXT, local_actions={"jump": ref_joints}, **kw)


def test_generate_many_matches_generate(pipe):
    texts = [TEXT, "a man jumps"]
    many = pipe.generate_many(texts, seed=2, n_frames=40, steps=FAST)
    assert [r.text for r in many] == texts
    assert np.array_equal(many[1].joints, pipe.generate("a man jumps", seed=2, n_frames=40, steps=FAST).joints)


def test_from_pretrained_errors(tmp_path, model_dir):
    with pytest.raises(ModelFolderError, match="model folder not found"):
        GuidedMotionPipeline.from_pretrained(tmp_path / "nowhere", device="cpu")
    import shutil

    broken = tmp_path / "broken"
    shutil.copytree(model_dir, broken)
    (broken / "denoiser_action.safetensors").unlink()
    with pytest.raises(ModelFolderError, match="missing denoiser_action.safetensors"):
        load_model(broken)
    (broken / "denoiser_action.safetensors").write_bytes(b"not a safetensors file")
    with pytest.raises(ModelFolderError, match="component 'denoiser_action'.*cannot read"):
        load_model(broken)
    from core.models.gat import GAT
    from core.train.common import save_weights

    save_weights(broken / "gat.safetensors", GAT(384, 48))  # the tiny preset's GAT is 384 -> 32
    shutil.copy(model_dir / "denoiser_action.safetensors", broken / "denoiser_action.safetensors")
    with pytest.raises(ModelFolderError, match="component 'gat'.*shape mismatch"):
        load_model(broken)
    shutil.copy(model_dir / "gat.safetensors", broken / "gat.safetensors")
    spec = broken / "vae_specific.safetensors"
    save_weights(spec, {"head.weight": torch.zeros(3)})
    with pytest.raises(ModelFolderError, match="component 'vae_specific'.*decoder"):
        load_model(broken)
    shutil.copy(model_dir / "vae_specific.safetensors", spec)
    (broken / "config.json").write_text("{}")
    with pytest.raises(ModelFolderError, match="config"):
        load_model(broken)
    (broken / "manifest.json").unlink()
    with pytest.raises(ModelFolderError, match="manifest"):
        load_model(broken)


def test_device_auto_resolves(monkeypatch):
    from core.pipeline import resolve_device

    assert resolve_device("cpu").type == "cpu"
    assert resolve_device("auto").type in ("cpu", "cuda", "mps")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="no CUDA"):
            resolve_device("cuda")


def test_per_level_cfg_scale(model_dir):
    from core.models.config import GuidedMotionConfig

    pipe = GuidedMotionPipeline.from_pretrained(model_dir, device="cpu")
    one = pipe.generate(TEXT, seed=4, n_frames=40, steps=FAST, ranges=False).joints
    s = pipe.cfg.cfg_scale
    pipe.cfg.cfg_scale = {"motion": s, "action": s, "specific": s}
    np.testing.assert_array_equal(pipe.generate(TEXT, seed=4, n_frames=40, steps=FAST, ranges=False).joints, one)
    pipe.cfg.cfg_scale = {"motion": s, "action": s, "specific": 1.0}   # only the last level changes
    assert np.abs(pipe.generate(TEXT, seed=4, n_frames=40, steps=FAST, ranges=False).joints - one).max() > 1e-4
    d = pipe.cfg.to_dict()
    assert GuidedMotionConfig.from_dict(json.loads(json.dumps(d))).guidance_scale("specific") == 1.0
    with pytest.raises(ValueError, match="one per level"):
        GuidedMotionConfig.from_dict({**d, "cfg_scale": {"motion": 2.0}})


def test_cfg_interval_config_and_cli(model_dir):
    import argparse
    import dataclasses

    from core.eval.cli_args import add_cfg_args, apply_cfg_args
    from core.models.config import GuidedMotionConfig

    pipe = GuidedMotionPipeline.from_pretrained(model_dir, device="cpu")
    assert pipe.cfg.guidance_interval("motion") == (0.0, 1.0)     # folders without the key: CFG everywhere
    one = pipe.generate(TEXT, seed=4, n_frames=40, steps=FAST, ranges=False).joints
    ap = argparse.ArgumentParser()
    add_cfg_args(ap)
    assert apply_cfg_args(pipe, ap.parse_args([])) == {}
    set_ = apply_cfg_args(pipe, ap.parse_args(["--cfg-interval", "0:0.5,0:1,0:1"]))
    assert set_ == {"cfg_interval": {"motion": [0.0, 0.5], "action": [0.0, 1.0], "specific": [0.0, 1.0]}}
    assert pipe.cfg.guidance_interval("motion") == (0.0, 0.5)
    assert not np.array_equal(pipe.generate(TEXT, seed=4, n_frames=40, steps=FAST, ranges=False).joints, one)
    d = pipe.cfg.to_dict()
    assert GuidedMotionConfig.from_dict(json.loads(json.dumps(d))).guidance_interval("motion") == (0.0, 0.5)
    for bad in ([0.5, 0.2], [0, 2], {"motion": [0, 1]}, [0, 0.5, 1]):
        with pytest.raises(ValueError, match="cfg_interval must be"):
            dataclasses.replace(pipe.cfg, cfg_interval=bad)
    for bad in (["--cfg-interval", "0.6:0.2"], ["--cfg-interval", "0:1,0:1"], ["--cfg-scale", "0"],
                ["--cfg-scale", "1,2"]):
        with pytest.raises(SystemExit):
            ap.parse_args(bad)


def test_single_levels_are_generates_own(pipe):
    """local_references and sample_level (what core.eval.calibrate drives) are generate's steps:
    with every λ 0, the action and specific levels sampled on their own give generate's take bit for bit."""
    ref = pipe.local_references(TEXT, seed=3, steps=FAST)
    assert ref.refs.shape[:2] == (2, 1) and ref.motion.shape[0] == 1 and min(ref.lengths) > 0
    z_a = pipe.sample_level("action", TEXT, ref.motion, seed=3, n_steps=FAST[1])
    z_s = pipe.sample_level("specific", TEXT, z_a, seed=3, n_steps=FAST[2])
    take = pipe.generate(TEXT, lambdas=[0, 0], seed=3, steps=FAST, foot_lock=False)
    with torch.inference_mode():
        mask = torch.ones(1, len(take.joints), dtype=torch.bool)
        feats = (pipe.model.decode("specific", z_s, mask) * pipe.std + pipe.mean)[0].float().cpu().numpy()
    assert np.array_equal(feats, take.decoded_features)
    with pytest.raises(ValueError, match="'action' or 'specific'"):
        pipe.sample_level("motion", TEXT, None)


def test_calibrate_rows(pipe):
    from core.eval.calibrate import measure

    with torch.inference_mode():  # as its main() runs it
        rows = measure(pipe, TEXT, 0, [GuidanceConfig(rho=0.0), GuidanceConfig(rho=0.3)], steps=FAST)
    assert [r["setting"].rho for r in rows] == [0.0, 0.3]
    assert rows[0]["change"] == 0.0 and rows[0]["pull"] == pytest.approx(1.0)
    assert rows[1]["change"] > 0 and all(np.isfinite(r["feat"]) and r["feat_unguided"] > 0 for r in rows)
