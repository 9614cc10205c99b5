"""python -m core.data {build-bandai, build-cmu, combine, stats}"""
from __future__ import annotations

import argparse
import sys

from .bandai import SourceError


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m core.data", description=__doc__)
    sub = p.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("build-bandai", help="build a HumanML3D-layout training set from the Bandai-Namco mocap")
    b.add_argument("--src", required=True, help="folder with bandai-namco.tar.xz and index.csv (or the unpacked dataset)")
    b.add_argument("--out", required=True, help="output folder")
    b.add_argument("--limit", type=int, default=None, help="use N clips spread over the index (quick builds)")
    b.add_argument("--clips", default=None, help="comma-separated clip names (file stems) to build from")
    b.add_argument("--compositions", type=int, default=3000, help="number of multi-action compositions")
    b.add_argument("--train-compositions", type=int, default=None,
                   help="compositions of the train split alone (default: its share of --compositions); "
                        "val and test keep theirs, so evaluations stay comparable")
    b.add_argument("--comp-min-actions", type=int, default=2)
    b.add_argument("--comp-max-actions", type=int, default=4)
    b.add_argument("--comp-min-frames", type=int, default=120,
                   help="compositions aim at a length drawn in [this, --max-frames]")
    b.add_argument("--min-frames", type=int, default=10, help="shorter clips are dropped")
    b.add_argument("--max-frames", type=int, default=196)
    b.add_argument("--captions-per-clip", type=int, default=8)
    b.add_argument("--comp-by-content", action=argparse.BooleanOptionalAction, default=True,
                   help="compositions draw a content label first, then a clip, so rare labels (bow) get their share "
                        "(default; --no-comp-by-content draws clips uniformly, as builds before 2026-12-15 did)")
    b.add_argument("--no-mirror", action="store_true", help="leave out the left/right mirrored copies")
    b.add_argument("--workers", type=int, default=2)
    b.add_argument("--seed", type=int, default=0)
    c = sub.add_parser("build-cmu", help="build a HumanML3D-layout training set from the CMU mocap with human descriptions")
    c.add_argument("--src", required=True, help="the CMU folder: joints/, frame_rates.json, texts.jsonl")
    c.add_argument("--out", required=True, help="output folder")
    c.add_argument("--limit", type=int, default=None, help="use N trials spread over the sorted list (quick builds)")
    c.add_argument("--trials", default=None, help="comma-separated trials (e.g. 02_01,13_18) to build from")
    c.add_argument("--min-frames", type=int, default=20, help="shorter items (at 20 fps) are dropped")
    c.add_argument("--max-frames", type=int, default=196)
    c.add_argument("--kit-max-seconds", type=float, default=15.0,
                   help="KIT-ML's whole-trial sentences caption the windows of trials up to this long")
    c.add_argument("--no-mirror", action="store_true", help="leave out the left/right mirrored copies")
    c.add_argument("--workers", type=int, default=2)
    c.add_argument("--seed", type=int, default=0)
    m = sub.add_parser("combine", help="join built folders (e.g. the Bandai and CMU builds) into one training folder")
    m.add_argument("parts", nargs="+", help="built folders")
    m.add_argument("--out", required=True)
    s = sub.add_parser("stats", help="print what a dataset folder holds")
    s.add_argument("root")
    a = p.parse_args(argv)
    from core.log import setup_console

    setup_console()  # the builders' progress lines on stdout, as before

    if a.cmd == "stats":
        from .stats import folder_stats, format_stats

        print(format_stats(folder_stats(a.root)))
        return 0

    if a.cmd == "build-cmu":
        from .cmu import CMUSettings, build_cmu

        cs = CMUSettings(src=a.src, out=a.out, limit=a.limit, workers=a.workers, seed=a.seed,
                         trials=tuple(t.strip() for t in a.trials.split(",") if t.strip()) if a.trials else None,
                         min_frames=a.min_frames, max_frames=a.max_frames, mirror=not a.no_mirror,
                         kit_max_seconds=a.kit_max_seconds)
        try:
            summary = build_cmu(cs)
        except ValueError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        print(f"converted {summary['converted_trials']}/{summary['source_trials']} trials, "
              f"failed {len(summary['failed_trials'])}, without items {len(summary['trials_without_items'])}")
        for err in summary["failed_trials"][:10]:
            print(f"  failed: {err}")
        print(f"items {summary['items']}, trials {summary['trials']}, {summary['captions']} distinct descriptions")
        return 0
    if a.cmd == "combine":
        from .combine import combine

        try:
            combine(a.parts, a.out)
        except (ValueError, OSError) as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        return 0

    from .build import BuildSettings, build
    from .stats import folder_stats, format_stats

    settings = BuildSettings(
        src=a.src, out=a.out, limit=a.limit,
        clips=tuple(c.strip() for c in a.clips.split(",") if c.strip()) if a.clips else None, compositions=a.compositions,
        train_compositions=a.train_compositions, workers=a.workers, seed=a.seed,
        min_frames=a.min_frames, max_frames=a.max_frames, mirror=not a.no_mirror,
        captions_per_clip=a.captions_per_clip, comp_min_actions=a.comp_min_actions, comp_max_actions=a.comp_max_actions,
        comp_min_frames=a.comp_min_frames, comp_by_content=a.comp_by_content,
    )
    try:
        summary = build(settings)
    except (SourceError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"converted {summary['converted_clips']}/{summary['source_clips']} clips, "
          f"failed {len(summary['failed_clips'])}, label mismatches {len(summary['label_mismatches'])}")
    notes = summary.get("turns_against_label", {})
    print(f"turn clips whose root path disagrees with the label (captioned from the path): {len(notes)}")
    for name, note in list(notes.items())[:10]:
        print(f"  {name}: {note}")
    for err in summary["failed_clips"][:10]:
        print(f"  failed: {err}")
    print(format_stats(folder_stats(a.out)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
