"""Train the evaluator contrastively on a dataset's training split (resumable, time-boxed).

    python -m core.eval.train_evaluator --data .cache/datasets/bandai --out models/evaluator \
        --config configs/evaluator.json --minutes 8

The loop is core.train.loop.TrainLoop, like the VAE and diffusion stages': the checkpoint
(core.train.common's format: weights, AdamW state, RNG, data position, training time, the epoch
records) is written to `--work`/checkpoint every few minutes, after every epoch and when the time
budget runs out; rerunning the same command resumes from it. Each epoch logs its mean loss (and
the val R-Precision). The epoch with the best validation R-Precision (Top-1 + Top-2 + Top-3) is
what lands in `--out`.
"""
from __future__ import annotations

import argparse
import json
import platform
import logging
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from core.eval import metrics
from core.eval.evaluator import Evaluator, EvaluatorConfig, duplicate_mask, info_nce
# One training loop and one checkpoint / manifest format for every trained part of the project.
from core.train.common import atomic_write_json, data_hash, find_checkpoint, git_commit, save_checkpoint
from core.train.export import CMU_LICENSE, trained_on_cmu
from core.train.loop import TrainLoop, resume_checkpoint

_log = logging.getLogger(__name__)

ROOT = Path(__file__).resolve().parents[2]
DATA_LICENCE = (
    "The evaluator's weights were trained on the Bandai-Namco Research Motion Dataset and inherit its\n"
    "licence: Creative Commons Attribution-NonCommercial 4.0 International (CC BY-NC 4.0),\n"
    "https://creativecommons.org/licenses/by-nc/4.0/ . Non-commercial use only.\n\n"
    "Cite: Kobayashi, M., Liao, C.-C., Inoue, K., Yojima, S., Takahashi, M. Motion Capture Dataset for\n"
    "Practical Use of AI-based Motion Editing and Stylization. arXiv:2306.08861, 2023.\n"
)


def evaluator_licence(data) -> str:
    """The evaluator's LICENSE: the Bandai-Namco terms, plus the CMU credits and the descriptions'
    terms when DATA holds the CMU build (the same lines as a model's)."""
    return DATA_LICENCE + (CMU_LICENSE if trained_on_cmu(data) else "")


class SentenceCache:
    """Frozen sentence embeddings, computed once per distinct caption."""

    def __init__(self, encode):
        self.encode = encode
        self.cache: dict[str, torch.Tensor] = {}

    def __call__(self, texts) -> torch.Tensor:
        todo = sorted({t for t in texts if t not in self.cache})
        if todo:
            emb = self.encode(todo).float()
            self.cache.update(zip(todo, emb))
        return torch.stack([self.cache[t] for t in texts])


# ----------------------------------------------------------------------------- evaluation
@torch.no_grad()
def validate(model: Evaluator, items: list[dict], sentences: SentenceCache, seed: int = 0) -> dict:
    """R-Precision / MM-Dist of the evaluator on held-out (normalised) items, one caption each."""
    model.eval()
    zs = []
    for s in range(0, len(items), 64):
        chunk = items[s:s + 64]
        x, mask = _pad([it["features"] for it in chunk])
        zs.append(model.encode_motion_normalized(x, mask))
    mz = torch.cat(zs).double().numpy()
    tz = model.encode_text_embeddings(sentences([it["text"] for it in items])).double().numpy()
    reps = [metrics.r_precision(mz, tz, rng=np.random.default_rng(seed + r)) for r in range(5)]
    top = np.mean([r.top_k for r in reps], axis=0)
    model.train()
    return {"top1": float(top[0]), "top2": float(top[1]), "top3": float(top[2]),
            "mm_dist": float(np.mean([r.mm_dist for r in reps])), "n": len(items)}


def _pad(feats) -> tuple[torch.Tensor, torch.Tensor]:
    t = max(len(f) for f in feats)
    x = torch.zeros(len(feats), t, feats[0].shape[-1])
    mask = torch.zeros(len(feats), t, dtype=torch.bool)
    for i, f in enumerate(feats):
        x[i, : len(f)] = torch.as_tensor(np.asarray(f, dtype=np.float32))
        mask[i, : len(f)] = True
    return x, mask


