"""Training of one motion VAE level: `python -m core.train vae --level motion ...`.

Determinism / resume: the epoch order comes from DistributedSampler(seed, epoch) and each batch's
crop length and offsets from a generator seeded with (seed, epoch, batch); dropout and the
reparameterisation draw from torch's global RNG, which the checkpoint stores. Resuming therefore
replays exactly the run that was interrupted, whichever step the checkpoint was taken at.
"""
from __future__ import annotations

import json
import logging
import math
import os
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import torch
import torch.distributed as dist
import torch.nn.functional as F
from torch.utils.data import DistributedSampler

from core.dataclass_dict import from_dict
from core.models.vae import (LEVEL_TOKENS, VAE_PRESETS, MotionVAE, VAEConfig, count_parameters, kl_divergence,
                             lengths_from_mask)
from core.motion.features import CONTACT
from core.motion.skeleton import FEET, WRISTS
# The loaders live with the model folder's format (eval reads trained VAEs without training code);
# kept importable from here, where the trainers and older scripts look for them.
from core.models.io import NORMALIZATION, load_normalization, load_trained_vae  # noqa: F401
from core.train.common import (add_run_arguments, atomic_write_json, check_run_arguments, read_normalization,
                               save_weights, seed_everything, write_manifest)
from core.train.loop import EarlyStop, RunLog, TrainLoop, dist_info, resume_checkpoint, save_on_rank0
from core.train.sampling import action_factors, boosted_weights, check_boosts, rank_batches, weighted_order

_log = logging.getLogger(__name__)

ROOT_CHANNELS = slice(0, 4)      # root angular vel, XZ linear vel, height: integrated -> drift
RIC_CHANNELS = slice(4, 67)      # 21 x 3 root-invariant joint positions


@dataclass
class VAETrainConfig:
    batch_size: int = 64           # per process
    crop_min: int = 40             # each batch gets one crop length drawn in [crop_min, crop_max]
    crop_max: int = 196
    lr: float = 2e-4
    warmup_steps: int = 100
    lr_schedule: str = "constant"  # "constant" | "cosine" (to lr_min over schedule_steps, then flat)
    schedule_steps: int = 0        # length of the cosine; 0 = the run's --max-steps
    lr_min: float = 1e-5
    patience: int = 0              # stop after this many epochs without a better val global error (0 = off)
    weight_decay: float = 0.0
    epochs: int = 20
    kl_weight: float = 1e-4
    root_weight: float = 4.0       # SmoothL1 weight of feature channels 0:4 relative to the others
    joint_weight: float = 1.0      # L1 on recovered joints, metres (local pose + global trajectory)
    # squared error on the local pose, metres: an L1 loss lets a rare far reach go (a kick's ankle
    # 9 std above its mean came back at the knee, whatever the boost); a square weighs it by its size
    joint_mse_weight: float = 0.0
    vel_weight: float = 0.0        # L1 on per-frame global joint displacement, metres
    foot_weight: float = 0.0       # L1 on the feet's floor-plane displacement where the data has them planted
    hand_weight: float = 0.0       # L1 on the wrists' per-frame displacement relative to the root (a wave's swing)
    swing_weight: float = 0.0      # L1 on the wrists' short-time spectrum magnitudes relative to the root (phase-free)
    # {content class: factor}: clips of that class drawn factor times as often (with replacement);
    # a "class/style" key multiplies in for that style's clips; empty = every clip once an epoch.
    # Needs clips that know their names (DatasetClips).
    boost: dict = field(default_factory=dict)
    # {action family: factor} (core.data.action_families, e.g. {"kick": 6}): items whose descriptions
    # name the family drawn that much more often, on top of `boost`. The CMU kicks, punches and throws
    # are ~1 % of the joined set, and a VAE_s drawing every item alike gave none of them back.
    boost_actions: dict = field(default_factory=dict)
    grad_clip: float = 1.0
    seed: int = 0
    checkpoint_minutes: float = 3.0
    log_every: int = 50            # progress line every N steps (0 = epoch lines only)
    export_minutes: float = 2.0    # final/ is refreshed at an epoch end at most this often (and at the end)
    val_clips: int = 128           # first N val clips, first max_frames frames each
    latent_scale_clips: int = 1024  # train clips used for std(mu) at export
    threads: int = 0               # 0 = leave torch's default

    @classmethod
    def from_dict(cls, d: dict) -> "VAETrainConfig":
        cfg = from_dict(cls, d, "train config")
        if cfg.lr_schedule not in ("constant", "cosine"):
            raise ValueError(f"train config: lr_schedule must be 'constant' or 'cosine', got {cfg.lr_schedule!r}")
        if not 1 <= cfg.crop_min <= cfg.crop_max:
            raise ValueError(f"train config: need 1 <= crop_min ({cfg.crop_min}) <= crop_max ({cfg.crop_max})")
        check_boosts(cfg.boost, cfg.boost_actions, "train config")
        return cfg


