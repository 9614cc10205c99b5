"""The composed GuidedMotion model: three motion VAEs, the GAT over the semantic graph and the
three hierarchical denoisers (paper §3.2-3.3). Diffusion runs on z / latent_scale."""
from __future__ import annotations

import torch
from torch import nn

from .config import LEVELS, PREVIOUS_LEVEL, GuidedMotionConfig
from .denoiser import Condition, Denoiser
from .vae import MotionVAE

COMPONENTS = tuple([f"vae_{l}" for l in LEVELS] + [f"denoiser_{l}" for l in LEVELS] + ["gat"])


class GuidedMotion(nn.Module):
    def __init__(self, cfg: GuidedMotionConfig):
        super().__init__()
        from .gat import GAT  # graph engineer's module; imported here so config-only users skip it

        self.cfg = cfg
        self.vaes = nn.ModuleDict({l: MotionVAE(cfg.vae(l)) for l in LEVELS})
        self.denoisers = nn.ModuleDict({l: Denoiser(cfg.denoiser(l)) for l in LEVELS})
        self.gat = GAT(**cfg.gat, vocabulary=cfg.words)
        # Which parts hold real weights ("full" | "decoder" | "none"); a model folder written for
        # generation leaves out VAE_m and VAE_s's encoder (core.models.io.INFERENCE_PARTS).
        self.parts = {name: "full" for name in COMPONENTS}

    def component(self, name: str) -> nn.Module:
        if name == "gat":
            return self.gat
        kind, level = name.split("_", 1)
        return (self.vaes if kind == "vae" else self.denoisers)[level]

    # ------------------------------------------------------------------ latents
    def latent_scale(self, level: str) -> float:
        return float(self.cfg.vae(level).latent_scale)

    def encode(self, level: str, features: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Normalised features -> scaled posterior mean (B, Q, D') for diffusion."""
        if self.parts[f"vae_{level}"] != "full":
            raise RuntimeError(f"this model folder has no {level}-level VAE encoder (generation never needs it); "
                               "load the training run (core.train.diffusion.load_trained_diffusion) to encode")
        mu, _ = self.vaes[level].encode(features, mask)
        return mu / self.latent_scale(level)

    def decode(self, level: str, z: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Scaled latent -> normalised features (B, T, 263)."""
        if self.parts[f"vae_{level}"] == "none":
            raise RuntimeError(f"this model folder has no {level}-level VAE decoder (generation never needs it)")
        return self.vaes[level].decode(z * self.latent_scale(level), mask)

    # ------------------------------------------------------------------ graph
    def embed_nodes(self, graph_batch) -> tuple[torch.Tensor, torch.Tensor]:
        """GraphBatch -> node embeddings V (B, N, node_dim) and node kinds (B, N)."""
        return self.gat(graph_batch), graph_batch.node_kind

    def guiding_weights(self, graph_batch) -> torch.Tensor:
        return self.gat.guiding_weights(graph_batch)

    def condition(self, level: str, V: torch.Tensor, node_kind: torch.Tensor,
                  prev: torch.Tensor | None = None, drop: torch.Tensor | None = None) -> Condition:
        return self.denoisers[level].condition(V, node_kind, prev, drop)

    def cfg_conditions(self, level: str, V, node_kind, prev=None) -> tuple[Condition, Condition]:
        """(conditional, null-condition) pair for classifier-free guidance."""
        B = V.shape[0]
        on = torch.zeros(B, dtype=torch.bool, device=V.device)
        return (self.condition(level, V, node_kind, prev, on),
                self.condition(level, V, node_kind, prev, ~on))

    # ------------------------------------------------------------------ training
    @torch.no_grad()
    def estimated_latent(self, level: str, latents: dict[str, torch.Tensor], V, kinds, scheduler, *,
                         generator: torch.Generator | None = None) -> torch.Tensor:
        """`level`'s denoiser's one-step z0 estimate from the true latent noised to a timestep
        ~ U(0, prev_pred_t * T) (its own previous level: the truth); no gradient. What the level
        below reads instead of the truth in a share prev_pred of the training rows."""
        from ..diffusion.scheduler import add_noise, predict_sample

        z0 = latents[level]
        B, dev = z0.shape[0], z0.device
        t_max = max(1, int(round(self.cfg.prev_pred_t * scheduler.config.num_train_timesteps)))
        t = torch.randint(0, t_max, (B,), generator=generator, device="cpu").to(dev)
        noise = torch.randn(z0.shape, generator=generator, device="cpu").to(dev)
        z_t = add_noise(scheduler, z0, noise, t)
        a = scheduler.alphas_cumprod.to(dev, z0.dtype)[t].view(B, 1, 1)
        above = PREVIOUS_LEVEL[level]
        cond = self.condition(level, V, kinds, latents[above] if above else None)
        return predict_sample(self.denoisers[level](z_t, t, cond), z_t, a, self.cfg.prediction_type)

    def diffusion_loss(self, latents: dict[str, torch.Tensor], graph_batch, scheduler, *,
                       generator: torch.Generator | None = None, levels=LEVELS) -> dict[str, torch.Tensor]:
        """Sum of the levels' MSE losses on the model's prediction target (noise, v or z0), over
        ``levels`` (default all three). ``latents[level]`` are ground-truth scaled latents; phi_a sees
        the ground-truth z^m and phi_s the ground-truth z^a (teacher forcing), with noise of std
        ~ U(0, prev_noise) on them; in a share prev_pred of the rows the level above's own estimate
        (estimated_latent) takes the truth's place."""
        from ..diffusion.scheduler import training_target

        V, kinds = self.embed_nodes(graph_batch)
        B = V.shape[0]
        dev = V.device
        losses = {}
        T = scheduler.config.num_train_timesteps
        alphas = scheduler.alphas_cumprod.to(dev)
        for level in levels:
            z0 = latents[level]
            t = torch.randint(0, T, (B,), generator=generator, device="cpu").to(dev)
            noise = torch.randn(z0.shape, generator=generator, device="cpu").to(dev)
            drop = torch.rand(B, generator=generator, device="cpu").to(dev) < self.cfg.cond_drop
            a = alphas[t].view(B, 1, 1)
            z_t = a.sqrt() * z0 + (1 - a).sqrt() * noise
            prev_level = PREVIOUS_LEVEL[level]
            prev = latents[prev_level] if prev_level else None
            if prev is not None and self.cfg.prev_pred > 0:  # draws only when on: old runs replay as before
                use = torch.rand(B, generator=generator, device="cpu").to(dev) < self.cfg.prev_pred
                est = self.estimated_latent(prev_level, latents, V, kinds, scheduler, generator=generator)
                prev = torch.where(use[:, None, None], est, prev)
            if prev is not None and self.cfg.prev_noise > 0:
                sigma = torch.rand(B, 1, 1, generator=generator, device="cpu").to(dev) * self.cfg.prev_noise
                prev = prev + sigma * torch.randn(prev.shape, generator=generator, device="cpu").to(dev)
            cond = self.condition(level, V, kinds, prev, drop)
            out = self.denoisers[level](z_t, t, cond)
            target = training_target(z0, noise, a, self.cfg.prediction_type)
            losses[level] = torch.mean((out - target) ** 2)
        losses["total"] = sum(losses[l] for l in levels)
        return losses
