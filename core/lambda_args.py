"""Per-action guidance weights written as text ("walk=1.5", "0=0", "wave=0.5+jump=2"), as the
batch script and the preview take them. Standard library only: Blender's own Python reads it."""
from __future__ import annotations


def parse_lambda_items(items) -> dict:
    """{verb or action index: weight} from VERB=WEIGHT / INDEX=WEIGHT items; several per item
    may be joined with '+' or ';'. Raises ValueError saying what is wrong."""
    out: dict = {}
    for item in items or []:
        for part in str(item).replace("+", ";").split(";"):
            part = part.strip()
            if not part:
                continue
            key, sep, val = part.partition("=")
            if not sep or not key.strip():
                raise ValueError(f"--lambda wants VERB=WEIGHT or INDEX=WEIGHT (e.g. walk=1.5); got {part!r}")
            try:
                weight = float(val)
            except ValueError:
                raise ValueError(f"--lambda weight must be a number; got {val!r} in {part!r}") from None
            key = key.strip()
            out[int(key) if key.isdigit() else key] = weight
    return out