def _load_split(root: Path, split: str, max_frames: int) -> list[dict]:
    """Every item of a split, read once (features normalised), with all its captions."""
    from core.data import MotionTextDataset

    ds = MotionTextDataset(root, split, max_frames=max_frames)
    items = []
    for i in range(len(ds)):
        it = dict(ds[i])
        it["features"] = np.asarray(it["features"], dtype=np.float16)  # half the memory; widened per batch
        it["captions"] = list(it.get("captions") or [it["text"]])
        items.append(it)
    return items


def clip_label(name: str) -> str | None:
    """Content + style of a single Bandai-Namco clip ("dataset-1_walk_proud_001..." -> "walk_proud"):
    clips sharing it have equivalent captions, so they are not each other's negatives. None for
    compositions and other datasets (only caption similarity filters those)."""
    parts = name.split("@")[0].split("_")
    if len(parts) < 3 or not parts[0].lstrip("M").startswith("dataset-"):
        return None
    content = parts[1]
    if parts[0].startswith("M"):  # a mirrored clip: its left is the source's right
        content = "-".join({"left": "right", "right": "left"}.get(w, w) for w in content.split("-"))
    return f"{content}_{parts[2]}"


def _pick_captions(chunk, rng: np.random.Generator) -> list[str]:
    return [it["captions"][rng.integers(len(it["captions"]))] if it.get("captions") else it["text"]
            for it in chunk]


# ----------------------------------------------------------------------------- training
@dataclass
class EvaluatorTrainConfig:
    """The evaluator's recipe in the fields core.train.loop.TrainLoop reads (a constant lr: no
    warm-up, no cosine, as the shipped evaluator was trained)."""
    batch_size: int = 128
    lr: float = 3e-4
    weight_decay: float = 0.01
    dup_threshold: float = 0.995
    seed: int = 0
    epochs: int = 200
    grad_clip: float = 1.0
    warmup_steps: int = 0
    lr_schedule: str = "constant"
    schedule_steps: int = 0
    lr_min: float = 0.0
    checkpoint_minutes: float = 3.0
    log_every: int = 20       # progress line every N steps
    export_minutes: float = 0.0  # the manifest is rewritten at every epoch end


