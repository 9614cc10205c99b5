"""The λ slider on the final motion: does dragging one action's λ from 0 to 2 visibly steer the take?

    python -m core.eval slider --model models/default [--seeds 0 1] [--frames 140] [--steps 50 50 50]
                               [--guidance placement=timed,...]

For each two-action prompt and seed, the swept action's λ takes 0, 0.5, 1, 1.5, 2 (the other action
stays at its GAT weight; same seed, so only λ changes) and these numbers are kept (docs/GUIDANCE.md):

- move:        mean joint distance (cm) between the λ = 0 and λ = 2 takes (target >= 5 cm);
- dist ratio:  ‖VAE_a(take) − c_k‖ at λ = 2 over λ = 0, c_k = the action's local action (<= 0.75);
- Spearman:    of that distance over the five λ (<= -0.9);
- on its stretch: the same two against c_k re-timed to the action's own stretch of the take
               (controllability.stretch_distance): what `timed` guidance pulls toward; each take
               on its own stretches (under `timed` a λ above stretch_from, 0.75, lengthens its action:
               n_k · (λ / stretch_from)^stretch_growth frames, stretch_lengths);
- skating:     foot skating (core.eval.footskate, the take's own contact flags) at λ = 2 and 0;
- max feature: the largest |decoded feature| over every take, in std units of the data.

The issue's skating target compares the sums over all sweeps: skating(λ = 2) / skating(λ = 0) <= 1.5.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from .controllability import lambda_sweep, spearman, take_distances, take_lambdas
from .footskate import contacts_from_features, foot_skating_ratio

ROOT = Path(__file__).resolve().parents[2]

# two actions each, the second swept: every family of the vocabulary appears on one side or the other
PROMPTS = (
    ("a person walks forward, then raises both arms", 1),
    ("a person waves the right hand, then bows", 1),
    ("a person raises the left hand, then walks forward", 1),
    ("someone runs forward, then turns left", 1),
    ("a person bows, then waves both hands", 1),
    ("a man walks forward and then raises his right hand", 1),
)


def sweep(pipe, text: str, action: int, *, seed: int = 0, n_frames: int = 140, steps=(50, 50, 50),
          n_values: int = 5, max_value: float = 2.0, foot_lock: bool = True) -> dict:
    """One sweep of `action`'s λ; the numbers of the module docstring for it."""
    k = len(pipe.parse(text).graph.actions)
    if not 0 <= action < k:
        raise ValueError(f"action {action} out of range: {text!r} parses into {k} action(s)")
    lams = lambda_sweep(n_values, max_value)
    takes = [pipe.generate(text, lambdas={action: lam}, seed=seed, n_frames=n_frames, steps=steps, foot_lock=foot_lock)
             for lam in lams]
    dists, stretch = take_distances(pipe, [t.features for t in takes], takes[-1].local_actions, action,
                                    take_lambdas(takes))
    std = pipe.std.cpu().numpy()
    mean = pipe.mean.cpu().numpy()
    skate = [foot_skating_ratio(t.joints, contacts_from_features(t.features)) for t in takes]
    return {
        "text": text, "action": action, "seed": seed, "lambdas": lams, "distances": dists,
        "move_cm": 100 * float(np.linalg.norm(takes[-1].joints - takes[0].joints, axis=-1).mean()),
        "dist_ratio": dists[-1] / max(dists[0], 1e-12),
        "spearman": spearman(lams, dists),
        "stretch_distances": stretch, "stretch_ratio": stretch[-1] / max(stretch[0], 1e-12),
        "stretch_spearman": spearman(lams, stretch),
        "skating_0": skate[0], "skating_max": skate[-1],
        "max_feature": float(max(np.abs((t.features - mean) / std).max() for t in takes)),
    }


