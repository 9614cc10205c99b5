"""Local-action energy guidance at the action level (paper Eq. 4-5).

    z_{t-1} = z~_{t-1} - sum_k lambda_t^k grad_{z_t} E(c_k, z_t),   lambda_t^k = rho_t * w_k

E is the squared l2 distance (summed over the Q x D' latent) between c_k and either the
predicted clean latent z0_hat(z_t) ("x0", the default) or z_t itself ("zt"). For "x0" the
noise prediction is held constant in the gradient (no backward pass through the denoiser):
grad = 2 (z0_hat - c_k) / sqrt(a_bar_t). rho_t = rho * s(t) * 50 / n_steps inside the step window,
0 outside; s = 1, a_bar_t or sqrt(a_bar_t). The 50 / n_steps factor keeps the total pull of a
draft (fewer steps) like that of the default 50 steps. docs/GUIDANCE.md has the measurements.

Guard: one step moves z0_hat (x0) or z_t (zt) toward the weighted mean of the references by the
fraction f = 2 rho_t sum_k |w_k| (/ a_bar_t for x0, an upper bound). Past f = 1 it overshoots, past
2 it diverges (how lambdas=[100, 100] gave NaN). The update is scaled so f <= MAX_PULL: any rho and
lambda give a bounded latent, and settings with f <= MAX_PULL (the default rho at lambda <= 4 and
50 steps has f <= 0.16 for two actions) are untouched bit for bit.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from ..models.config import GuidanceConfig
from .scheduler import predict_x0


def energy(z: torch.Tensor, refs: torch.Tensor) -> torch.Tensor:
    """z (B, Q, D), refs (B, K, Q, D) -> E (B, K) = ||z - c_k||^2."""
    return (z[:, None] - refs).pow(2).flatten(2).sum(-1)


REFERENCE_STEPS = 50
MAX_PULL = 1.0  # most of the gap to the references' weighted mean one step may close (see above)


def rho_at(cfg: GuidanceConfig, step: int, n_steps: int, a_bar: float) -> float:
    """rho_t for sampling step `step` (0 = the noisiest) of `n_steps`."""
    frac = step / max(n_steps, 1)
    if not (cfg.start <= frac < cfg.end):
        return 0.0
    scale = {"constant": 1.0, "alpha_bar": a_bar, "sqrt_alpha_bar": a_bar ** 0.5}[cfg.schedule]
    return cfg.rho * scale * REFERENCE_STEPS / n_steps


@dataclass
class LocalActionGuide:
    """References c_k (B, K, Q, D) and per-reference weights w_k (B, K) for one batch."""
    refs: torch.Tensor
    weights: torch.Tensor
    cfg: GuidanceConfig

    def __post_init__(self):
        if self.refs.dim() != 4 or self.weights.shape != self.refs.shape[:2]:
            raise ValueError(f"guide: refs must be (B, K, Q, D) and weights (B, K), got "
                             f"{tuple(self.refs.shape)} and {tuple(self.weights.shape)}")

    def gradient(self, z_t: torch.Tensor, eps: torch.Tensor, a_bar: float) -> torch.Tensor:
        """sum_k w_k grad_{z_t} E(c_k, z_t) (B, Q, D), rho not applied."""
        if self.cfg.energy == "zt":
            diff = z_t[:, None] - self.refs
            dz = 1.0
        else:
            diff = predict_x0(z_t, eps, a_bar)[:, None] - self.refs
            dz = 1.0 / a_bar ** 0.5
        w = self.weights.to(z_t.dtype)[..., None, None]
        return (2.0 * dz) * (w * diff).sum(1)

    def step_fraction(self, rho: float, a_bar: float) -> torch.Tensor:
        """(B,) fraction of the way to the references' weighted mean that one step with rho_t = rho
        moves z0_hat ("x0", bounded above: the exact value has sqrt(a_bar_t a_bar_t-1)) or z_t ("zt")."""
        total = self.weights.abs().sum(1).float()
        return 2.0 * rho * total / (a_bar if self.cfg.energy == "x0" else 1.0)

    def apply(self, z_prev: torch.Tensor, z_t: torch.Tensor, eps: torch.Tensor, a_bar: float,
              step: int, n_steps: int) -> torch.Tensor:
        rho = rho_at(self.cfg, step, n_steps, a_bar)
        if rho == 0.0:
            return z_prev
        update = rho * self.gradient(z_t, eps, a_bar)
        frac = self.step_fraction(rho, a_bar).to(z_prev.device)
        if bool((frac > MAX_PULL).any()):  # scaled only where it would overshoot: others stay bit-equal
            scale = torch.where(frac > MAX_PULL, MAX_PULL / frac.clamp_min(1e-30), torch.ones_like(frac))
            update = update * scale.to(update.dtype)[:, None, None]
        # Zero weights give an exact zero update (z - 0 == z bit for bit): w = 0 is unguided.
        return z_prev - update
