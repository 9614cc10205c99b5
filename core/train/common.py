"""Checkpoint, weight-loading, manifest and seeding helpers shared by every training stage.

Layout of one stage folder (``runs/default/vae_motion`` etc.):
    checkpoint/state.safetensors   model + optimizer tensors + torch RNG states (resumable)
    checkpoint/state.json          epoch, step, losses, optimizer scalars, python/numpy RNG
    final/config.json, final/model.safetensors, final/manifest.json   (usable model)

Nothing here is pickled: tensors go to safetensors, everything else to JSON.
"""
from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
import os
import platform
import random
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch
from safetensors import safe_open
from safetensors.torch import load_file, save_file

from core.models.weights import (  # noqa: F401  (re-exported: the trainers import them from here)
    WeightsError, _cpu_tensors, atomic_write_bytes, atomic_write_json, load_weights, read_safetensors_metadata,
    save_weights,
)

REPO_ROOT = Path(__file__).resolve().parents[2]
# Files whose content identifies a dataset build (HumanML3D layout + our meta.json).
DATA_HASH_FILES = ("meta.json", "Mean.npy", "Std.npy", "train.txt", "val.txt", "test.txt")


class CheckpointError(RuntimeError):
    """A checkpoint folder is missing or unreadable."""


# --------------------------------------------------------------------------- learning rate

def lr_at(cfg, step: int, total: int, peak: float | None = None) -> float:
    """Linear warm-up to the peak (cfg.lr unless `peak` is given, e.g. a warm restart's), then
    constant or a cosine down to cfg.lr_min over `total` steps.
    `cfg` is either trainer's config (fields lr, warmup_steps, lr_schedule, lr_min)."""
    top = cfg.lr if peak is None else peak
    w = cfg.warmup_steps
    if w > 0 and step < w:
        return top * (step + 1) / w
    if cfg.lr_schedule != "cosine" or total <= w:
        return top
    frac = min(1.0, (step - w) / max(1, total - w))
    return cfg.lr_min + 0.5 * (top - cfg.lr_min) * (1.0 + math.cos(math.pi * frac))



# --------------------------------------------------------------------------- seeding / RNG

