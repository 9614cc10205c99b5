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


def to_epsilon(output: torch.Tensor, z_t: torch.Tensor, a_bar: float, prediction_type: str) -> torch.Tensor:
    """The noise estimate implied by a denoiser output of `prediction_type` at alpha_bar `a_bar`."""
    if prediction_type == "epsilon":
        return output
    a, s = a_bar ** 0.5, (1.0 - a_bar) ** 0.5
    if prediction_type == "v_prediction":      # v = a eps - s z0  ->  eps = a v + s z_t
        return a * output + s * z_t
    if prediction_type == "sample":            # z_t = a z0 + s eps
        return (z_t - a * output) / max(s, 1e-6)
    raise ValueError(f"unknown prediction_type {prediction_type!r}")


def training_target(z0: torch.Tensor, noise: torch.Tensor, a_bar: torch.Tensor, prediction_type: str) -> torch.Tensor:
    """What a denoiser of `prediction_type` should output for z_t = sqrt(a) z0 + sqrt(1 - a) noise;
    `a_bar` broadcasts against z0 (e.g. (B, 1, 1))."""
    if prediction_type == "epsilon":
        return noise
    if prediction_type == "v_prediction":
        return a_bar.sqrt() * noise - (1 - a_bar).sqrt() * z0
    if prediction_type == "sample":
        return z0
    raise ValueError(f"unknown prediction_type {prediction_type!r}")


def predict_sample(output: torch.Tensor, z_t: torch.Tensor, a_bar: torch.Tensor, prediction_type: str) -> torch.Tensor:
    """The z0 estimate implied by a denoiser output of `prediction_type` at z_t; `a_bar` a tensor
    that broadcasts against z_t (training: one timestep a row)."""
    if prediction_type == "sample":
        return output
    a, s = a_bar.sqrt(), (1 - a_bar).sqrt()
    if prediction_type == "v_prediction":      # z0 = a z_t - s v
        return a * z_t - s * output
    if prediction_type == "epsilon":
        return (z_t - s * output) / a
    raise ValueError(f"unknown prediction_type {prediction_type!r}")


def alpha_bar(scheduler: DDIMScheduler, t: int | torch.Tensor) -> float:
    return float(scheduler.alphas_cumprod[int(t)])


def predict_x0(z_t: torch.Tensor, eps: torch.Tensor, a_bar: float) -> torch.Tensor:
    """z0_hat = (z_t - sqrt(1 - a_bar) eps) / sqrt(a_bar)."""
    return (z_t - (1.0 - a_bar) ** 0.5 * eps) / a_bar ** 0.5


def add_noise(scheduler: DDIMScheduler, z0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """z_t = sqrt(a_bar_t) z0 + sqrt(1 - a_bar_t) noise, t (B,) long (training)."""
    a = scheduler.alphas_cumprod.to(z0.device, z0.dtype)[t].view(-1, *([1] * (z0.dim() - 1)))
    return a.sqrt() * z0 + (1 - a).sqrt() * noise
