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

from .weights import WeightsError, atomic_write_json, load_weights, save_weights
from .config import GuidedMotionConfig, preset as config_preset
from .guidedmotion import COMPONENTS, GuidedMotion
from .vae import MotionVAE, VAEConfig

FORMAT = "guidedmotion-model/2"
# 2 (2026-12-15): centred text features in the GAT, word bag, v-prediction, segment-prior VAEs.
OLD_FORMATS = ("guidedmotion-model/1",)
NORMALIZATION = "normalization.safetensors"
# Optional: what the training data covered, {"verbs": {verb: count}, "content": {label: count},
# "source": "..."}; the pipeline flags prompt verbs the model never saw.
VOCABULARY = "vocabulary.json"
# What generation needs of each component: VAE_m is never run (only its latent shape matters),
# VAE_s only decodes; VAE_a encodes user clips and decodes the local actions for display.
INFERENCE_PARTS = {"vae_motion": "none", "vae_specific": "decoder"}
VAE_ENCODER_PREFIXES = ("enc_pre.", "enc_blocks.", "enc_in.", "dist_queries", "enc_pos", "encoder.", "to_mu.", "to_logvar.")
VAE_DECODER_PREFIXES = ("from_latent.", "latent_pos", "dec_queries", "decoder.", "up.", "dec_blocks.", "head.")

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
    vocabulary: dict | None = None  # vocabulary.json, None when the folder has none


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def vae_part_keys(vae, part: str) -> list[str]:
    """State-dict keys of a MotionVAE's encoder or decoder half (every key is in exactly one)."""
    keys = list(vae.state_dict())
    enc = [k for k in keys if k.startswith(VAE_ENCODER_PREFIXES)]
    dec = [k for k in keys if k.startswith(VAE_DECODER_PREFIXES)]
    if sorted(enc + dec) != sorted(keys):
        stray = sorted(set(keys) - set(enc) - set(dec))
        raise ModelFolderError(f"MotionVAE keys {stray} are neither encoder nor decoder: update "
                               "VAE_ENCODER_PREFIXES / VAE_DECODER_PREFIXES in core/models/io.py")
    return dec if part == "decoder" else enc


def save_model(out_dir, model: GuidedMotion, mean, std, *, manifest: dict | None = None,
               license_text: str, fp16: bool = False, inference_only: bool = True) -> Path:
    """Write the folder. ``manifest`` extra fields (commands, commit, data hash, losses) are merged.
    ``inference_only`` leaves out what generation never runs (see INFERENCE_PARTS)."""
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
    files, parts = {}, {}
    for name in COMPONENTS:
        part = INFERENCE_PARTS.get(name, "full") if inference_only else "full"
        parts[name] = part
        path = out / f"{name}.safetensors"
        if part == "none":
            path.unlink(missing_ok=True)
            continue
        state = model.component(name).state_dict()
        if part != "full":
            state = {k: state[k] for k in vae_part_keys(model.component(name), part)}
        save_weights(path, state, metadata={"component": name, "part": part, "format": FORMAT},
                     dtype=torch.float16 if fp16 else None)
        files[name] = {"file": path.name, "part": part, "sha256": _sha256(path),
                       "parameters": sum(v.numel() for v in state.values())}
    save_weights(out / NORMALIZATION, {"mean": mean, "std": std}, metadata={"format": FORMAT})
    (out / "LICENSE").write_text(license_text)
    info = {"format": FORMAT, "preset": model.cfg.preset, "dtype": "float16" if fp16 else "float32",
            "parts": parts, "components": files, "size_bytes": sum((out / f["file"]).stat().st_size for f in files.values())}
    info.update(manifest or {})
    atomic_write_json(out / "manifest.json", info)
    return out


def load_model(path, device="cpu") -> LoadedModel:
    p = Path(path)
    if not p.is_dir():
        raise ModelFolderError(f"model folder not found: {p}. Train and export one "
                               "(python -m core.train export --run runs/default --out models/default) "
                               "or pass the folder of a downloaded model")
    if not (p / "manifest.json").is_file():
        raise ModelFolderError(f"model folder {p} has no manifest.json; re-export it with python -m core.train export")
    try:
        manifest = json.loads((p / "manifest.json").read_text())
    except json.JSONDecodeError as e:
        raise ModelFolderError(f"{p / 'manifest.json'} is not valid JSON: {e}") from e
    if manifest.get("format") in OLD_FORMATS:
        raise ModelFolderError(
            f"model folder {p} was written in the older format {manifest['format']!r} (before 2026-12-15), "
            f"which this version cannot load (it expects {FORMAT!r}). Use the models/default shipped with this "
            "version, or retrain and export: bash scripts/train_default.sh (see models/default/TRAINING.md)")
    parts = {n: manifest.get("parts", {}).get(n, "full") for n in COMPONENTS}
    bad = {n: v for n, v in parts.items() if v not in ("full", "decoder", "none")}
    if bad:
        raise ModelFolderError(f"{p / 'manifest.json'}: unknown parts {bad}")
    need = ["config.json", NORMALIZATION] + [f"{n}.safetensors" for n in COMPONENTS if parts[n] != "none"]
    missing = [n for n in need if not (p / n).is_file()]
    if missing:
        raise ModelFolderError(f"model folder {p} is incomplete: missing {', '.join(missing)}; "
                               "re-export it with python -m core.train export")
    try:
        cfg = GuidedMotionConfig.from_json(p / "config.json")
    except (ValueError, TypeError) as e:
        raise ModelFolderError(f"{p / 'config.json'} is not a valid GuidedMotion config: {e}") from e
    with torch.random.fork_rng(devices=[]):  # module init must not move the caller's global RNG
        model = GuidedMotion(cfg)
    for name in COMPONENTS:
        try:
            if parts[name] == "full":
                load_weights(p / f"{name}.safetensors", model.component(name))
            elif parts[name] == "decoder":
                _load_part(p / f"{name}.safetensors", model.component(name), "decoder")
        except WeightsError as e:
            raise ModelFolderError(f"component {name!r}: {e}") from e
    model.parts = parts
    try:
        norm = load_file(str(p / NORMALIZATION))
    except Exception as e:
        raise ModelFolderError(f"cannot read {p / NORMALIZATION}: {e}") from e
    for key in ("mean", "std"):
        if key not in norm or tuple(norm[key].shape) != (cfg.nfeats,):
            raise ModelFolderError(f"{p / NORMALIZATION} needs '{key}' with {cfg.nfeats} values")
    model.eval().to(device)
    return LoadedModel(model, norm["mean"].float().to(device), norm["std"].float().to(device), cfg, manifest, p,
                       read_vocabulary(p))


