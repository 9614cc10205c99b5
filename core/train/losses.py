"""The diffusion stage's training losses over a `core.models.GuidedMotion` (paper §3.3).

They live with the trainer rather than on the model class so that core.models (what generation
loads) does not import core.diffusion: the layers point one way, models <- diffusion <- train.
"""
from __future__ import annotations

import torch

from ..diffusion.scheduler import add_noise, predict_sample, training_target
from ..models.config import LEVELS, PREVIOUS_LEVEL


@torch.no_grad()
def estimated_latent(model, level: str, latents: dict[str, torch.Tensor], V, kinds, scheduler, *,
                     generator: torch.Generator | None = None) -> torch.Tensor:
    """`level`'s denoiser's one-step z0 estimate from the true latent noised to a timestep
    ~ U(0, prev_pred_t * T) (its own previous level: the truth); no gradient. What the level
    below reads instead of the truth in a share prev_pred of the training rows."""
    z0 = latents[level]
    B, dev = z0.shape[0], z0.device
    t_max = max(1, int(round(model.cfg.prev_pred_t * scheduler.config.num_train_timesteps)))
    t = torch.randint(0, t_max, (B,), generator=generator, device="cpu").to(dev)
    noise = torch.randn(z0.shape, generator=generator, device="cpu").to(dev)
    z_t = add_noise(scheduler, z0, noise, t)
    a = scheduler.alphas_cumprod.to(dev, z0.dtype)[t].view(B, 1, 1)
    above = PREVIOUS_LEVEL[level]
    cond = model.condition(level, V, kinds, latents[above] if above else None)
    return predict_sample(model.denoisers[level](z_t, t, cond), z_t, a, model.cfg.prediction_type)


def diffusion_loss(model, latents: dict[str, torch.Tensor], graph_batch, scheduler, *,
                   generator: torch.Generator | None = None, levels=LEVELS) -> dict[str, torch.Tensor]:
    """Sum of the levels' MSE losses on the model's prediction target (noise, v or z0), over
    ``levels`` (default all three). ``latents[level]`` are ground-truth scaled latents; phi_a sees
    the ground-truth z^m and phi_s the ground-truth z^a (teacher forcing), with noise of std
    ~ U(0, prev_noise) on them; in a share prev_pred of the rows the level above's own estimate
    (estimated_latent) takes the truth's place. The random draws come from ``generator`` in a
    fixed order, so a resumed run replays the same losses."""
    cfg = model.cfg
    V, kinds = model.embed_nodes(graph_batch)
    B = V.shape[0]
    dev = V.device
    losses = {}
    T = scheduler.config.num_train_timesteps
    alphas = scheduler.alphas_cumprod.to(dev)
    for level in levels:
        z0 = latents[level]
        t = torch.randint(0, T, (B,), generator=generator, device="cpu").to(dev)
        noise = torch.randn(z0.shape, generator=generator, device="cpu").to(dev)
        drop = torch.rand(B, generator=generator, device="cpu").to(dev) < cfg.cond_drop
        a = alphas[t].view(B, 1, 1)
        z_t = a.sqrt() * z0 + (1 - a).sqrt() * noise
        prev_level = PREVIOUS_LEVEL[level]
        prev = latents[prev_level] if prev_level else None
        if prev is not None and cfg.prev_pred > 0:  # draws only when on: old runs replay as before
            use = torch.rand(B, generator=generator, device="cpu").to(dev) < cfg.prev_pred
            est = estimated_latent(model, prev_level, latents, V, kinds, scheduler, generator=generator)
            prev = torch.where(use[:, None, None], est, prev)
        if prev is not None and cfg.prev_noise > 0:
            sigma = torch.rand(B, 1, 1, generator=generator, device="cpu").to(dev) * cfg.prev_noise
            prev = prev + sigma * torch.randn(prev.shape, generator=generator, device="cpu").to(dev)
        cond = model.condition(level, V, kinds, prev, drop)
        out = model.denoisers[level](z_t, t, cond)
        target = training_target(z0, noise, a, cfg.prediction_type)
        losses[level] = torch.mean((out - target) ** 2)
    losses["total"] = sum(losses[l] for l in levels)
    return losses
