"""Train the evaluator contrastively on a dataset's training split (resumable, time-boxed).

    python -m core.eval.train_evaluator --data .cache/datasets/bandai --out models/evaluator \
        --config configs/evaluator.json --minutes 8

The checkpoint (weights, AdamW state, data position, elapsed time) is written to `--work` after
every epoch and when the time budget runs out; rerunning the same command resumes from it. The
epoch with the best validation R-Precision (Top-1 + Top-2 + Top-3) is what lands in `--out`.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import platform
import subprocess
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from core.eval import metrics
from core.eval.evaluator import Evaluator, EvaluatorConfig, duplicate_mask, info_nce

ROOT = Path(__file__).resolve().parents[2]
DATA_LICENCE = (
    "The evaluator's weights were trained on the Bandai-Namco Research Motion Dataset and inherit its\n"
    "licence: Creative Commons Attribution-NonCommercial 4.0 International (CC BY-NC 4.0),\n"
    "https://creativecommons.org/licenses/by-nc/4.0/ . Non-commercial use only.\n\n"
    "Cite: Kobayashi, M., Liao, C.-C., Inoue, K., Yojima, S., Takahashi, M. Motion Capture Dataset for\n"
    "Practical Use of AI-based Motion Editing and Stylization. arXiv:2306.08861, 2023.\n"
)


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


def _data_hash(root: Path) -> str:
    h = hashlib.sha256()
    for name in ("train.txt", "val.txt", "test.txt", "Mean.npy", "Std.npy", "meta.json"):
        p = root / name
        if p.is_file():
            h.update(name.encode())
            h.update(p.read_bytes())
    return h.hexdigest()[:16]


def _git_commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                              timeout=10).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


# ----------------------------------------------------------------------------- checkpoint
def _save_ckpt(work: Path, model: Evaluator, opt: torch.optim.Optimizer, state: dict) -> None:
    from safetensors.torch import save_file

    work.mkdir(parents=True, exist_ok=True)
    save_file({k: v.detach().contiguous().clone() for k, v in model.state_dict().items()}, str(work / "model.safetensors"))
    osd = opt.state_dict()
    flat = {f"{i}.{k}": v.detach().contiguous().clone().reshape(v.shape) for i, s in osd["state"].items()
            for k, v in s.items() if torch.is_tensor(v)}
    if flat:
        save_file(flat, str(work / "optim.safetensors"))
    save_file({"torch": torch.get_rng_state()}, str(work / "rng.safetensors"))  # dropout draws resume exactly
    groups = [{k: v for k, v in g.items()} for g in osd["param_groups"]]
    tmp = work / "state.json.tmp"
    tmp.write_text(json.dumps({**state, "param_groups": groups}, indent=2))
    tmp.replace(work / "state.json")  # written last: a checkpoint is complete only once this exists


def _load_ckpt(work: Path, model: Evaluator, opt: torch.optim.Optimizer) -> dict | None:
    from safetensors.torch import load_file

    if not (work / "state.json").is_file():
        return None
    state = json.loads((work / "state.json").read_text())
    model.load_state_dict(load_file(str(work / "model.safetensors")))
    per_param: dict[int, dict] = {}
    if (work / "optim.safetensors").is_file():
        for key, v in load_file(str(work / "optim.safetensors")).items():
            i, name = key.split(".", 1)
            per_param.setdefault(int(i), {})[name] = v
    opt.load_state_dict({"state": per_param, "param_groups": state.pop("param_groups")})
    if (work / "rng.safetensors").is_file():
        torch.set_rng_state(load_file(str(work / "rng.safetensors"))["torch"])
    return state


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
def train(data, out, *, cfg: EvaluatorConfig | None = None, work=None, minutes: float = 8.0,
          max_epochs: int = 200, batch_size: int = 128, lr: float = 3e-4, weight_decay: float = 0.01,
          dup_threshold: float = 0.995, seed: int = 0, threads: int | None = 1, encode_sentences=None,
          train_items=None, val_items=None, command: str | None = None, log=print) -> dict:
    """Train (or resume) and write the best epoch's evaluator to `out`. Returns the manifest.

    `train_items` / `val_items` (lists of dataset items) may be given instead of reading `data`;
    `encode_sentences` defaults to `core.text.TextEncoder(cfg.text_encoder).encode_sentences`.
    """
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
    sentences = SentenceCache(encode_sentences)

    mean = np.load(data / "Mean.npy", allow_pickle=False) if (data / "Mean.npy").is_file() else None
    std = np.load(data / "Std.npy", allow_pickle=False) if (data / "Std.npy").is_file() else None
    torch.manual_seed(seed)
    model = Evaluator(cfg, mean, std)
    opt = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=weight_decay)
    recipe = {"config": asdict(cfg), "batch_size": batch_size, "lr": lr, "seed": seed, "n_train": len(train_items)}
    if (work / "state.json").is_file():
        made_with = json.loads((work / "state.json").read_text()).get("recipe")
        if made_with != recipe:
            raise ValueError(f"the checkpoint in {work} was made with another recipe ({made_with}); "
                             "resume with the same settings, or start over with --fresh")
    state = _load_ckpt(work, model, opt)
    if state is None:
        state = {"epoch": 0, "batch": 0, "elapsed_s": 0.0, "best": None, "history": [], "steps": 0,
                 "recipe": recipe}
    else:
        log(f"resumed from {work}: epoch {state['epoch']}, batch {state['batch']}, {state['elapsed_s']:.0f} s done")
    budget = minutes * 60.0
    model.train()
    bs = min(batch_size, len(train_items))
    n_batches = len(train_items) // bs
    stop = False
    while state["epoch"] < max_epochs and not stop:
        epoch = state["epoch"]
        order = torch.randperm(len(train_items), generator=torch.Generator().manual_seed(seed * 100_003 + epoch))
        losses = []
        for b in range(state["batch"], n_batches):
            if state["elapsed_s"] >= budget:
                stop = True
                break
            t0 = time.monotonic()
            chunk = [train_items[i] for i in order[b * bs:(b + 1) * bs].tolist()]
            x, mask = _pad([it["features"] for it in chunk])
            # caption choice depends only on (seed, epoch, batch): a resumed run sees the same data
            emb = sentences(_pick_captions(chunk, np.random.default_rng([seed, epoch, b])))
            mz = model.encode_motion_normalized(x, mask)
            tz = model.encode_text_embeddings(emb)
            dup = duplicate_mask(emb, dup_threshold, labels=[clip_label(it["name"]) for it in chunk])
            loss = info_nce(mz, tz, cfg.temperature, dup)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            opt.step()
            losses.append(float(loss.detach()))
            state["batch"] = b + 1
            state["steps"] += 1
            state["elapsed_s"] += time.monotonic() - t0
            if state["steps"] % 20 == 0:
                log(f"epoch {epoch + 1} batch {b + 1}/{n_batches} loss {np.mean(losses[-20:]):.3f} "
                    f"({state['elapsed_s']:.0f} s trained)")
        if state["batch"] >= n_batches:  # epoch complete
            state["epoch"] += 1
            state["batch"] = 0
            record = {"epoch": state["epoch"], "loss": float(np.mean(losses)) if losses else None,
                      "elapsed_s": round(state["elapsed_s"], 1)}
            if val_items:
                record["val"] = validate(model, val_items, sentences, seed)
                v = record["val"]  # all three R-Precisions count; MM-Dist breaks ties
                score = v["top1"] + v["top2"] + v["top3"] - 1e-3 * v["mm_dist"]
            else:
                score = -record["loss"]
            if state["best"] is None or score > state["best"]["score"]:
                state["best"] = {"score": score, "epoch": state["epoch"], "record": record}
                model.save(out)
            state["history"].append(record)
            log(json.dumps(record))
        _save_ckpt(work, model, opt, state)
    if state["best"] is None:  # budget ran out inside the first epoch: keep what there is
        model.save(out)
        state["best"] = {"score": None, "epoch": state["epoch"], "record": None}
        _save_ckpt(work, model, opt, state)
    manifest = {
        "what": "GuidedMotion evaluator: text-motion feature space for R-Precision/FID/MM-Dist/Diversity/MModality",
        "command": command or "core.eval.train_evaluator.train(...) from Python",
        "commit": _git_commit(),
        "data": str(data),
        "data_hash": _data_hash(data),
        "n_train": len(train_items), "n_val": len(val_items),
        "config": asdict(cfg),
        "training": {"batch_size": bs, "lr": lr, "weight_decay": weight_decay, "dup_threshold": dup_threshold,
                     "seed": seed, "threads": threads, "minutes_budget": minutes, "epochs_done": state["epoch"],
                     "steps": state["steps"], "train_seconds": round(state["elapsed_s"], 1),
                     "wall_seconds_this_run": round(time.monotonic() - t_start, 1)},
        "best_epoch": state["best"]["epoch"], "best": state["best"]["record"],
        "history": state["history"],
        "torch": torch.__version__, "python": platform.python_version(),
        "licence": "CC BY-NC 4.0 (inherited from the Bandai-Namco data; see LICENSE)",
    }
    model_best = Evaluator.from_pretrained(out)
    model_best.save(out, manifest)
    (out / "LICENSE").write_text(DATA_LICENCE)
    return manifest


def main(argv=None) -> int:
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
