"""Temporal order of the actions: text order, reversed by "after" / "before", "while" for overlap."""
from __future__ import annotations

from typing import Any

from .types import ORDER_THEN, ORDER_WHILE

_WHILE_MARKS = frozenset({"while", "as", "whilst"})
_SIMULTANEOUS_ADVERBS = frozenset({"simultaneously", "meanwhile", "concurrently"})


def _clause_marker(v: Any, frames_of: dict[int, list[Any]]) -> tuple[str | None, Any | None]:
    """('after' | 'before' | 'while' | ..., the token the clause attaches to)."""
    for o in [v] + frames_of.get(v.i, []):
        for c in o.children:
            if c.dep_ == "mark":
                if c.lower_ == "after" and any(d.lower_ in ("that", "this") and d.i == c.i + 1 for d in o.children):
                    return "then", o.head   # "after that" continues the sequence
                return c.lower_, o.head
        if o.dep_ in ("pcomp", "pobj") and o.head.dep_ == "prep":
            if any(d.lower_ in ("that", "this") and d.dep_ == "det" for d in o.children):
                return "then", o.head.head   # "after that jogs" (a mis-tagged verb under "after")
            return o.head.lower_, o.head.head
    return None, None


def _owning_action(tok: Any | None, action_ids: set[int], frames: dict[int, Any]) -> Any | None:
    cur = tok
    for _ in range(12):
        if cur is None:
            return None
        if cur.i in action_ids:
            return cur
        if cur.i in frames:
            return frames[cur.i]
        if cur.head.i == cur.i:
            return None
        cur = cur.head
    return None


def temporal_order(actions: list[Any], frames_of: dict[int, list[Any]], doc: Any):
    action_ids = {a.i for a in actions}
    frames = {f.i: inner for inner_i, fl in frames_of.items() for f in fl for inner in [doc[inner_i]]}
    key = {a.i: float(a.i) for a in actions}
    simultaneous: set[frozenset[int]] = set()
    for a in actions:
        marker, attach = _clause_marker(a, frames_of)
        other = _owning_action(attach, action_ids, frames) if attach is not None else None
        if other is not None and other.i == a.i and marker in _WHILE_MARKS:
            # "someone waves while walking": the parser made the while-clause the root
            near = [b for b in actions if b.i != a.i]
            other = min(near, key=lambda b: abs(b.i - a.i)) if near else None
        if other is not None and other.i != a.i:
            if marker == "after" and a.i > other.i:
                key[a.i] = key[other.i] - 0.5
            elif marker in ("before", "until", "till") and a.i < other.i:
                key[a.i] = key[other.i] + 0.5
            elif marker in _WHILE_MARKS:
                simultaneous.add(frozenset((a.i, other.i)))
        # "walks forward, slowly turning left"; "..., is raising the left hand" (the parser's advcl
        # for a finite progressive in a list) is the next action, not a participle
        if (marker is None and a.dep_ == "advcl" and a.tag_ == "VBG" and a.head.i in action_ids
                and not any(c.dep_ == "aux" for c in a.children)):
            simultaneous.add(frozenset((a.i, a.head.i)))
        if any(c.lower_ in _SIMULTANEOUS_ADVERBS for c in a.children):
            earlier = [b for b in actions if b.i < a.i]
            if earlier:
                simultaneous.add(frozenset((earlier[-1].i, a.i)))
    ordered = sorted(actions, key=lambda t: (key[t.i], t.i))
    order = []
    for a, b in zip(ordered, ordered[1:]):
        rel = ORDER_WHILE if frozenset((a.i, b.i)) in simultaneous else ORDER_THEN
        order.append((a, b, rel))
    return ordered, order
