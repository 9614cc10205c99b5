"""`python -m core.train length --model DIR --data DATA [--run RUN]`: refit a model folder's length
rule (`LengthConfig`: frames per verb, per verb sequence, linear fallback) on the training split
the model was trained on, and write it into DIR/config.json. No weight changes.

The diffusion stage fits the same rule (`fit_length_rule`) when it trains; this stage brings a
folder trained before a change of the rule up to date. With `--run`, the captions' parsed graphs
come from RUN's diffusion cache (seconds) when it was built from DATA; otherwise every unique
caption of the split is parsed (`core.graph.parse_many`, as the diffusion stage does).
"""
from __future__ import annotations

import argparse
import json
import logging
import shlex
from pathlib import Path
from types import SimpleNamespace

from ..models.config import GuidedMotionConfig
from .common import atomic_write_json, data_hash
from .diffusion import cached_captions, fit_length_rule, item_action_frames

_log = logging.getLogger(__name__)


def parsed_captions(data: Path, split: str, max_frames: int, log=None) -> SimpleNamespace:
    """lengths, item_captions (indices) and graphs of the split, parsed here (no cache)."""
    from ..data import MotionTextDataset
    from ..graph import parse_many

    log = log or _log.info
    ds = MotionTextDataset(data, split, max_frames=max_frames, normalize=False, seed=0)
    lengths = [min(it["end"] - it["start"], max_frames) for it in ds.items]
    unique = sorted({c for it in ds.items for c, _ in it["captions"]})
    log(f"[length] parsing {len(unique)} captions of {data}/{split} (no usable cache)")
    index = {c: i for i, c in enumerate(unique)}
    graphs = parse_many(unique)
    return SimpleNamespace(lengths=lengths, graphs=graphs,
                           item_captions=[[index[c] for c, _ in it["captions"]] for it in ds.items],
                           # ds[i]: the same epoch-0 crop of a long clip as the diffusion cache
                           action_frames=[item_action_frames(ds[i]["actions"], n) for i, n in enumerate(lengths)])


def refit(model_dir, data, *, run=None, split: str = "train", dry_run: bool = False,
          force: bool = False, command: str | None = None, log=None) -> GuidedMotionConfig:
    """Fit the rule on DATA's split and write it into MODEL_DIR's config.json (and a note in its
    manifest.json). A data folder other than the one the manifest records is refused unless
    `force`: the lengths must be those of the data the denoisers learnt."""
    log = log or _log.info
    model_dir, data = Path(model_dir), Path(data)
    cfg_path, man_path = model_dir / "config.json", model_dir / "manifest.json"
    for need in (cfg_path, man_path):
        if not need.is_file():
            raise SystemExit(f"{need} not found: --model must be a model folder (e.g. models/default)")
    manifest = json.loads(man_path.read_text())
    dh = data_hash(data)
    if manifest.get("data_hash") not in (None, dh) and not force:
        raise SystemExit(f"{data} is not the data {model_dir} was trained on (its manifest records "
                         f"{manifest.get('data_dir')!r}, {manifest['data_hash'][:19]}..., this folder "
                         f"{dh[:19]}...): pass that folder, or --force to fit on this one anyway")
    if run is not None and not Path(run).is_dir():
        raise SystemExit(f"--run {run} is not a folder: give the run whose diffusion cache to read, or leave "
                         "--run out to parse the captions")
    cfg = GuidedMotionConfig.from_json(cfg_path)
    table = cached_captions(Path(run), data, split, cfg.text_encoder) if run is not None else None
    if table is None:
        table = parsed_captions(data, split, cfg.max_frames, log=log)
    else:
        log(f"[length] {split}: {len(table.graphs)} parsed captions from {run}'s diffusion cache")
    old, cfg.length = cfg.length, fit_length_rule(table, cfg.length)
    changed = {k for k, v in cfg.length.to_dict().items() if old.to_dict().get(k) != v}
    log(f"[length] {len(table.lengths)} items: {len(cfg.length.per_verb)} verbs, "
        f"{len(cfg.length.per_sequence)} verb sequences, {len(cfg.length.per_verb_in_sequence)} verbs inside "
        f"sequences; changed: {sorted(changed) or 'nothing'}")
    if not dry_run:
        cfg.to_json(cfg_path)
        manifest["length_rule"] = {"command": command, "data_dir": str(data), "data_hash": dh,
                                   "sequences": len(cfg.length.per_sequence)}
        atomic_write_json(man_path, manifest)
        log(f"[length] wrote {cfg_path}")
    return cfg


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", required=True, help="model folder whose config.json gets the rule")
    p.add_argument("--data", required=True, help="the dataset folder the model was trained on")
    p.add_argument("--run", help="a run whose diffusion cache holds the split's parsed captions")
    p.add_argument("--split", default="train")
    p.add_argument("--dry-run", action="store_true", help="fit and report, write nothing")
    p.add_argument("--force", action="store_true", help="fit on a data folder the manifest does not record")


def main(args: argparse.Namespace) -> int:
    opts = [f"--model {shlex.quote(str(args.model))}", f"--data {shlex.quote(str(args.data))}"]
    opts += [f"--run {shlex.quote(str(args.run))}"] if args.run else []
    opts += [f"--split {args.split}"] if args.split != "train" else []
    opts += ["--force"] if args.force else []
    command = "python -m core.train length " + " ".join(opts)
    refit(args.model, args.data, run=args.run, split=args.split, dry_run=args.dry_run,
          force=args.force, command=command)
    return 0
