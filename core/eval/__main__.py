"""python -m core.eval --model models/default --split test [--reps 20] [--data DIR] ...

Subcommands: `python -m core.eval probes ...` (prompt probes, core/eval/probes.py), `slider` (the λ sweep
on the final motion, core/eval/slider.py), `tab4` (the complex subset over several caption draws,
core/eval/tab4.py) and
`python -m core.eval boundaries ...` (core/eval/boundaries.py); each takes its own options.

Without a subcommand it prints one markdown table (real motion, VAE reconstruction per level, generated without and with
local-action guidance, the complex subset), the reconstruction errors and the controllability
line; `--results docs/RESULTS.md` also writes them there with the command and the date.
"""
from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _steps(text: str) -> tuple[int, int, int]:
    from core.eval.cli_args import steps_arg

    return steps_arg(text)


SUBCOMMANDS = {"probes": "core.eval.probes", "boundaries": "core.eval.boundaries", "slider": "core.eval.slider",
               "tab4": "core.eval.tab4", "coverage": "core.eval.coverage"}


def main(argv=None) -> int:
    from core.eval.cli_args import add_cfg_args

    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] in SUBCOMMANDS:
        import importlib

        # imported only when asked for: each pulls in its own dependencies
        return importlib.import_module(SUBCOMMANDS[argv[0]]).main(argv[1:])
    ap = argparse.ArgumentParser(prog="python -m core.eval", description=__doc__.split("\n")[0],
                                 epilog="subcommands: " + ", ".join(SUBCOMMANDS) + " (python -m core.eval probes --help)")
    ap.add_argument("--model", default=str(ROOT / "models" / "default"), help="model folder")
    ap.add_argument("--evaluator", default=str(ROOT / "models" / "evaluator"), help="evaluator folder")
    ap.add_argument("--data", default=str(ROOT / ".cache" / "datasets" / "bandai"), help="HumanML3D-layout dataset folder")
    ap.add_argument("--split", default="test")
    ap.add_argument("--vae-run", default=None,
                    help="training run with the full VAEs (default: runs/default when the model is models/default "
                         "and that run exists); the shipped folder has no VAE_m / VAE_s encoder")
    ap.add_argument("--reps", type=int, default=20, help="metric repetitions (mean ± 95%% CI)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=_steps, default=(50, 50, 50), help="DDIM steps per level m,a,s")
    ap.add_argument("--limit", type=int, default=None, help="generate for N test clips (default: all)")
    ap.add_argument("--complex-limit", type=int, default=None, help="generate for N complex clips (default: all)")
    ap.add_argument("--mm-texts", type=int, default=8, help="texts for MModality")
    ap.add_argument("--mm-gens", type=int, default=20, help="generations per MModality text")
    ap.add_argument("--ctrl-prompts", type=int, default=4, help="prompts for the controllability sweep (0: skip)")
    ap.add_argument("--no-generate", action="store_true", help="only the real and VAE rows")
    ap.add_argument("--guidance", default=None, metavar="KEY=VALUE,...",
                    help="override the model's guidance settings for this run, e.g. placement=timed,rho=0.005 "
                         "(keys of core.models.config.GuidanceConfig)")
    add_cfg_args(ap)
    ap.add_argument("--device", default="auto")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch CPU threads (default 1: these small models run fastest so, even more so on a shared machine)")
    ap.add_argument("--results", default=None, help="also write the table into this markdown file (docs/RESULTS.md)")
    ap.add_argument("--json", default=None, help="also write the numbers as JSON to this file")
    args = ap.parse_args(argv)
    if args.reps < 1:
        ap.error("--reps must be >= 1")

    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(args.threads)
    try:
        return _evaluate(args, argv)
    finally:
        torch.set_num_threads(before)  # leave a calling process (tests, notebooks) as it was


def _evaluate(args, argv) -> int:
    from core.eval.benchmark import Settings, run
    from core.eval.cli_args import apply_cfg_args, load_scoring_inputs
    from core.eval.table import render, to_json, write_results

    import logging

    from core.log import setup_console

    setup_console("stderr")  # progress on stderr, the table on stdout
    log = logging.getLogger("core.eval").info
    try:
        pipe, evaluator, clips = load_scoring_inputs(args.model, args.evaluator, args.data, args.split,
                                                     device=args.device, threads=args.threads, guidance=args.guidance)
        apply_cfg_args(pipe, args)
    except (ValueError, FileNotFoundError) as e:
        print(f"core.eval: {e}", file=sys.stderr)
        return 2
    settings = Settings(reps=args.reps, seed=args.seed, steps=args.steps, limit=args.limit,
                        complex_limit=args.complex_limit, mm_texts=args.mm_texts, mm_gens=args.mm_gens,
                        ctrl_prompts=args.ctrl_prompts, generate=not args.no_generate)
    t = time.perf_counter()
    vae_run = args.vae_run
    if vae_run is None and Path(args.model).resolve() == (ROOT / "models" / "default").resolve() \
            and (ROOT / "runs" / "default").is_dir():
        vae_run = str(ROOT / "runs" / "default")
    report = run(pipe, evaluator, clips, settings, log=log, vae_run=vae_run)
    body = render(report)
    print(body)
    log(f"[eval] done in {time.perf_counter() - t:.0f} s")
    if args.json:
        Path(args.json).write_text(json.dumps(to_json(report), indent=2, default=float) + "\n")
    if args.results:
        cmd = "python -m core.eval " + " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
        date = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
        write_results(args.results, body, command=cmd, date=date, model=args.model,
                      evaluator=args.evaluator, data=args.data)
        log(f"[eval] wrote {args.results}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
