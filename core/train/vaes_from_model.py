"""`python -m core.train vaes-from-model --model DIR --run RUN`: put a model folder's three VAEs into
RUN/vae_{motion,action,specific}/final/, as the VAE stage would have left them.

The VAE stages take most of the recipe's time (about 2 h 10 min of its 3 h 20 min on 2 cores); a
diffusion retrain on finished VAEs needs only their final/ folders. A folder exported with `--full`
keeps every encoder, so its VAEs can seed a new run: then `python -m core.train diffusion --run RUN`
trains on exactly the latents the folder's decoders read (fp16-rounded weights, as generation uses
them). The stage manifests are the ones the folder recorded, with where they came from added.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from ..models.config import LEVELS
from .common import atomic_write_json, save_weights


def seed_run(model_dir: str | Path, run: str | Path, *, force: bool = False) -> list[Path]:
    """Write RUN/vae_<level>/final/ for every level from the model folder; returns the folders."""
    from ..models.io import NORMALIZATION, load_model

    model_dir, run = Path(model_dir), Path(run)
    loaded = load_model(model_dir)
    model = loaded.model
    missing = [l for l in LEVELS if model.parts[f"vae_{l}"] != "full"]
    if missing:
        raise SystemExit(f"{model_dir}: the {', '.join(missing)} VAE(s) are stored without their encoder "
                         "(an inference-only folder); export the run with --full to seed a run from it")
    existing = [run / f"vae_{l}" / "final" for l in LEVELS if (run / f"vae_{l}" / "final").exists()]
    if existing and not force:
        raise SystemExit(f"{existing[0]} exists: give another --run, or --force to overwrite its VAE stages")
    stages = loaded.manifest.get("stages", {})
    out = []
    for level in LEVELS:
        folder = run / f"vae_{level}" / "final"
        folder.mkdir(parents=True, exist_ok=True)
        vae = model.vaes[level].float()
        save_weights(folder / "model.safetensors", vae, metadata={"format": "guidedmotion-vae/1", "level": level})
        save_weights(folder / NORMALIZATION, {"mean": loaded.mean.float(), "std": loaded.std.float()})
        atomic_write_json(folder / "config.json", model.cfg.vae(level).to_dict())
        atomic_write_json(folder / "manifest.json", {**stages.get(f"vae_{level}", {}),
                                                      "stage": f"vae_{level}",
                                                      "seeded_from": str(model_dir),
                                                      "seeded_from_dtype": loaded.manifest.get("dtype")})
        out.append(folder)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m core.train vaes-from-model",
                                description="seed a run's VAE stages from a model folder (exported with --full)")
    p.add_argument("--model", required=True, help="model folder, e.g. models/default")
    p.add_argument("--run", required=True, help="run folder to write RUN/vae_*/final/ into")
    p.add_argument("--force", action="store_true", help="overwrite VAE stages already in RUN")
    args = p.parse_args(argv)
    for folder in seed_run(args.model, args.run, force=args.force):
        print(f"wrote {folder}")
    return 0