class EvaluatorTrainer:
    """The contrastive training as a core.train.loop.TrainTask: the loop owns the epochs, the lr,
    the time limit, the checkpoints (core.train.common's format, in `work`/checkpoint) and the
    epoch records; this holds the model, one step, the validation and the best-epoch export."""

    def __init__(self, cfg: EvaluatorConfig, tcfg: EvaluatorTrainConfig, train_items: list[dict],
                 val_items: list[dict], sentences: SentenceCache, out: Path, work: Path, *, data: Path,
                 mean=None, std=None, minutes: float, threads: int | None, command: str | None, log=None):
        self.cfg, self.tcfg = cfg, tcfg
        self.train_items, self.val_items, self.sentences = train_items, val_items, sentences
        self.out, self.work, self.data = out, work, data
        self.minutes, self.threads, self.command = minutes, threads, command
        self.log = log or _log.info
        self.device = torch.device("cpu")
        self.bs = min(tcfg.batch_size, len(train_items))
        self.labels = [clip_label(it["name"]) for it in train_items]
        self.t_start = time.monotonic()
        torch.manual_seed(tcfg.seed)
        self.model = Evaluator(cfg, mean, std)
        self.opt = torch.optim.AdamW(self.model.parameters(), lr=tcfg.lr, weight_decay=tcfg.weight_decay)
        recipe = {"config": asdict(cfg), "batch_size": tcfg.batch_size, "lr": tcfg.lr,
                  "weight_decay": tcfg.weight_decay, "dup_threshold": tcfg.dup_threshold, "seed": tcfg.seed,
                  "n_train": len(train_items)}
        self.state = {"epoch": 0, "batch": 0, "step": 0, "train_seconds": 0.0, "history": [], "best": None,
                      "recipe": recipe}
        self.loop = TrainLoop(self, name="evaluator")
        if (work / "state.json").is_file() and find_checkpoint(self.ckpt_dir) is None:
            raise ValueError(f"{work} holds a checkpoint of the older evaluator trainer, which cannot be "
                             "resumed; delete it, or start over with --fresh")
        found = find_checkpoint(self.ckpt_dir)
        if found is not None:
            made_with = json.loads((found / "state.json").read_text()).get("state", {}).get("recipe")
            if made_with != recipe:
                raise ValueError(f"the checkpoint in {work} was made with another recipe ({made_with}); "
                                 "resume with the same settings, or start over with --fresh")
            self.state.update(resume_checkpoint(self.ckpt_dir, model=self.model, optimizer=self.opt))
            st = self.state
            log(f"resumed from {self.ckpt_dir}: epoch {st['epoch']}, batch {st['batch']}, "
                f"{st['train_seconds']:.0f} s done")
        self.model.train()

    @property
    def ckpt_dir(self) -> Path:
        return self.work / "checkpoint"

    def save(self) -> None:
        save_checkpoint(self.ckpt_dir, model=self.model, optimizer=self.opt, state=self.state)

    def epoch_batches(self, epoch: int) -> list[list[int]]:
        order = torch.randperm(len(self.train_items),
                               generator=torch.Generator().manual_seed(self.tcfg.seed * 100_003 + epoch)).tolist()
        return [order[b * self.bs:(b + 1) * self.bs] for b in range(len(self.train_items) // self.bs)]

    def train_step(self, idx: list[int], epoch: int, batch: int) -> dict[str, float]:
        chunk = [self.train_items[i] for i in idx]
        x, mask = _pad([it["features"] for it in chunk])
        # caption choice depends only on (seed, epoch, batch): a resumed run sees the same data
        emb = self.sentences(_pick_captions(chunk, np.random.default_rng([self.tcfg.seed, epoch, batch])))
        mz = self.model.encode_motion_normalized(x, mask)
        tz = self.model.encode_text_embeddings(emb)
        dup = duplicate_mask(emb, self.tcfg.dup_threshold, labels=[self.labels[i] for i in idx])
        loss = info_nce(mz, tz, self.cfg.temperature, dup)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.tcfg.grad_clip)
        self.opt.step()
        return {"loss": float(loss.detach())}

    def validate(self) -> dict:
        return validate(self.model, self.val_items, self.sentences, self.tcfg.seed) if self.val_items else {}

    def epoch_done(self, rec: dict) -> None:
        """The epoch with the best val R-Precision (Top-1 + Top-2 + Top-3; MM-Dist breaks ties),
        or without val data the lowest loss, is what lands in `out`."""
        v = rec["val"]
        score = v["top1"] + v["top2"] + v["top3"] - 1e-3 * v["mm_dist"] if v else -rec["train"]["loss"]
        best = self.state["best"]
        if best is None or score > best["score"]:
            self.state["best"] = {"score": score, "epoch": rec["epoch"], "record": _record(rec)}
            self.model.save(self.out)

    def format_epoch(self, rec: dict, lr: float) -> str:
        v = rec["val"]
        val = (f" | val top1={v['top1']:.3f} top2={v['top2']:.3f} top3={v['top3']:.3f} "
               f"mm_dist={v['mm_dist']:.3f}") if v else ""
        return (f"epoch {rec['epoch']} step {rec['step']} {rec['seconds']:.0f}s lr={lr:.2e} | "
                f"loss={rec['train']['loss']:.4f}{val}")

    def train(self, epochs: int) -> dict:
        """Train to `epochs` (absolute) within what is left of the `minutes` budget (over all runs)."""
        left = self.minutes - self.state["train_seconds"] / 60.0
        if left <= 0:
            self.log(f"[evaluator] time budget of {self.minutes} min spent ({self.state['train_seconds']:.0f} s trained)")
            return self.export(final=True)
        return self.loop.run(epochs=epochs, max_minutes=left)

    def export(self, final: bool = True) -> dict:
        """The manifest (and LICENSE) beside the best epoch's weights in `out`; returns the manifest.
        Writes JSON only (no module is built), so the RNG a checkpoint stored stays where it was."""
        st = self.state
        if final and st["best"] is None:  # the budget ran out inside the first epoch: keep what there is
            self.model.save(self.out)
            st["best"] = {"score": None, "epoch": st["epoch"], "record": None}
            self.save()
        if st["best"] is None:
            return {}
        tcfg, licence = self.tcfg, evaluator_licence(self.data)
        cmu = licence != DATA_LICENCE   # the CMU lines were added
        manifest = {
            "what": "GuidedMotion evaluator: text-motion feature space for R-Precision/FID/MM-Dist/Diversity/MModality",
            "command": self.command or "core.eval.train_evaluator.train(...) from Python",
            "commit": git_commit(),
            "data": str(self.data),
            "data_hash": data_hash(self.data),
            "n_train": len(self.train_items), "n_val": len(self.val_items),
            "config": asdict(self.cfg),
            "training": {"batch_size": self.bs, "lr": tcfg.lr, "weight_decay": tcfg.weight_decay,
                         "dup_threshold": tcfg.dup_threshold, "seed": tcfg.seed, "threads": self.threads,
                         "minutes_budget": self.minutes, "epochs_done": st["epoch"], "steps": st["step"],
                         "train_seconds": round(st["train_seconds"], 1),
                         "wall_seconds_this_run": round(time.monotonic() - self.t_start, 1),
                         "checkpoint": str(self.ckpt_dir)},
            "best_epoch": st["best"]["epoch"], "best": st["best"]["record"],
            "history": [_record(r) for r in st["history"]],
            "torch": torch.__version__, "python": platform.python_version(),
            "licence": "CC BY-NC 4.0 (inherited from the Bandai-Namco data"
                       + (" and the CMU descriptions' non-commercial terms" if cmu else "") + "; see LICENSE)",
        }
        atomic_write_json(self.out / "manifest.json", manifest)
        (self.out / "LICENSE").write_text(licence)
        return manifest


def _record(rec: dict) -> dict:
    """A loop epoch record in the manifest's form (the shipped models/evaluator's: epoch, loss,
    elapsed_s, val)."""
    out = {"epoch": rec["epoch"], "step": rec["step"], "loss": rec["train"].get("loss"), "elapsed_s": rec["seconds"]}
    if rec["val"]:
        out["val"] = rec["val"]
    return out


def train(data, out, *, cfg: EvaluatorConfig | None = None, work=None, minutes: float = 8.0,
          max_epochs: int = 200, batch_size: int = 128, lr: float = 3e-4, weight_decay: float = 0.01,
          dup_threshold: float = 0.995, seed: int = 0, threads: int | None = 1, encode_sentences=None,
          train_items=None, val_items=None, command: str | None = None, log=None) -> dict:
    """Train (or resume) and write the best epoch's evaluator to `out`. Returns the manifest.

    `train_items` / `val_items` (lists of dataset items) may be given instead of reading `data`;
    `encode_sentences` defaults to `core.text.TextEncoder(cfg.text_encoder).encode_sentences`.
    """
    log = log or _log.info
    prev_threads = torch.get_num_threads()
    if threads:
        torch.set_num_threads(threads)
    try:
        return _train(data, out, cfg=cfg, work=work, minutes=minutes, max_epochs=max_epochs,
                      batch_size=batch_size, lr=lr, weight_decay=weight_decay, dup_threshold=dup_threshold,
                      seed=seed, threads=threads, encode_sentences=encode_sentences, train_items=train_items,
                      val_items=val_items, command=command, log=log)
    finally:
        torch.set_num_threads(prev_threads)  # leave the caller's process as it was


def _train(data, out, *, cfg, work, minutes, max_epochs, batch_size, lr, weight_decay, dup_threshold,
           seed, threads, encode_sentences, train_items, val_items, command, log) -> dict:
    t_start = time.monotonic()
    cfg = cfg or EvaluatorConfig()
    data = Path(data)
    out = Path(out)
    work = Path(work) if work else ROOT / ".cache" / "train_evaluator" / out.name
    if train_items is None:
        train_items = _load_split(data, "train", cfg.max_frames)
    if val_items is None:
        val_items = _load_split(data, "val", cfg.max_frames) if (data / "val.txt").is_file() else []
    log(f"data: {len(train_items)} train / {len(val_items)} val items ({time.monotonic() - t_start:.0f} s to read)")
    if len(train_items) < 2:
        raise ValueError(f"need at least 2 training clips, found {len(train_items)} in {data}")
    if encode_sentences is None:
        from core.text import TextEncoder

        encode_sentences = TextEncoder(cfg.text_encoder).encode_sentences
    mean = np.load(data / "Mean.npy", allow_pickle=False) if (data / "Mean.npy").is_file() else None
    std = np.load(data / "Std.npy", allow_pickle=False) if (data / "Std.npy").is_file() else None
    tcfg = EvaluatorTrainConfig(batch_size=batch_size, lr=lr, weight_decay=weight_decay,
                                dup_threshold=dup_threshold, seed=seed, epochs=max_epochs)
    trainer = EvaluatorTrainer(cfg, tcfg, train_items, val_items, SentenceCache(encode_sentences), out, work,
                               data=data, mean=mean, std=std, minutes=minutes, threads=threads, command=command,
                               log=log)
    return trainer.train(max_epochs)


def main(argv=None) -> int:
    from core.log import setup_console

    ap = argparse.ArgumentParser(prog="python -m core.eval.train_evaluator", description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, help="HumanML3D-layout dataset folder (train.txt, val.txt, Mean.npy ...)")
    ap.add_argument("--out", default=str(ROOT / "models" / "evaluator"))
    ap.add_argument("--config", default=None, help="EvaluatorConfig JSON (default: configs/evaluator.json if present)")
    ap.add_argument("--work", default=None, help="checkpoint folder (default .cache/train_evaluator/<out name>)")
    ap.add_argument("--minutes", type=float, default=8.0, help="training time budget over all runs")
    ap.add_argument("--epochs", type=int, default=200)
    ap.add_argument("--batch-size", type=int, default=128)
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--dup-threshold", type=float, default=0.995,
                    help="captions whose sentence embeddings have cosine >= this are not negatives of each other")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (1 when other training shares the CPU)")
    ap.add_argument("--fresh", action="store_true", help="ignore an existing checkpoint in --work")
    args = ap.parse_args(argv)
    setup_console()  # progress and the epoch lines on stdout, as before the JSON summary
    cfg_path = Path(args.config) if args.config else ROOT / "configs" / "evaluator.json"
    cfg = EvaluatorConfig.from_json(cfg_path.read_text()) if cfg_path.is_file() else EvaluatorConfig()
    if args.fresh and args.work:
        raise SystemExit("--fresh with --work: delete the checkpoint folder yourself (refusing to remove it)")
    work = args.work
    if args.fresh:
        work = str(ROOT / ".cache" / "train_evaluator" / f"{Path(args.out).name}-{int(time.time())}")
    try:
        m = train(args.data, args.out, cfg=cfg, work=work, minutes=args.minutes, max_epochs=args.epochs,
                  batch_size=args.batch_size, lr=args.lr, dup_threshold=args.dup_threshold, seed=args.seed,
                  threads=args.threads,
                  command="python -m core.eval.train_evaluator " + " ".join(argv if argv is not None else sys.argv[1:]))
    except (ValueError, FileNotFoundError) as e:
        print(f"train_evaluator: {e}", file=sys.stderr)
        return 2
    print(json.dumps({"out": args.out, "best_epoch": m["best_epoch"], "best": m["best"]}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
