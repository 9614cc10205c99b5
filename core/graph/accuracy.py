"""Scores parses against hand-checked annotations (tests/fixtures/graph/kitml_hand_checked.json)."""
from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Any

from .lexicon import CONNECTOR_WORDS
from .parser import parse_many

# The subject (ARG0, or ARG1 of a passive: copied to every action) and the connector "then" are left out of the
# role score: their attachment says nothing about the action's own specifics.
IGNORED_ROLES = frozenset({"ARG0"})


def _roles(action) -> list[tuple[str, str]]:
    return [(s.role, s.text.strip().lower()) for s in action.specifics
            if s.role not in IGNORED_ROLES and not s.is_subject and not (s.role == "ARGM-TMP" and s.text.lower() in CONNECTOR_WORDS)]


def _align(pred_verbs: list[str], gold_verbs: list[str]) -> list[tuple[int, int]]:
    """(pred index, gold index) pairs: same verb, in order (greedy)."""
    pairs, used = [], set()
    for gi, gv in enumerate(gold_verbs):
        for pi, pv in enumerate(pred_verbs):
            if pi not in used and pv == gv and (not pairs or pi > pairs[-1][0]):
                pairs.append((pi, gi))
                used.add(pi)
                break
    return pairs


def score(fixtures: list[dict[str, Any]]) -> dict[str, Any]:
    graphs = parse_many([f["text"] for f in fixtures])
    exact = order_ok = order_n = 0
    verb_tp = verb_pred = verb_gold = 0
    role_tp = role_pred = role_gold = 0
    misses: list[dict[str, Any]] = []
    for f, g in zip(fixtures, graphs):
        pred_verbs = [a.verb for a in g.actions]
        gold_verbs = [a["verb"] for a in f["actions"]]
        exact += pred_verbs == gold_verbs
        verb_tp += sum((Counter(pred_verbs) & Counter(gold_verbs)).values())
        verb_pred += len(pred_verbs)
        verb_gold += len(gold_verbs)
        if pred_verbs == gold_verbs and len(gold_verbs) > 1:
            order_n += 1
            order_ok += [r for _, _, r in g.order] == list(f.get("order", []))
        pairs = dict(_align(pred_verbs, gold_verbs))
        gold_by_pred = {gi: pi for pi, gi in pairs.items()}
        wrong_roles = []
        for gi, ga in enumerate(f["actions"]):
            gold = Counter((r, t.lower()) for r, t in ga["roles"])
            pred = Counter(_roles(g.actions[gold_by_pred[gi]])) if gi in gold_by_pred else Counter()
            role_tp += sum((gold & pred).values())
            role_gold += sum(gold.values())
            if gold != pred:
                wrong_roles.append({"verb": ga["verb"], "expected": sorted(gold), "got": sorted(pred)})
        for pi, pa in enumerate(g.actions):
            if pi not in pairs:
                wrong_roles.append({"verb": pa.verb, "expected": [], "got": sorted(_roles(pa))})
            role_pred += len(_roles(pa))
        if pred_verbs != gold_verbs or wrong_roles:
            misses.append({"text": f["text"], "expected_verbs": gold_verbs, "got_verbs": pred_verbs,
                           "roles": wrong_roles})
    p = role_tp / max(1, role_pred)
    r = role_tp / max(1, role_gold)
    return {
        "sentences": len(fixtures),
        "action_sequence_accuracy": exact / max(1, len(fixtures)),
        "action_precision": verb_tp / max(1, verb_pred),
        "action_recall": verb_tp / max(1, verb_gold),
        "role_precision": p,
        "role_recall": r,
        "role_f1": 2 * p * r / max(1e-9, p + r),
        "order_accuracy": order_ok / max(1, order_n),
        "order_sentences": order_n,
        "misses": misses,
    }


def load_fixtures(path: str | Path) -> list[dict[str, Any]]:
    data = json.loads(Path(path).read_text(encoding="utf-8"))
    return data["sentences"] if isinstance(data, dict) else data
