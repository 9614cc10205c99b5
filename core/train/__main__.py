"""`python -m core.train vae|diffusion|export|vaes-from-model|length ...` (also under `torchrun`, one process per GPU).

A stage module `core.train.<stage>` provides either `add_arguments(parser)` + `main(namespace)`
(as `core.train.vae` does) or just `main(argv: list[str])`."""
from __future__ import annotations

import argparse
import importlib
import sys

STAGES = {
    "vae": "train one motion VAE level",
    "diffusion": "train the three denoisers",
    "export": "assemble a model folder from a run",
    "vaes-from-model": "seed a run's VAE stages from a model folder exported with --full",
    "length": "refit a model folder's length rule on its training data",
}


def _load_stage(name: str):
    module = name.replace("-", "_")
    try:
        return importlib.import_module(f"core.train.{module}")
    except ModuleNotFoundError as e:
        if e.name == f"core.train.{module}":
            raise SystemExit(f"stage {name!r} is not available: core/train/{module}.py is missing")
        raise


def main(argv: list[str] | None = None) -> int:
    from core.log import setup_console

    setup_console()  # the stages' progress lines (RunLog, caches, warnings) on stdout
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in STAGES:
        usage = "\n".join(f"  {k:16s} {v}" for k, v in STAGES.items())
        print(f"usage: python -m core.train {{{','.join(STAGES)}}} [options]\n{usage}", file=sys.stderr)
        if argv and argv[0] not in ("-h", "--help"):
            print(f"error: unknown stage {argv[0]!r}", file=sys.stderr)
            return 2
        return 0 if argv else 2
    stage, rest = argv[0], argv[1:]
    mod = _load_stage(stage)
    if hasattr(mod, "add_arguments"):
        p = argparse.ArgumentParser(prog=f"python -m core.train {stage}", description=STAGES[stage])
        mod.add_arguments(p)
        return int(mod.main(p.parse_args(rest)) or 0)
    return int(mod.main(rest) or 0)


if __name__ == "__main__":
    sys.exit(main())
