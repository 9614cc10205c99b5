"""Motion VAE: shapes per level, masking, determinism, config round trip, input errors."""
from __future__ import annotations

import json

import pytest
import torch

from core.models.vae import LEVEL_TOKENS, MotionVAE, VAEConfig, kl_divergence, lengths_from_mask, vae_preset


def _mask(lengths, T):
    return torch.arange(T)[None] < torch.as_tensor(lengths)[:, None]


def _model(level="motion", **kw):
    torch.manual_seed(0)
    return MotionVAE(vae_preset("tiny", level, **kw)).eval()


@pytest.mark.parametrize("level", sorted(LEVEL_TOKENS))
@pytest.mark.parametrize("downsample", [1, 2, 4])
def test_round_trip_shapes(level, downsample):
    m = _model(level, downsample=downsample)
    T = 53  # not a multiple of the stride
    x = torch.randn(3, T, 263)
    mask = _mask([53, 40, 7], T)
    mu, logvar = m.encode(x, mask)
    Q = LEVEL_TOKENS[level]
    assert mu.shape == logvar.shape == (3, Q, m.cfg.latent_dim)
    y = m.decode(mu, mask)
    assert y.shape == (3, T, 263)
    assert torch.isfinite(y).all()


@pytest.mark.parametrize("downsample", [1, 2, 4])
def test_padding_does_not_change_valid_frames_and_output_is_zero_there(downsample):
    m = _model("action", downsample=downsample)
    g = torch.Generator().manual_seed(1)
    x = torch.randn(2, 45, 263, generator=g)
    mask = _mask([45, 30], 45)
    with torch.no_grad():
        mu, logvar = m.encode(x, mask)
        y = m.decode(mu, mask)
        # more padding, filled with garbage
        x_long = torch.cat([x, 50 * torch.randn(2, 30, 263, generator=g)], dim=1)
        x_long[1, 30:45] = -77.0
        mask_long = _mask([45, 30], 75)
        mu2, logvar2 = m.encode(x_long, mask_long)
        y2 = m.decode(mu2, mask_long)
    torch.testing.assert_close(mu2, mu, rtol=0, atol=1e-5)
    torch.testing.assert_close(logvar2, logvar, rtol=0, atol=1e-5)
    torch.testing.assert_close(y2[0, :45], y[0, :45], rtol=0, atol=1e-5)
    torch.testing.assert_close(y2[1, :30], y[1, :30], rtol=0, atol=1e-5)
    assert torch.count_nonzero(y[1, 30:]) == 0
    assert torch.count_nonzero(y2[0, 45:]) == 0 and torch.count_nonzero(y2[1, 30:]) == 0
    # a clip alone gives the same latent as inside a padded batch
    with torch.no_grad():
        mu_alone, _ = m.encode(x[1:, :30], _mask([30], 30))
    torch.testing.assert_close(mu_alone[0], mu[1], rtol=0, atol=1e-5)


def test_batch_members_are_independent():
    m = _model("specific")
    x = torch.randn(2, 40, 263)
    mask = _mask([40, 40], 40)
    with torch.no_grad():
        mu, _ = m.encode(x, mask)
        x2 = x.clone()
        x2[1] += 3.0
        mu2, _ = m.encode(x2, mask)
    torch.testing.assert_close(mu2[0], mu[0], rtol=0, atol=1e-6)
    assert not torch.allclose(mu2[1], mu[1])


def test_encode_latent_deterministic_and_seeded_sampling():
    m = _model("motion")
    x = torch.randn(2, 60, 263)
    mask = _mask([60, 33], 60)
    with torch.no_grad():
        z1 = m.encode_latent(x, mask)
        z2 = m.encode_latent(x, mask)
        mu, logvar = m.encode(x, mask)
        s1 = m.encode_latent(x, mask, sample=True, generator=torch.Generator().manual_seed(5))
        s2 = m.encode_latent(x, mask, sample=True, generator=torch.Generator().manual_seed(5))
        s3 = m.encode_latent(x, mask, sample=True, generator=torch.Generator().manual_seed(6))
    assert torch.equal(z1, z2) and torch.equal(z1, mu)
    assert torch.equal(s1, s2)
    assert not torch.equal(s1, s3) and not torch.equal(s1, mu)
    # the sample is mu + sigma * eps: standardised residuals look like N(0, 1) draws
    eps = (s1 - mu) / torch.exp(0.5 * logvar)
    assert eps.abs().max() < 6


def test_same_seed_same_weights_and_outputs():
    a, b = _model("action"), _model("action")
    x = torch.randn(1, 20, 263)
    mask = _mask([20], 20)
    with torch.no_grad():
        assert torch.equal(a.decode(a.encode_latent(x, mask), mask), b.decode(b.encode_latent(x, mask), mask))


