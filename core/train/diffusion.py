"""Training of the three denoisers + GAT: `python -m core.train diffusion --config F --data DIR --run RUN`.

1. Loads the trained VAEs from RUN/vae_{motion,action,specific}/final/ (frozen).
2. Precomputes, once, into RUN/diffusion/cache/ (safetensors + JSON, keyed by a hash of the data,
   the VAE weights and the text encoder): every clip's posterior means mu / latent_scale at the
   three levels, and the semantic graph + frozen text-encoder node features of every caption.
3. Trains phi_m, phi_a, phi_s, the GAT and the node projections jointly on the sum of the three
   epsilon losses. Teacher forcing: phi_a is conditioned on the ground-truth z^m and phi_s on the
   ground-truth z^a of the same clip (the paper trains the levels together; at sampling time the
   previous level's sample takes their place). Conditions are dropped with p = cond_drop for
   classifier-free guidance. AdamW; the lr (warm-up + cosine, core.train.common.lr_at) is set by the loop.
4. Fits the length rule (frames ~ actions + specifics of the parsed caption, least squares).
`--init-from DIR --train-levels specific --stage diffusion_specific` instead starts from DIR's GAT,
denoisers and config (word bag, length rule, text statistics) and trains only the named denoisers:
after a VAE retrained with its encoder, the levels that read its latents are re-fitted, the rest
stays bit-identical.
Writes RUN/diffusion/checkpoint/ (resumable; see core.train.common) and RUN/diffusion/final/
(config.json = the whole GuidedMotionConfig, model.safetensors = GAT + denoisers, metrics.json,
manifest.json) after every epoch; the outer loop (limits, checkpoints, epoch records, early stop)
is core.train.loop.TrainLoop, shared with the VAE stage. Determinism: batch order, caption choice,
timesteps, noise and condition dropout all come from generators seeded with (seed, epoch, batch[, rank]).
Several GPUs: `torchrun --nproc_per_node N -m core.train diffusion ...` (the same script): each
rank takes its share of every global batch (batch_size per rank), gradients are averaged with
all_reduce, rank 0 builds the cache and writes checkpoints, logs and final/.
"""
from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import logging
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from safetensors.torch import load_file, save_file
from torch import nn

from ..dataclass_dict import from_dict
from ..models.config import LEVELS, GuidanceConfig, GuidedMotionConfig, LengthConfig, preset, sequence_key
from ..models.guidedmotion import GuidedMotion
from ..models.io import NORMALIZATION, load_normalization, load_trained_vae
from .common import (add_run_arguments, atomic_write_json, check_run_arguments, load_weights, read_normalization,
                     save_weights, seed_everything, stage_summary, write_manifest)
from .loop import EarlyStop, RunLog, TrainLoop, dist_info, resume_checkpoint, save_on_rank0
from .losses import diffusion_loss
from .sampling import (action_factors, boosted_weights, check_boosts, content_class, rank_batches,
                       sampling_weights, weighted_order)

_log = logging.getLogger(__name__)

CACHE_VERSION = 1
LICENCE_NOTE = ("trained on the Bandai-Namco Research Motion Dataset (CC BY-NC 4.0; "
                "Kobayashi et al. 2023, arXiv 2306.08861)")


@dataclass
class DiffusionTrainConfig:
    batch_size: int = 64
    lr: float = 1e-4
    weight_decay: float = 0.0
    epochs: int = 500
    grad_clip: float = 1.0
    seed: int = 0
    checkpoint_minutes: float = 3.0
    val_batches: int = 4
    threads: int = 0           # 0 = leave torch's default
    warmup_steps: int = 0
    lr_schedule: str = "constant"  # "constant" | "cosine" (to lr_min over schedule_steps or --max-steps)
    schedule_steps: int = 0
    lr_min: float = 1e-5
    ema: float = 0.0           # EMA decay of the exported weights (0 = export the raw weights)
    balance: float = 0.0       # single clips drawn with weight n_class^-balance (0 = uniform; 0.5 = sqrt)
    comp_share: float = 0.0    # > 0: compositions drawn in this share of the rows (0 = their share of the items)
    patience: int = 0          # stop after this many epochs without a better val loss (0 = off)
    vocab_min_count: int = 0   # > 0: a word bag over the training captions' words seen this often
    log_every: int = 0         # progress line every N steps (0 = epoch lines only)
    export_minutes: float = 0.0  # final/ is refreshed at an epoch end at most this often (0 = every epoch)
    # {content class: factor} (core.train.sampling.boosted_weights) multiplied into the draw weights:
    # on the joined set the ~110 CMU subjects balanced against 23 Bandai classes take 68 % of the rows
    # and the Bandai singles 19 %, and a model trained so lost half of the Bandai turns and raises
    boost: dict = field(default_factory=dict)
    # {action family: factor} (core.data.action_families), multiplied in too: items whose
    # descriptions name the family drawn that much more often (the CMU spins, kicks and punches are
    # ~1 % of the joined set's rows, and a specific denoiser fine-tuned on uniform draws drew none)
    boost_actions: dict = field(default_factory=dict)

    @classmethod
    def from_dict(cls, d: dict) -> "DiffusionTrainConfig":
        cfg = from_dict(cls, d, "diffusion train config")
        check_boosts(cfg.boost, cfg.boost_actions, "diffusion train config")
        return cfg


