"""Paper Tab. 4 on our data, over several caption draws:

    python -m core.eval tab4 --model models/default --split test [--draws 5] [--steps 10,10,20]

The main evaluation scores the complex (multi-action) subset on one caption per clip, drawn once,
and one generation per clip: its ± covers only the metric's own sampling, not which caption or
which noise a clip got. Both move the answer: on the same weights, guided − unguided Top-3 was
+0.110 with the main evaluation's draw and −0.016 with another (docs/RESULTS.md). Here each draw d
picks a new caption per complex clip and a new generation seed, generates every clip with λ = 0
and with the model's guidance (the GAT's weights), and scores both against the same real clips.
The table gives each row's mean over the draws with a 95 % interval, and the paired change
(guided against unguided within a draw), which is what the target reads: FID ≥ 10 % lower and
Top-3 ≥ 0.05 higher with guidance (issue "λ sliders that visibly steer the take", item 3).
"""
from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from core.eval import metrics

_log = logging.getLogger(__name__)

ROOT = Path(__file__).resolve().parents[2]
TARGET_FID_CHANGE = -0.10   # relative, guided vs unguided
TARGET_TOP3_GAIN = 0.05
METRIC_REPS = 10            # R-Precision batches are random: averaged over this many shuffles per draw
BEGIN = "<!-- core.eval tab4: begin -->"
END = "<!-- core.eval tab4: end -->"


@dataclass
class Draw:
    """One caption draw's scores (FID against the complex subset's real clips)."""
    fid_unguided: float
    fid_guided: float
    top3_unguided: float
    top3_guided: float
    top3_real: float

    @property
    def fid_change(self) -> float:
        return self.fid_guided / self.fid_unguided - 1.0

    @property
    def top3_gain(self) -> float:
        return self.top3_guided - self.top3_unguided


@dataclass
class Tab4Report:
    draws: list[Draw]
    info: dict

    def summary(self) -> dict:
        """name -> (mean, 95 % half-width) over the draws."""
        cols = {"fid_unguided": [d.fid_unguided for d in self.draws], "fid_guided": [d.fid_guided for d in self.draws],
                "fid_change": [d.fid_change for d in self.draws],
                "top3_unguided": [d.top3_unguided for d in self.draws],
                "top3_guided": [d.top3_guided for d in self.draws], "top3_gain": [d.top3_gain for d in self.draws],
                "top3_real": [d.top3_real for d in self.draws]}
        return {k: metrics.mean_ci(v) for k, v in cols.items()}

    def met(self) -> dict:
        s = self.summary()
        return {"fid": s["fid_change"][0] <= TARGET_FID_CHANGE, "top3": s["top3_gain"][0] >= TARGET_TOP3_GAIN}


def top3(evaluator_z: np.ndarray, text_z: np.ndarray, seed: int) -> float:
    tops = [metrics.r_precision(evaluator_z, text_z, rng=np.random.default_rng([seed, r])).top_k[2]
            for r in range(METRIC_REPS)]
    return float(np.mean(tops))


def run(pipe, evaluator, clips, *, draws: int = 5, seed: int = 0, steps=(10, 10, 20), limit: int | None = None,
        log=None) -> Tab4Report:
    """Tab. 4 over `draws` caption draws of the complex clips among `clips` (core.eval.testset)."""
    from core.eval.testset import pick_captions

    log = log or _log.info
    if draws < 2:
        raise ValueError(f"draws must be at least 2 (the interval is over the draws), got {draws}")
    cx = [c for c in clips if c.is_complex]
    if limit is not None:
        cx = cx[:limit]
    if len(cx) < 2:
        raise ValueError(f"the split has {len(cx)} complex (multi-action) clip(s); Tab. 4 needs at least 2 "
                         "(build the data with compositions: python -m core.data build-bandai)")
    real_z = evaluator.encode_motions([c.features for c in cx])
    out, t0 = [], time.perf_counter()
    for d in range(draws):
        caps = pick_captions(cx, np.random.default_rng([seed, 13, d]))
        feats = {False: [], True: []}
        for i, (clip, cap) in enumerate(zip(cx, caps)):
            k = len(pipe.parse(cap).graph.actions)
            n = min(clip.length, pipe.cfg.max_frames)
            for guided in (False, True):
                r = pipe.generate(cap, lambdas=None if guided else [0.0] * k, seed=seed + 100_000 * (d + 1) + i,
                                  n_frames=n, steps=steps)
                feats[guided].append(r.features)
        text_z = evaluator.encode_texts(caps)
        z = {g: evaluator.encode_motions(f) for g, f in feats.items()}
        out.append(Draw(metrics.fid(z[False], real_z), metrics.fid(z[True], real_z),
                        top3(z[False], text_z, seed + d), top3(z[True], text_z, seed + d),
                        top3(real_z, text_z, seed + d)))
        log(f"[tab4] draw {d + 1}/{draws}: FID {out[-1].fid_unguided:.3f} -> {out[-1].fid_guided:.3f}, "
            f"Top-3 {out[-1].top3_unguided:.3f} -> {out[-1].top3_guided:.3f} ({time.perf_counter() - t0:.0f} s)")
    return Tab4Report(out, {"clips": len(cx), "draws": draws, "seed": seed, "steps": list(steps),
                            "metric_reps": METRIC_REPS, "placement": pipe.cfg.guidance.placement,
                            "seconds": round(time.perf_counter() - t0, 1)})


