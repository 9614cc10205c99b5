"""Measure local-action guidance settings on a model folder (docs/GUIDANCE.md):
`python -m core.eval.calibrate --model models/default [--rhos 0.01 0.03 0.1 0.3] [--seeds 0 1]`.

For each prompt and seed the motion level and the local-action references c_k are sampled once;
the action level is then re-sampled under each setting (energy x schedule x rho x window) with the
GAT weights, and compared with the unguided action-level latent z_u:
  pull   mean_k ||z - c_k|| / ||z_u - c_k||   (< 1: the result moved toward the local actions)
  change ||z - z_u|| / ||z_u||                 (how much guidance altered the action level)
  scale  std(z) / std(z_u)                      (stability: far above 1 = the latent blows up)
  feat   max |decoded specific-level features| in std units (stability of the final motion)
"""
from __future__ import annotations

import argparse
import itertools
import statistics
import sys

import torch

from ..diffusion.guidance import LocalActionGuide
from ..models.config import GuidanceConfig

PROMPTS = [
    "a person walks forward then sits down slowly",
    "a man jumps twice and then waves with his right hand",
    "someone turns around, kicks with the left leg and then crouches",
]


def measure(pipe, text: str, seed: int, settings: list[GuidanceConfig], steps=(50, 50, 50), n_frames=120) -> list[dict]:
    """One row per setting for this prompt and seed (see the module docstring). `pipe` is a
    core.pipeline.GuidedMotionPipeline; its levels are generate's own (same noise, same cache)."""
    parsed = pipe.parse(text)
    k = len(parsed.graph.actions)
    if k == 0:
        return []
    local = pipe.local_references(text, seed=seed, steps=steps)
    z_m, refs = local.motion, local.refs.reshape(1, k, *local.refs.shape[2:])
    w = torch.tensor([parsed.lambdas], dtype=torch.float32, device=pipe.device)  # what generate() uses

    def run(guide):
        z_a = pipe.sample_level("action", text, z_m, seed=seed, n_steps=steps[1], guide=guide)
        z_s = pipe.sample_level("specific", text, z_a, seed=seed, n_steps=steps[2])
        mask = torch.ones(1, n_frames, dtype=torch.bool, device=pipe.device)
        feats = pipe.model.decode("specific", z_s, mask)  # normalised: std units
        return z_a, float(feats.abs().max())

    z_u, feat_u = run(None)
    d_u = (z_u[:, None] - refs).flatten(2).norm(dim=-1)
    rows = []
    for g in settings:
        z, feat = run(LocalActionGuide(refs, w, g))
        d = (z[:, None] - refs).flatten(2).norm(dim=-1)
        rows.append({"setting": g, "pull": float((d / d_u).mean()), "change": float((z - z_u).norm() / z_u.norm()),
                     "scale": float(z.std() / z_u.std()), "feat": feat, "feat_unguided": feat_u})
    return rows


def main(argv=None) -> int:
    from ..pipeline import GuidedMotionPipeline

    p = argparse.ArgumentParser(prog="python -m core.eval.calibrate", description=__doc__.splitlines()[0])
    p.add_argument("--model", default=None, help="model folder (default models/default)")
    p.add_argument("--rhos", type=float, nargs="+", default=[0.01, 0.03, 0.1, 0.3, 1.0])
    p.add_argument("--energies", nargs="+", default=["x0", "zt"])
    p.add_argument("--schedules", nargs="+", default=["alpha_bar", "constant"])
    p.add_argument("--windows", nargs="+", default=["0:1", "0:0.8", "0.2:1"], help="start:end fractions of the steps")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    p.add_argument("--steps", type=int, default=50, help="DDIM steps per level")
    args = p.parse_args(argv)
    pipe = GuidedMotionPipeline.from_pretrained(args.model, device="cpu")
    settings = []
    for e, s, r, win in itertools.product(args.energies, args.schedules, args.rhos, args.windows):
        a, b = (float(x) for x in win.split(":"))
        settings.append(GuidanceConfig(rho=r, energy=e, schedule=s, start=a, end=b))
    table: dict[int, list[dict]] = {i: [] for i in range(len(settings))}
    with torch.inference_mode(), pipe.threads():
        for text in PROMPTS:
            for seed in args.seeds:
                for i, row in enumerate(measure(pipe, text, seed, settings, steps=(args.steps,) * 3)):
                    table[i].append(row)
    print(f"model {pipe.loaded.path} ({pipe.cfg.preset}), {len(PROMPTS)} prompts x {len(args.seeds)} seeds, "
          f"{args.steps} steps; means over prompts and seeds")
    print(f"{'energy':6s} {'schedule':10s} {'rho':>6s} {'window':>8s} {'pull':>6s} {'change':>7s} {'scale':>6s} "
          f"{'feat':>6s} {'feat_u':>6s}")
    for i, g in enumerate(settings):
        rows = table[i]
        m = {k: statistics.mean(r[k] for r in rows) for k in ("pull", "change", "scale", "feat", "feat_unguided")}
        print(f"{g.energy:6s} {g.schedule:10s} {g.rho:6.3f} {f'{g.start:g}:{g.end:g}':>8s} {m['pull']:6.3f} "
              f"{m['change']:7.3f} {m['scale']:6.2f} {m['feat']:6.1f} {m['feat_unguided']:6.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
