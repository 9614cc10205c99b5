"""The composed GuidedMotion model: three motion VAEs, the GAT over the semantic graph and the
three hierarchical denoisers (paper §3.2-3.3). Diffusion runs on z / latent_scale. The training
losses are core.train.losses (this package imports no sampler or scheduler)."""
from __future__ import annotations

import torch
from torch import nn

from .config import LEVELS, GuidedMotionConfig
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
