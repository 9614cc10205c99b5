"""Denoisers phi_m, phi_a, phi_s: shapes, what each level is conditioned on, null condition, configs."""
import json

import pytest
import torch

from core.models.config import DenoiserConfig, GuidedMotionConfig, LEVELS, preset
from core.models.denoiser import Condition, Denoiser, timestep_embedding

D, NODE = 16, 32


def make(level):
    prev = {"motion": (0, 0), "action": (2, D), "specific": (4, D)}[level]
    q = {"motion": 2, "action": 4, "specific": 8}[level]
    torch.manual_seed({"motion": 0, "action": 1, "specific": 2}[level])
    cfg = DenoiserConfig(level=level, num_tokens=q, latent_dim=D, prev_tokens=prev[0], prev_latent_dim=prev[1],
                         node_dim=NODE, width=32, layers=2, heads=2, ff=64, dropout=0.0)
    return Denoiser(cfg).eval()


@pytest.fixture(scope="module")
def dens():
    return {l: make(l) for l in LEVELS}


@pytest.fixture()
def inputs():
    g = torch.Generator().manual_seed(3)
    # graph order: motion, 2 actions, 3 specifics; second row padded (1 action, 1 specific)
    kinds = torch.tensor([[0, 1, 1, 2, 2, 2], [0, 1, 2, -1, -1, -1]])
    nodes = torch.randn(2, 6, NODE, generator=g)
    prev = {"motion": None, "action": torch.randn(2, 2, D, generator=g), "specific": torch.randn(2, 4, D, generator=g)}
    z = {l: torch.randn(2, q, D, generator=g) for l, q in zip(LEVELS, (2, 4, 8))}
    return nodes, kinds, prev, z


def run(den, level, nodes, kinds, prev, z, drop=None, t=500):
    with torch.no_grad():
        return den(z[level], torch.tensor([t, t]), den.condition(nodes, kinds, prev[level], drop))


def test_output_shape(dens, inputs):
    nodes, kinds, prev, z = inputs
    for l in LEVELS:
        out = run(dens[l], l, nodes, kinds, prev, z)
        assert out.shape == z[l].shape and torch.isfinite(out).all()


@pytest.mark.parametrize("kind,changes", [(0, {"motion", "action", "specific"}), (1, {"action", "specific"}),
                                          (2, {"specific"})])
def test_each_level_reads_only_its_nodes(dens, inputs, kind, changes):
    nodes, kinds, prev, z = inputs
    edited = nodes.clone()
    edited[0][kinds[0] == kind] += 1.0
    for l in LEVELS:
        a = run(dens[l], l, nodes, kinds, prev, z)[0]
        b = run(dens[l], l, edited, kinds, prev, z)[0]
        if l in changes:
            assert (a - b).abs().max() > 1e-4, f"{l} ignores node kind {kind}"
        else:
            assert torch.equal(a, b), f"{l} must not read node kind {kind}"


def test_motion_level_reading_the_action_nodes_too(inputs):
    nodes, kinds, prev, z = inputs
    torch.manual_seed(0)
    cfg = DenoiserConfig(level="motion", num_tokens=2, latent_dim=D, node_dim=NODE, width=32, layers=2,
                         heads=2, ff=64, dropout=0.0, reads=[1, 0])
    den = Denoiser(cfg).eval()
    assert cfg.node_kinds == (0, 1) and DenoiserConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    for kind, reads in ((1, True), (2, False)):
        edited = nodes.clone()
        edited[0][kinds[0] == kind] += 1.0
        a, b = (run(den, "motion", n, kinds, prev, z)[0] for n in (nodes, edited))
        assert ((a - b).abs().max() > 1e-4) == reads, f"node kind {kind}"
    # the order of the actions reaches it: swapping the two actions changes the output
    swapped = nodes.clone()
    swapped[0, [1, 2]] = nodes[0, [2, 1]]
    assert (run(den, "motion", nodes, kinds, prev, z)[0] - run(den, "motion", swapped, kinds, prev, z)[0]).abs().max() > 1e-4
    # a folder written before the key existed reads as the paper's kinds
    old = cfg.to_dict()
    del old["reads"]
    assert DenoiserConfig.from_dict(old).node_kinds == (0,)
    with pytest.raises(ValueError, match="include the motion level's own"):
        DenoiserConfig(level="motion", num_tokens=2, latent_dim=D, node_dim=NODE, reads=[1])
    with pytest.raises(ValueError, match="node kinds among 0"):
        DenoiserConfig(level="action", num_tokens=4, latent_dim=D, prev_tokens=2, prev_latent_dim=D,
                       node_dim=NODE, reads=[0, 1, 5])


