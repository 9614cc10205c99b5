"""Argument types shared by the evaluation CLIs (`python -m core.eval ...`, `... probes`), and what the
CLIs that score against the test split load."""
from __future__ import annotations

import argparse


def steps_arg(text: str) -> tuple[int, int, int]:
    """"m,a,s" -> three positive DDIM step counts, or an argparse error that shows the form."""
    try:
        s = tuple(int(x) for x in text.split(","))
    except ValueError:
        s = ()
    if len(s) != 3 or min(s) < 1:
        raise argparse.ArgumentTypeError(f"--steps wants three positive numbers m,a,s (e.g. 50,50,50), got {text!r}")
    return s


def guidance_override(current, spec: str):
    """GuidanceConfig with `spec` ("key=value,...") over `current`; numbers stay numbers, a switch
    takes true or false."""
    from dataclasses import fields

    from core.models.config import GuidanceConfig

    d = current.to_dict()
    kinds = {f.name: f.type for f in fields(GuidanceConfig)}
    for item in filter(None, (s.strip() for s in spec.split(","))):
        key, sep, value = item.partition("=")
        if not sep or key not in kinds:
            raise ValueError(f"--guidance: {item!r} is not KEY=VALUE with KEY one of {sorted(kinds)}")
        if kinds[key] in ("bool", bool):
            if value.strip().lower() not in ("true", "false"):
                raise ValueError(f"--guidance: {key} is a switch; give {key}=true or {key}=false, got {value!r}")
            d[key] = value.strip().lower() == "true"
        else:
            d[key] = value if kinds[key] in ("str", str) else float(value)
    return GuidanceConfig.from_dict(d)


LEVEL_ORDER = ("motion", "action", "specific")   # core.models.config.LEVELS; not imported: it pulls in torch


def cfg_scale_arg(text: str):
    """"s" or "m,a,s" -> one classifier-free guidance scale, or {level: scale}."""
    try:
        v = [float(x) for x in text.split(",")]
    except ValueError:
        v = []
    if len(v) not in (1, 3) or min(v) <= 0:
        raise argparse.ArgumentTypeError(f"--cfg-scale wants one positive number or three m,a,s (e.g. 1.25,2.5,1.25), "
                                         f"got {text!r}")
    return v[0] if len(v) == 1 else dict(zip(LEVEL_ORDER, v))


def cfg_interval_arg(text: str):
    """"lo:hi" or "lo:hi,lo:hi,lo:hi" (motion, action, specific) -> where CFG applies, as t / T."""
    try:
        spans = [[float(x) for x in part.split(":")] for part in text.split(",")]
    except ValueError:
        spans = []
    if len(spans) not in (1, 3) or not all(len(p) == 2 and 0 <= p[0] <= p[1] <= 1 for p in spans):
        raise argparse.ArgumentTypeError(f"--cfg-interval wants lo:hi with 0 <= lo <= hi <= 1, once or per level "
                                         f"m,a,s (e.g. 0:0.7 or 0:0.7,0:1,0:1), got {text!r}")
    return spans[0] if len(spans) == 1 else dict(zip(LEVEL_ORDER, spans))


def add_cfg_args(ap: argparse.ArgumentParser) -> None:
    """--cfg-scale / --cfg-interval: the model's classifier-free guidance, overridden for one run."""
    ap.add_argument("--cfg-scale", type=cfg_scale_arg, default=None, metavar="S|M,A,S",
                    help="classifier-free guidance scale, one or per level (default: the model's)")
    ap.add_argument("--cfg-interval", type=cfg_interval_arg, default=None, metavar="LO:HI[,LO:HI,LO:HI]",
                    help="apply CFG only where t/T is in [lo, hi], one span or per level (default: the model's)")


def apply_cfg_args(pipe, args) -> dict:
    """Set the parsed --cfg-scale / --cfg-interval on `pipe` (validated by the config); what was set."""
    import dataclasses

    over = {k: v for k, v in (("cfg_scale", args.cfg_scale), ("cfg_interval", args.cfg_interval)) if v is not None}
    if over:
        pipe.cfg = dataclasses.replace(pipe.cfg, **over)
        pipe.clear_cache()
    return over


def load_scoring_inputs(model: str, evaluator: str, data: str, split: str, *, device="auto", threads=None,
                        guidance: str | None = None):
    """(pipeline, evaluator, clips of `split`) for a CLI that scores generated takes: the pipeline
    with `guidance` ("key=value,...") over its model's settings, the evaluator sharing the
    pipeline's MiniLM when both use the same one (loaded once). Raises ValueError /
    FileNotFoundError with what to do."""
    from core.eval.evaluator import Evaluator
    from core.eval.testset import load_split
    from core.pipeline import GuidedMotionPipeline

    pipe = GuidedMotionPipeline.from_pretrained(model, device=device, num_threads=threads)
    ev = Evaluator.from_pretrained(evaluator)
    if getattr(pipe.text_encoder, "name", None) == ev.cfg.text_encoder:
        ev.use_sentence_encoder(pipe.text_encoder)
    if guidance:
        pipe.cfg.guidance = guidance_override(pipe.cfg.guidance, guidance)
        pipe.clear_cache()
    return pipe, ev, load_split(data, split, max_frames=pipe.cfg.max_frames)