def seed_everything(seed: int, deterministic: bool = False) -> None:
    """Seed python, numpy and torch (CPU and CUDA). ``deterministic`` also asks torch for
    deterministic kernels (slower on GPU; CPU kernels used here are deterministic already)."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
    if torch.cuda.is_available():
        torch.cuda.manual_seed_all(seed)
    if deterministic:
        torch.use_deterministic_algorithms(True, warn_only=True)


def capture_rng_state() -> tuple[dict, dict[str, torch.Tensor]]:
    """Current RNG states as (JSON part, tensor part)."""
    version, mt, gauss = random.getstate()
    np_name, np_keys, np_pos, np_has_gauss, np_gauss = np.random.get_state()
    meta = {
        "python": [version, list(mt), gauss],
        "numpy": [np_name, np_keys.tolist(), int(np_pos), int(np_has_gauss), float(np_gauss)],
    }
    tensors = {"rng.torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        for i, s in enumerate(torch.cuda.get_rng_state_all()):
            tensors[f"rng.cuda.{i}"] = s
    return meta, tensors


def restore_rng_state(meta: Mapping, tensors: Mapping[str, torch.Tensor]) -> None:
    version, mt, gauss = meta["python"]
    random.setstate((version, tuple(mt), gauss))
    name, keys, pos, has_gauss, g = meta["numpy"]
    np.random.set_state((name, np.asarray(keys, dtype=np.uint32), pos, has_gauss, g))
    torch.set_rng_state(tensors["rng.torch"])
    if torch.cuda.is_available():
        states = [tensors[k] for k in sorted(k for k in tensors if k.startswith("rng.cuda."))]
        if len(states) == torch.cuda.device_count():
            torch.cuda.set_rng_state_all(states)


# --------------------------------------------------------------------------- atomic writes

# --------------------------------------------------------------------------- checkpoints

def _optimizer_split(opt: torch.optim.Optimizer) -> tuple[dict, dict[str, torch.Tensor]]:
    sd = opt.state_dict()
    tensors, scalars = {}, {}
    for idx, st in sd["state"].items():
        for k, v in st.items():
            if torch.is_tensor(v):
                tensors[f"optim.{idx}.{k}"] = v
            else:
                scalars.setdefault(str(idx), {})[k] = v
    return {"param_groups": sd["param_groups"], "scalars": scalars}, tensors


def _optimizer_join(meta: Mapping, tensors: Mapping[str, torch.Tensor]) -> dict:
    state: dict[int, dict] = {}
    for key, v in tensors.items():
        _, idx, name = key.split(".", 2)
        state.setdefault(int(idx), {})[name] = v
    for idx, sc in meta.get("scalars", {}).items():
        state.setdefault(int(idx), {}).update(sc)
    groups = []
    for g in meta["param_groups"]:
        g = dict(g)
        if isinstance(g.get("betas"), list):
            g["betas"] = tuple(g["betas"])
        groups.append(g)
    return {"state": state, "param_groups": groups}


def save_checkpoint(ckpt_dir: str | os.PathLike, *, model: torch.nn.Module,
                    optimizer: torch.optim.Optimizer | None = None, state: Mapping | None = None,
                    extra_tensors: Mapping[str, torch.Tensor] | None = None, rng: bool = True) -> Path:
    """Write ``ckpt_dir/state.safetensors`` + ``state.json`` as one unit.

    ``model`` is the bare module (unwrap DDP first). ``state`` is any JSON-able dict (epoch,
    step, losses, ...). The pair is written into a sibling folder and swapped in by renames, so
    a crash at any moment leaves either the old or the new checkpoint complete."""
    ckpt_dir = Path(ckpt_dir)
    tensors = {f"model.{k}": v for k, v in model.state_dict().items()}
    meta: dict[str, Any] = {"format": "guidedmotion-checkpoint/1", "state": dict(state or {})}
    if optimizer is not None:
        ometa, otensors = _optimizer_split(optimizer)
        meta["optimizer"] = ometa
        tensors.update(otensors)
    if rng:
        rmeta, rtensors = capture_rng_state()
        meta["rng"] = rmeta
        tensors.update(rtensors)
    for k, v in (extra_tensors or {}).items():
        tensors[f"extra.{k}"] = v
    new, old = ckpt_dir.with_name(ckpt_dir.name + ".new"), ckpt_dir.with_name(ckpt_dir.name + ".old")
    shutil.rmtree(new, ignore_errors=True)
    new.mkdir(parents=True)
    save_file(_cpu_tensors(tensors), str(new / "state.safetensors"))
    atomic_write_json(new / "state.json", meta)
    shutil.rmtree(old, ignore_errors=True)
    if ckpt_dir.exists():
        os.replace(ckpt_dir, old)
    os.replace(new, ckpt_dir)
    shutil.rmtree(old, ignore_errors=True)
    return ckpt_dir


def find_checkpoint(ckpt_dir: str | os.PathLike) -> Path | None:
    """The complete checkpoint folder to resume from, or None (falls back to the ``.old`` copy
    left by a crash in the middle of a swap)."""
    ckpt_dir = Path(ckpt_dir)
    for cand in (ckpt_dir, ckpt_dir.with_name(ckpt_dir.name + ".old")):
        if (cand / "state.json").is_file() and (cand / "state.safetensors").is_file():
            return cand
    return None


def load_checkpoint(ckpt_dir: str | os.PathLike, *, model: torch.nn.Module | None = None,
                    optimizer: torch.optim.Optimizer | None = None, restore_rng: bool = True,
                    map_location: str | torch.device = "cpu") -> dict:
    """Restore model / optimizer / RNG from a checkpoint and return its JSON ``state``.
    Extra tensors saved with ``extra_tensors`` come back under ``state["extra_tensors"]``."""
    found = find_checkpoint(ckpt_dir)
    if found is None:
        raise CheckpointError(f"no checkpoint in {ckpt_dir} (expected state.json + state.safetensors); "
                              "start without --resume")
    meta = json.loads((found / "state.json").read_text())
    tensors = load_file(str(found / "state.safetensors"), device=str(map_location))
    if model is not None:
        sd = {k[6:]: v for k, v in tensors.items() if k.startswith("model.")}
        expected = model.state_dict()
        bad = sorted(set(sd) ^ set(expected)) + [k for k in sd if k in expected and sd[k].shape != expected[k].shape]
        if bad:
            raise CheckpointError(f"checkpoint {found} does not fit the model (config changed?): "
                                  + ", ".join(bad[:20]))
        model.load_state_dict(sd)
    if optimizer is not None:
        if "optimizer" not in meta:
            raise CheckpointError(f"checkpoint {found} holds no optimizer state")
        otensors = {k: v for k, v in tensors.items() if k.startswith("optim.")}
        optimizer.load_state_dict(_optimizer_join(meta["optimizer"], otensors))
    if restore_rng and "rng" in meta:
        restore_rng_state(meta["rng"], {k: v for k, v in tensors.items() if k.startswith("rng.")})
    state = dict(meta.get("state", {}))
    extra = {k[6:]: v for k, v in tensors.items() if k.startswith("extra.")}
    if extra:
        state["extra_tensors"] = extra
    return state


# --------------------------------------------------------------------------- manifests

def git_commit(repo: str | os.PathLike = REPO_ROOT) -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True,
                             text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() if out.returncode == 0 and out.stdout.strip() else "unknown"


def _meta_identity(raw: bytes) -> bytes:
    """meta.json's bytes as `core.data.build.data_identity` reads it (not a JSON object: as they are)."""
    from core.data.build import data_identity

    try:
        meta = json.loads(raw)
    except ValueError:
        return raw
    return json.dumps(data_identity(meta), sort_keys=True).encode() if isinstance(meta, dict) else raw