def load_recipe(path: str | os.PathLike, level: str) -> tuple[VAEConfig, VAETrainConfig]:
    """Read a `configs/vae_*.json` recipe: {"preset", "model": {...}, "levels": {level: {...}}, "train": {...}}."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"config file not found: {path} (see configs/README.md)")
    if level not in LEVEL_TOKENS:
        raise ValueError(f"unknown level {level!r}; choose one of {sorted(LEVEL_TOKENS)}")
    raw = json.loads(path.read_text())
    unknown = sorted(set(raw) - {"preset", "model", "levels", "train", "comment"})
    if unknown:
        raise ValueError(f"{path}: unknown top-level key(s) {unknown}")
    preset = raw.get("preset", "small")
    if preset not in VAE_PRESETS:
        raise ValueError(f"{path}: unknown preset {preset!r}; choose one of {sorted(VAE_PRESETS)}")
    model = {**VAE_PRESETS[preset], "num_tokens": LEVEL_TOKENS[level], **raw.get("model", {}),
             **raw.get("levels", {}).get(level, {})}
    return VAEConfig.from_dict(model), VAETrainConfig.from_dict(raw.get("train", {}))


# --------------------------------------------------------------------------- data

class DatasetClips:
    """Normalised (T, 263) feature arrays of a `core.data.MotionTextDataset` split, read lazily."""

    def __init__(self, root: str | os.PathLike, split: str, max_frames: int = 100_000, norm=None):
        """`norm` (mean, std) replaces the folder's Mean/Std (a resumed stage keeps its own)."""
        from core.data import MotionTextDataset  # imported here: core.data is optional for tests
        self.ds = MotionTextDataset(root, split, max_frames=max_frames, normalize=True, norm=norm)
        self.root = Path(root)

    def __len__(self) -> int:
        return len(self.ds)

    @property
    def names(self) -> list[str]:
        """Item names in index order (a timed caption's item is "NAME@start-end")."""
        return [it["name"] for it in self.ds.items]

    def families(self) -> list[list[str]]:
        """Per item, the action families at least half of its clip's descriptions name."""
        from core.data.action_families import item_families
        return item_families(self.root, self.names)

    def __getitem__(self, i: int) -> np.ndarray:
        item = self.ds[i]
        return np.asarray(item["features"], dtype=np.float32)[: int(item["length"])]


def make_batch(clips: Sequence[np.ndarray], crop: int | None, rng: np.random.Generator | None):
    """Crop every clip to at most `crop` frames (random offset when `rng`, else the start),
    pad to the longest, return features (B, T, F) float32 tensor and mask (B, T) bool."""
    out = []
    for c in clips:
        L = len(c)
        n = L if crop is None else min(L, crop)
        start = int(rng.integers(0, L - n + 1)) if rng is not None else 0
        out.append(c[start: start + n])
    T = max(len(c) for c in out)
    feats = np.zeros((len(out), T, out[0].shape[-1]), dtype=np.float32)
    mask = np.zeros((len(out), T), dtype=bool)
    for i, c in enumerate(out):
        feats[i, : len(c)] = c
        mask[i, : len(c)] = True
    return torch.from_numpy(feats), torch.from_numpy(mask)


# --------------------------------------------------------------------------- loss / metrics

SWING_FFT, SWING_HOP, SWING_LOW_BIN = 32, 8, 2   # 1.6 s windows at 20 fps; bins from 1.25 Hz up


