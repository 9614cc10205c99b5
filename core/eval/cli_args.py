"""Argument types shared by the evaluation CLIs (`python -m core.eval ...`, `... probes`)."""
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