def load_recipe(path, vae_cfgs) -> tuple[GuidedMotionConfig, DiffusionTrainConfig]:
    """`configs/diffusion_*.json`: {"preset", "denoiser": {sizes}, "gat": {...}, "guidance": {...},
    "cfg_scale", "cond_drop", "train": {...}}. The VAEs come from the trained runs."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"config file not found: {path} (see configs/README.md, section diffusion)")
    raw = json.loads(path.read_text())
    allowed = {"preset", "denoiser", "gat", "guidance", "cfg_scale", "cond_drop", "train", "comment",
               "prediction_type", "prev_noise", "prev_pred", "prev_pred_t", "reads"}
    unknown = sorted(set(raw) - allowed)
    if unknown:
        raise ValueError(f"{path}: unknown top-level key(s) {unknown}; allowed: {sorted(allowed)}")
    cfg = preset(raw.get("preset", "small"), vae_cfgs=vae_cfgs)
    d = cfg.to_dict()
    for lvl in LEVELS:
        d[f"denoiser_{lvl}"].update(raw.get("denoiser", {}))
    # "reads": {level: node kinds}, all the nodes a level's denoiser reads (the paper's and more)
    reads = raw.get("reads", {})
    if not isinstance(reads, dict) or set(reads) - set(LEVELS):
        raise ValueError(f"{path}: \"reads\" must map levels {list(LEVELS)} to node kinds, got {reads!r}")
    for lvl, kinds in reads.items():
        d[f"denoiser_{lvl}"]["reads"] = kinds
    if "gat" in raw:
        d["gat"].update(raw["gat"])
        for lvl in LEVELS:
            d[f"denoiser_{lvl}"]["node_dim"] = d["gat"]["out_dim"]
    if "guidance" in raw:
        d["guidance"] = {**d["guidance"], **raw["guidance"]}
    for k in ("cfg_scale", "cond_drop", "prediction_type", "prev_noise", "prev_pred", "prev_pred_t"):
        if k in raw:
            d[k] = raw[k]
    return GuidedMotionConfig.from_dict(d), DiffusionTrainConfig.from_dict(raw.get("train", {}))


# --------------------------------------------------------------------------- precomputation

def _file_digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def load_vaes(run: Path, device="cpu"):
    vaes = {}
    for lvl in LEVELS:
        final = run / f"vae_{lvl}" / "final"
        if not (final / "model.safetensors").is_file():
            raise FileNotFoundError(f"{final}/model.safetensors missing: train the {lvl} VAE first "
                                    f"(python -m core.train vae --level {lvl} --config configs/vae_small.json "
                                    f"--data DIR --run {run})")
        vaes[lvl] = load_trained_vae(final, device=device)
    return vaes


def vae_normalization(run: Path) -> tuple[np.ndarray, np.ndarray] | None:
    """The Mean/Std the VAEs were trained with (RUN/vae_*/final/normalization.safetensors), which
    their latents and decoders assume; None for a run whose VAE folders predate that file. The three
    levels must agree: one pair normalises the features that all three encode."""
    pairs = {}
    for lvl in LEVELS:
        path = run / f"vae_{lvl}" / "final" / NORMALIZATION
        if not path.is_file():
            return None
        pairs[lvl] = read_normalization(path)
    ref = pairs[LEVELS[0]]
    for lvl in LEVELS[1:]:
        if not (np.array_equal(pairs[lvl][0], ref[0]) and np.array_equal(pairs[lvl][1], ref[1])):
            raise SystemExit(f"{run}: vae_{lvl} was trained with another Mean/Std than vae_{LEVELS[0]} "
                             f"(their final/{NORMALIZATION} differ); retrain it on the same data build")
    return ref


def _dataset_items(data: Path, split: str, max_frames: int, norm=None):
    """The split's items, normalised with `norm` (the VAEs' Mean/Std) when given, else the data
    folder's. A data folder rebuilt since the VAEs were trained has a slightly other pair; encoding
    with it would shift every latent off what the decoders learnt (measured 2026-12-15: 9.6 -> 22 cm)."""
    from ..data import MotionTextDataset

    ds = MotionTextDataset(data, split, max_frames=max_frames, seed=0, norm=norm)
    ds.set_epoch(0)
    return ds


@torch.no_grad()
def precompute_latents(vaes, ds, batch_size: int = 32, device="cpu", log=None) -> dict:
    """mu / latent_scale of every item (epoch-0 crop of long clips) at each level."""
    from ..data import collate

    log = log or _log.info
    out = {lvl: [] for lvl in LEVELS}
    lengths, caps, names, acts = [], [], [], []
    t0 = time.monotonic()
    for start in range(0, len(ds), batch_size):
        batch = collate([ds[i] for i in range(start, min(start + batch_size, len(ds)))])
        x, mask = batch["features"].to(device), batch["mask"].to(device)
        for lvl, vae in vaes.items():
            mu, _ = vae.encode(x, mask)
            out[lvl].append((mu / vae.cfg.latent_scale).cpu())
        lengths += batch["lengths"].tolist()
        for i, n in zip(range(start, min(start + batch_size, len(ds))), batch["lengths"].tolist()):
            it = ds.items[i]
            names.append(it["name"])
            caps.append([c for c, _ in it["captions"]])
            acts.append(item_action_frames(batch["actions"][i - start], n))
    log(f"[diffusion] encoded {len(ds)} clips at 3 levels in {time.monotonic() - t0:.0f}s")
    return {"latents": {lvl: torch.cat(v) for lvl, v in out.items()}, "lengths": lengths,
            "captions": caps, "names": names, "action_frames": acts}


def item_action_frames(actions: list[dict], n: int) -> list[int]:
    """Frames of each action of an item of `n` frames (its actions/<name>.json ranges, clipped)."""
    return [max(0, min(int(a["end"]), n) - min(int(a["start"]), n)) for a in actions]


def precompute_text(captions: list[str], encoder_name: str, log=None) -> tuple[list, list[torch.Tensor]]:
    """Parse + encode every caption: graphs and (num_nodes, D) node features."""
    from ..graph import parse_many
    from ..text import TextEncoder

    log = log or _log.info
    t0 = time.monotonic()
    graphs = parse_many(captions)
    enc = TextEncoder(encoder_name, device="cpu", cache_size=16)
    feats = []
    for s in range(0, len(graphs), 256):
        feats += [f.stacked().float() for f in enc.encode_many(graphs[s: s + 256])]
    log(f"[diffusion] parsed and encoded {len(captions)} captions in {time.monotonic() - t0:.0f}s")
    return graphs, feats


class TrainingCache:
    """Latents per item and graphs/features per caption, for one split."""

    def __init__(self, latents, lengths, item_captions, names, graphs, feats, action_frames=None):
        self.latents, self.lengths, self.item_captions, self.names = latents, lengths, item_captions, names
        self.graphs, self.feats = graphs, feats
        self.action_frames = action_frames  # per item, its actions' frames (None: a cache from before)

    def __len__(self):
        return len(self.lengths)


# Two files per split under RUN/diffusion/cache/: the text part (parsed graphs + node features,
# keyed by data + text encoder) survives a retrained VAE; the latent part is keyed by the VAEs too.

def _save_text(folder: Path, split: str, key: str, captions, graphs, feats) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    offsets = np.cumsum([0] + [len(f) for f in feats]).tolist()
    nf = (torch.cat(feats) if feats else torch.zeros(0, 1)).half().contiguous()
    save_file({"node_features": nf}, str(folder / f"text_{split}.safetensors"))
    atomic_write_json(folder / f"text_{split}.json", {"version": CACHE_VERSION, "key": key, "captions": captions,
                                                     "offsets": offsets, "graphs": [g.to_dict() for g in graphs]})


def _cache_meta(path: Path, key: str) -> dict | None:
    """A cache file's JSON half, or None when it is missing or of another version / key."""
    if not path.is_file():
        return None
    meta = json.loads(path.read_text())
    return meta if meta.get("version") == CACHE_VERSION and meta.get("key") == key else None