def read_vocabulary(folder: Path) -> dict | None:
    """The folder's vocabulary.json checked for shape, or None when there is none."""
    path = Path(folder) / VOCABULARY
    if not path.is_file():
        return None
    try:
        vocab = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ModelFolderError(f"{path} is not valid JSON: {e}; re-export the model or delete the file") from e
    for key in ("verbs", "content"):
        table = vocab.get(key, {}) if isinstance(vocab, dict) else None
        if not isinstance(table, dict) or not all(isinstance(k, str) and isinstance(v, (int, float))
                                                  for k, v in table.items()):
            raise ModelFolderError(f"{path}: '{key}' must be an object {{name: count}}; re-export the model "
                                   "or delete the file")
    if "verbs" not in vocab:
        raise ModelFolderError(f"{path} has no 'verbs'; re-export the model or delete the file")
    return vocab


# ------------------------------------------------------------------ a training run's VAE stages
# Read by the diffusion trainer and by the evaluation alike, so they sit with the folder format
# (core.train.vae re-imports them: `from core.train.vae import load_trained_vae` still works).

def load_trained_vae(final_dir, device: str = "cpu") -> MotionVAE:
    """A VAE from a `final/` folder (config.json + model.safetensors), in eval mode."""
    final_dir = Path(final_dir)
    cfg_path = final_dir / "config.json"
    if not cfg_path.is_file():
        raise FileNotFoundError(f"{cfg_path} missing: train the VAE first (python -m core.train vae ...)")
    model = MotionVAE(VAEConfig.from_dict(json.loads(cfg_path.read_text())))
    load_weights(final_dir / "model.safetensors", model)
    return model.to(device).eval()


def load_normalization(root) -> tuple[np.ndarray, np.ndarray]:
    """(mean, std) float32 from a HumanML3D-layout data folder's Mean.npy / Std.npy."""
    root = Path(root)
    for name in ("Mean.npy", "Std.npy"):
        if not (root / name).is_file():
            raise FileNotFoundError(f"{root / name} missing: the data folder must be in HumanML3D layout "
                                    "(build it with `python -m core.data build-bandai`)")
    mean = np.load(root / "Mean.npy", allow_pickle=False).astype(np.float32)
    std = np.load(root / "Std.npy", allow_pickle=False).astype(np.float32)
    return mean, std


def _load_part(path: Path, vae, part: str) -> None:
    """Load one half of a VAE: the file must hold exactly that half's keys, with their shapes."""
    keys = vae_part_keys(vae, part)
    try:
        raw = load_file(str(path))
    except Exception as e:
        raise WeightsError(f"cannot read {path} as safetensors: {e}") from e
    expected = vae.state_dict()
    missing, unexpected = sorted(set(keys) - set(raw)), sorted(set(raw) - set(keys))
    shapes = [f"{k}: file {tuple(raw[k].shape)} vs model {tuple(expected[k].shape)}"
              for k in keys if k in raw and raw[k].shape != expected[k].shape]
    if missing or unexpected or shapes:
        raise WeightsError(f"weights in {path} do not fit the VAE {part}: missing {missing[:10]}, "
                           f"unexpected {unexpected[:10]}, shape mismatch {shapes[:10]}")
    vae.load_state_dict({k: raw[k].to(expected[k].dtype) for k in keys}, strict=False)


def stored_keys(model: GuidedMotion) -> list[str]:
    """Keys of model.state_dict() that hold weights read from the folder (per model.parts)."""
    out = []
    for name in COMPONENTS:
        part = model.parts[name]
        if part == "none":
            continue
        comp = model.component(name)
        keys = list(comp.state_dict()) if part == "full" else vae_part_keys(comp, part)
        prefix = "gat." if name == "gat" else ("vaes." if name.startswith("vae_") else "denoisers.") + name.split("_", 1)[1] + "."
        out += [prefix + k for k in keys]
    return out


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
    out = save_model(out_dir, model, mean, std, license_text=RANDOM_LICENSE,
                     manifest={"random": True, "seed": seed})
    atomic_write_json(out / VOCABULARY, RANDOM_VOCABULARY)
    return out


# A small fixed vocabulary so tests have one to check against (not counted from any data).
RANDOM_VOCABULARY = {
    "verbs": {"walk": 120, "run": 60, "sit down": 40, "jump": 30, "wave": 40, "raise": 50, "turn": 30, "bow": 10},
    "content": {"walk": 120, "run": 60, "raise-up-both-hands": 50, "wave-right-hand": 40, "bow": 10},
    "source": "core.models.save_random_model: fixed test vocabulary, not counted from data",
}
