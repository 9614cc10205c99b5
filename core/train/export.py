"""Assemble a model folder from a training run:
`python -m core.train export --run runs/default --out models/default [--fp16] [--full] [--data DIR]`.

Reads RUN/vae_*/final and RUN/diffusion/final, takes the normalisation (Mean/Std) the VAEs were
trained with (their final/normalization.safetensors; the data folder's only for a run older than
that file), records the data folder the diffusion stage read (its manifest names it; --data
overrides) with its hash, and writes
config.json, one safetensors per component, normalization.safetensors, manifest.json (commands,
git commit, data hash, losses of every stage) and LICENSE (CC BY-NC 4.0, inherited from the
Bandai-Namco data).

`--diffusion-from MODEL_DIR` re-exports after decoder-only VAE stages without re-running the
diffusion stage: the GAT, the denoisers and the text parts come from MODEL_DIR (a folder exported
from an earlier run of the same recipe), the VAEs from RUN. The decoder-only stages freeze the
encoders, so the latent space the denoisers learnt is unchanged; the export checks that each
level's latent scale is MODEL_DIR's and refuses otherwise.

`--diffusion-stage NAME` reads RUN/NAME/final instead of RUN/diffusion/final (e.g. diffusion_specific,
a diffusion stage trained with --init-from --train-levels; its manifest names where it started)."""
from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

import numpy as np

from ..models.config import LEVELS
from ..models.io import save_model
from .common import data_hash, git_commit, stage_summary

_log = logging.getLogger(__name__)

SIZE_LIMIT_MB = 40.0

MODEL_LICENSE = """GuidedMotion model weights — licence

These weights were trained on the Bandai-Namco Research Motion Dataset 1 and 2 and inherit its
licence: Creative Commons Attribution-NonCommercial 4.0 International (CC BY-NC 4.0),
https://creativecommons.org/licenses/by-nc/4.0/ . Non-commercial use only; give credit.

Please cite the dataset:
  Kobayashi, M., Liao, C.-C., Inoue, K., Yojima, S., Takahashi, M. (2023).
  Motion Capture Dataset for Practical Use of AI-based Motion Editing and Stylization.
  arXiv:2306.08861.

The model implements: Jin, P., Li, H., Cheng, Z., Li, K., Yu, R., Liu, C., Ji, X., Yuan, L.,
Chen, J. (2024). Local Action-Guided Motion Diffusion Model for Text-to-Motion Generation. ECCV 2024.

The code that produced and runs these weights is GPL-3.0-or-later (see the repository's LICENSE).
"""


CMU_LICENSE = """
These weights were also trained on CMU motion with human-written descriptions:
- Motion: CMU Graphics Lab Motion Capture Database. The data used in this project was obtained from
  mocap.cs.cmu.edu. The database was created with funding from NSF EIA-0196217. (CMU's terms: free to
  use, including in products; the data itself may not be resold.) Positions from the CMU conversion
  shipped with the Action2Motion code (Guo et al., ACM MM 2020).
- Descriptions: HumanML3D (Guo et al., CVPR 2022), KIT Motion-Language Dataset (Plappert, Mandery,
  Asfour 2016), CMU index (B. Hahne). The HumanML3D copy came with a non-commercial licence, so these
  weights are for non-commercial use only, like the Bandai-Namco terms above.
"""


def _read_json(path: Path) -> dict:
    return json.loads(path.read_text()) if path.is_file() else {}


def trained_on_cmu(data_dir) -> bool:
    """Whether a built data folder holds the CMU build (itself, or as a part of a combined folder)."""
    if data_dir is None:
        return False
    settings = _read_json(Path(data_dir) / "meta.json").get("settings", {})
    kinds = [settings.get("kind")] + [p.get("kind") for p in settings.get("parts", [])]
    return "cmu" in kinds


def model_licence(data_dir) -> str:
    """The weights' LICENSE: the Bandai-Namco terms, plus the CMU credits and terms when trained on them."""
    if not trained_on_cmu(data_dir):
        return MODEL_LICENSE
    head, tail = MODEL_LICENSE.split("\nThe model implements:", 1)
    return head + CMU_LICENSE + "\nThe model implements:" + tail


LICENCE_LINE = "CC BY-NC 4.0 (Bandai-Namco Research Motion Dataset; Kobayashi et al. 2023, arXiv 2306.08861)"


def _stage_info(run: Path, stage: str) -> dict:
    """What the manifest keeps of one stage's final/manifest.json."""
    return stage_summary(_read_json(run / stage / "final" / "manifest.json"))


def _manifest(data_dir, data_hash_, stages: dict, command, **extra) -> dict:
    return {
        "git_commit": git_commit(),
        "data_dir": data_dir,
        "data_hash": data_hash_,
        "export_command": " ".join(command or [Path(sys.executable).name, "-m", "core.train", "export", *sys.argv[2:]]),
        "stages": stages,
        **extra,
        "licence": LICENCE_LINE,
        "random": False,
    }


