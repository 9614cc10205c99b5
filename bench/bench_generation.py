"""Generation timings for 196 frames: full generation, lambda-regeneration and their ratio,
guided vs unguided. `python bench/bench_generation.py [--model DIR] [--preset small] [--steps 50 50 50]`.

Without --model a random-weight model of the preset is written to a temp folder (same sizes and
code path as a trained one). "full" clears the pipeline's caches (prompt graph/GAT, motion level,
local actions) before each run; the frozen text encoder keeps its own per-text cache, the
text column shows what parsing + encoding cost when the prompt is new. Median of --repeats runs.
The long-take section (off with --no-long) times a 30-s take of a six-action prompt, made window by
window (core.long_takes), and `edit` of one action of it and of a 196-frame take, beside the
196-frame full generation of the same run (the targets: 30 s <= 5 s, an edit <= the full figure).
Both wall-clock and process CPU seconds are printed: on a shared machine (other jobs on the same
cores) the CPU time of a single-threaded run is what an idle machine's wall clock would show.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

PROMPTS = [
    "a person walks forward then sits down slowly",
    "a man jumps twice and then waves with his right hand",
    "someone turns around, kicks with the left leg and then crouches",
]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", default=None, help="model folder (default: a random `--preset` model)")
    p.add_argument("--preset", default="small")
    p.add_argument("--steps", type=int, nargs=3, default=[50, 50, 50])
    p.add_argument("--frames", type=int, default=196)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: the pipeline's choice)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--long-seconds", type=float, default=30.0, help="length of the long take (default 30)")
    p.add_argument("--no-long", action="store_true", help="skip the long-take and edit timings")
    p.add_argument("--placement", default=None, choices=["whole", "timed"],
                   help="where the λ pulls (generate(placement=); default: the model's setting)")
    args = p.parse_args()

    import torch
    from core.models import save_random_model
    from core.pipeline import GuidedMotionPipeline

    tmp = None
    model_dir = args.model
    if model_dir is None:
        tmp = tempfile.TemporaryDirectory()
        model_dir = save_random_model(Path(tmp.name) / "model", preset=args.preset, seed=0)
    pipe = GuidedMotionPipeline.from_pretrained(model_dir, device=args.device, num_threads=args.threads)
    kw = dict(n_frames=args.frames, steps=tuple(args.steps), placement=args.placement)
    print(f"model {model_dir} (preset {pipe.cfg.preset}), device {pipe.device}, threads "
          f"{pipe.num_threads or torch.get_num_threads()}, steps {args.steps}, {args.frames} frames, "
          f"placement {args.placement or pipe.cfg.guidance.placement}, median of {args.repeats}")
    for text in PROMPTS:  # warm-up: text encoder, allocator, lazy imports
        pipe.generate(text, seed=0, n_frames=args.frames, steps=(2, 2, 2))

    rows = []
    for text in PROMPTS:
        k = len(pipe.parse(text).graph.actions)
        runs = {"full": [], "regen": [], "unguided": []}

        def timed(name, **gk):
            w, c = time.perf_counter(), time.process_time()
            res = pipe.generate(text, **gk, **kw)
            runs[name].append((time.perf_counter() - w, time.process_time() - c))
            return res

        for r in range(args.repeats):
            pipe.clear_cache()
            res = timed("full", seed=r)
            timed("regen", seed=r, lambdas=[w * 2.0 + 0.1 for w in res.lambdas])
            pipe.clear_cache()
            timed("unguided", seed=r, lambdas=[0.0] * k)
        med = {n: (statistics.median(x[0] for x in v), statistics.median(x[1] for x in v)) for n, v in runs.items()}
        rows.append((text, k, med))
    for j, clock in enumerate(("wall", "cpu")):
        print(f"--- {clock} seconds")
        print(f"{'prompt':55s} {'K':>2s} {'full':>7s} {'regen':>7s} {'regen/full':>10s} {'unguided':>8s} "
              f"{'guided/unguided':>15s}")
        for text, k, m in rows:
            f, g, u = m["full"][j], m["regen"][j], m["unguided"][j]
            print(f"{text[:55]:55s} {k:2d} {f:7.3f} {g:7.3f} {g / f:10.2f} {u:8.3f} {f / u:15.2f}")
        f, g, u = (statistics.mean(r[2][n][j] for r in rows) for n in ("full", "regen", "unguided"))
        print(f"{'mean':55s} {'':2s} {f:7.3f} {g:7.3f} {g / f:10.2f} {u:8.3f} {f / u:15.2f}")
    if not args.no_long:
        bench_long(pipe, args, statistics.median(r[2]["full"][0] for r in rows))
    if tmp is not None:
        tmp.cleanup()
    return 0


LONG_PROMPT = ("a person walks forward, then turns around, then runs, then waves with the right hand, "
               "then bows, and then raises both arms")


def bench_long(pipe, args, full_196: float) -> None:
    """Median wall / CPU seconds of a long take, of `edit` on it and on a 196-frame take."""
    n = int(round(args.long_seconds * 20))
    steps = tuple(args.steps)
    runs = {f"long take {n} frames": [], "edit of the long take": [], "edit of a 196-frame take": []}

    def timed(name, fn):
        w, c = time.perf_counter(), time.process_time()
        res = fn()
        runs[name].append((time.perf_counter() - w, time.process_time() - c))
        return res

    pipe.generate(LONG_PROMPT, seed=0, n_frames=n, steps=(2, 2, 2))   # warm-up of the window path
    for r in range(args.repeats):
        pipe.clear_cache()
        take = timed(f"long take {n} frames", lambda: pipe.generate(LONG_PROMPT, seed=r, n_frames=n, steps=steps))
        k = len(take.action_ranges) // 2
        timed("edit of the long take", lambda: pipe.edit(take, k))
        short = pipe.generate(LONG_PROMPT, seed=r, n_frames=args.frames, steps=steps)
        timed("edit of a 196-frame take", lambda: pipe.edit(short, k))
    print(f"--- long takes: {LONG_PROMPT!r}, median of {args.repeats}; full {args.frames}-frame generation "
          f"above: {full_196:.3f} s wall")
    print(f"{'':32s} {'wall':>7s} {'cpu':>7s} {'wall/full':>9s}")
    for name, v in runs.items():
        w, c = statistics.median(x[0] for x in v), statistics.median(x[1] for x in v)
        print(f"{name:32s} {w:7.3f} {c:7.3f} {w / full_196:9.2f}")


if __name__ == "__main__":
    sys.exit(main())
