"""Rule-based semantic graph parser on spaCy dependencies, tuned on KIT-ML / HumanML3D captions.

Stands in for the SRL-BERT parser GraphMotion used (not reachable offline): each movement verb is
an action, its dependents become specific nodes with PropBank-style roles (see `roles.py`), and
"then" / "after" / "before" / "while" / commas / "and" give the actions' temporal order.
"""
from __future__ import annotations

from typing import Any, Iterable

from .action_nodes import action_nodes
from .clean import clean_text
from .detect import find_actions
from .nlp import get_nlp
from .order import temporal_order
from .types import ORDER_THEN, ActionNode, SemanticGraph


def parse(text: str) -> SemanticGraph:
    """Parse one description into a SemanticGraph (ValueError on empty / unusable input)."""
    cleaned, truncated = clean_text(text)
    doc = get_nlp()(_for_parser(cleaned))
    return _build(doc, cleaned, truncated)


def parse_many(texts: Iterable[str], batch_size: int = 256) -> list[SemanticGraph]:
    """Parse many descriptions through `nlp.pipe` (one ValueError naming the first bad entry)."""
    cleaned: list[tuple[str, bool]] = []
    for i, t in enumerate(texts):
        try:
            cleaned.append(clean_text(t))
        except ValueError as exc:
            raise ValueError(f"description {i}: {exc}") from None
    docs = get_nlp().pipe((_for_parser(c) for c, _ in cleaned), batch_size=batch_size)
    return [_build(doc, c, tr) for doc, (c, tr) in zip(docs, cleaned)]


def _for_parser(text: str) -> str:
    # Captions are often lowercase without a full stop; the parser tags verbs better on a proper
    # sentence. Only the first letter's case changes and a stop is appended, so character
    # offsets into `text` stay valid.
    s = text[0].upper() + text[1:]
    return s if s[-1] in ".!?" else s + "."


def _build(doc: Any, text: str, truncated: bool) -> SemanticGraph:
    limit = len(text)
    actions, frames = find_actions(doc, limit)
    frames_of: dict[int, list[Any]] = {}
    for fi, inner in frames.items():
        frames_of.setdefault(inner.i, []).append(doc[fi])
    action_ids = {a.i for a in actions}

    nodes: dict[int, list[ActionNode]] = {}
    for v in actions:
        nodes[v.i] = action_nodes(v, doc, text, actions, frames, frames_of, action_ids)

    ordered, order = temporal_order(actions, frames_of, doc)
    flat: list[ActionNode] = []
    first: dict[int, int] = {}
    last: dict[int, int] = {}
    relations: list[tuple[int, int, str]] = []
    for t in ordered:
        first[t.i] = len(flat)
        for k, node in enumerate(nodes[t.i]):
            if k:
                relations.append((len(flat) - 1, len(flat), ORDER_THEN))   # elliptical repeat
            flat.append(node)
        last[t.i] = len(flat) - 1
    relations += [(last[a.i], first[b.i], rel) for a, b, rel in order]
    relations.sort()
    return SemanticGraph(text=text, actions=flat, order=relations, truncated=truncated)
