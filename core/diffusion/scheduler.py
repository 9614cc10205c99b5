"""DDIM scheduler (diffusers) built from our SchedulerConfig, plus the two closed-form helpers
the sampler and the guidance need (predicted clean latent, forward noising)."""
from __future__ import annotations

import torch
from diffusers import DDIMScheduler

from ..models.config import SchedulerConfig


def make_scheduler(cfg: SchedulerConfig | None = None) -> DDIMScheduler:
    """A fresh DDIMScheduler. Make one per level: `set_timesteps` keeps state on the object."""
    cfg = cfg or SchedulerConfig()
    return DDIMScheduler(
        num_train_timesteps=cfg.num_train_timesteps, beta_start=cfg.beta_start, beta_end=cfg.beta_end,
        beta_schedule=cfg.beta_schedule, clip_sample=cfg.clip_sample, set_alpha_to_one=cfg.set_alpha_to_one,
        steps_offset=cfg.steps_offset, prediction_type="epsilon",
    )


def alpha_bar(scheduler: DDIMScheduler, t: int | torch.Tensor) -> float:
    return float(scheduler.alphas_cumprod[int(t)])


def predict_x0(z_t: torch.Tensor, eps: torch.Tensor, a_bar: float) -> torch.Tensor:
    """z0_hat = (z_t - sqrt(1 - a_bar) eps) / sqrt(a_bar)."""
    return (z_t - (1.0 - a_bar) ** 0.5 * eps) / a_bar ** 0.5


def add_noise(scheduler: DDIMScheduler, z0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """z_t = sqrt(a_bar_t) z0 + sqrt(1 - a_bar_t) noise, t (B,) long (training)."""
    a = scheduler.alphas_cumprod.to(z0.device, z0.dtype)[t].view(-1, *([1] * (z0.dim() - 1)))
    return a.sqrt() * z0 + (1 - a).sqrt() * noise