def _export_with_folder_diffusion(run: Path, out: Path, folder: Path, *, fp16: bool, command, full: bool) -> dict:
    """FOLDER's model with RUN's VAEs put in (the folder's latent scales are kept); refuses a VAE whose
    latent scale or architecture is not FOLDER's."""
    from ..models.io import load_model, vae_part_keys
    from .diffusion import load_vaes, vae_mismatch

    lm = load_model(folder)
    model, vaes = lm.model, load_vaes(run)
    arch, scale = vae_mismatch(vaes, model.cfg)
    bad = [l for l in LEVELS if l in arch or l in scale]
    if bad:
        lvl = bad[0]
        ours, theirs = vaes[lvl].cfg.latent_scale, model.cfg.vae(lvl).latent_scale
        raise ValueError(f"{run}/vae_{lvl} (latent scale {ours:.10f}) is not the VAE the denoisers of "
                         f"{folder} were trained on (latent scale {theirs:.10f}, or another architecture): "
                         "re-run the diffusion stage instead (GM_STAGES=\"diffusion export\" "
                         "bash scripts/train_default.sh)")
    moved = {}
    for lvl in LEVELS:
        held = model.parts.get(f"vae_{lvl}", "full")
        keys = set(vae_part_keys(model.vaes[lvl], "decoder") if held == "decoder" else
                   [] if held == "none" else model.vaes[lvl].state_dict())
        before = {k: v.clone() for k, v in model.vaes[lvl].state_dict().items() if k in keys}
        model.vaes[lvl].load_state_dict(vaes[lvl].state_dict())
        after = model.vaes[lvl].state_dict()
        # how far each level moved from what FOLDER held, at fp16 (VAE_m / VAE_a: 0 when reproduced)
        moved[lvl] = max((float((after[k].half().float() - before[k].half().float()).abs().max()) for k in keys),
                         default=None)
    stages = {f"vae_{lvl}": _stage_info(run, f"vae_{lvl}") for lvl in LEVELS}
    stages["diffusion"] = dict(lm.manifest.get("stages", {}).get("diffusion", {}), exported_from=str(folder),
                               exported_from_commit=lm.manifest.get("git_commit"))
    manifest = _manifest(lm.manifest.get("data_dir"), lm.manifest.get("data_hash"), stages, command,
                         diffusion_from={"folder": str(folder), "git_commit": lm.manifest.get("git_commit"),
                                         "vae_max_change_fp16": moved})
    # FOLDER may be OUT: read its vocabulary before the folder is rewritten
    vocab = (folder / "vocabulary.json").read_text() if (folder / "vocabulary.json").is_file() else None
    save_model(out, model, lm.mean.cpu().numpy(), lm.std.cpu().numpy(), manifest=manifest,
               license_text=model_licence(lm.manifest.get("data_dir")), fp16=fp16, inference_only=not full)
    if vocab is not None:
        (out / "vocabulary.json").write_text(vocab)
    return _size_info(out)


def _size_info(out: Path) -> dict:
    info = _read_json(out / "manifest.json")
    size_mb = info["size_bytes"] / 2**20
    info["size_mb"] = round(size_mb, 2)
    if size_mb > SIZE_LIMIT_MB:
        _log.warning(f"warning: the model folder's weights take {size_mb:.1f} MB (> {SIZE_LIMIT_MB:.0f} MB); "
                     "export with --fp16 or use a smaller preset")
    return info


def _diffusion_stage_info(run: Path, stage: str) -> dict:
    """_stage_info of a diffusion stage, with where it started when it was initialised from a folder."""
    m = _read_json(run / stage / "final" / "manifest.json")
    info = stage_summary(m)
    if m.get("init_from"):   # what it started from, as recorded when it trained (DIR may have changed since)
        info.update(stage=stage, train_levels=m.get("train_levels"), init_from=m["init_from"],
                    init_stage=m.get("init_stage"))
    return info


