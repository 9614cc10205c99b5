"""DDIM sampling loop for one level, with classifier-free guidance batched as one forward pass
(conditional rows first, then their null-condition twins) and optional local-action guidance."""
from __future__ import annotations

from typing import Callable

import numpy as np
import torch
from diffusers import DDIMScheduler

from ..cancel import GenerationCancelled
from ..models.denoiser import Condition, Denoiser
from .guidance import LocalActionGuide
from .scheduler import to_epsilon


def is_cancelled(cancel) -> bool:
    if cancel is None:
        return False
    if hasattr(cancel, "is_set"):
        return bool(cancel.is_set())
    return bool(cancel())


def derive_seed(*parts: int) -> int:
    """A 63-bit seed from integers (main seed, level, action, variant): independent streams."""
    return int(np.random.SeedSequence([int(p) % 2**63 for p in parts]).generate_state(1, np.uint64)[0]) >> 1


def initial_noise(seeds: list[int], shape: tuple[int, ...], device, dtype=torch.float32) -> torch.Tensor:
    """(len(seeds), *shape) standard normal, one CPU generator per row: a row's noise does not
    depend on what else is in the batch nor on the device."""
    rows = [torch.randn(shape, generator=torch.Generator().manual_seed(s), dtype=dtype) for s in seeds]
    return torch.stack(rows).to(device)


def sample_level(denoiser: Denoiser, cond: Condition, uncond: Condition | None, z_T: torch.Tensor, *,
                 scheduler: DDIMScheduler, steps: int, cfg_scale: float = 7.5, eta: float = 0.0,
                 guide: LocalActionGuide | None = None, level: str = "", callback: Callable | None = None,
                 cancel=None, prediction_type: str = "epsilon",
                 cfg_interval: tuple[float, float] = (0.0, 1.0)) -> torch.Tensor:
    """Run `steps` DDIM steps from z_T (B, Q, D). ``uncond`` None (or cfg_scale 1) disables CFG;
    ``cfg_interval`` [lo, hi] of t / T limits it to those steps (the others run the condition alone).
    The denoiser's output (of `prediction_type`) is combined for CFG, then turned into the noise
    estimate that the DDIM step and the guidance read (CFG is linear, so the order is the same)."""
    if steps < 1:
        raise ValueError(f"{level or 'level'}: steps must be >= 1, got {steps}")
    scheduler.set_timesteps(steps, device=z_T.device)
    B = z_T.shape[0]
    use_cfg = uncond is not None and cfg_scale != 1.0
    both = Condition.cat([cond, uncond]) if use_cfg else cond
    z = z_T
    timesteps = scheduler.timesteps
    T = scheduler.config.num_train_timesteps
    lo, hi = cfg_interval
    for i, t in enumerate(timesteps):
        if is_cancelled(cancel):
            raise GenerationCancelled(f"generation cancelled at the {level} level, step {i}/{steps}")
        with torch.no_grad():
            if use_cfg and lo <= int(t) / T <= hi:
                e = denoiser(torch.cat([z, z]), t, both)
                e_c, e_u = e[:B], e[B:]
                eps = e_u + cfg_scale * (e_c - e_u)
            else:
                eps = denoiser(z, t, cond)
            a_bar = float(scheduler.alphas_cumprod[int(t)])
            eps = to_epsilon(eps, z, a_bar, prediction_type)
            z_prev = scheduler.step(eps, t, z, eta=eta).prev_sample
            if guide is not None:
                z_prev = guide.apply(z_prev, z, eps, a_bar, i, steps)
        z = z_prev
        if callback is not None:
            callback(level, i + 1, steps)
    return z
