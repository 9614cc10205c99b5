"""Per-action arguments: how an action is named (`action_key`, the one normaliser the pipeline,
the worker, the backends and the command lines share) and per-action λ written as text
("walk=1.5", "0=0", "wave=0.5+jump=2"), as the batch script and the preview take them.
Standard library only: Blender's own Python reads it."""
from __future__ import annotations

import numbers
import re

_INDEX = re.compile(r"-?\d+")


def action_key(key, what: str = "action"):
    """An action as a per-action argument names it: an index (int, numpy integer, or a digit string
    such as a JSON object's "0") -> int; any other non-empty string -> a verb, stripped. Which
    actions exist is the pipeline's to check; anything else raises ValueError naming `what`."""
    if isinstance(key, numbers.Integral) and not isinstance(key, bool):
        return int(key)
    if isinstance(key, str) and key.strip():
        s = key.strip()
        return int(s) if _INDEX.fullmatch(s) else s
    raise ValueError(f"{what}: {key!r} is neither an action index nor a verb")


def action_keyed(obj, what: str):
    """A per-action object {action index or verb: value} with its keys through `action_key`;
    None and lists (one entry per action) pass unchanged."""
    if obj is None or isinstance(obj, list):
        return obj
    if not isinstance(obj, dict):
        raise ValueError(f"{what} must be an object {{action index or verb: value}} or a list, got {obj!r}")
    return {action_key(k, what): v for k, v in obj.items()}


def action_dicts(graph, lambdas, known=None) -> list[dict]:
    """Per action of a parsed prompt, what parse and generate report: {verb, text,
    local_description, lambda, weight, span, known}. "weight" repeats "lambda" under the name worker
    protocol 2 clients and older takes.json readers look for."""
    known = list(known) if known is not None else [None] * len(graph.actions)
    return [{"verb": a.verb, "text": a.text, "local_description": a.local_description,
             "lambda": float(x), "weight": float(x), "span": list(a.span), "known": kn}
            for a, x, kn in zip(graph.actions, lambdas, known)]


def action_lambda(action: dict, default: float = 1.0) -> float:
    """The λ of an action dict (parse/generate results, takes.json): its "lambda", or "weight",
    the name worker protocol 2 and older takes.json files used."""
    return float(action.get("lambda", action.get("weight", default)))


def parse_lambda_items(items) -> dict:
    """{verb or action index: λ} from VERB=WEIGHT / INDEX=WEIGHT items (the λ as a number); several per item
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
                value = float(val)
            except ValueError:
                raise ValueError(f"--lambda weight must be a number; got {val!r} in {part!r}") from None
            out[action_key(key, "--lambda")] = value
    return out
