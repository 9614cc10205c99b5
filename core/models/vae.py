"""Motion VAE (one per level): 263-d feature sequence <-> Q latent tokens (paper §3.2, GraphMotion's VAE).

Encoder: zero the padded frames -> strided 1-D conv (temporal down-sampling by ``downsample``)
-> skip transformer over [Q mu-queries, Q logvar-queries, frame tokens] -> mu, logvar (B, Q, D').
Decoder: skip transformer over [Q latent tokens, learned positional queries of the down-sampled
length] -> transposed-conv up-sampling -> conv head -> 263 features, padded frames zero.

Masks are (B, T) bool, True = real frame, always a prefix (frames 0..length-1). Padded frames never
reach a valid frame: they are zeroed on input, masked in attention, and zeroed again before every
convolution, so a valid frame's output does not depend on how much padding follows it.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn
import torch.nn.functional as F

from ..dataclass_dict import from_dict

LEVEL_TOKENS = {"motion": 2, "action": 4, "specific": 8}


@dataclass
class VAEConfig:
    num_tokens: int = 2        # Q: 2 / 4 / 8 for motion / action / specific
    latent_dim: int = 256      # D'
    width: int = 256           # transformer width
    layers: int = 9            # transformer blocks (odd: in-half, middle, out-half with long skips)
    heads: int = 4
    ff: int = 1024
    dropout: float = 0.1
    downsample: int = 1        # temporal stride before the transformer: 1, 2 or 4
    max_frames: int = 196
    nfeats: int = 263
    latent_scale: float = 1.0  # std of mu over the train set; diffusion works on z / latent_scale
    conv_blocks: int = 0       # residual conv blocks at full frame rate before the encoder / after the decoder
    # Token q starts from the mean of the q-th of Q equal time segments (encoder) and each frame
    # query from the latent tokens interpolated at its relative time (decoder). The tokens stay
    # global (attention mixes everything), but a direct local path lets a CPU-sized run learn the
    # pose: without it the decoders stayed at the mean pose (~10 cm) for 1,000+ steps.
    segment_prior: bool = False
    # Initial log-variance of the posterior (None: the layer's default, ~0 = unit noise). A
    # small start (-6) keeps the reparameterisation noise from drowning mu early in training.
    logvar_init: float | None = None

    def __post_init__(self):
        checks = [
            (self.num_tokens >= 1, "num_tokens must be >= 1"),
            (self.downsample in (1, 2, 4), "downsample must be 1, 2 or 4"),
            (self.width % self.heads == 0, f"width {self.width} must be divisible by heads {self.heads}"),
            (self.layers >= 1, "layers must be >= 1"),
            (self.max_frames >= 1 and self.nfeats >= 1, "max_frames and nfeats must be positive"),
            (self.latent_scale > 0, "latent_scale must be > 0"),
            (self.conv_blocks >= 0, "conv_blocks must be >= 0"),
        ]
        for ok, msg in checks:
            if not ok:
                raise ValueError(f"VAEConfig: {msg}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "VAEConfig":
        return from_dict(cls, d, "VAEConfig")

    @property
    def max_tokens(self) -> int:
        return math.ceil(self.max_frames / self.downsample)


# Sizes per preset; the level only changes num_tokens. `small` is sized for 2 CPU cores
# (see configs/README.md for the step-time measurements behind it).
VAE_PRESETS = {
    "tiny": dict(latent_dim=16, width=32, layers=3, heads=2, ff=64, dropout=0.0, downsample=4),
    # 4.1 M params: at equal steps as good as width 256 / ff 512 (7.0 M) and ~2x faster per step
    "small": dict(latent_dim=256, width=192, layers=5, heads=4, ff=384, dropout=0.1, downsample=4),
    "paper": dict(latent_dim=256, width=256, layers=9, heads=4, ff=1024, dropout=0.1, downsample=1),
}


def vae_preset(name: str, level: str = "motion", **overrides) -> VAEConfig:
    if name not in VAE_PRESETS:
        raise ValueError(f"unknown VAE preset {name!r}; choose one of {sorted(VAE_PRESETS)}")
    if level not in LEVEL_TOKENS:
        raise ValueError(f"unknown level {level!r}; choose one of {sorted(LEVEL_TOKENS)}")
    return VAEConfig(**{**VAE_PRESETS[name], "num_tokens": LEVEL_TOKENS[level], **overrides})


def lengths_from_mask(mask: torch.Tensor) -> torch.Tensor:
    """(B, T) prefix mask -> (B,) lengths; rejects masks with holes."""
    if mask.dim() != 2 or mask.dtype != torch.bool:
        raise ValueError(f"mask must be a (B, T) bool tensor (True = real frame), got {tuple(mask.shape)} {mask.dtype}")
    lengths = mask.sum(1)
    prefix = torch.arange(mask.shape[1], device=mask.device)[None] < lengths[:, None]
    if not torch.equal(prefix, mask):
        raise ValueError("mask must be True for frames 0..length-1 and False after (padding at the end only)")
    return lengths


class SkipTransformer(nn.Module):
    """Pre-norm transformer encoder with long skips from the first half of the blocks to the
    mirrored second half (GraphMotion's layout): 9 blocks = 4 in, 1 middle, 4 out."""

    def __init__(self, width: int, layers: int, heads: int, ff: int, dropout: float):
        super().__init__()
        def block():
            return nn.TransformerEncoderLayer(width, heads, ff, dropout, activation="gelu",
                                              batch_first=True, norm_first=True)
        n_half = layers // 2
        self.down = nn.ModuleList(block() for _ in range(n_half))
        self.middle = block() if layers % 2 else None
        self.up = nn.ModuleList(block() for _ in range(n_half))
        self.merge = nn.ModuleList(nn.Linear(2 * width, width) for _ in range(n_half))
        self.norm = nn.LayerNorm(width)

    def forward(self, x: torch.Tensor, pad: torch.Tensor) -> torch.Tensor:
        """x (B, N, W); pad (B, N) bool, True = ignore this key."""
        skips = []
        for blk in self.down:
            x = blk(x, src_key_padding_mask=pad)
            skips.append(x)
        if self.middle is not None:
            x = self.middle(x, src_key_padding_mask=pad)
        for blk, merge in zip(self.up, self.merge):
            x = blk(merge(torch.cat([x, skips.pop()], dim=-1)), src_key_padding_mask=pad)
        return self.norm(x)


class ResConvBlock(nn.Module):
    """x + conv(gelu(conv(gelu(x)))), kernel 3, padded frames zeroed before each convolution."""

    def __init__(self, width: int):
        super().__init__()
        self.c1 = nn.Conv1d(width, width, 3, padding=1)
        self.c2 = nn.Conv1d(width, width, 3, padding=1)

    def forward(self, x: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
        """x (B, W, T), m (B, 1, T) float mask."""
        h = self.c1(F.gelu(x) * m)
        return x + self.c2(F.gelu(h) * m) * m


def segment_weights(tok_len: torch.Tensor, n_tok: int, Q: int) -> torch.Tensor:
    """(B, Q, n_tok) averaging weights of each sample's valid tokens over Q equal segments."""
    t = torch.arange(n_tok, device=tok_len.device)[None].float()
    L = tok_len[:, None].float().clamp_min(1)
    seg = torch.floor(t * Q / L).clamp(max=Q - 1)                 # (B, n_tok)
    valid = t < L
    w = (seg[:, None, :] == torch.arange(Q, device=tok_len.device)[None, :, None].float()) & valid[:, None, :]
    w = w.float()
    return w / w.sum(-1, keepdim=True).clamp_min(1.0)


def interpolation_weights(tok_len: torch.Tensor, n_tok: int, Q: int) -> torch.Tensor:
    """(B, n_tok, Q) linear interpolation weights of Q tokens at each frame token's relative time."""
    t = torch.arange(n_tok, device=tok_len.device)[None].float()
    L = tok_len[:, None].float().clamp_min(1)
    u = ((t + 0.5) / L * Q - 0.5).clamp(0, Q - 1)                 # (B, n_tok) in token units
    lo = torch.floor(u).long()
    hi = (lo + 1).clamp(max=Q - 1)
    frac = (u - lo.float())[..., None]
    eye = torch.eye(Q, device=tok_len.device)
    return eye[lo] * (1 - frac) + eye[hi] * frac


class MotionVAE(nn.Module):
    def __init__(self, cfg: VAEConfig):
        super().__init__()
        self.cfg = cfg
        c, s, w = cfg, cfg.downsample, cfg.width
        # Optional full-rate residual conv stacks: one strided conv and one transposed conv alone
        # leave the per-frame pose detail to a single linear map (root-relative error stalled at ~10 cm).
        self.enc_pre = nn.Conv1d(c.nfeats, w, kernel_size=3, padding=1) if c.conv_blocks else None
        self.enc_blocks = nn.ModuleList(ResConvBlock(w) for _ in range(c.conv_blocks))
        self.dec_blocks = nn.ModuleList(ResConvBlock(w) for _ in range(c.conv_blocks))
        c_in = w if c.conv_blocks else c.nfeats
        # Encoder. Kernel 2s (s > 1) lets neighbouring windows overlap; padding s//2 keeps T' = ceil(T/s).
        if s == 1:
            self.enc_in = nn.Conv1d(c_in, w, kernel_size=3, padding=1)
        else:
            self.enc_in = nn.Conv1d(c_in, w, kernel_size=2 * s, stride=s, padding=s // 2)
        self.dist_queries = nn.Parameter(torch.randn(2 * c.num_tokens, w) * 0.02)
        self.enc_pos = nn.Parameter(torch.randn(c.max_tokens, w) * 0.02)
        self.encoder = SkipTransformer(w, c.layers, c.heads, c.ff, c.dropout)
        self.to_mu = nn.Linear(w, c.latent_dim)
        self.to_logvar = nn.Linear(w, c.latent_dim)
        if c.logvar_init is not None:
            with torch.no_grad():
                self.to_logvar.weight.mul_(0.01)
                self.to_logvar.bias.fill_(c.logvar_init)
        # Decoder.
        self.from_latent = nn.Linear(c.latent_dim, w)
        self.latent_pos = nn.Parameter(torch.randn(c.num_tokens, w) * 0.02)
        self.dec_queries = nn.Parameter(torch.randn(c.max_tokens, w) * 0.02)
        self.decoder = SkipTransformer(w, c.layers, c.heads, c.ff, c.dropout)
        self.up = nn.ConvTranspose1d(w, w, kernel_size=s, stride=s) if s > 1 else None
        self.head = nn.Conv1d(w, c.nfeats, kernel_size=3, padding=1)

    # ----------------------------------------------------------------- helpers
    ENCODER_PARTS = ("enc_pre", "enc_blocks", "enc_in", "dist_queries", "enc_pos", "encoder", "to_mu", "to_logvar")

    def encoder_parameters(self):
        """The parameters that map features to the posterior (mu, logvar): they define the latent space."""
        for name, p in self.named_parameters():
            if name.split(".", 1)[0] in self.ENCODER_PARTS:
                yield p

    def _check_length(self, T: int) -> None:
        if T > self.cfg.max_frames:
            raise ValueError(f"sequence of {T} frames exceeds max_frames={self.cfg.max_frames}; "
                             "crop the motion or use a model trained with a larger max_frames")
        if T < 1:
            raise ValueError("sequence must have at least one frame")

    def _token_mask(self, lengths: torch.Tensor, T: int) -> torch.Tensor:
        s = self.cfg.downsample
        n_tok = math.ceil(T / s)
        tok_len = torch.div(lengths + s - 1, s, rounding_mode="floor")
        return torch.arange(n_tok, device=lengths.device)[None] < tok_len[:, None]

    # ----------------------------------------------------------------- API
    def encode(self, features: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """features (B, T, nfeats) normalised, mask (B, T) -> mu, logvar (B, Q, D')."""
        if features.dim() != 3 or features.shape[-1] != self.cfg.nfeats:
            raise ValueError(f"features must be (B, T, {self.cfg.nfeats}), got {tuple(features.shape)}")
        B, T, _ = features.shape
        self._check_length(T)
        if mask.shape != (B, T):
            raise ValueError(f"mask shape {tuple(mask.shape)} does not match features (B, T) = {(B, T)}")
        lengths = lengths_from_mask(mask)
        if (lengths == 0).any():
            raise ValueError("every sequence needs at least one valid frame")
        s = self.cfg.downsample
        x = features * mask[..., None].to(features.dtype)
        pad_T = math.ceil(T / s) * s
        x = F.pad(x.transpose(1, 2), (0, pad_T - T))           # (B, nfeats, pad_T)
        if self.enc_pre is not None:
            m = F.pad(mask[:, None, :].to(x.dtype), (0, pad_T - T))
            x = self.enc_pre(x) * m
            for blk in self.enc_blocks:
                x = blk(x, m)
        h = self.enc_in(x)[..., : pad_T // s].transpose(1, 2)  # (B, T', W)
        tok_mask = self._token_mask(lengths, T)
        h = h + self.enc_pos[: h.shape[1]]
        q = self.dist_queries.expand(B, -1, -1)
        if self.cfg.segment_prior:
            Q = self.cfg.num_tokens
            tok_len = tok_mask.sum(1)
            seg = segment_weights(tok_len, h.shape[1], Q) @ h            # (B, Q, W)
            q = q + torch.cat([seg, seg], dim=1)
        seq = torch.cat([q, h], dim=1)
        pad = torch.cat([torch.zeros(B, q.shape[1], dtype=torch.bool, device=mask.device), ~tok_mask], dim=1)
        out = self.encoder(seq, pad)
        Q = self.cfg.num_tokens
        return self.to_mu(out[:, :Q]), self.to_logvar(out[:, Q: 2 * Q])

    def encode_latent(self, features: torch.Tensor, mask: torch.Tensor, sample: bool = False,
                      generator: torch.Generator | None = None) -> torch.Tensor:
        """z (B, Q, D'): the posterior mean, or a reparameterised sample when ``sample``."""
        mu, logvar = self.encode(features, mask)
        if not sample:
            return mu
        eps = torch.randn(mu.shape, generator=generator, device=mu.device, dtype=mu.dtype)
        return mu + eps * torch.exp(0.5 * logvar)

    def decode(self, z: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """z (B, Q, D'), mask (B, T) -> features (B, T, nfeats), normalised, zero on padding."""
        c = self.cfg
        if z.dim() != 3 or z.shape[1:] != (c.num_tokens, c.latent_dim):
            raise ValueError(f"z must be (B, {c.num_tokens}, {c.latent_dim}), got {tuple(z.shape)}")
        B, T = mask.shape
        if B != z.shape[0]:
            raise ValueError(f"z has batch {z.shape[0]} but mask has batch {B}")
        self._check_length(T)
        lengths = lengths_from_mask(mask)
        tok_mask = self._token_mask(lengths, T)
        n_tok = tok_mask.shape[1]
        lat = self.from_latent(z) + self.latent_pos
        queries = self.dec_queries[:n_tok].expand(B, -1, -1)
        if c.segment_prior:
            queries = queries + interpolation_weights(tok_mask.sum(1), n_tok, c.num_tokens) @ lat
        seq = torch.cat([lat, queries], dim=1)
        pad = torch.cat([torch.zeros(B, c.num_tokens, dtype=torch.bool, device=mask.device), ~tok_mask], dim=1)
        h = self.decoder(seq, pad)[:, c.num_tokens:]
        h = (h * tok_mask[..., None].to(h.dtype)).transpose(1, 2)   # (B, W, T')
        if self.up is not None:
            h = F.gelu(self.up(h))[..., :T]
        m = mask[:, None, :].to(h.dtype)
        h = h * m
        for blk in self.dec_blocks:
            h = blk(h, m)
        out = self.head(h).transpose(1, 2)
        return out * mask[..., None].to(out.dtype)

    @torch.no_grad()
    def renormalize(self, old: tuple, new: tuple) -> None:
        """Make the VAE read and write features normalised with `new` (mean, std) instead of `old`,
        by folding the change into the first encoder layer and the decoder's head: x_old =
        x_new * new_std / old_std + (new_mean - old_mean) / old_std. The decoder is exact; the
        encoder is exact wherever its input window holds valid frames only (the first and last
        window also see zero padding, where the folded offset does not apply). For joining VAEs
        fine-tuned with different Mean/Std into one model."""
        om, os_ = (torch.as_tensor(np.asarray(a, dtype=np.float64)) for a in old)
        nm, ns = (torch.as_tensor(np.asarray(a, dtype=np.float64)) for a in new)
        scale_in, shift_in = ns / os_, (nm - om) / os_          # x_old = x_new * scale_in + shift_in
        first = self.enc_pre if self.enc_pre is not None else self.enc_in
        w = first.weight.double()                                # (out, nfeats, k)
        first.bias.copy_((first.bias.double() + (w * shift_in[None, :, None]).sum((1, 2))).float())
        first.weight.copy_((w * scale_in[None, :, None]).float())
        # decoder: y_old = head(h); y_new = (y_old - shift_in) / scale_in
        hw, hb = self.head.weight.double(), self.head.bias.double()
        self.head.weight.copy_((hw / scale_in[:, None, None]).float())
        self.head.bias.copy_(((hb - shift_in) / scale_in).float())

    def forward(self, features: torch.Tensor, mask: torch.Tensor, sample: bool = True):
        """Reconstruction for training: returns (recon, mu, logvar)."""
        mu, logvar = self.encode(features, mask)
        z = mu + torch.randn_like(mu) * torch.exp(0.5 * logvar) if sample else mu
        return self.decode(z, mask), mu, logvar


def kl_divergence(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """KL(N(mu, sigma^2) || N(0, 1)), mean over all latent elements."""
    return 0.5 * torch.mean(mu.pow(2) + logvar.exp() - 1.0 - logvar)


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())