def wrist_swing_loss(pred_local: torch.Tensor, target_local: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """L1 between the short-time spectrum magnitudes of the wrists' root-relative paths, from
    1.25 Hz up, over windows inside the clip. A small fast flick (the dataset-2 "feminine" waves:
    ~2 cm at 2.5-3 Hz) whose phase the latent does not pin down is averaged away by a per-frame loss;
    a magnitude loss asks for a swing of that size and rate whatever its phase, and for none where
    the data holds the hand still. Zero for clips shorter than one window."""
    B, T = mask.shape
    if T < SWING_FFT:
        return pred_local.new_zeros(())
    w = list(WRISTS)
    win = torch.hann_window(SWING_FFT, dtype=pred_local.dtype, device=pred_local.device)
    m = mask[:, :, None, None].to(pred_local.dtype)

    def mag(j):
        x = (j[:, :, w] - j[:, :, :1]) * m                    # (B, T, 2, 3), zero past the clip
        x = x.permute(0, 2, 3, 1).reshape(-1, T)
        s = torch.stft(x, SWING_FFT, SWING_HOP, window=win, center=False, return_complex=True)
        s = s[:, SWING_LOW_BIN:]
        return torch.sqrt(s.real ** 2 + s.imag ** 2 + 1e-10)  # (B*6, bins, frames); finite gradient at 0

    p, t = mag(pred_local), mag(target_local)
    n_win = p.shape[-1]
    ends = torch.arange(n_win, device=mask.device) * SWING_HOP + SWING_FFT   # a window's end (exclusive)
    inside = (ends[None] <= lengths_from_mask(mask)[:, None]).to(p.dtype)        # (B, frames)
    inside = inside.repeat_interleave(len(w) * 3, dim=0)[:, None, :]
    return ((p - t).abs() * inside).sum() / (inside.sum().clamp_min(1.0) * p.shape[1])


class VAELoss:
    """SmoothL1 on normalised features (root channels weighted up) + joint losses on recovered
    positions (local pose and global trajectory, so integrated root drift is penalised) + KL."""

    def __init__(self, cfg: VAETrainConfig, mean: np.ndarray, std: np.ndarray, nfeats: int = 263):
        self.cfg = cfg
        self.mean = torch.as_tensor(mean, dtype=torch.float32)
        self.std = torch.as_tensor(std, dtype=torch.float32)
        w = torch.ones(nfeats)
        w[ROOT_CHANNELS] = cfg.root_weight
        self.channel_w = w / w.mean()

    def to(self, device):
        self.mean, self.std, self.channel_w = (t.to(device) for t in (self.mean, self.std, self.channel_w))
        return self

    def joints(self, feats_norm: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(local, global) joint positions (B, T, 22, 3) in metres. Local: root at the XZ origin,
        facing +Z (root height + the root-invariant channels); global: integrated trajectory."""
        from core.motion.features import features_to_joints_torch
        raw = feats_norm * self.std + self.mean
        B, T, _ = raw.shape
        root = torch.zeros(B, T, 1, 3, device=raw.device, dtype=raw.dtype)
        root = root + F.pad(raw[..., 3:4], (1, 1))[..., None, :]     # (0, h, 0)
        local = torch.cat([root, raw[..., RIC_CHANNELS].reshape(B, T, 21, 3)], dim=2)
        return local, features_to_joints_torch(raw)

    def __call__(self, recon, target, mask, mu, logvar) -> tuple[torch.Tensor, dict]:
        m = mask[..., None].to(recon.dtype)
        n_valid = m.sum().clamp_min(1.0)
        feat = (F.smooth_l1_loss(recon, target, reduction="none") * self.channel_w * m).sum() / (n_valid * recon.shape[-1])
        root = (F.smooth_l1_loss(recon[..., ROOT_CHANNELS], target[..., ROOT_CHANNELS], reduction="none") * m).sum() / (n_valid * 4)
        kl = kl_divergence(mu, logvar)
        total = feat + self.cfg.kl_weight * kl
        terms = {"feat": feat, "root": root, "kl": kl}
        if self.cfg.joint_weight > 0 or self.cfg.vel_weight > 0 or self.cfg.joint_mse_weight > 0:
            pl, pg = self.joints(recon)
            with torch.no_grad():
                tl, tg = self.joints(target)
            mj = m[..., None]
            denom = n_valid * 22 * 3
            j_local = ((pl - tl).abs() * mj).sum() / denom
            j_global = ((pg - tg).abs() * mj).sum() / denom
            terms.update(j_local=j_local, j_global=j_global)
            total = total + self.cfg.joint_weight * (j_local + j_global)
            if self.cfg.joint_mse_weight > 0:
                j_mse = ((pl - tl).pow(2) * mj).sum() / denom
                terms["j_mse"] = j_mse
                total = total + self.cfg.joint_mse_weight * j_mse
            mv = (mask[:, 1:] & mask[:, :-1])[..., None, None].to(recon.dtype)
            if self.cfg.vel_weight > 0:
                dv = ((pg[:, 1:] - pg[:, :-1]) - (tg[:, 1:] - tg[:, :-1])).abs()
                vel = (dv * mv).sum() / (mv.sum().clamp_min(1.0) * 66)
                terms["vel"] = vel
                total = total + self.cfg.vel_weight * vel
            if self.cfg.foot_weight > 0:
                # A planted foot must not slide: its floor-plane step, where the data's contact
                # flag is on, matched to the data's (near zero). Damped legs under a correctly
                # moving root are what makes a decoded walk skate.
                feet = list(FEET)   # the contact channels' order
                raw_t = target * self.std + self.mean
                planted = (raw_t[:, :-1, CONTACT] > 0.5).to(recon.dtype)[..., None] * mv
                step_p = pg[:, 1:, feet][..., [0, 2]] - pg[:, :-1, feet][..., [0, 2]]
                step_t = tg[:, 1:, feet][..., [0, 2]] - tg[:, :-1, feet][..., [0, 2]]
                foot = ((step_p - step_t).abs() * planted).sum() / (planted.sum().clamp_min(1.0) * 2)
                terms["foot"] = foot
                total = total + self.cfg.foot_weight * foot
            if self.cfg.hand_weight > 0:
                # A wave is a fast side-to-side swing of the wrist over a still body; the smooth
                # decoder draws the mean pose of the arm. Matching each frame's step relative to the
                # root keeps the swing.
                w = list(WRISTS)
                dh = ((pl[:, 1:, w] - pl[:, :-1, w]) - (tl[:, 1:, w] - tl[:, :-1, w])).abs()
                hand = (dh * mv).sum() / (mv.sum().clamp_min(1.0) * len(w) * 3)
                terms["hand"] = hand
                total = total + self.cfg.hand_weight * hand
            if self.cfg.swing_weight > 0:
                swing = wrist_swing_loss(pl, tl, mask)
                terms["swing"] = swing
                total = total + self.cfg.swing_weight * swing
        terms["total"] = total
        return total, terms


@torch.no_grad()
def reconstruction_metrics(model: MotionVAE, loss: VAELoss, clips: Sequence[np.ndarray], batch_size: int = 32,
                           device="cpu") -> dict:
    """Posterior-mean reconstruction of whole clips (first max_frames frames): feature SmoothL1,
    mean per-joint position error in cm, root-relative (local) and global, and the global error
    on the last valid frame (drift)."""
    was_training = model.training
    model.eval()
    sums = {"feat": 0.0, "rel_cm": 0.0, "global_cm": 0.0, "end_global_cm": 0.0}
    n_frames = n_clips = 0
    for i in range(0, len(clips), batch_size):
        x, mask = make_batch([clips[j] for j in range(i, min(i + batch_size, len(clips)))], model.cfg.max_frames, None)
        x, mask = x.to(device), mask.to(device)
        recon = model.decode(model.encode_latent(x, mask), mask)
        m = mask[..., None].float()
        sums["feat"] += float((F.smooth_l1_loss(recon, x, reduction="none") * m).sum() / recon.shape[-1])
        pl, pg = loss.joints(recon)
        tl, tg = loss.joints(x)
        sums["rel_cm"] += float(((pl - tl).norm(dim=-1) * m).sum() / 22 * 100)
        err_g = (pg - tg).norm(dim=-1).mean(-1)                  # (B, T)
        sums["global_cm"] += float((err_g * mask).sum() * 100)
        last = mask.sum(1) - 1
        sums["end_global_cm"] += float(err_g[torch.arange(len(last)), last].sum() * 100)
        n_frames += int(mask.sum())
        n_clips += len(last)
    model.train(was_training)
    return {
        "feat": sums["feat"] / max(n_frames, 1),
        "rel_cm": sums["rel_cm"] / max(n_frames, 1),
        "global_cm": sums["global_cm"] / max(n_frames, 1),
        "end_global_cm": sums["end_global_cm"] / max(n_clips, 1),
        "clips": n_clips,
    }


@torch.no_grad()
def latent_std(model: MotionVAE, clips: Sequence[np.ndarray], batch_size: int = 32, device="cpu") -> float:
    """std of the posterior means over `clips` (all elements together): the VAE's latent_scale."""
    was_training = model.training
    model.eval()
    s = s2 = 0.0
    n = 0
    for i in range(0, len(clips), batch_size):
        x, mask = make_batch([clips[j] for j in range(i, min(i + batch_size, len(clips)))], model.cfg.max_frames, None)
        mu = model.encode_latent(x.to(device), mask.to(device)).double()
        s, s2, n = s + float(mu.sum()), s2 + float((mu * mu).sum()), n + mu.numel()
    model.train(was_training)
    mean = s / n
    return float(math.sqrt(max(s2 / n - mean * mean, 1e-12)))


# --------------------------------------------------------------------------- trainer

class VAETrainer:
    """One level's training run in `out_dir` (e.g. runs/default/vae_motion). The outer loop
    (limits, checkpoints, epoch records, early stop, export of final/) is core.train.loop.TrainLoop."""

    def __init__(self, model_cfg: VAEConfig, train_cfg: VAETrainConfig, train_clips: Sequence[np.ndarray],
                 val_clips: Sequence[np.ndarray], mean: np.ndarray, std: np.ndarray, out_dir: str | os.PathLike,
                 *, level: str = "motion", data_dir: str | os.PathLike | None = None, resume: bool = False,
                 device: str = "auto", log: Callable[[str], None] | None = None, command: list[str] | None = None):
        if len(train_clips) == 0:
            raise ValueError("no training clips: check the data folder's train.txt")
        self.rank, self.world, local_rank = dist_info()
        if self.world > 1 and not dist.is_initialized():
            dist.init_process_group(backend="nccl" if torch.cuda.is_available() else "gloo")
        if device == "auto":
            device = f"cuda:{local_rank}" if torch.cuda.is_available() else "cpu"
        self.device = torch.device(device)
        if self.device.type == "cuda":
            torch.cuda.set_device(self.device)
        self.mcfg, self.tcfg, self.level = model_cfg, train_cfg, level
        self.train_clips, self.val_clips = train_clips, val_clips
        self.mean, self.std = np.asarray(mean, np.float32), np.asarray(std, np.float32)
        self.out_dir, self.data_dir, self.command = Path(out_dir), data_dir, command
        self.log = RunLog(self.out_dir / "train.log", self.rank, log)
        if train_cfg.threads > 0:
            torch.set_num_threads(train_cfg.threads)

        seed_everything(train_cfg.seed)
        self.model = MotionVAE(model_cfg).to(self.device)
        self.ddp = (torch.nn.parallel.DistributedDataParallel(self.model, device_ids=[self.device] if self.device.type == "cuda" else None)
                    if self.world > 1 else self.model)
        self.opt = torch.optim.AdamW(self.model.parameters(), lr=train_cfg.lr, weight_decay=train_cfg.weight_decay)
        self.loss = VAELoss(train_cfg, self.mean, self.std, model_cfg.nfeats).to(self.device)
        self.sampler = DistributedSampler(range(len(train_clips)), num_replicas=self.world, rank=self.rank,
                                          shuffle=True, seed=train_cfg.seed, drop_last=False)
        self.weights = None
        if train_cfg.boost or train_cfg.boost_actions:
            names = getattr(train_clips, "names", None)
            if names is None:
                raise ValueError("train config: boost and boost_actions draw clips by content class or description, "
                                 "which needs named clips (core.train.vae.DatasetClips)")
            factors = None
            if train_cfg.boost_actions:
                factors = action_factors(train_clips.families(), train_cfg.boost_actions)
            self.weights = boosted_weights(names, train_cfg.boost, factors)
        self.state = {"epoch": 0, "batch": 0, "step": 0, "train_seconds": 0.0, "history": [],
                      "level": level, "model_config": model_cfg.to_dict(), "train_config": asdict(train_cfg)}
        # Early stop on the val feature loss: the global joint error swings with the
        # integrated root while the lr is high (13.6 -> 18.5 -> 17.8 cm while the pose kept improving).
        self.loop = TrainLoop(self, name=f"vae/{level}", early_stop=EarlyStop(
            train_cfg.patience, "feat", "best_val_feat", "val feature loss", count_key="bad_feat_epochs"))
        self.step_losses = self.loop.step_losses   # every step's loss terms (not checkpointed)
        if resume:
            self._resume()

    # ----------------------------------------------------------------- bookkeeping
    @property
    def ckpt_dir(self) -> Path:
        return self.out_dir / "checkpoint"

    def _resume(self) -> None:
        st = resume_checkpoint(self.ckpt_dir, model=self.model, optimizer=self.opt, map_location=self.device)
        if st.get("model_config") != self.mcfg.to_dict():
            raise ValueError(f"--resume: the checkpoint in {self.ckpt_dir} was made with model config "
                             f"{st.get('model_config')}, not {self.mcfg.to_dict()}; use the same --config")
        self.state.update({k: st[k] for k in ("epoch", "batch", "step", "train_seconds", "history", "epoch_sums",
                                              "schedule_steps", "best_val_feat", "bad_feat_epochs", "restart",
                                              "decoder_only", "init_from", "latent_scale") if k in st})
        if self.state.get("decoder_only"):
            self.freeze_encoder()

    def start_from(self, init: dict, keep_latent_scale: bool) -> None:
        """Step 0 from a trained VAE's weights (`read_init`); `keep_latent_scale`: export its scale
        instead of re-measuring it (the frozen encoder's latent space is the one downstream stages know)."""
        from core.models.weights import load_weights

        old, new = init.get("num_tokens", self.mcfg.num_tokens), self.mcfg.num_tokens
        load_weights(Path(init["folder"]) / "model.safetensors", self.model,
                     adapt=None if old == new else (lambda state: resize_tokens(state, old, new)))
        if old != new:
            self.log(f"[vae/{self.level}] {old} latent tokens resampled to {new}")
        self.state["init_from"] = str(init["folder"])
        if keep_latent_scale:
            self.state["latent_scale"] = init["latent_scale"]
        self.log(f"[vae/{self.level}] weights from {init['folder']}")

    def freeze_encoder(self) -> None:
        """Train the decoder only from here on: the encoder, hence the latent space (and the latent
        scale) that the diffusion stage was trained in, stays bit-identical, so a longer-trained
        decoder drops into a finished model. AdamW skips parameters without gradients."""
        for p in self.model.encoder_parameters():
            p.requires_grad_(False)
        if not self.state.get("decoder_only"):
            self.state["decoder_only"] = True
            self.log(f"[vae/{self.level}] decoder only from step {self.state['step']}: the encoder is frozen")

    def unfreeze_encoder(self) -> None:
        """The opposite of freeze_encoder, for a resumed decoder-only run (the latent space moves)."""
        for p in self.model.encoder_parameters():
            p.requires_grad_(True)
        if self.state.get("decoder_only"):
            self.state["decoder_only"] = False
            self.log(f"[vae/{self.level}] encoder trains again from step {self.state['step']}")

    def save(self) -> None:
        save_on_rank0(self.ckpt_dir, rank=self.rank, world=self.world, model=self.model, optimizer=self.opt,
                      state=self.state)

    def epoch_batches(self, epoch: int) -> list[list[int]]:
        B = self.tcfg.batch_size
        if self.weights is None:
            self.sampler.set_epoch(epoch)
            order = list(iter(self.sampler))
            return [order[i: i + B] for i in range(0, len(order), B)]
        # Boosted: an epoch is len(train) draws with replacement, the same on every rank, split by rank.
        return rank_batches(weighted_order(self.weights, self.tcfg.seed, epoch), B, self.rank, self.world)

    # ----------------------------------------------------------------- steps
    def train_step(self, idx: list[int], epoch: int, batch: int) -> dict:
        """One optimizer step (the loop has set this step's lr)."""
        rng = np.random.default_rng([self.tcfg.seed, epoch, batch, self.rank])
        crop = int(rng.integers(self.tcfg.crop_min, min(self.tcfg.crop_max, self.mcfg.max_frames) + 1))
        x, mask = make_batch([self.train_clips[i] for i in idx], crop, rng)
        x, mask = x.to(self.device), mask.to(self.device)
        recon, mu, logvar = self.ddp(x, mask)
        total, terms = self.loss(recon, x, mask, mu, logvar)
        self.opt.zero_grad(set_to_none=True)
        total.backward()
        if self.tcfg.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.tcfg.grad_clip)
        self.opt.step()
        return {k: float(v.detach()) for k, v in terms.items()}

    def validate(self) -> dict:
        return reconstruction_metrics(self.model, self.loss, self.val_clips, device=self.device) if self.val_clips else {}

    def train(self, epochs: int | None = None, max_minutes: float | None = None,
              max_steps: int | None = None, restart_lr: float | None = None) -> dict:
        """Train until `epochs` (absolute count) or `max_steps` (absolute) or `max_minutes` of this
        call; checkpoint every epoch and every `checkpoint_minutes`; export final/ at epoch ends
        (at most every `export_minutes`) and at the end. Returns the final metrics."""
        self.out_dir.mkdir(parents=True, exist_ok=True)
        if self.state["step"] == 0:
            self.log(f"[vae/{self.level}] {count_parameters(self.model) / 1e6:.2f} M params, "
                     f"{len(self.train_clips)} train / {len(self.val_clips)} val clips, {self.world} process(es) on {self.device}, "
                     f"config {self.mcfg.to_dict()}")
        else:
            self.log(f"[vae/{self.level}] resumed at epoch {self.state['epoch']} batch {self.state['batch']} step {self.state['step']}")
        return self.loop.run(epochs=epochs, max_minutes=max_minutes, max_steps=max_steps, restart_lr=restart_lr)

    def format_epoch(self, rec: dict, lr: float) -> str:
        tr = " ".join(f"{k}={v:.4f}" for k, v in rec["train"].items())
        v = rec["val"]
        val = (f" | val feat={v['feat']:.4f} rel={v['rel_cm']:.2f}cm global={v['global_cm']:.2f}cm "
               f"end={v['end_global_cm']:.2f}cm") if v else ""
        return f"epoch {rec['epoch']} step {rec['step']} {rec['seconds']:.0f}s | {tr}{val}"

    # ----------------------------------------------------------------- export
    def export(self, final: bool = True) -> dict:
        """Write final/: config.json (with latent_scale), model.safetensors, normalization.safetensors,
        metrics.json, manifest.json. Returns the metrics. The refresh at an epoch end (`final`
        False) measures the latent scale on at most 256 train clips, to stay quick."""
        if self.rank != 0:
            if self.world > 1:
                dist.barrier()
            return {}
        scale = self.state.get("latent_scale")  # kept from --init-from --decoder-only: nothing to measure
        n_scale = 0
        if scale is None:
            n = self.tcfg.latent_scale_clips if final else min(256, self.tcfg.latent_scale_clips)
            n_scale = min(n, len(self.train_clips))
            scale = latent_std(self.model, [self.train_clips[i] for i in range(n_scale)], device=self.device)
        cfg = VAEConfig.from_dict({**self.mcfg.to_dict(), "latent_scale": scale})
        folder = self.out_dir / "final"
        folder.mkdir(parents=True, exist_ok=True)
        val = self.validate()
        last_train = self.state["history"][-1]["train"] if self.state["history"] else {}
        metrics = {"level": self.level, "epoch": self.state["epoch"], "step": self.state["step"],
                   "train_seconds": round(self.state["train_seconds"], 1), "latent_scale": scale,
                   "latent_scale_clips": n_scale, "val": val, "train_last_epoch": last_train}
        save_weights(folder / "model.safetensors", self.model, metadata={"format": "guidedmotion-vae/1", "level": self.level})
        save_weights(folder / "normalization.safetensors",
                     {"mean": torch.from_numpy(self.mean), "std": torch.from_numpy(self.std)})
        atomic_write_json(folder / "config.json", cfg.to_dict())
        atomic_write_json(folder / "metrics.json", metrics)
        write_manifest(folder / "manifest.json", data_dir=self.data_dir, command=self.command,
                       epochs=self.state["epoch"], losses={"train": last_train, "val": val},
                       extra={"stage": f"vae_{self.level}", "step": self.state["step"],
                              "train_config": asdict(self.tcfg),
                              "licence": "trained on Bandai-Namco Research Motion Dataset (CC BY-NC 4.0; "
                                         "Kobayashi et al. 2023, arXiv 2306.08861)"})
        if self.world > 1:
            dist.barrier()
        return metrics


def read_init(folder: Path, level: str, mcfg: VAEConfig) -> dict:
    """A trained VAE's final/ folder for --init-from: its weights, Mean/Std and latent scale. The
    recipe's model config must describe the same network (the latent scale aside)."""
    need = [folder / n for n in ("config.json", "model.safetensors", NORMALIZATION)]
    missing = [p.name for p in need if not p.is_file()]
    if missing:
        raise SystemExit(f"--init-from {folder}: {', '.join(missing)} missing; give a VAE's final/ folder "
                         f"(e.g. runs/default/vae_{level}/final, or one made by `python -m core.train vaes-from-model`)")
    cfg = json.loads(need[0].read_text())
    # num_tokens may differ: the token queries and positions are resampled (`resize_tokens`)
    own = {k: v for k, v in cfg.items() if k not in ("latent_scale", "num_tokens")}
    want = {k: v for k, v in mcfg.to_dict().items() if k not in ("latent_scale", "num_tokens")}
    if own != want:
        diff = sorted(k for k in set(own) | set(want) if own.get(k) != want.get(k))
        raise SystemExit(f"--init-from {folder}: its model config differs from the recipe's in {diff}; "
                         "use the recipe it was trained with")
    return {"folder": folder, "norm": read_normalization(need[2]),
            "latent_scale": float(cfg["latent_scale"]), "num_tokens": int(cfg.get("num_tokens", mcfg.num_tokens))}


def resize_tokens(state: dict, old: int, new: int) -> dict:
    """A VAE's weights for `new` latent tokens from a VAE with `old`: the per-token parameters
    (the posterior's mean and log-variance queries, the decoder's token positions) resampled
    linearly along the tokens, so a token starts as its time's neighbours did."""
    out = dict(state)
    q = state["dist_queries"]
    out["dist_queries"] = torch.cat([resample_tokens(q[:old], new), resample_tokens(q[old:], new)])
    out["latent_pos"] = resample_tokens(state["latent_pos"], new)
    return out


def resample_tokens(x: torch.Tensor, new: int) -> torch.Tensor:
    """(Q, W) per-token rows -> (new, W), linearly along the tokens (ends kept)."""
    return F.interpolate(x.T[None].float(), size=new, mode="linear", align_corners=True)[0].T.to(x.dtype)


# --------------------------------------------------------------------------- CLI

def add_arguments(p) -> None:
    p.add_argument("--level", required=True, choices=sorted(LEVEL_TOKENS))
    p.add_argument("--decoder-only", action="store_true",
                   help="with --resume: train only the decoder from here on (the latent space stays as it is, so "
                        "a finished diffusion stage keeps working with the new decoder)")
    p.add_argument("--encoder-too", action="store_true",
                   help="with --resume of a decoder-only checkpoint: train the encoder again (a new latent space: "
                        "the diffusion stage must be re-run after it)")
    p.add_argument("--init-from", default=None, metavar="FINAL_DIR",
                   help="start from a trained VAE of this level (a final/ folder: config.json, model.safetensors, "
                        "normalization.safetensors) with a fresh optimizer and schedule; with --decoder-only the "
                        "encoder, its Mean/Std and its latent scale stay as they are, so the new decoder drops "
                        "into a model whose diffusion was trained on that VAE's latents")
    add_run_arguments(p, "vae_<level>", "configs/vae_small.json")


def main(args) -> int:
    check_run_arguments(args)  # before the clips are read
    if args.encoder_too and (args.decoder_only or not args.resume):
        raise SystemExit("--encoder-too un-freezes a resumed decoder-only run's encoder: give --resume, "
                         "without --decoder-only")
    if args.init_from is not None and args.resume:
        raise SystemExit("--init-from starts a new stage from a trained VAE; --resume continues this stage's own "
                         "checkpoint: give one of them")
    if args.decoder_only and not (args.resume or args.init_from):
        raise SystemExit("--decoder-only fine-tunes a trained VAE's decoder: give --resume or --init-from too")
    mcfg, tcfg = load_recipe(args.config, args.level)
    init = read_init(Path(args.init_from), args.level, mcfg) if args.init_from is not None else None
    if init is not None and args.decoder_only and init["num_tokens"] != mcfg.num_tokens:
        raise SystemExit(f"--decoder-only keeps the encoder's latent space, but the recipe has {mcfg.num_tokens} "
                         f"latent tokens and --init-from {init['num_tokens']}: train the encoder too")
    if args.threads is not None:
        tcfg.threads = args.threads
    if args.seed is not None:
        tcfg.seed = args.seed
    if args.run and args.out and args.run != args.out:
        raise SystemExit("give --run or --out, not two different folders")
    run = Path(args.run or args.out or "runs/default")
    data = Path(args.data)
    if not data.is_dir():
        raise SystemExit(f"data folder not found: {data} (build it with `python -m core.data build-bandai --out {data}`)")
    mean, std = load_normalization(data)
    # the pair the stage trains with, written when it starts: a stage resumed before its first
    # final/ (an --init-from stage keeps the init's pair, not the data's) must read it back
    started = run / f"vae_{args.level}" / NORMALIZATION
    stored = run / f"vae_{args.level}" / "final" / NORMALIZATION
    if args.resume and not stored.is_file() and started.is_file():
        stored = started
    if args.resume and stored.is_file():
        # A resumed stage keeps the Mean/Std it was trained with: a data folder rebuilt since has
        # another pair, which would shift every input off what the encoder and decoder learnt.
        own = read_normalization(stored)
        if not (np.array_equal(own[0], mean) and np.array_equal(own[1], std)):
            _log.warning(f"[vae/{args.level}] {data}'s Mean/Std differ from the ones this stage was trained with "
                         f"({stored}); the stage keeps its own")
        mean, std = own
    if init is not None:  # the trained VAE's own Mean/Std: its encoder and decoder learnt them
        mean, std = init["norm"]
    if not (args.resume and stored.is_file()):
        started.parent.mkdir(parents=True, exist_ok=True)
        save_weights(started, {"mean": torch.from_numpy(np.asarray(mean, np.float32)),
                               "std": torch.from_numpy(np.asarray(std, np.float32))})
    train_clips = DatasetClips(data, "train", norm=(mean, std))
    val_clips = DatasetClips(data, "val", norm=(mean, std))
    if len(val_clips) > tcfg.val_clips:
        val_clips = [val_clips[i] for i in range(tcfg.val_clips)]
    trainer = VAETrainer(mcfg, tcfg, train_clips, val_clips, mean, std, run / f"vae_{args.level}",
                         level=args.level, data_dir=data, resume=args.resume, device=args.device,
                         command=[Path(sys.executable).name, "-m", "core.train", *sys.argv[1:]])
    if init is not None:  # never with --resume (refused above): a new stage at step 0
        trainer.start_from(init, keep_latent_scale=args.decoder_only)
    if args.decoder_only:
        trainer.freeze_encoder()
    if args.encoder_too:
        trainer.unfreeze_encoder()
    metrics = trainer.train(epochs=args.epochs, max_minutes=args.max_minutes, max_steps=args.max_steps,
                            restart_lr=args.restart_lr)
    if trainer.rank == 0:
        v = metrics.get("val", {})
        print(f"[vae/{args.level}] done: epoch {metrics['epoch']} step {metrics['step']} latent_scale "
              f"{metrics['latent_scale']:.4f} val rel {v.get('rel_cm', float('nan')):.2f} cm global "
              f"{v.get('global_cm', float('nan')):.2f} cm -> {run / f'vae_{args.level}' / 'final'}", flush=True)
    if trainer.world > 1:
        dist.destroy_process_group()
    return 0
