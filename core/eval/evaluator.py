"""The evaluator: a text-motion feature space (TMR / T2M style) the metrics are computed in.

Motion side: normalised 263-d HumanML3D features -> strided convolution (temporal down-sampling,
for speed on CPU) -> small transformer with a [CLS] token and a padding mask -> unit vector.
Text side: frozen sentence embeddings (`core.text.TextEncoder(...).encode_sentences`) -> MLP
head -> unit vector. Trained contrastively (`core.eval.train_evaluator`). Distances between the
unit vectors are what R-Precision, FID, MM-Dist, Diversity and MModality measure.
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

N_FEATS = 263
WEIGHTS_FILE = "evaluator.safetensors"
CONFIG_FILE = "config.json"


@dataclass
class EvaluatorConfig:
    n_feats: int = N_FEATS
    text_encoder: str = "minilm"  # name given to core.text.TextEncoder
    text_dim: int = 384           # width of its sentence embeddings
    width: int = 128
    layers: int = 2
    heads: int = 4
    ff: int = 256
    dropout: float = 0.1
    downsample: int = 4           # frames per motion token
    max_frames: int = 196
    latent_dim: int = 128
    temperature: float = 0.1      # InfoNCE temperature

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2)

    @classmethod
    def from_json(cls, text: str) -> "EvaluatorConfig":
        data = json.loads(text)
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown evaluator config keys {sorted(unknown)}; known: {sorted(known)}")
        return cls(**data)


class MotionEncoder(nn.Module):
    def __init__(self, cfg: EvaluatorConfig):
        super().__init__()
        self.cfg = cfg
        self.patch = nn.Conv1d(cfg.n_feats, cfg.width, kernel_size=cfg.downsample, stride=cfg.downsample)
        n_tokens = math.ceil(cfg.max_frames / cfg.downsample) + 1
        self.pos = nn.Parameter(torch.zeros(1, n_tokens, cfg.width))
        self.cls = nn.Parameter(torch.zeros(1, 1, cfg.width))
        nn.init.normal_(self.pos, std=0.02)
        nn.init.normal_(self.cls, std=0.02)
        layer = nn.TransformerEncoderLayer(cfg.width, cfg.heads, cfg.ff, cfg.dropout, activation="gelu",
                                           batch_first=True, norm_first=True)
        self.encoder = nn.TransformerEncoder(layer, cfg.layers, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(cfg.width)
        self.out = nn.Linear(cfg.width, cfg.latent_dim)

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """x (B, T, 263) normalised features, mask (B, T) True on real frames -> (B, latent) unit."""
        d = self.cfg.downsample
        x = x[:, : self.cfg.max_frames] * mask[:, : self.cfg.max_frames, None]
        mask = mask[:, : self.cfg.max_frames]
        pad = (-x.shape[1]) % d
        if pad:
            x = F.pad(x, (0, 0, 0, pad))
            mask = F.pad(mask, (0, pad))
        tok = self.patch(x.transpose(1, 2)).transpose(1, 2)           # (B, T/d, width)
        tok_mask = mask.view(mask.shape[0], -1, d).any(-1)            # a token is real if any frame is
        b = tok.shape[0]
        h = torch.cat([self.cls.expand(b, -1, -1), tok], 1) + self.pos[:, : tok.shape[1] + 1]
        keep = torch.cat([torch.ones(b, 1, dtype=torch.bool, device=h.device), tok_mask], 1)
        h = self.encoder(h, src_key_padding_mask=~keep)
        return F.normalize(self.out(self.norm(h[:, 0])), dim=-1)


class TextHead(nn.Module):
    def __init__(self, cfg: EvaluatorConfig):
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(cfg.text_dim, 2 * cfg.width), nn.GELU(), nn.Dropout(cfg.dropout),
            nn.Linear(2 * cfg.width, cfg.latent_dim),
        )

    def forward(self, emb: torch.Tensor) -> torch.Tensor:
        return F.normalize(self.net(emb), dim=-1)


class Evaluator(nn.Module):
    """Both encoders plus the feature statistics, so raw (un-normalised) features go straight in."""

    def __init__(self, cfg: EvaluatorConfig | None = None, mean=None, std=None):
        super().__init__()
        self.cfg = cfg or EvaluatorConfig()
        self.motion = MotionEncoder(self.cfg)
        self.text = TextHead(self.cfg)
        mean = torch.zeros(self.cfg.n_feats) if mean is None else torch.as_tensor(np.asarray(mean), dtype=torch.float32)
        std = torch.ones(self.cfg.n_feats) if std is None else torch.as_tensor(np.asarray(std), dtype=torch.float32)
        if mean.shape != (self.cfg.n_feats,) or std.shape != (self.cfg.n_feats,):
            raise ValueError(f"mean/std must be ({self.cfg.n_feats},), got {tuple(mean.shape)}/{tuple(std.shape)}")
        self.register_buffer("mean", mean)
        self.register_buffer("std", std.clamp_min(1e-5))
        self._sentence_encoder = None

    # --------------------------------------------------------------- torch API (training)
    def encode_motion_normalized(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        return self.motion(x, mask)

    def encode_text_embeddings(self, emb: torch.Tensor) -> torch.Tensor:
        return self.text(emb)

    # --------------------------------------------------------------- numpy API (metrics)
    @torch.no_grad()
    def encode_motions(self, motions, batch_size: int = 64) -> np.ndarray:
        """List of raw (T, 263) feature arrays (any lengths) -> (N, latent) float64 embeddings.
        Clips longer than `max_frames` are cut to their first `max_frames` frames."""
        if len(motions) == 0:
            raise ValueError("no motions to encode")
        arrs = []
        for i, m in enumerate(motions):
            a = np.asarray(m, dtype=np.float32)
            if a.ndim != 2 or a.shape[1] != self.cfg.n_feats or a.shape[0] < 1:
                raise ValueError(f"motion {i}: expected raw features (T, {self.cfg.n_feats}), got {a.shape}")
            arrs.append(a[: self.cfg.max_frames])
        was_training = self.training
        self.eval()
        out = np.zeros((len(arrs), self.cfg.latent_dim))
        order = np.argsort([len(a) for a in arrs], kind="stable")  # similar lengths batch together
        for s in range(0, len(order), batch_size):
            idx = order[s:s + batch_size]
            t = max(len(arrs[i]) for i in idx)
            x = torch.zeros(len(idx), t, self.cfg.n_feats)
            mask = torch.zeros(len(idx), t, dtype=torch.bool)
            for r, i in enumerate(idx):
                x[r, : len(arrs[i])] = torch.from_numpy(arrs[i])
                mask[r, : len(arrs[i])] = True
            x = (x - self.mean) / self.std
            out[idx] = self.motion(x, mask).double().numpy()
        self.train(was_training)
        return out

    @torch.no_grad()
    def encode_texts(self, texts) -> np.ndarray:
        """Captions -> (N, latent) float64 embeddings (frozen sentence encoder + the trained head)."""
        texts = list(texts)
        if not texts or not all(isinstance(t, str) and t.strip() for t in texts):
            raise ValueError("encode_texts wants a non-empty list of non-empty strings")
        was_training = self.training
        self.eval()
        emb = self.sentence_encoder().encode_sentences(texts).float()
        out = self.text(emb).double().numpy()
        self.train(was_training)
        return out

    def use_sentence_encoder(self, encoder) -> None:
        """Share an already loaded `core.text.TextEncoder` (e.g. the pipeline's) instead of loading one."""
        if getattr(encoder, "name", self.cfg.text_encoder) != self.cfg.text_encoder or encoder.dim != self.cfg.text_dim:
            raise ValueError(f"the evaluator needs text encoder {self.cfg.text_encoder!r} ({self.cfg.text_dim}-d), "
                             f"got {getattr(encoder, 'name', '?')!r} ({encoder.dim}-d)")
        self._sentence_encoder = encoder

    def sentence_encoder(self):
        if self._sentence_encoder is None:
            from core.text import TextEncoder

            self._sentence_encoder = TextEncoder(self.cfg.text_encoder)
            if self._sentence_encoder.dim != self.cfg.text_dim:
                raise ValueError(f"text encoder {self.cfg.text_encoder!r} gives {self._sentence_encoder.dim}-d "
                                 f"embeddings, the evaluator was built for {self.cfg.text_dim}")
        return self._sentence_encoder

    # --------------------------------------------------------------- files
    def save(self, folder, manifest: dict | None = None) -> Path:
        from safetensors.torch import save_file

        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        (folder / CONFIG_FILE).write_text(self.cfg.to_json() + "\n")
        state = {k: v.detach().contiguous().clone() for k, v in self.state_dict().items()}
        save_file(state, str(folder / WEIGHTS_FILE))
        if manifest is not None:
            (folder / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
        return folder

    @classmethod
    def from_pretrained(cls, folder) -> "Evaluator":
        from safetensors.torch import load_file

        folder = Path(folder)
        cfg_path, w_path = folder / CONFIG_FILE, folder / WEIGHTS_FILE
        if not cfg_path.is_file() or not w_path.is_file():
            raise FileNotFoundError(
                f"no evaluator in {folder}: expected {CONFIG_FILE} and {WEIGHTS_FILE}; train one with "
                f"`python -m core.eval.train_evaluator --data DIR --out {folder}`")
        cfg = EvaluatorConfig.from_json(cfg_path.read_text())
        model = cls(cfg)
        state = load_file(str(w_path))
        model.load_state_dict({k: v.float() for k, v in state.items()})
        model.eval()
        return model


def info_nce(motion_z: torch.Tensor, text_z: torch.Tensor, temperature: float,
             negatives_mask: torch.Tensor | None = None) -> torch.Tensor:
    """Symmetric InfoNCE over a batch of unit vectors; pair i is (motion i, text i).
    `negatives_mask` (B, B) True where j must not count as a negative for i (near-duplicate
    captions): those logits are removed, the positive on the diagonal is always kept."""
    logits = motion_z @ text_z.T / temperature
    if negatives_mask is not None:
        drop = negatives_mask & ~torch.eye(len(logits), dtype=torch.bool, device=logits.device)
        logits = logits.masked_fill(drop, float("-inf"))
    target = torch.arange(len(logits), device=logits.device)
    return 0.5 * (F.cross_entropy(logits, target) + F.cross_entropy(logits.T, target))


def duplicate_mask(text_emb: torch.Tensor, threshold: float, labels=None) -> torch.Tensor:
    """(B, B) True where captions i and j are near duplicates: cosine of their sentence
    embeddings >= threshold, or the same label (e.g. the clip's content/style class; None = no
    label, never equal) when given."""
    e = F.normalize(text_emb.float(), dim=-1)
    dup = (e @ e.T) >= threshold
    if labels is not None:
        lab = list(labels)
        same = torch.tensor([[a is not None and a == b for b in lab] for a in lab], dtype=torch.bool)
        dup |= same.to(dup.device)
    return dup
