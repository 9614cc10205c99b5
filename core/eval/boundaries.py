"""Where each action lands: boundary error of MotionResult.action_ranges on real compositions.

    python -m core.eval boundaries --model models/default --data .cache/datasets/bandai [--n 100]

The data builder's compositions (2-4 clips joined with cross-fades) know their true action
boundaries (actions/<name>.json, frames, end exclusive). For each composition of the split, the
first caption whose parse has as many actions as the truth is generated at the composition's
length, and three numbers are kept per inner boundary (|frames|):

- data:  the real composition aligned against the model's own local actions: the method that
         fills MotionResult.action_ranges, on a motion whose true boundaries are known (the
         number docs/RESULTS.md holds against the issue's <= 10 frames);
- take:  the generated take's action_ranges vs the source composition's boundaries: the model
         picks its own timing (a caption does not say how long the walk lasts), so this mixes
         that choice with the aligner's error and has no true boundary of its own;
- prior: the take split by the local actions' lengths only (what the poses add over a guess).
"""
from __future__ import annotations

import argparse
import json
import logging
import time
from pathlib import Path

import numpy as np

from ..alignment import align_actions, boundary_errors

_log = logging.getLogger(__name__)
ROOT = Path(__file__).resolve().parents[2]
DEFAULT_DATA = ROOT / ".cache" / "datasets" / "bandai"


def compositions(data_dir, split: str = "test") -> list[str]:
    """Names of the split's compositions, in listing order."""
    data = Path(data_dir)
    listing = data / f"{split}.txt"
    if not listing.is_file():
        raise FileNotFoundError(f"{listing} not found: pass the built dataset folder "
                                "(python -m core.data build-bandai --src ../shared/data/bandai-namco --out DIR)")
    # comp_*: the builder's joined clips (a walk-turn clip alone also has two actions, but its
    # boundary is a detected turn, not a join)
    names = [n for n in listing.read_text().split() if n.startswith("comp")]
    missing = [n for n in names if not (data / "actions" / f"{n}.json").is_file()]
    if missing:
        raise FileNotFoundError(f"{data / 'actions'} lacks {missing[0]}.json (and {len(missing) - 1} more): rebuild the dataset")
    return names


def _captions(data: Path, name: str) -> list[str]:
    lines = (data / "texts" / f"{name}.txt").read_text(encoding="utf-8").splitlines()
    return [ln.split("#", 1)[0].strip() for ln in lines if ln.strip()]


def run(model_dir, data_dir=DEFAULT_DATA, split: str = "test", n: int = 50, seed: int = 0,
        steps=(50, 50, 50), device: str = "cpu", pipe=None, progress=None) -> dict:
    """Evaluate up to `n` compositions of `split` (in listing order); seed + i for the i-th."""
    from ..pipeline import GuidedMotionPipeline

    data = Path(data_dir)
    names = compositions(data, split)
    if pipe is None:
        pipe = GuidedMotionPipeline.from_pretrained(model_dir, device=device)
    items, skipped = [], []
    t0 = time.perf_counter()
    for name in names:
        if len(items) >= n:
            break
        meta = json.loads((data / "actions" / f"{name}.json").read_text())
        true = [(int(a["start"]), int(a["end"])) for a in meta["actions"]]
        caption = next((c for c in _captions(data, name) if len(pipe.parse(c).graph.actions) == len(true)), None)
        if caption is None:
            skipped.append(name)  # no caption parses into the true number of actions
            continue
        joints = np.load(data / "new_joints" / f"{name}.npy", allow_pickle=False)
        frames = min(len(joints), pipe.cfg.max_frames)
        true = [(min(s, frames), min(e, frames)) for s, e in true]
        r = pipe.generate(caption, seed=seed + len(items), n_frames=frames, steps=tuple(steps))
        lengths = [len(j) for j in r.local_actions]
        items.append({
            "name": name, "text": caption, "frames": frames, "true": true, "pred": r.action_ranges,
            "take": boundary_errors(r.action_ranges, true),
            "data": boundary_errors(align_actions(joints[:frames], r.local_actions), true),
            "prior": boundary_errors(align_actions(r.joints, [None] * len(true), lengths=lengths), true),
        })
        if progress is not None:
            progress(len(items), n, items[-1])
    out = {"model": str(model_dir), "data": str(data), "split": split, "seed": seed, "steps": list(steps),
           "n": len(items), "skipped": skipped, "seconds": round(time.perf_counter() - t0, 1), "items": items}
    for key in ("take", "data", "prior"):
        errs = [e for it in items for e in it[key]]
        out[key] = {"mean": float(np.mean(errs)) if errs else float("nan"),
                    "median": float(np.median(errs)) if errs else float("nan"),
                    "within_10": float(np.mean(np.asarray(errs) <= 10)) if errs else float("nan"),
                    "boundaries": len(errs)}
    return out


def main(argv=None) -> int:
    from core.log import setup_console

    ap = argparse.ArgumentParser(prog="python -m core.eval boundaries", description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=str(ROOT / "models" / "default"), help="model folder")
    ap.add_argument("--data", default=str(DEFAULT_DATA), help="built dataset folder (with actions/)")
    ap.add_argument("--split", default="test")
    ap.add_argument("--n", type=int, default=50, help="compositions to generate")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, nargs=3, default=[50, 50, 50])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--json", default=None, help="write the full result (every composition) here")
    args = ap.parse_args(argv)
    if args.n < 1:
        ap.error("--n must be >= 1")
    setup_console("stderr")  # progress on stderr, the table on stdout
    res = run(args.model, args.data, split=args.split, n=args.n, seed=args.seed, steps=tuple(args.steps),
              device=args.device,
              progress=lambda i, n, it: _log.info(f"[{i}/{n}] {it['name']}: take {it['take']} data {it['data']}"))
    print(f"boundary error in frames (20 fps), {res['n']} compositions of {res['split']} "
          f"({len(res['skipped'])} skipped: no caption with the true number of actions), {res['seconds']} s")
    print(f"{'':6s} {'mean':>6s} {'median':>6s} {'<=10':>6s} {'n':>4s}")
    for key in ("take", "data", "prior"):
        r = res[key]
        print(f"{key:6s} {r['mean']:6.2f} {r['median']:6.1f} {r['within_10']:6.2f} {r['boundaries']:4d}")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
