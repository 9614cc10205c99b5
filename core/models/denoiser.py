"""Latent denoisers phi_m, phi_a, phi_s (paper Eq. 10-12): transformers over the noisy latent.
What the output means (noise, v or clean latent) is the model's `prediction_type`
(core.models.config.GuidedMotionConfig); the sampler converts it to the noise estimate.

Sequence = [timestep token, node tokens (the level's kinds), previous-level latent tokens,
this level's latent tokens]; the output at the latent positions is the predicted noise.
The condition is projected once per sample (`condition`) and reused at every sampling step.
Classifier-free guidance: a dropped condition is one learned null token in place of the nodes;
the previous-level latent stays (it is the hierarchy's input, not the text).
Type and order embeddings start small (std 0.02): at N(0, 1) they were ~16x the node tokens
and swamped the prompt-specific part of the condition (shared/notes/MODEL_DIAGNOSIS.md).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from .config import DenoiserConfig

# Token-type embeddings: node kinds 0..2, then the previous latent, the null token, the timestep.
_PREV, _NULL, _TIME = 3, 4, 5


def timestep_embedding(t: torch.Tensor, dim: int, flip_sin_to_cos: bool = True,
                       freq_shift: float = 0.0, max_period: float = 10000.0) -> torch.Tensor:
    """Sinusoidal embedding (B,) -> (B, dim); cos first when ``flip_sin_to_cos``."""
    half = dim // 2
    exponent = -math.log(max_period) * torch.arange(half, dtype=torch.float32, device=t.device)
    freqs = torch.exp(exponent / (half - freq_shift))
    args = t.float()[:, None] * freqs[None]
    sin, cos = torch.sin(args), torch.cos(args)
    return torch.cat([cos, sin] if flip_sin_to_cos else [sin, cos], dim=-1)


@dataclass
class Condition:
    """Projected condition tokens of a batch: tokens (B, L, W), pad (B, L) True = ignore."""
    tokens: torch.Tensor
    pad: torch.Tensor

    def repeat(self, n: int) -> "Condition":
        return Condition(self.tokens.repeat_interleave(n, 0), self.pad.repeat_interleave(n, 0))

    @staticmethod
    def cat(conds: list["Condition"]) -> "Condition":
        return Condition(torch.cat([c.tokens for c in conds]), torch.cat([c.pad for c in conds]))


class Denoiser(nn.Module):
    def __init__(self, cfg: DenoiserConfig):
        super().__init__()
        self.cfg = cfg
        w = cfg.width
        self.latent_in = nn.Linear(cfg.latent_dim, w)
        self.latent_pos = nn.Parameter(torch.randn(cfg.num_tokens, w) * 0.02)
        self.latent_out = nn.Linear(w, cfg.latent_dim)
        self.time_mlp = nn.Sequential(nn.Linear(w, w), nn.SiLU(), nn.Linear(w, w))
        self.node_proj = nn.Linear(cfg.node_dim, w)
        self.type_emb = nn.Embedding(6, w)
        self.action_order = nn.Embedding(cfg.max_actions, w)
        nn.init.normal_(self.type_emb.weight, std=0.02)
        nn.init.normal_(self.action_order.weight, std=0.02)
        self.null_token = nn.Parameter(torch.randn(w) * 0.02)
        if cfg.prev_tokens:
            self.prev_in = nn.Linear(cfg.prev_latent_dim, w)
            self.prev_pos = nn.Parameter(torch.randn(cfg.prev_tokens, w) * 0.02)
        layer = nn.TransformerEncoderLayer(w, cfg.heads, cfg.ff, cfg.dropout, activation="gelu",
                                           batch_first=True, norm_first=True)
        self.encoder = nn.TransformerEncoder(layer, cfg.layers, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(w)

    # ------------------------------------------------------------------ condition
    def condition(self, nodes: torch.Tensor, node_kind: torch.Tensor, prev: torch.Tensor | None = None,
                  drop: torch.Tensor | None = None) -> Condition:
        """nodes (B, N, node_dim) GAT embeddings in graph order ([motion] + actions + specifics),
        node_kind (B, N) long (-1 = padding), prev (B, Qp, Dp) previous-level latent (scaled),
        drop (B,) bool: replace the nodes by the null token (classifier-free guidance)."""
        c = self.cfg
        B, N, _ = nodes.shape
        if nodes.shape[-1] != c.node_dim:
            raise ValueError(f"{c.level} denoiser: node embeddings must be (B, N, {c.node_dim}), got {tuple(nodes.shape)}")
        if node_kind.shape != (B, N):
            raise ValueError(f"{c.level} denoiser: node_kind {tuple(node_kind.shape)} must be (B, N) = {(B, N)}")
        # Keep only the kinds this level reads; trim trailing columns nobody uses (shorter sequence).
        keep = torch.zeros_like(node_kind, dtype=torch.bool)
        for k in c.node_kinds:
            keep |= node_kind == k
        used = int(keep.any(0).nonzero().max()) + 1 if keep.any() else 1
        nodes, node_kind, keep = nodes[:, :used], node_kind[:, :used], keep[:, :used]
        kind = node_kind.clamp(min=0)
        tok = self.node_proj(nodes) + self.type_emb(kind)
        # Temporal order of the actions (node 1 is action 0, ...).
        is_action = (node_kind == 1)
        order = (torch.cumsum(is_action.long(), 1) - 1).clamp(0, c.max_actions - 1)
        tok = tok + self.action_order(order) * is_action[..., None].to(tok.dtype)
        pad = ~keep
        if drop is not None:
            drop = drop.to(torch.bool).view(B)
            null = (self.null_token + self.type_emb.weight[_NULL]).expand(B, 1, -1)
            null_seq = torch.cat([null, torch.zeros_like(tok[:, 1:])], 1)
            null_pad = torch.ones_like(pad)
            null_pad[:, 0] = False
            tok = torch.where(drop[:, None, None], null_seq, tok)
            pad = torch.where(drop[:, None], null_pad, pad)
        # A row with no node of its kinds still attends to the rest: never fully padded.
        parts, pads = [tok], [pad]
        if c.prev_tokens:
            if prev is None or prev.shape[1:] != (c.prev_tokens, c.prev_latent_dim):
                raise ValueError(f"{c.level} denoiser needs the previous level's latent (B, {c.prev_tokens}, "
                                 f"{c.prev_latent_dim}), got {None if prev is None else tuple(prev.shape)}")
            parts.append(self.prev_in(prev) + self.prev_pos + self.type_emb.weight[_PREV])
            pads.append(torch.zeros(B, c.prev_tokens, dtype=torch.bool, device=nodes.device))
        elif prev is not None:
            raise ValueError(f"{c.level} denoiser takes no previous-level latent")
        return Condition(torch.cat(parts, 1), torch.cat(pads, 1))

    # ------------------------------------------------------------------ forward
    def forward(self, z: torch.Tensor, t: torch.Tensor, cond: Condition) -> torch.Tensor:
        """z (B, Q, D') noisy scaled latent, t (B,) or scalar timesteps -> (B, Q, D') prediction
        (noise, v or clean latent, as the model's prediction_type says)."""
        c = self.cfg
        if z.dim() != 3 or z.shape[1:] != (c.num_tokens, c.latent_dim):
            raise ValueError(f"{c.level} denoiser: z must be (B, {c.num_tokens}, {c.latent_dim}), got {tuple(z.shape)}")
        B = z.shape[0]
        if cond.tokens.shape[0] != B:
            raise ValueError(f"{c.level} denoiser: condition batch {cond.tokens.shape[0]} != latent batch {B}")
        t = torch.as_tensor(t, device=z.device)
        if t.dim() == 0:
            t = t.expand(B)
        temb = self.time_mlp(timestep_embedding(t, c.width, c.flip_sin_to_cos, c.freq_shift).to(z.dtype))
        time_tok = (temb + self.type_emb.weight[_TIME])[:, None]
        lat = self.latent_in(z) + self.latent_pos
        seq = torch.cat([time_tok, cond.tokens, lat], 1)
        no_pad = torch.zeros(B, 1, dtype=torch.bool, device=z.device)
        lat_pad = torch.zeros(B, c.num_tokens, dtype=torch.bool, device=z.device)
        pad = torch.cat([no_pad, cond.pad, lat_pad], 1)
        h = self.encoder(seq, src_key_padding_mask=pad)
        return self.latent_out(self.norm(h[:, -c.num_tokens:]))