def data_hash(data_dir: str | os.PathLike | None) -> str:
    """sha256 over the dataset's identifying files (meta.json, Mean/Std, split lists). meta.json
    counts without its build seconds, source path and source mtimes (`core.data.build.data_identity`), so the
    same data built again, or elsewhere, hash the same."""
    if data_dir is None:
        return "none"
    data_dir = Path(data_dir)
    h = hashlib.sha256()
    found = 0
    for name in DATA_HASH_FILES:
        p = data_dir / name
        if p.is_file():
            raw = p.read_bytes()
            h.update(name.encode() + b"\0" + (_meta_identity(raw) if name == "meta.json" else raw) + b"\0")
            found += 1
    return f"sha256:{h.hexdigest()}" if found else "missing"


def write_manifest(path: str | os.PathLike, *, data_dir: str | os.PathLike | None = None,
                   command: list[str] | str | None = None, epochs: int | None = None,
                   losses: Mapping | None = None, extra: Mapping | None = None) -> dict:
    """Write ``manifest.json``: git commit, data hash, command line, epochs, final losses."""
    if command is None:
        command = [Path(sys.executable).name, *sys.argv]
    manifest = {
        "git_commit": git_commit(),
        "data_dir": str(data_dir) if data_dir is not None else None,
        "data_hash": data_hash(data_dir),
        "command": command if isinstance(command, str) else " ".join(map(str, command)),
        "epochs": epochs,
        "losses": dict(losses or {}),
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "python": platform.python_version(),
        "torch": torch.__version__,
    }
    manifest.update(dict(extra or {}))
    atomic_write_json(path, manifest)
    return manifest


# What a model folder's manifest keeps of each stage's manifest.
STAGE_KEYS = ("command", "git_commit", "data_hash", "epochs", "losses", "created_utc")


def read_normalization(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """(mean, std) as float32 arrays from a normalization.safetensors (a VAE stage's final/)."""
    t = load_file(str(path))
    return t["mean"].float().numpy(), t["std"].float().numpy()


def stage_summary(manifest: Mapping) -> dict:
    out = {k: manifest.get(k) for k in STAGE_KEYS}
    if manifest.get("seeded_from"):  # a VAE stage taken from a model folder (core.train.vaes_from_model)
        out["seeded_from"] = manifest["seeded_from"]
    return out


def check_run_arguments(args) -> None:
    """The cross-option rules of add_run_arguments' options (SystemExit with what to give)."""
    if args.restart_lr is not None and not args.resume:
        raise SystemExit("--restart-lr continues a finished run: give --resume too")


def add_run_arguments(p, stage_dir: str, example_config: str) -> None:
    """The options every training stage's CLI shares (`stage_dir`: the stage's folder under RUN)."""
    p.add_argument("--config", required=True, help=f"recipe JSON, e.g. {example_config}")
    p.add_argument("--data", required=True, help="dataset folder in HumanML3D layout (e.g. .cache/datasets/bandai)")
    p.add_argument("--run", default=None, help=f"run root (default runs/default); the stage writes RUN/{stage_dir}/")
    p.add_argument("--out", default=None, help="alias of --run")
    p.add_argument("--resume", action="store_true", help=f"continue from RUN/{stage_dir}/checkpoint")
    p.add_argument("--epochs", type=int, default=None, help="total epochs (overrides the config)")
    p.add_argument("--max-minutes", type=float, default=None, help="stop cleanly (checkpoint + final/) after M minutes")
    p.add_argument("--max-steps", type=int, default=None, help="stop after this many optimizer steps in total")
    p.add_argument("--restart-lr", type=float, default=None,
                   help="with --resume: a warm restart, a new warm-up + cosine from the checkpoint's step to "
                        "--max-steps peaking at this lr (continues a run whose schedule has ended)")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    p.add_argument("--device", default="auto", help="auto | cpu | cuda | cuda:N")
    p.add_argument("--seed", type=int, default=None, help="overrides the config's seed")