def parse_cfg_scale(text: str):
    """`--cfg-scale`: one number, or JSON {"motion": ..., "action": ..., "specific": ...}."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError:
        raise ValueError(f"--cfg-scale {text!r}: give a number or JSON like "
                         '\'{"motion": 2.5, "action": 2.5, "specific": 1.5}\'') from None
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if isinstance(value, dict):
        return {k: float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else v for k, v in value.items()}
    raise ValueError(f"--cfg-scale {text!r}: give a number or one per level")


def export_model(run, out, *, fp16: bool = False, data=None, command=None, full: bool = False,
                 diffusion_from=None, diffusion_stage: str = "diffusion", cfg_scale=None) -> dict:
    from .diffusion import load_trained_diffusion, vae_normalization

    run, out = Path(run), Path(out)
    if diffusion_from is not None:
        return _export_with_folder_diffusion(run, out, Path(diffusion_from), fp16=fp16, command=command, full=full)
    if not (run / diffusion_stage / "final" / "config.json").is_file():
        stage_arg = "" if diffusion_stage == "diffusion" else f" --stage {diffusion_stage}"
        raise FileNotFoundError(f"{run / diffusion_stage}/final/config.json missing: train the diffusion stage first "
                                f"(python -m core.train diffusion --run {run}{stage_arg} ...)")
    dman = _read_json(run / diffusion_stage / "final" / "manifest.json")
    data_dir = Path(data) if data is not None else (Path(dman["data_dir"]) if dman.get("data_dir") else None)
    # The Mean/Std the VAEs were trained with: their decoders assume it, whatever the data folder
    # holds now. A run whose VAE folders predate normalization.safetensors falls back to the data's.
    norm = vae_normalization(run)
    if norm is None:
        if data_dir is None or not (data_dir / "Mean.npy").is_file() or not (data_dir / "Std.npy").is_file():
            raise FileNotFoundError(f"normalisation not found: the VAE folders in {run} keep none and "
                                    f"{data_dir}/Mean.npy and Std.npy are missing; pass --data with the dataset "
                                    "folder the VAEs were trained on")
        norm = (np.load(data_dir / "Mean.npy", allow_pickle=False), np.load(data_dir / "Std.npy", allow_pickle=False))
    mean, std = norm
    model = load_trained_diffusion(run, stage=diffusion_stage)
    if cfg_scale is not None:   # the sampling scale chosen after training (validated by the config)
        import dataclasses
        model.cfg = dataclasses.replace(model.cfg, cfg_scale=cfg_scale)
    stages = {f"vae_{l}": _stage_info(run, f"vae_{l}") for l in LEVELS}
    stages["diffusion"] = _diffusion_stage_info(run, diffusion_stage)
    manifest = _manifest(str(data_dir), data_hash(data_dir), stages, command)
    save_model(out, model, mean, std, manifest=manifest, license_text=model_licence(data_dir), fp16=fp16,
               inference_only=not full)
    # What the model was trained on (verbs and content labels with counts): the add-on and the
    # batch warn about actions outside it.
    vocab = run / diffusion_stage / "final" / "vocabulary.json"
    if vocab.is_file():
        (out / "vocabulary.json").write_text(vocab.read_text())
    return _size_info(out)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m core.train export", description="assemble a model folder from a run")
    p.add_argument("--run", default="runs/default", help="run root holding vae_*/final and diffusion/final")
    p.add_argument("--out", default="models/default", help="model folder to write")
    p.add_argument("--fp16", action="store_true", help="store weights as float16 (loaded back as float32)")
    p.add_argument("--data", default=None, help="dataset folder recorded in the manifest (default: the one in the diffusion manifest); "
                        "its Mean/Std are used only when the VAE folders keep no normalization.safetensors")
    p.add_argument("--full", action="store_true",
                   help="keep the encoders generation never runs (VAE_m, VAE_s's encoder): the folder then "
                        "evaluates every VAE level (python -m core.eval) without the training run")
    p.add_argument("--diffusion-from", default=None, metavar="MODEL_DIR",
                   help="take the GAT, denoisers and text parts from this model folder (exported from an earlier "
                        "run of the same recipe) and only the VAEs from --run: after decoder-only VAE stages, "
                        "which keep the latent space; refused when a latent scale differs")
    p.add_argument("--cfg-scale", default=None, metavar="S",
                   help='classifier-free guidance scale stored in the folder: a number or JSON per level, '
                        'e.g. \'{"motion": 2.5, "action": 2.5, "specific": 1.5}\' (default: the stage\'s)')
    p.add_argument("--diffusion-stage", default="diffusion", metavar="NAME",
                   help="the diffusion stage's folder under --run (default diffusion; e.g. diffusion_specific)")
    args = p.parse_args(sys.argv[2:] if argv is None else argv)
    if args.diffusion_from is not None and args.data is not None:
        p.error("--data is not used with --diffusion-from (the normalisation comes from MODEL_DIR)")
    if args.diffusion_from is not None and (args.diffusion_stage != "diffusion" or args.cfg_scale is not None):
        p.error("--diffusion-stage and --cfg-scale are not used with --diffusion-from (MODEL_DIR's are kept)")
    try:
        cfg_scale = None if args.cfg_scale is None else parse_cfg_scale(args.cfg_scale)
        info = export_model(args.run, args.out, fp16=args.fp16, data=args.data, full=args.full,
                            diffusion_from=args.diffusion_from, diffusion_stage=args.diffusion_stage,
                            cfg_scale=cfg_scale)
    except (ValueError, FileNotFoundError) as e:
        print(f"export: {e}", file=sys.stderr)
        return 2
    print(f"[export] {args.out}: {info['size_mb']} MB of weights ({info['dtype']}), preset {info['preset']}")
    return 0