def _load_text(folder: Path, split: str, key: str):
    from ..graph import SemanticGraph

    ten_p = folder / f"text_{split}.safetensors"
    meta = _cache_meta(folder / f"text_{split}.json", key)
    if meta is None or not ten_p.is_file():
        return None
    nf, off = load_file(str(ten_p))["node_features"].float(), meta["offsets"]
    feats = [nf[off[i]: off[i + 1]] for i in range(len(off) - 1)]
    return meta["captions"], [SemanticGraph.from_dict(g) for g in meta["graphs"]], feats


def _save_latents(folder: Path, split: str, key: str, lat: dict) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    save_file({f"z_{l}": v.contiguous() for l, v in lat["latents"].items()}, str(folder / f"latents_{split}.safetensors"))
    atomic_write_json(folder / f"latents_{split}.json", {"version": CACHE_VERSION, "key": key, "lengths": lat["lengths"],
                                                        "captions": lat["captions"], "names": lat["names"],
                                                        "action_frames": lat.get("action_frames")})


def _load_latents(folder: Path, split: str, key: str):
    ten_p = folder / f"latents_{split}.safetensors"
    meta = _cache_meta(folder / f"latents_{split}.json", key)
    if meta is None or not ten_p.is_file():
        return None
    t = load_file(str(ten_p))
    return {"latents": {l: t[f"z_{l}"] for l in LEVELS}, "lengths": meta["lengths"], "captions": meta["captions"],
            "names": meta["names"], "action_frames": meta.get("action_frames")}


def cache_keys(run: Path, data: Path, split: str, encoder_name: str) -> tuple[str, str]:
    from .common import data_hash

    dh = data_hash(data)
    vae_key = "".join(_file_digest(run / f"vae_{l}" / "final" / "model.safetensors") for l in LEVELS)
    norm_file = run / f"vae_{LEVELS[-1]}" / "final" / NORMALIZATION
    if norm_file.is_file():  # the latents are encoded with the VAEs' Mean/Std (vae_normalization)
        vae_key += _file_digest(norm_file)
    text_key = hashlib.sha256(f"{dh}|{encoder_name}|{split}".encode()).hexdigest()[:24]
    lat_key = hashlib.sha256(f"{dh}|{vae_key}|{split}".encode()).hexdigest()[:24]
    return text_key, lat_key


def build_cache(run: Path, data: Path, split: str, vaes, encoder_name: str, log=None) -> TrainingCache:
    """Load the cache for `split` or compute and save it (rank 0 computes, the others wait).
    Training always reads the stored copy (fp16 node features), so a resumed run sees the same inputs."""
    log = log or _log.info
    folder = run / "diffusion" / "cache"
    text_key, lat_key = cache_keys(run, data, split, encoder_name)
    rank, world, _ = dist_info()
    if rank == 0:
        if _load_latents(folder, split, lat_key) is None:
            norm = vae_normalization(run)
            if norm is None:
                log(f"[diffusion] {run}: the VAE folders keep no {NORMALIZATION}; the latents use {data}'s Mean/Std")
            else:
                dmean, dstd = load_normalization(data)
                gap = float(np.max(np.abs(dmean - norm[0]) / norm[1]))
                if gap > 1e-6 or not np.allclose(dstd, norm[1], rtol=1e-6, atol=0):
                    log(f"[diffusion] {data}'s Mean/Std differ from the VAEs' (mean up to {gap:.3f} std apart); "
                        "the latents are encoded with the VAEs' pair, which their decoders assume")
            ds = _dataset_items(data, split, max_frames=min(v.cfg.max_frames for v in vaes.values()), norm=norm)
            if len(ds) == 0:
                raise ValueError(f"{data}: the {split} split has no usable clip (see its {split}.txt and texts/)")
            _save_latents(folder, split, lat_key, precompute_latents(vaes, ds, log=log))
        else:
            log(f"[diffusion] {split}: latents from the cache {folder}")
        lat = _load_latents(folder, split, lat_key)
        text = _load_text(folder, split, text_key)
        unique = sorted({c for cs in lat["captions"] for c in cs})
        if text is None or text[0] != unique:
            graphs, feats = precompute_text(unique, encoder_name, log=log)
            _save_text(folder, split, text_key, unique, graphs, feats)
        else:
            log(f"[diffusion] {split}: {len(unique)} caption graphs from the cache {folder}")
    if world > 1:
        dist.barrier()
    lat, text = _load_latents(folder, split, lat_key), _load_text(folder, split, text_key)
    if lat is None or text is None:
        raise RuntimeError(f"rank {rank}: the cache in {folder} was not written by rank 0")
    index = {c: i for i, c in enumerate(text[0])}
    return TrainingCache(lat["latents"], lat["lengths"], [[index[c] for c in cs] for cs in lat["captions"]],
                         lat["names"], text[1], text[2], lat.get("action_frames"))


def cached_captions(run: Path, data: Path, split: str, encoder_name: str):
    """lengths, item_captions and graphs of `split` from RUN's diffusion cache (its JSON halves
    only, no tensors), or None when the cache is missing or was built from other data / VAEs."""
    from types import SimpleNamespace

    from ..graph import SemanticGraph

    folder = run / "diffusion" / "cache"
    try:
        text_key, lat_key = cache_keys(run, data, split, encoder_name)  # reads RUN's VAE files
        lat = _cache_meta(folder / f"latents_{split}.json", lat_key)
        text = _cache_meta(folder / f"text_{split}.json", text_key)
    except (OSError, json.JSONDecodeError):
        return None
    if lat is None or text is None:
        return None
    index = {c: i for i, c in enumerate(text["captions"])}
    return SimpleNamespace(lengths=lat["lengths"], item_captions=[[index[c] for c in cs] for cs in lat["captions"]],
                           graphs=[SemanticGraph.from_dict(g) for g in text["graphs"]],
                           action_frames=lat.get("action_frames"))


SEQUENCE_MIN_ITEMS = 3  # items (not captions: one item has 8) behind a per_sequence length


