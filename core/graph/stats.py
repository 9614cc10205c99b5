"""Statistics of parses over a caption file: actions per description, zero-action share, speed."""
from __future__ import annotations

import json
import time
from collections import Counter
from pathlib import Path
from typing import Any

from .nlp import get_nlp
from .parser import parse, parse_many


def load_texts(path: str | Path) -> list[str]:
    """Descriptions from a KIT-ML `train_sentences.json` ({id: {"texts": [...]}}), a JSON list of
    strings, a HumanML3D `texts/` folder or .txt file (`caption#tokens#start#end`), or plain lines."""
    p = Path(path)
    if p.is_dir():
        out: list[str] = []
        for f in sorted(p.glob("*.txt")):
            out += load_texts(f)
        return out
    if not p.is_file():
        raise FileNotFoundError(f"no such caption file or folder: {p}")
    raw = p.read_text(encoding="utf-8")
    if p.suffix == ".json":
        data = json.loads(raw)
        if isinstance(data, dict):
            return [t for v in data.values() for t in (v.get("texts", []) if isinstance(v, dict) else [v])]
        if isinstance(data, list):
            return [str(t) for t in data]
        raise ValueError(f"{p}: expected a JSON object of {{id: {{'texts': [...]}}}} or a list of strings")
    return [line.split("#", 1)[0].strip() for line in raw.splitlines() if line.strip()]


def graph_stats(texts: list[str]) -> dict[str, Any]:
    get_nlp()   # load outside the timed part
    parse("a person walks forward")   # warm up
    t0 = time.perf_counter()
    graphs = parse_many(texts)
    batched = time.perf_counter() - t0
    sample = texts[: min(200, len(texts))]
    t0 = time.perf_counter()
    for t in sample:
        parse(t)
    single = time.perf_counter() - t0
    counts = [len(g.actions) for g in graphs]
    hist = Counter(counts)
    roles = Counter(s.role for g in graphs for s in g.specifics)
    verbs = Counter(a.verb for g in graphs for a in g.actions)
    n = max(1, len(graphs))
    return {
        "descriptions": len(graphs),
        "actions_histogram": {str(k): hist[k] for k in sorted(hist)},
        "mean_actions": sum(counts) / n,
        "zero_action_share": hist.get(0, 0) / n,
        "ms_per_sentence_batched": 1000 * batched / n,
        "ms_per_sentence_single": 1000 * single / max(1, len(sample)),
        "roles": dict(roles.most_common()),
        "top_verbs": dict(verbs.most_common(25)),
        "zero_action_examples": [g.text for g in graphs if not g.actions][:15],
    }


def format_stats(s: dict[str, Any]) -> str:
    lines = [f"descriptions: {s['descriptions']}",
             f"mean actions per description: {s['mean_actions']:.2f}",
             f"zero-action share: {100 * s['zero_action_share']:.1f}%",
             "actions per description:"]
    total = max(1, s["descriptions"])
    for k, v in s["actions_histogram"].items():
        lines.append(f"  {k:>2}: {v:5d}  {100 * v / total:5.1f}%  " + "#" * int(60 * v / total))
    lines.append(f"parse speed: {s['ms_per_sentence_batched']:.2f} ms/sentence batched (nlp.pipe), "
                 f"{s['ms_per_sentence_single']:.2f} ms/sentence one at a time")
    lines.append("roles: " + ", ".join(f"{k} {v}" for k, v in s["roles"].items()))
    lines.append("top verbs: " + ", ".join(f"{k} {v}" for k, v in s["top_verbs"].items()))
    if s["zero_action_examples"]:
        lines.append("zero-action examples:")
        lines += [f"  {t}" for t in s["zero_action_examples"]]
    return "\n".join(lines)