def test_every_parameter_gets_a_gradient():
    torch.manual_seed(0)
    m = MotionVAE(vae_preset("tiny", "action", dropout=0.0))
    x = torch.randn(2, 30, 263)
    mask = _mask([30, 21], 30)
    recon, mu, logvar = m(x, mask)
    (((recon - x) ** 2).mean() + kl_divergence(mu, logvar)).backward()
    missing = [n for n, p in m.named_parameters() if p.grad is None or not torch.isfinite(p.grad).all()]
    assert missing == []


def test_config_json_round_trip_and_errors():
    cfg = vae_preset("small", "specific", latent_scale=0.731)
    again = VAEConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
    assert again == cfg and again.num_tokens == 8
    with pytest.raises(ValueError, match="unknown key"):
        VAEConfig.from_dict({**cfg.to_dict(), "depth": 3})
    with pytest.raises(ValueError, match="downsample must be 1, 2 or 4"):
        VAEConfig(downsample=3)
    with pytest.raises(ValueError, match="divisible by heads"):
        VAEConfig(width=30, heads=4)
    with pytest.raises(ValueError, match="unknown VAE preset"):
        vae_preset("huge")
    with pytest.raises(ValueError, match="unknown level"):
        vae_preset("tiny", "global")


def test_paper_preset_matches_the_paper():
    cfg = vae_preset("paper", "motion")
    assert (cfg.layers, cfg.heads, cfg.ff, cfg.latent_dim, cfg.num_tokens) == (9, 4, 1024, 256, 2)
    m = MotionVAE(cfg)
    # 9 blocks = 4 down + middle + 4 up with long skips
    assert len(m.encoder.down) == 4 and m.encoder.middle is not None and len(m.encoder.up) == 4


def test_bad_inputs_raise_clear_errors():
    m = _model("motion")
    with pytest.raises(ValueError, match="exceeds max_frames=196"):
        m.encode(torch.zeros(1, 200, 263), torch.ones(1, 200, dtype=torch.bool))
    with pytest.raises(ValueError, match=r"features must be \(B, T, 263\)"):
        m.encode(torch.zeros(1, 20, 262), torch.ones(1, 20, dtype=torch.bool))
    holes = torch.ones(1, 20, dtype=torch.bool)
    holes[0, 5] = False
    with pytest.raises(ValueError, match="padding at the end only"):
        m.encode(torch.zeros(1, 20, 263), holes)
    with pytest.raises(ValueError, match="bool"):
        lengths_from_mask(torch.ones(1, 20))
    with pytest.raises(ValueError, match="at least one valid frame"):
        m.encode(torch.zeros(1, 20, 263), torch.zeros(1, 20, dtype=torch.bool))
    with pytest.raises(ValueError, match=r"z must be \(B, 2, 16\)"):
        m.decode(torch.zeros(1, 4, 16), torch.ones(1, 20, dtype=torch.bool))


def test_renormalize_folds_a_new_mean_std_into_the_vae():
    """Fed features normalised with the new pair, the renormalised VAE decodes what the original
    decoded from the old pair (exactly) and encodes nearly the same posterior (the edge windows
    see zero padding)."""
    import numpy as np

    from core.models.vae import MotionVAE, vae_preset

    torch.manual_seed(0)
    vae = MotionVAE(vae_preset("tiny", "specific")).eval()
    rng = np.random.default_rng(0)
    f = vae.cfg.nfeats
    old = (rng.normal(size=f), rng.uniform(0.5, 2.0, size=f))
    new = (rng.normal(size=f), rng.uniform(0.5, 2.0, size=f))
    raw = torch.from_numpy(rng.normal(size=(2, 64, f))).float()
    x_old = (raw - torch.tensor(old[0]).float()) / torch.tensor(old[1]).float()
    x_new = (raw - torch.tensor(new[0]).float()) / torch.tensor(new[1]).float()
    mask = torch.ones(2, 64, dtype=torch.bool)
    with torch.no_grad():
        mu_old = vae.encode_latent(x_old, mask)
        y_old = vae.decode(mu_old, mask) * torch.tensor(old[1]).float() + torch.tensor(old[0]).float()
        twin = MotionVAE(vae.cfg).eval()
        twin.load_state_dict(vae.state_dict())
        twin.renormalize(old, new)
        mu_new = twin.encode_latent(x_new, mask)
        y_new = twin.decode(mu_old, mask) * torch.tensor(new[1]).float() + torch.tensor(new[0]).float()
    torch.testing.assert_close(y_new, y_old, rtol=1e-4, atol=1e-4)
    assert (mu_new - mu_old).abs().max() < 0.1 * mu_old.abs().max()