def fit_length_rule(cache: TrainingCache, base: LengthConfig, overlap: float = 10.0,
                    min_items: int = SEQUENCE_MIN_ITEMS) -> LengthConfig:
    """Least squares frames ~ 1 + actions + specifics over (item, caption) pairs, the median
    length of one action per verb (from single-action captions): a take lasts the sum of its
    actions' typical lengths, less `overlap` frames per join (the compositions' cross-fade); and
    the median length per verb sequence of several actions that the captions of at least
    `min_items` items hold (LengthConfig.per_sequence). Where the cache has each item's action
    ranges (`action_frames`), also the median frames of one action per verb inside items of
    several actions, from the captions that name as many actions as the item holds, in order
    (LengthConfig.per_verb_in_sequence) and the turn verbs among them (LengthConfig.turn_verbs)."""
    from ..data.captions import TURN_VERBS

    rows, ys, per_verb, per_seq, in_seq = [], [], {}, {}, {}
    item_actions = getattr(cache, "action_frames", None)
    for item, (n, caps) in enumerate(zip(cache.lengths, cache.item_captions)):
        frames = item_actions[item] if item_actions is not None else []
        for c in caps:
            g = cache.graphs[c]
            rows.append([1.0, len(g.actions), len(g.specifics)])
            ys.append(float(n))
            if len(g.actions) == 1:
                per_verb.setdefault(g.actions[0].verb, []).append(float(n))
            elif len(g.actions) > 1:
                per_seq.setdefault(sequence_key([a.verb for a in g.actions]), []).append((item, float(n)))
                if len(frames) == len(g.actions):
                    for a, f in zip(g.actions, frames):
                        in_seq.setdefault(a.verb, []).append(float(f))
    if len(rows) < 3:
        return base
    coef, *_ = np.linalg.lstsq(np.asarray(rows), np.asarray(ys), rcond=None)
    table = {v: round(float(np.median(ns)), 1) for v, ns in sorted(per_verb.items()) if len(ns) >= 3}
    seqs = {k: round(float(np.median([n for _, n in v])), 1) for k, v in sorted(per_seq.items())
            if len({i for i, _ in v}) >= min_items}
    within = {v: round(float(np.median(ns)), 1) for v, ns in sorted(in_seq.items()) if len(ns) >= 3}
    turns = sorted(v for v in in_seq if v in TURN_VERBS)
    return LengthConfig(intercept=float(coef[0]), per_action=float(coef[1]), per_specific=float(coef[2]),
                        min_frames=base.min_frames, max_frames=base.max_frames, per_verb=table,
                        overlap=overlap if table else 0.0, per_sequence=seqs, per_verb_in_sequence=within,
                        turn_verbs=turns)


def vocabulary_summary(cache: TrainingCache) -> dict:
    """What the model was trained on: action verbs of the parsed captions and content labels, with counts."""
    verbs: dict[str, int] = {}
    for caps in cache.item_captions:
        for c in caps:
            for a in cache.graphs[c].actions:
                verbs[a.verb] = verbs.get(a.verb, 0) + 1
    content: dict[str, int] = {}
    for n in cache.names:
        k = content_class(n)
        content[k] = content.get(k, 0) + 1
    return {"verbs": dict(sorted(verbs.items(), key=lambda kv: (-kv[1], kv[0]))),
            "content": dict(sorted(content.items(), key=lambda kv: (-kv[1], kv[0]))),
            "source": "Bandai-Namco Research Motion Dataset 1 and 2 (CC BY-NC 4.0), captions of core.data.captions"}


# --------------------------------------------------------------------------- trainer

class Trainable(nn.Module):
    """The parts trained here (the VAEs stay frozen and are not checkpointed)."""

    def __init__(self, model: GuidedMotion):
        super().__init__()
        self.gat = model.gat
        self.denoisers = model.denoisers


def make_batch(cache: TrainingCache, idx: list[int], rng: np.random.Generator, device):
    from ..models.gat import GraphBatch

    caps = [cache.item_captions[i][int(rng.integers(len(cache.item_captions[i])))] for i in idx]
    gb = GraphBatch.from_graphs([cache.graphs[c] for c in caps], [cache.feats[c] for c in caps]).to(device)
    lat = {l: cache.latents[l][idx].to(device) for l in LEVELS}
    return lat, gb


def draw_weights(names, tcfg: DiffusionTrainConfig, data_dir) -> np.ndarray | None:
    """Per-item draw probabilities of the training items NAMES (None = every item once an epoch):
    the class balance and the compositions' share, times `boost` on content classes and
    `boost_actions` on the families the items' descriptions in DATA_DIR name (as the VAE stage's)."""
    if tcfg.balance <= 0 and tcfg.comp_share <= 0 and not tcfg.boost and not tcfg.boost_actions:
        return None
    w = sampling_weights(names, tcfg.balance, tcfg.comp_share)
    if tcfg.boost or tcfg.boost_actions:
        from ..data.action_families import item_families

        factors = action_factors(item_families(data_dir, names), tcfg.boost_actions) if tcfg.boost_actions else None
        w = w * boosted_weights(names, tcfg.boost, factors)
    return w / w.sum()