def summarize(sweeps: list[dict]) -> dict:
    sp = np.array([s["spearman"] for s in sweeps])
    ssp = np.array([s["stretch_spearman"] for s in sweeps])
    s0 = float(np.mean([s["skating_0"] for s in sweeps]))
    s2 = float(np.mean([s["skating_max"] for s in sweeps]))
    return {
        "sweeps": len(sweeps),
        "move_cm": float(np.mean([s["move_cm"] for s in sweeps])),
        "dist_ratio": float(np.mean([s["dist_ratio"] for s in sweeps])),
        "spearman": float(np.nanmean(sp)),
        "spearman_on_target": float(np.mean(np.nan_to_num(sp, nan=1.0) <= -0.9)),
        "stretch_ratio": float(np.mean([s["stretch_ratio"] for s in sweeps])),
        "stretch_spearman": float(np.nanmean(ssp)),
        "stretch_spearman_on_target": float(np.mean(np.nan_to_num(ssp, nan=1.0) <= -0.9)),
        "skating_0": s0, "skating_max": s2, "skating_ratio": s2 / s0 if s0 > 0 else float("nan"),
        "max_feature": float(max(s["max_feature"] for s in sweeps)),
    }


def main(argv=None) -> int:
    from .cli_args import add_cfg_args, apply_cfg_args, guidance_override

    ap = argparse.ArgumentParser(prog="python -m core.eval slider", description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=str(ROOT / "models" / "default"), help="model folder")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--frames", type=int, default=140)
    ap.add_argument("--steps", type=int, nargs=3, default=[50, 50, 50])
    ap.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: the pipeline's choice)")
    ap.add_argument("--no-foot-lock", action="store_true", help="score the decoder's output (generate(foot_lock=False))")
    ap.add_argument("--json", default=None, help="write every sweep here")
    ap.add_argument("--guidance", default=None, metavar="KEY=VALUE,...",
                    help="override the model's guidance settings, e.g. placement=timed,specific_rho=0.05")
    add_cfg_args(ap)
    args = ap.parse_args(argv)
    from ..pipeline import GuidedMotionPipeline

    try:
        pipe = GuidedMotionPipeline.from_pretrained(args.model, device="cpu", num_threads=args.threads)
        if args.guidance:
            pipe.cfg.guidance = guidance_override(pipe.cfg.guidance, args.guidance)
        apply_cfg_args(pipe, args)
    except (ValueError, FileNotFoundError) as e:
        print(f"core.eval slider: {e}", file=sys.stderr)
        return 2
    t = time.perf_counter()
    sweeps = []
    for text, action in PROMPTS:
        for seed in args.seeds:
            s = sweep(pipe, text, action, seed=seed, n_frames=args.frames, steps=tuple(args.steps),
                      foot_lock=not args.no_foot_lock)
            print(f"{text!r} λ_{action} seed {seed}: move {s['move_cm']:.0f} cm, ratio {s['dist_ratio']:.3f}, "
                  f"Spearman {s['spearman']:.2f} (on its stretch {s['stretch_ratio']:.3f}, "
                  f"{s['stretch_spearman']:.2f}), skating {s['skating_0']:.3f} -> {s['skating_max']:.3f}",
                  file=sys.stderr, flush=True)
            sweeps.append(s)
    r = summarize(sweeps)
    print(f"{r['sweeps']} sweeps, {time.perf_counter() - t:.0f} s: move {r['move_cm']:.0f} cm | dist ratio "
          f"{r['dist_ratio']:.3f} | Spearman {r['spearman']:.3f} ({r['spearman_on_target']:.2f} <= -0.9) | "
          f"on its stretch: ratio {r['stretch_ratio']:.3f}, Spearman {r['stretch_spearman']:.3f} "
          f"({r['stretch_spearman_on_target']:.2f} <= -0.9) | "
          f"skating {r['skating_0']:.3f} -> {r['skating_max']:.3f} (x{r['skating_ratio']:.2f}) | "
          f"max |feature| {r['max_feature']:.1f}")
    if args.json:
        Path(args.json).write_text(json.dumps({"summary": r, "sweeps": sweeps}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