def render(report: Tab4Report) -> str:
    s, met, i = report.summary(), report.met(), report.info

    def pm(key, fmt="{:.3f}"):
        m, ci = s[key]
        return f"{fmt.format(m)} ± {fmt.format(ci)}"

    per = ", ".join(f"{d.fid_change:+.0%} / {d.top3_gain:+.3f}" for d in report.draws)
    return "\n".join([
        "| complex subset | FID ↓ | R-Precision Top-3 ↑ |",
        "|---|---|---|",
        f"| real | 0 (ref.) | {pm('top3_real')} |",
        f"| no guidance (λ = 0) | {pm('fid_unguided')} | {pm('top3_unguided')} |",
        f"| local-action guidance | {pm('fid_guided')} | {pm('top3_guided')} |",
        f"| guided vs unguided, paired | {s['fid_change'][0]:+.1%} ± {s['fid_change'][1]:.1%} "
        f"(target ≤ {TARGET_FID_CHANGE:+.0%}: {'met' if met['fid'] else 'missed'}) | "
        f"{s['top3_gain'][0]:+.3f} ± {s['top3_gain'][1]:.3f} (target ≥ +{TARGET_TOP3_GAIN}: "
        f"{'met' if met['top3'] else 'missed'}) |",
        "",
        f"{i['clips']} complex clips × {i['draws']} draws (a new caption per clip and a new generation seed each; "
        f"± = 95 % interval over the draws); DDIM steps m/a/s = {i['steps']}; placement {i['placement']}; "
        f"Top-3 averaged over {i['metric_reps']} batch shuffles per draw; {i['seconds']} s. "
        f"Per draw, FID change / Top-3 gain: {per}.",
    ])


def to_json(report: Tab4Report) -> dict:
    return {"draws": [{**asdict(d), "fid_change": d.fid_change, "top3_gain": d.top3_gain} for d in report.draws],
            "summary": report.summary(), "met": report.met(), "info": report.info,
            "targets": {"fid_change": TARGET_FID_CHANGE, "top3_gain": TARGET_TOP3_GAIN}}


def main(argv=None) -> int:
    from core.eval.cli_args import add_cfg_args, apply_cfg_args, load_scoring_inputs, steps_arg
    from core.log import setup_console

    ap = argparse.ArgumentParser(prog="python -m core.eval tab4", description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=str(ROOT / "models" / "default"), help="model folder")
    ap.add_argument("--evaluator", default=str(ROOT / "models" / "evaluator"), help="evaluator folder")
    ap.add_argument("--data", default=str(ROOT / ".cache" / "datasets" / "bandai"), help="built dataset folder")
    ap.add_argument("--split", default="test")
    ap.add_argument("--draws", type=int, default=5, help="caption draws (each: a caption per clip, a seed)")
    ap.add_argument("--limit", type=int, default=None, help="first N complex clips (default: all)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=steps_arg, default=(10, 10, 20), help="DDIM steps per level m,a,s")
    ap.add_argument("--guidance", default=None, metavar="KEY=VALUE,...",
                    help="override the model's guidance settings, e.g. placement=whole")
    add_cfg_args(ap)
    ap.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: the pipeline's choice)")
    ap.add_argument("--json", default=None, help="also write the numbers here")
    ap.add_argument("--results", default=None, help="also write the table into this markdown file (docs/RESULTS.md)")
    args = ap.parse_args(argv)
    setup_console("stderr")  # progress on stderr, the table on stdout
    try:
        pipe, evaluator, clips = load_scoring_inputs(args.model, args.evaluator, args.data, args.split, device="cpu",
                                                     threads=args.threads, guidance=args.guidance)
        cfg_over = apply_cfg_args(pipe, args)
        report = run(pipe, evaluator, clips, draws=args.draws, seed=args.seed, steps=args.steps, limit=args.limit)
    except (ValueError, FileNotFoundError) as e:
        print(f"core.eval tab4: {e}", file=sys.stderr)
        return 2
    report.info.update(split=args.split, guidance=args.guidance, **cfg_over)
    body = render(report)
    print(body)
    if args.json:
        Path(args.json).write_text(json.dumps(to_json(report), indent=2) + "\n")
    if args.results:
        import shlex

        from core.eval.table import replace_block

        cmd = "python -m core.eval tab4 " + " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv[2:]))
        replace_block(args.results, BEGIN, END, [f"Command: `{cmd}`  ", "", body])
        _log.info(f"[tab4] wrote {args.results}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
