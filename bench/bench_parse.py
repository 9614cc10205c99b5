"""Prints the semantic-graph parser's speed: ms per sentence warm, one at a time and through
parse_many (target: <= 10 ms per sentence warm on an idle core).

    .venv/bin/python bench/bench_parse.py [--file ../shared/data/kitml-texts/train_sentences.json]
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from core.graph import parse, parse_many

PAPER = ("a man walks forward, then squats to pick something up with both hands, "
         "stands back up, and resumes walking")


def sentences(path: Path | None, n: int) -> list[str]:
    if path is None or not path.is_file():
        return [PAPER, "a person walks forward and turns around", "someone jumps twice"] * (n // 3)
    data = json.loads(path.read_text())
    texts = [t for v in data.values() for t in v["texts"]]
    return texts[:n]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--file", type=Path, default=Path(__file__).resolve().parents[1].parent
                    / "shared/data/kitml-texts/train_sentences.json")
    ap.add_argument("-n", type=int, default=300)
    args = ap.parse_args()
    texts = sentences(args.file, args.n)
    parse("a person walks")  # load spaCy once
    t0 = time.perf_counter()
    for t in texts:
        parse(t)
    one = (time.perf_counter() - t0) / len(texts)
    t0 = time.perf_counter()
    parse_many(texts)
    many = (time.perf_counter() - t0) / len(texts)
    print(f"parse:      {1000 * one:.2f} ms per sentence ({len(texts)} sentences, warm)")
    print(f"parse_many: {1000 * many:.2f} ms per sentence")


if __name__ == "__main__":
    main()
