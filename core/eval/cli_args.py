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
    """GuidanceConfig with `spec` ("key=value,...") over `current`; numbers stay numbers."""
    from dataclasses import fields

    from core.models.config import GuidanceConfig

    d = current.to_dict()
    kinds = {f.name: f.type for f in fields(GuidanceConfig)}
    for item in filter(None, (s.strip() for s in spec.split(","))):
        key, sep, value = item.partition("=")
        if not sep or key not in kinds:
            raise ValueError(f"--guidance: {item!r} is not KEY=VALUE with KEY one of {sorted(kinds)}")
        d[key] = value if kinds[key] in ("str", str) else float(value)
    return GuidanceConfig.from_dict(d)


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
