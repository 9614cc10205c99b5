"""python -m core.graph stats FILE [--json] | parse "TEXT" | accuracy FIXTURES.json"""
from __future__ import annotations

import argparse
import json
import sys

from .parser import parse
from .stats import format_stats, graph_stats, load_texts


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m core.graph", description=__doc__)
    sub = ap.add_subparsers(dest="cmd", required=True)
    st = sub.add_parser("stats", help="parse statistics of a caption file (KIT-ML json, HumanML3D texts)")
    st.add_argument("file")
    st.add_argument("--json", action="store_true", help="print the statistics as JSON")
    st.add_argument("--limit", type=int, default=0, help="use only the first N descriptions")
    ac = sub.add_parser("accuracy", help="score the parser on hand-checked sentences (fixture JSON)")
    ac.add_argument("file")
    ac.add_argument("--misses", action="store_true", help="list the sentences parsed differently")
    pa = sub.add_parser("parse", help="print the semantic graph of one description as JSON")
    pa.add_argument("text")
    args = ap.parse_args(argv)
    try:
        if args.cmd == "stats":
            texts = load_texts(args.file)
            if args.limit:
                texts = texts[: args.limit]
            s = graph_stats(texts)
            print(json.dumps(s, indent=2) if args.json else format_stats(s))
        elif args.cmd == "accuracy":
            from .accuracy import load_fixtures, score

            res = score(load_fixtures(args.file))
            misses = res.pop("misses")
            print(json.dumps(res, indent=2))
            if args.misses:
                for m in misses:
                    print(json.dumps(m, ensure_ascii=False))
        else:
            print(json.dumps(parse(args.text).to_dict(), indent=2))
    except (ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
