"""Vocabulary coverage: how many real descriptions have every parsed action in a model's vocabulary.

`python -m core.eval coverage --model models/default [--data .cache/datasets/cmu --split test]
[--texts FILE]` parses held-out descriptions people wrote (by default the CMU build's test split,
mirrored copies left out, and KIT-ML's sentences when ../shared/data/kitml-texts is there) with
`core.graph.parse`, and counts a description as covered when each of its actions' verbs is in the
model's `vocabulary.json` (the verbs its training captions had: the same test as the unseen-verb
flags of the panel, the batch and takes.json). A description with no action parsed counts apart.
Prints the share covered per source and the most frequent missing verbs. Needs no torch.
"""
from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
KITML_TEXTS = ROOT.parent / "shared" / "data" / "kitml-texts" / "train_sentences.json"


def split_descriptions(data: Path, split: str) -> list[str]:
    """The distinct descriptions of a built folder's split, mirrored copies ("M..." items) left out."""
    from core.data.dataset import parse_text_file

    names = (data / f"{split}.txt").read_text().split()
    out = []
    for n in names:
        if n.startswith("M"):
            continue
        out += [c for c, *_ in parse_text_file(data / "texts" / f"{n}.txt")]
    return list(dict.fromkeys(out))


def kitml_descriptions(path: Path) -> list[str]:
    d = json.loads(path.read_text())
    return list(dict.fromkeys(t for v in d.values() for t in v.get("texts", [])))


def parsed_verbs(texts: list[str], parse=None) -> list[list[str]]:
    """Each description's action verbs, in order (`core.graph.parse`)."""
    if parse is None:
        from core.graph import parse
    return [[a.verb for a in parse(t).actions] for t in texts]


def coverage(texts: list[str], verbs: set[str], parse=None, parsed: list[list[str]] | None = None) -> dict:
    """{n, covered, no_action, share, misses: Counter of missing verbs}; `parsed` (parsed_verbs of
    `texts`) spares the parse when several vocabularies are compared on the same texts."""
    if parsed is None:
        parsed = parsed_verbs(texts, parse)
    covered = no_action = 0
    misses: Counter = Counter()
    for acts in parsed:
        if not acts:
            no_action += 1
            continue
        missing = [v for v in acts if v not in verbs]
        covered += not missing
        misses.update(set(missing))
    n = len(texts)
    return {"n": n, "covered": covered, "no_action": no_action, "share": covered / n if n else float("nan"),
            "misses": misses}


def model_verbs(model: Path) -> set[str]:
    p = model / "vocabulary.json"
    if not p.is_file():
        raise SystemExit(f"{model} has no vocabulary.json: export the model with `python -m core.train export`")
    return set(json.loads(p.read_text()).get("verbs", {}))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m core.eval coverage", description=__doc__.splitlines()[0])
    ap.add_argument("--model", action="append", default=None,
                    help="model folder (repeat to compare several on the same parse; default models/default)")
    ap.add_argument("--data", default=str(ROOT / ".cache" / "datasets" / "cmu"),
                    help="a built folder whose split holds held-out descriptions (python -m core.data build-cmu)")
    ap.add_argument("--split", default="test")
    ap.add_argument("--texts", default=None, help="a text file, one description a line, instead of --data")
    ap.add_argument("--kitml", default=str(KITML_TEXTS), help="KIT-ML's sentences (JSON); '' leaves them out")
    ap.add_argument("--top", type=int, default=15, help="missing verbs to print")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    models = a.model or [str(ROOT / "models" / "default")]
    vocabularies = {m: model_verbs(Path(m)) for m in models}
    sets: dict[str, list[str]] = {}
    if a.texts:
        sets[Path(a.texts).name] = [l.strip() for l in Path(a.texts).read_text().splitlines() if l.strip()]
    else:
        data = Path(a.data)
        if not (data / f"{a.split}.txt").is_file():
            raise SystemExit(f"{data}/{a.split}.txt not found: build it with `python -m core.data build-cmu "
                             f"--src ../shared/data/cmu-mocap --out {data}`, or give --texts FILE")
        sets[f"{data.name}/{a.split}"] = split_descriptions(data, a.split)
    if a.kitml and Path(a.kitml).is_file():
        sets["kitml-texts"] = kitml_descriptions(Path(a.kitml))
    parsed = {name: parsed_verbs(texts) for name, texts in sets.items()}
    report = {m: {name: coverage(texts, verbs, parsed=parsed[name]) for name, texts in sets.items()}
              for m, verbs in vocabularies.items()}
    if a.json:
        print(json.dumps({m: {k: {**v, "misses": dict(v["misses"].most_common(a.top))} for k, v in r.items()}
                          for m, r in report.items()}, indent=1))
        return 0
    for m, rep in report.items():
        print(f"model {m}: {len(vocabularies[m])} verbs in vocabulary.json")
        for name, r in rep.items():
            print(f"  {name}: {r['covered']}/{r['n']} descriptions have every action in the vocabulary "
                  f"({r['share']:.3f}); {r['no_action']} parse to no action")
            print("    most frequent misses: " + ", ".join(f"{v} {c}" for v, c in r["misses"].most_common(a.top)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