def test_previous_level_latent_conditions(dens, inputs):
    nodes, kinds, prev, z = inputs
    for l in ("action", "specific"):
        p2 = dict(prev)
        p2[l] = prev[l] + 0.5
        assert (run(dens[l], l, nodes, kinds, prev, z) - run(dens[l], l, nodes, kinds, p2, z)).abs().max() > 1e-4


def test_padding_nodes_are_ignored(dens, inputs):
    nodes, kinds, prev, z = inputs
    edited = nodes.clone()
    edited[1, 3:] = 100.0  # padding of row 1
    for l in LEVELS:
        assert torch.allclose(run(dens[l], l, nodes, kinds, prev, z)[1], run(dens[l], l, edited, kinds, prev, z)[1],
                              atol=1e-5)


def test_null_condition_ignores_nodes_but_keeps_previous_latent(dens, inputs):
    nodes, kinds, prev, z = inputs
    drop = torch.tensor([True, True])
    for l in LEVELS:
        a = run(dens[l], l, nodes, kinds, prev, z, drop)
        b = run(dens[l], l, torch.randn_like(nodes), kinds, prev, z, drop)
        assert torch.allclose(a, b, atol=1e-6)
        assert (a - run(dens[l], l, nodes, kinds, prev, z)).abs().max() > 1e-4
    p2 = dict(prev)
    p2["action"] = prev["action"] + 0.5
    assert (run(dens["action"], "action", nodes, kinds, prev, z, drop)
            - run(dens["action"], "action", nodes, kinds, p2, z, drop)).abs().max() > 1e-4


def test_timestep_changes_output(dens, inputs):
    nodes, kinds, prev, z = inputs
    a = run(dens["motion"], "motion", nodes, kinds, prev, z, t=10)
    b = run(dens["motion"], "motion", nodes, kinds, prev, z, t=900)
    assert (a - b).abs().max() > 1e-4


def test_timestep_embedding_layout():
    e = timestep_embedding(torch.tensor([0, 7]), 8, flip_sin_to_cos=True)
    assert e.shape == (2, 8)
    assert torch.allclose(e[0, :4], torch.ones(4)) and torch.allclose(e[0, 4:], torch.zeros(4))
    assert torch.allclose(e[1, 0], torch.cos(torch.tensor(7.0)))
    f = timestep_embedding(torch.tensor([7]), 8, flip_sin_to_cos=False)
    assert torch.allclose(f[0, :4], e[1, 4:])


def test_condition_errors(dens, inputs):
    nodes, kinds, prev, z = inputs
    with pytest.raises(ValueError, match="previous level"):
        dens["action"].condition(nodes, kinds, None)
    with pytest.raises(ValueError, match="node embeddings"):
        dens["motion"].condition(nodes[..., :5], kinds)
    cond = dens["motion"].condition(nodes, kinds)
    with pytest.raises(ValueError, match="z must be"):
        dens["motion"](z["action"], torch.tensor(1), cond)


def test_condition_batches_concatenate(dens, inputs):
    nodes, kinds, prev, z = inputs
    d = dens["specific"]
    c = d.condition(nodes, kinds, prev["specific"])
    both = Condition.cat([c, d.condition(nodes, kinds, prev["specific"], torch.tensor([True, True]))])
    assert both.tokens.shape[0] == 4 and both.pad.shape == both.tokens.shape[:2]
    assert c.repeat(3).tokens.shape[0] == 6


def test_config_json_round_trip_and_presets(tmp_path):
    for name in ("tiny", "small", "paper"):
        cfg = preset(name)
        path = tmp_path / f"{name}.json"
        cfg.to_json(path)
        back = GuidedMotionConfig.from_json(path)
        assert back.to_dict() == cfg.to_dict()
        assert GuidedMotionConfig.from_json(cfg.to_json()).to_dict() == cfg.to_dict()
    paper = preset("paper").denoiser_motion
    assert (paper.layers, paper.heads, paper.ff, paper.width) == (17, 16, 4096, 1024)
    assert (preset("small").vae_action.num_tokens, preset("small").vae_specific.num_tokens) == (4, 8)


def test_config_errors(tmp_path):
    d = preset("tiny").to_dict()
    d["denoiser_action"]["latent_dim"] = 7
    with pytest.raises(ValueError, match="does not match vae_action"):
        GuidedMotionConfig.from_dict(d)
    d = preset("tiny").to_dict()
    d["bogus"] = 1
    with pytest.raises(ValueError, match="unknown key"):
        GuidedMotionConfig.from_dict(d)
    with pytest.raises(ValueError, match="unknown preset"):
        preset("huge")
    with pytest.raises(ValueError, match="energy"):
        GuidedMotionConfig.from_dict({**preset("tiny").to_dict(), "guidance": {"energy": "l1"}})
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        GuidedMotionConfig.from_json(bad)
    with pytest.raises(FileNotFoundError):
        GuidedMotionConfig.from_json(tmp_path / "nope.json")