class DiffusionTrainer:
    def __init__(self, cfg: GuidedMotionConfig, tcfg: DiffusionTrainConfig, model: GuidedMotion,
                 train: TrainingCache, val: TrainingCache | None, out_dir: Path, *, data_dir: Path,
                 resume: bool = False, device="cpu", command=None, log=None, train_levels=None, init_from=None,
                 init_stage=None):
        from ..diffusion.scheduler import make_scheduler

        self.rank, self.world, _ = dist_info()
        self.cfg, self.tcfg, self.model = cfg, tcfg, model.to(device)
        self.train_cache, self.val_cache = train, val
        self.out_dir, self.data_dir, self.device, self.log = Path(out_dir), data_dir, device, log or _log.info
        self.command = command
        for p in model.vaes.parameters():
            p.requires_grad_(False)
        self.trainable = Trainable(model)
        # train_levels: only those denoisers learn; the GAT and the other denoisers stay bit-identical
        # (a level whose VAE changed is re-fitted without moving what the others learnt).
        self.levels = tuple(LEVELS if train_levels is None else train_levels)
        self.init_from = None if init_from is None else str(init_from)
        if train_levels is not None:
            for p in self.trainable.parameters():
                p.requires_grad_(False)
            for lvl in self.levels:
                for p in model.denoisers[lvl].parameters():
                    p.requires_grad_(True)
        self.params = [p for p in self.trainable.parameters() if p.requires_grad]
        self._ema_keys = {n for n, p in self.trainable.named_parameters() if p.requires_grad}
        self.opt = torch.optim.AdamW(self.params, lr=tcfg.lr, weight_decay=tcfg.weight_decay)
        self.scheduler = make_scheduler(cfg.scheduler)
        self.state = {"epoch": 0, "batch": 0, "step": 0, "train_seconds": 0.0, "history": [], "epoch_sums": {},
                      "schedule_steps": 0, "best_val": None, "bad_epochs": 0,
                      # the diffusion stage --init-from started from, kept in the checkpoint: DIR may be
                      # overwritten later (a model folder replaced by this stage's own export)
                      "init_stage": init_stage}
        # EMA of every trainable tensor (buffers included, copied as they are).
        self.ema = ({k: v.detach().clone() for k, v in self.trainable.state_dict().items()}
                    if tcfg.ema > 0 else None)
        self.weights = draw_weights(train.names, tcfg, data_dir)
        self.loop = TrainLoop(self, name="diffusion", early_stop=EarlyStop(tcfg.patience, "total", "best_val", "val loss"))
        if resume:
            self._resume()

    @property
    def ckpt_dir(self) -> Path:
        return self.out_dir / "checkpoint"

    def _resume(self) -> None:
        st = resume_checkpoint(self.ckpt_dir, model=self.trainable, optimizer=self.opt)
        extra = st.get("extra_tensors", {})
        if self.ema is not None:
            missing = [k for k in self.ema if f"ema.{k}" not in extra]
            if missing:
                raise ValueError(f"--resume: the checkpoint in {self.ckpt_dir} holds no EMA weights; "
                                 "resume with the config it was started with")
            self.ema = {k: extra[f"ema.{k}"].clone() for k in self.ema}
        if st.get("model_config") and st["model_config"] != self._config_key():
            raise ValueError(f"--resume: the checkpoint in {self.ckpt_dir} was made with another model config; "
                             "use the same --config (and the same trained VAEs)")
        self.state.update({k: st[k] for k in (*self.state, "restart") if k in st})
        self.log(f"[diffusion] resumed at epoch {self.state['epoch']} batch {self.state['batch']} step {self.state['step']}")

    def _config_key(self) -> dict:
        d = self.cfg.to_dict()
        d.pop("length", None)
        return d

    def save(self) -> None:
        save_on_rank0(self.ckpt_dir, rank=self.rank, world=self.world, model=self.trainable, optimizer=self.opt,
                      state={**self.state, "model_config": self._config_key()},
                      extra_tensors={f"ema.{k}": v for k, v in (self.ema or {}).items()})

    def epoch_batches(self, epoch: int) -> list[list[int]]:
        """This rank's share of each global batch (batch_size items per rank)."""
        if self.weights is None:
            order = np.random.default_rng([self.tcfg.seed, epoch]).permutation(len(self.train_cache)).tolist()
        else:   # class-balanced: an epoch is len(train) draws with replacement
            order = weighted_order(self.weights, self.tcfg.seed, epoch)
        return rank_batches(order, self.tcfg.batch_size, self.rank, self.world)

    def _sync_grads(self) -> None:
        for p in self.params:
            if p.grad is None:
                p.grad = torch.zeros_like(p)
            dist.all_reduce(p.grad)
            p.grad /= self.world

    def train_step(self, idx, epoch: int, batch: int) -> dict:
        """One optimizer step (the loop has set this step's lr)."""
        rng = np.random.default_rng([self.tcfg.seed, epoch, batch, 1] + ([self.rank] if self.world > 1 else []))
        gen = torch.Generator().manual_seed(int(rng.integers(2**62)))
        lat, gb = make_batch(self.train_cache, idx, rng, self.device)
        self.model.train()
        self.model.vaes.eval()
        torch.manual_seed(int(rng.integers(2**62)))  # dropout inside the transformers
        losses = diffusion_loss(self.model, lat, gb, self.scheduler, generator=gen, levels=self.levels)
        self.opt.zero_grad(set_to_none=True)
        losses["total"].backward()
        if self.world > 1:
            self._sync_grads()
        if self.tcfg.grad_clip > 0:
            gnorm = torch.nn.utils.clip_grad_norm_(self.params, self.tcfg.grad_clip)
            losses["grad_norm"] = gnorm
        self.opt.step()
        if self.ema is not None:
            with torch.no_grad():
                d = self.tcfg.ema
                for k, v in self.trainable.state_dict().items():
                    if k in self._ema_keys:
                        self.ema[k].mul_(d).add_(v.detach(), alpha=1 - d)
                    else:   # buffers and frozen parts: copied, so they stay exact
                        self.ema[k].copy_(v)
        return {k: float(v.detach()) for k, v in losses.items()}

    @contextlib.contextmanager
    def _swap_ema(self):
        """The EMA weights in the model (validation, export), the raw ones back after."""
        if self.ema is None:
            yield
            return
        raw = {k: v.detach().clone() for k, v in self.trainable.state_dict().items()}
        self.trainable.load_state_dict(self.ema)
        try:
            yield
        finally:
            self.trainable.load_state_dict(raw)

    @torch.no_grad()
    def validate(self) -> dict:
        """Mean losses (the model's prediction target) of the EMA weights on fixed val batches,
        timesteps and noise (comparable across epochs)."""
        cache = self.val_cache
        if cache is None or len(cache) == 0:
            return {}
        self.model.eval()
        B = self.tcfg.batch_size
        with self._swap_ema():
            return self._validate(cache, B)

    def _validate(self, cache, B) -> dict:
        sums, n = {}, 0
        for b in range(min(self.tcfg.val_batches, (len(cache) + B - 1) // B)):
            idx = list(range(b * B, min((b + 1) * B, len(cache))))
            rng = np.random.default_rng([self.tcfg.seed, 10**6, b])
            lat, gb = make_batch(cache, idx, rng, self.device)
            losses = diffusion_loss(self.model, lat, gb, self.scheduler, generator=torch.Generator().manual_seed(b),
                                    levels=self.levels)
            for k, v in losses.items():
                sums[k] = sums.get(k, 0.0) + float(v)
            n += 1
        return {k: v / n for k, v in sums.items()}

    def train(self, epochs: int | None = None, max_minutes: float | None = None, max_steps: int | None = None,
              restart_lr: float | None = None) -> dict:
        """Train until `epochs` (absolute), `max_steps` (absolute), `max_minutes` of this call or an
        early stop (core.train.loop.TrainLoop); returns the final metrics."""
        epochs = self.tcfg.epochs if epochs is None else epochs
        self.out_dir.mkdir(parents=True, exist_ok=True)
        n_params = sum(p.numel() for p in self.params)
        self.log(f"[diffusion] {n_params / 1e6:.2f} M trainable params, {len(self.train_cache)} train items, "
                 f"batch {self.tcfg.batch_size}, epochs {epochs}")
        return self.loop.run(epochs=epochs, max_minutes=max_minutes, max_steps=max_steps, restart_lr=restart_lr)

    def format_epoch(self, rec: dict, lr: float) -> str:
        tr = " ".join(f"{k}={v:.4f}" for k, v in rec["train"].items())
        va = " ".join(f"{k}={v:.4f}" for k, v in rec["val"].items())
        return f"epoch {rec['epoch']} step {rec['step']} {rec['seconds']:.0f}s lr={lr:.2e} | {tr} | val {va}"

    def export(self, final: bool = True) -> dict:
        """final/: config.json (whole model), model.safetensors (GAT + denoisers), metrics, manifest
        (the same at an epoch end and at the end of the run, `final`)."""
        if self.rank != 0:
            return {"epoch": self.state["epoch"], "step": self.state["step"], "val": {}}
        final = self.out_dir / "final"
        final.mkdir(parents=True, exist_ok=True)
        hist = self.state["history"]
        metrics = {"epoch": self.state["epoch"], "step": self.state["step"],
                   "train_seconds": round(self.state["train_seconds"], 1),
                   "train_last_epoch": hist[-1]["train"] if hist else {}, "val": hist[-1]["val"] if hist else {},
                   "history": hist}
        with self._swap_ema():
            save_weights(final / "model.safetensors", self.trainable, metadata={"format": "guidedmotion-diffusion/1"})
        if getattr(self, "vocabulary", None):
            atomic_write_json(final / "vocabulary.json", self.vocabulary)
        atomic_write_json(final / "config.json", self.cfg.to_dict())
        atomic_write_json(final / "metrics.json", metrics)
        write_manifest(final / "manifest.json", data_dir=self.data_dir, command=self.command,
                       epochs=self.state["epoch"], losses={"train": metrics["train_last_epoch"], "val": metrics["val"]},
                       extra={"stage": self.out_dir.name, "step": self.state["step"], "train_config": asdict(self.tcfg),
                              "teacher_forcing": True, "train_levels": list(self.levels),
                              "init_from": self.init_from, "init_stage": self.state.get("init_stage"),
                              "licence": LICENCE_NOTE})
        return metrics


def load_trained_diffusion(run: Path, device="cpu", stage: str = "diffusion") -> GuidedMotion:
    """The whole GuidedMotion model from RUN/<stage>/final + RUN/vae_*/final."""
    final = Path(run) / stage / "final"
    if not (final / "config.json").is_file():
        raise FileNotFoundError(f"{final}/config.json missing: train the diffusion stage first "
                                f"(python -m core.train diffusion --run {run} ...)")
    cfg = GuidedMotionConfig.from_json(final / "config.json")
    model = GuidedMotion(cfg)
    vaes = load_vaes(Path(run))
    # A VAE stage run after this one (an encoder that trained) moved the latent space its denoisers
    # learnt: the model would decode noise-like latents without a word.
    arch, changed = vae_mismatch(vaes, cfg)
    if arch or changed:
        lvl = (arch or sorted(changed))[0]
        raise ValueError(f"{run}/vae_{lvl}/final is not the VAE that {stage} was trained on (it trained after it); "
                         f"re-fit the denoisers on it (python -m core.train diffusion --run {run} --stage "
                         f"diffusion_specific --init-from {final} --train-levels {lvl} ...) and export that stage")
    for lvl in LEVELS:
        model.vaes[lvl].load_state_dict(vaes[lvl].state_dict())
    load_weights(final / "model.safetensors", Trainable(model))
    return model.to(device).eval()


# --------------------------------------------------------------------------- CLI

def parse_args(argv):
    p = argparse.ArgumentParser(prog="python -m core.train diffusion", description=__doc__.splitlines()[0])
    add_run_arguments(p, "diffusion", "configs/diffusion_small.json")  # reads RUN/vae_*/final too
    p.add_argument("--stage", default="diffusion",
                   help="the stage's folder under RUN (default diffusion; export reads it with --diffusion-stage)")
    p.add_argument("--init-from", default=None, metavar="DIR",
                   help="start from the GAT, denoisers and model config (word bag, length rule, text "
                        "statistics) of DIR: a model folder or a diffusion stage's final/; the VAEs come from RUN")
    p.add_argument("--train-levels", default=None, metavar="LEVELS",
                   help="with --init-from: train only these denoisers (comma list of motion, action, specific); "
                        "the GAT and the others stay as DIR has them")
    p.add_argument("--keep-words", action="store_true",
                   help="with --init-from: keep DIR's word bag as it is (default, when the GAT trains: the "
                        "training captions' words DIR has not seen are added, their embeddings starting at zero)")
    p.add_argument("--grow", action="store_true",
                   help="with --init-from: enlarge DIR's denoisers to the recipe's \"denoiser\" layers and ff "
                        "(the added layers and units start as identity, so training starts from what DIR draws)")
    p.add_argument("--lr", type=float, default=None, help="peak lr (overrides the config's)")
    args = p.parse_args(argv)
    if args.train_levels is not None:
        levels = [l.strip() for l in args.train_levels.split(",") if l.strip()]
        bad = [l for l in levels if l not in LEVELS]
        if bad or not levels:
            p.error(f"--train-levels {args.train_levels!r}: give a comma list of {', '.join(LEVELS)}")
        if args.init_from is None:
            p.error("--train-levels needs --init-from (the levels it does not train come from there)")
        args.train_levels = [l for l in LEVELS if l in levels]
    if args.grow and args.init_from is None:
        p.error("--grow needs --init-from (it enlarges that model's denoisers)")
    if args.stage in {f"vae_{l}" for l in LEVELS} or not args.stage or "/" in args.stage or args.stage.startswith("."):
        p.error(f"--stage {args.stage!r}: give a plain folder name that is not a VAE stage's, e.g. diffusion_specific")
    return args


# A decoder-only stage recomputes the latent scale from the same frozen encoder (last digits move,
# ~1e-10); an encoder that trained moves it by far more.
LATENT_SCALE_TOL = 1e-7


def vae_mismatch(vaes: dict, cfg: GuidedMotionConfig, any_tokens: bool = False) -> tuple[list[str], set[str]]:
    """Levels whose VAE in `vaes` is not the one `cfg`'s denoisers were trained on: (another
    architecture, another latent scale, i.e. an encoder that trained). `any_tokens`: another
    token count is not another architecture (an --init-from resamples the denoiser's tokens)."""
    import dataclasses

    arch, scale = [], set()
    for lvl in LEVELS:
        ours, theirs = vaes[lvl].cfg, cfg.vae(lvl)
        keep = {"num_tokens": theirs.num_tokens} if any_tokens else {}
        if dataclasses.replace(ours, latent_scale=theirs.latent_scale, **keep) != theirs:
            arch.append(lvl)
        if abs(ours.latent_scale - theirs.latent_scale) > LATENT_SCALE_TOL:
            scale.add(lvl)
    return arch, scale


WORD_BAG_MAX = 4000   # words a fine-tune's bag may hold (256-d rows: 1 M parameters at most)
WORD_EMB_KEY = "gat.words.emb.weight"


def extend_word_bag(words: list[str], new_words: list[str], state: dict) -> tuple[list[str], dict]:
    """`words` + the ones of `new_words` it lacks (in their order, up to WORD_BAG_MAX in all), and
    `state` with zero embedding rows for them (a text with none of them gets the bag it had)."""
    known = set(words)
    added = [w for w in new_words if w not in known][: max(0, WORD_BAG_MAX - len(words))]
    if not added:
        return list(words), state
    emb = state[WORD_EMB_KEY]
    if emb.shape[0] != len(words) + 1:
        raise ValueError(f"the word bag's embedding has {emb.shape[0]} rows for {len(words)} words (+1 padding)")
    state = dict(state)
    state[WORD_EMB_KEY] = torch.cat([emb, emb.new_zeros(len(added), emb.shape[1])])
    return list(words) + added, state


def load_init(path: Path, vaes: dict, train_levels) -> tuple[GuidedMotionConfig, dict, dict | None]:
    """The model config (with RUN's VAE configs put in), the GAT + denoiser weights and the diffusion
    stage's manifest summary of PATH, a model folder or a diffusion stage's final/. Refuses a level left untrained whose VAE, or whose previous
    level's VAE, is not the one PATH's denoiser was trained on."""
    from ..models.config import PREVIOUS_LEVEL
    from ..models.io import load_model

    path = Path(path)
    if (path / "manifest.json").is_file() and (path / "gat.safetensors").is_file():
        lm = load_model(path)
        cfg, model = lm.config, lm.model.float()
        init_stage = lm.manifest.get("stages", {}).get("diffusion")
    elif (path / "config.json").is_file() and (path / "model.safetensors").is_file():
        cfg = GuidedMotionConfig.from_json(path / "config.json")
        with torch.random.fork_rng(devices=[]):
            model = GuidedMotion(cfg)
        load_weights(path / "model.safetensors", Trainable(model))
        man = path / "manifest.json"
        init_stage = stage_summary(json.loads(man.read_text())) if man.is_file() else None
    else:
        raise SystemExit(f"--init-from {path}: neither a model folder (manifest.json + gat.safetensors) nor a "
                         "diffusion stage's final/ (config.json + model.safetensors)")
    trained = set(LEVELS if train_levels is None else train_levels)
    arch, changed = vae_mismatch(vaes, cfg, any_tokens=True)
    if arch:
        raise SystemExit(f"--init-from {path}: RUN's vae_{arch[0]} has another architecture than the one its "
                         "denoisers were trained on")
    stale = [l for l in LEVELS if l not in trained and ({l, PREVIOUS_LEVEL[l]} & changed)]
    if stale:
        raise SystemExit(f"--init-from {path}: RUN's VAEs {sorted(changed)} differ from the ones it was trained "
                         f"on (latent scale), so the {', '.join(stale)} denoiser(s) must train too "
                         f"(--train-levels {','.join(sorted(trained | set(stale), key=LEVELS.index))})")
    d = cfg.to_dict()
    for lvl in LEVELS:
        d[f"vae_{lvl}"] = vaes[lvl].cfg.to_dict()
    state = {k: v.detach().clone() for k, v in Trainable(model).state_dict().items()}
    d, state = retoken_denoisers(path, d, state, {l: vaes[l].cfg.num_tokens for l in LEVELS}, trained)
    return GuidedMotionConfig.from_dict(d), state, init_stage


def retoken_denoisers(path, d: dict, state: dict, tokens: dict, trained: set) -> tuple[dict, dict]:
    """A config dict and weights for VAEs with other token counts than PATH's denoisers had (a
    16-token VAE_s under a model trained on 8): the level's own token positions and the next
    level's positions of it resampled along the tokens (core.train.vae.resample_tokens). Both
    denoisers must train: they start from neighbouring tokens' positions, not trained ones."""
    from ..models.config import PREVIOUS_LEVEL
    from .vae import resample_tokens

    d, state = dict(d), dict(state)
    for lvl in LEVELS:
        old, new = d[f"denoiser_{lvl}"]["num_tokens"], tokens[lvl]
        if old == new:
            continue
        nxt = [l for l in LEVELS if PREVIOUS_LEVEL[l] == lvl]
        untrained = [l for l in [lvl, *nxt] if l not in trained]
        if untrained:
            raise SystemExit(f"--init-from {path}: RUN's vae_{lvl} has {new} latent tokens, its denoiser {old}, so the "
                             f"{', '.join(untrained)} denoiser(s) must train too (leave out --train-levels, or name them)")
        d[f"denoiser_{lvl}"] = {**d[f"denoiser_{lvl}"], "num_tokens": new}
        state[f"denoisers.{lvl}.latent_pos"] = resample_tokens(state[f"denoisers.{lvl}.latent_pos"], new)
        for l in nxt:
            d[f"denoiser_{l}"] = {**d[f"denoiser_{l}"], "prev_tokens": new}
            state[f"denoisers.{l}.prev_pos"] = resample_tokens(state[f"denoisers.{l}.prev_pos"], new)
    return d, state


GROWABLE = ("layers", "ff")   # what --grow may enlarge; the width and heads stay DIR's


def grow_denoisers(d: dict, state: dict, sizes: dict, seed: int = 0) -> tuple[dict, dict]:
    """A config dict and weights with each denoiser enlarged to `sizes` (the recipe's "denoiser":
    more layers, a wider feed-forward) and computing what it computed before: a new layer's
    attention output and second feed-forward projection start at zero, so the pre-norm residual
    block passes its input through; a layer's new feed-forward units have zero outgoing weights.
    Every new parameter still gets a gradient, so the capacity is there from the first step."""
    fixed = {k: sizes[k] for k in ("width", "heads") if k in sizes}
    d, state = dict(d), dict(state)
    gen = torch.Generator().manual_seed(seed)
    for lvl in LEVELS:
        old = d[f"denoiser_{lvl}"]
        bad = [k for k, v in fixed.items() if v != old[k]]
        if bad:
            raise SystemExit(f"--grow: the recipe's denoiser {bad[0]} {fixed[bad[0]]} is not the {lvl} denoiser's "
                             f"{old[bad[0]]}; --grow adds layers and feed-forward units, it does not widen")
        new = {k: int(sizes.get(k, old[k])) for k in GROWABLE}
        smaller = [k for k in GROWABLE if new[k] < old[k]]
        if smaller:
            raise SystemExit(f"--grow: the recipe's denoiser {smaller[0]} {new[smaller[0]]} is below the {lvl} "
                             f"denoiser's {old[smaller[0]]}; --grow only enlarges")
        w, f_old, f_new = old["width"], old["ff"], new["ff"]
        pre = f"denoisers.{lvl}.encoder.layers."
        for i in range(old["layers"] if f_new > f_old else 0):
            k = f"{pre}{i}."
            lin1 = torch.empty(f_new - f_old, w)
            torch.nn.init.kaiming_uniform_(lin1, a=5 ** 0.5, generator=gen)  # nn.Linear's own init
            state[k + "linear1.weight"] = torch.cat([state[k + "linear1.weight"], lin1.to(state[k + "linear1.weight"])])
            state[k + "linear1.bias"] = torch.cat([state[k + "linear1.bias"], state[k + "linear1.bias"].new_zeros(f_new - f_old)])
            state[k + "linear2.weight"] = torch.cat([state[k + "linear2.weight"],
                                                     state[k + "linear2.weight"].new_zeros(w, f_new - f_old)], 1)
        for i in range(old["layers"], new["layers"]):
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(seed * 1000 + i)
                layer = torch.nn.TransformerEncoderLayer(w, old["heads"], f_new, old["dropout"], activation="gelu",
                                                         batch_first=True, norm_first=True)
            for name in ("self_attn.out_proj.weight", "self_attn.out_proj.bias", "linear2.weight", "linear2.bias"):
                torch.nn.init.zeros_(layer.get_parameter(name))
            for name, v in layer.state_dict().items():
                state[f"{pre}{i}.{name}"] = v.detach().clone()
        d[f"denoiser_{lvl}"] = {**old, **new}
    return d, state


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    check_run_arguments(args)  # before the caches are built
    if args.run and args.out and args.run != args.out:
        raise SystemExit("give --run or --out, not two different folders")
    run, data = Path(args.run or args.out or "runs/default"), Path(args.data)
    if not data.is_dir():
        raise SystemExit(f"data folder not found: {data} (build it with `python -m core.data build-bandai --out {data}`)")
    device = ("cuda" if torch.cuda.is_available() else "cpu") if args.device == "auto" else args.device
    rank, world, local_rank = dist_info()
    if world > 1:
        dist.init_process_group("nccl" if device.startswith("cuda") else "gloo")
        if device.startswith("cuda"):
            device = f"cuda:{local_rank}"
            torch.cuda.set_device(device)
    out_dir = run / args.stage
    out_dir.mkdir(parents=True, exist_ok=True)
    log = RunLog(out_dir / "train.log", rank)
    vaes = load_vaes(run)
    cfg, tcfg = load_recipe(args.config, {l: v.cfg for l, v in vaes.items()})
    init_state = init_stage = None
    if args.init_from is not None:  # the model config is DIR's; the recipe gives the training settings
        cfg, init_state, init_stage = load_init(Path(args.init_from), vaes, args.train_levels)
        if args.grow:
            sizes = json.loads(Path(args.config).read_text()).get("denoiser", {})
            d, init_state = grow_denoisers(cfg.to_dict(), init_state, sizes, seed=tcfg.seed)
            cfg = GuidedMotionConfig.from_dict(d)
    if args.lr is not None:
        tcfg.lr = args.lr
    if args.seed is not None:
        tcfg.seed = args.seed
    if args.threads is not None:
        tcfg.threads = args.threads
    if tcfg.threads:
        torch.set_num_threads(tcfg.threads)
    seed_everything(tcfg.seed)
    train = build_cache(run, data, "train", vaes, cfg.text_encoder, log=log)
    val = build_cache(run, data, "val", vaes, cfg.text_encoder, log=log) if (data / "val.txt").is_file() else None
    if init_state is None:
        cfg.length = fit_length_rule(train, cfg.length)
    log(f"[diffusion] length rule: {cfg.length.to_dict()}")
    if tcfg.vocab_min_count > 0 and init_state is None:
        from ..models.words import build_vocabulary
        cfg.words = build_vocabulary([g.text for g in train.graphs], tcfg.vocab_min_count)
        log(f"[diffusion] word bag: {len(cfg.words)} words, e.g. {cfg.words[:12]}")
    elif tcfg.vocab_min_count > 0 and cfg.words and not args.keep_words and args.train_levels is None:
        # Starting from a model trained on other captions: their new words get rows of their own, or
        # "jump" and "squat" would reach the model only through the frozen sentence features.
        from ..models.words import build_vocabulary
        old = len(cfg.words)
        cfg.words, init_state = extend_word_bag(
            cfg.words, build_vocabulary([g.text for g in train.graphs], tcfg.vocab_min_count, max_size=WORD_BAG_MAX),
            init_state)
        log(f"[diffusion] word bag: {old} words from {args.init_from} + {len(cfg.words) - old} new, "
            f"e.g. {cfg.words[old:old + 12]}")
    torch.manual_seed(tcfg.seed)
    model = GuidedMotion(cfg)
    for lvl in LEVELS:
        model.vaes[lvl].load_state_dict(vaes[lvl].state_dict())
    if init_state is None:
        # Centre and scale the frozen text features per node kind (training captions' statistics).
        model.gat.set_input_statistics(train.feats, [g.node_kinds for g in train.graphs])
    else:
        Trainable(model).load_state_dict(init_state)
        log(f"[diffusion] initialised from {args.init_from}; training {', '.join(args.train_levels or LEVELS)}")
    trainer = DiffusionTrainer(cfg, tcfg, model, train, val, out_dir, data_dir=data, resume=args.resume,
                               train_levels=args.train_levels, init_from=args.init_from, init_stage=init_stage,
                               device=device, command=[Path(sys.executable).name, "-m", "core.train", "diffusion",
                                                       *(sys.argv[2:] if argv is None else argv)], log=log)
    trainer.vocabulary = vocabulary_summary(train)
    metrics = trainer.train(epochs=args.epochs, max_minutes=args.max_minutes, max_steps=args.max_steps,
                            restart_lr=args.restart_lr)
    log(f"[diffusion] done: epoch {metrics['epoch']} step {metrics['step']} val {metrics['val']} -> {out_dir / 'final'}")
    if world > 1:
        dist.destroy_process_group()
    return 0
