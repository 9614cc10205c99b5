"""Model folder: config.json, one safetensors per component, normalization.safetensors,
manifest.json, LICENSE. Loading checks every file, name and shape and says what is wrong."""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file

from ..train.common import WeightsError, atomic_write_json, load_weights, save_weights
from .config import GuidedMotionConfig, preset as config_preset
from .guidedmotion import COMPONENTS, GuidedMotion

FORMAT = "guidedmotion-model/1"
NORMALIZATION = "normalization.safetensors"

RANDOM_LICENSE = """Random-weight GuidedMotion model (no training data).
Written by core.models.save_random_model for tests; it generates noise-like motion.
Code and these weights: GPL-3.0-or-later, like the rest of the repository.
"""


class ModelFolderError(ValueError):
    """A model folder is missing, incomplete, or does not fit its config."""


@dataclass
class LoadedModel:
    model: GuidedMotion
    mean: torch.Tensor   # (263,)
    std: torch.Tensor    # (263,)
    config: GuidedMotionConfig
    manifest: dict
    path: Path


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def save_model(out_dir, model: GuidedMotion, mean, std, *, manifest: dict | None = None,
               license_text: str, fp16: bool = False) -> Path:
    """Write the folder. ``manifest`` extra fields (commands, commit, data hash, losses) are merged."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    mean = torch.as_tensor(np.asarray(mean, dtype=np.float32)).reshape(-1)
    std = torch.as_tensor(np.asarray(std, dtype=np.float32)).reshape(-1)
    nf = model.cfg.nfeats
    if mean.shape != (nf,) or std.shape != (nf,):
        raise ModelFolderError(f"mean/std must have {nf} values, got {tuple(mean.shape)} / {tuple(std.shape)}")
    if not (std > 0).all():
        raise ModelFolderError("std must be > 0 everywhere (fix the dataset's Std.npy)")
    model.cfg.to_json(out / "config.json")
    files = {}
    for name in COMPONENTS:
        path = out / f"{name}.safetensors"
        save_weights(path, model.component(name), metadata={"component": name, "format": FORMAT},
                     dtype=torch.float16 if fp16 else None)
        files[name] = {"file": path.name, "sha256": _sha256(path),
                       "parameters": sum(p.numel() for p in model.component(name).parameters())}
    save_weights(out / NORMALIZATION, {"mean": mean, "std": std}, metadata={"format": FORMAT})
    (out / "LICENSE").write_text(license_text)
    info = {"format": FORMAT, "preset": model.cfg.preset, "dtype": "float16" if fp16 else "float32",
            "components": files, "size_bytes": sum((out / f["file"]).stat().st_size for f in files.values())}
    info.update(manifest or {})
    atomic_write_json(out / "manifest.json", info)
    return out


def load_model(path, device="cpu") -> LoadedModel:
    p = Path(path)
    if not p.is_dir():
        raise ModelFolderError(f"model folder not found: {p}. Train and export one "
                               "(python -m core.train export --run runs/default --out models/default) "
                               "or pass the folder of a downloaded model")
    need = ["config.json", NORMALIZATION] + [f"{n}.safetensors" for n in COMPONENTS]
    missing = [n for n in need if not (p / n).is_file()]
    if missing:
        raise ModelFolderError(f"model folder {p} is incomplete: missing {', '.join(missing)}; "
                               "re-export it with python -m core.train export")
    try:
        cfg = GuidedMotionConfig.from_json(p / "config.json")
    except (ValueError, TypeError) as e:
        raise ModelFolderError(f"{p / 'config.json'} is not a valid GuidedMotion config: {e}") from e
    model = GuidedMotion(cfg)
    for name in COMPONENTS:
        try:
            load_weights(p / f"{name}.safetensors", model.component(name))
        except WeightsError as e:
            raise ModelFolderError(f"component {name!r}: {e}") from e
    try:
        norm = load_file(str(p / NORMALIZATION))
    except Exception as e:
        raise ModelFolderError(f"cannot read {p / NORMALIZATION}: {e}") from e
    for key in ("mean", "std"):
        if key not in norm or tuple(norm[key].shape) != (cfg.nfeats,):
            raise ModelFolderError(f"{p / NORMALIZATION} needs '{key}' with {cfg.nfeats} values")
    manifest = {}
    if (p / "manifest.json").is_file():
        manifest = json.loads((p / "manifest.json").read_text())
    model.eval().to(device)
    return LoadedModel(model, norm["mean"].float().to(device), norm["std"].float().to(device), cfg, manifest, p)


def random_normalization(nfeats: int = 263) -> tuple[np.ndarray, np.ndarray]:
    """Stats for a random model: small std keeps random features near a standing pose
    (root height 0.9 m) so decoded joints stay finite and plausible in size."""
    mean = np.zeros(nfeats, np.float32)
    mean[3] = 0.9
    std = np.full(nfeats, 0.02, np.float32)
    return mean, std


def save_random_model(out_dir, preset: str = "tiny", seed: int = 0) -> Path:
    """A random-weight model in the real folder format (for the Blender-side and evaluator tests)."""
    cfg = config_preset(preset)
    gen_state = torch.random.get_rng_state()
    try:
        torch.manual_seed(seed)  # module init draws from the global RNG; restored below
        model = GuidedMotion(cfg)
    finally:
        torch.random.set_rng_state(gen_state)
    mean, std = random_normalization(cfg.nfeats)
    return save_model(out_dir, model, mean, std, license_text=RANDOM_LICENSE,
                      manifest={"random": True, "seed": seed})
