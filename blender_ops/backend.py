"""Where the model runs: one interface (blender_ops.backend_base.Backend), two implementations.

- InProcessBackend (here): calls core.pipeline.GuidedMotionPipeline in this Python (needs torch
  here, e.g. the bpy wheel inside the project's .venv).
- WorkerBackend (blender_ops.worker_client): a persistent `python -m core.worker` process of an
  environment that has torch (default: the project's .venv), for a stock Blender.

get_backend(kind="auto") picks in-process when this Python can import torch and the core, else
the worker. Every failure surfaces as BackendError with a message a user can act on.
"""
from __future__ import annotations

import importlib.util
import sys

import numpy as np

from core.lambda_args import action_dicts

from .backend_base import (MAX_HELD_TAKES, ROOT, Backend, BackendError, GenerationCancelled, GenerationOutput,
                           UnknownTake, cancel_check, check_start_motion, default_model_dir, resolve_model_dir,
                           used_variants, variant_request)
from .worker_client import WorkerBackend

__all__ = ["Backend", "BackendError", "GenerationCancelled", "GenerationOutput", "InProcessBackend", "WorkerBackend",
           "get_backend", "default_model_dir", "resolve_model_dir", "ROOT"]

_NEEDED_IN_PROCESS = ("torch", "numpy", "safetensors", "transformers", "spacy")


def missing_in_process() -> list[str]:
    return [m for m in _NEEDED_IN_PROCESS if importlib.util.find_spec(m) is None]


class InProcessBackend(Backend):
    kind = "inprocess"

    def __init__(self, model_dir=None, device: str = "auto"):
        missing = missing_in_process()
        if missing:
            raise BackendError(f"{', '.join(missing)} not installed in {sys.executable}: use the worker backend "
                               "(a Python with the project installed, e.g. .venv/bin/python after scripts/bootstrap.sh)")
        self.model_dir = resolve_model_dir(model_dir)
        self.device = device
        self._pipe = None
        self._held: dict = {}  # take id -> core MotionResult, for edit (MAX_HELD_TAKES, oldest dropped)
        self._ids = 0

    def _hold(self, result) -> str:
        self._ids += 1
        key = f"t{self._ids}"
        self._held[key] = result
        while len(self._held) > MAX_HELD_TAKES:
            self._held.pop(next(iter(self._held)))
        return key

    @property
    def warm(self) -> bool:
        """Whether the model is loaded (a request now does not wait for it)."""
        return self._pipe is not None

    def load(self) -> None:
        """Load the model now (what the first request would wait for)."""
        self.pipeline

    @property
    def pipeline(self):
        if self._pipe is None:
            from core.pipeline import GuidedMotionPipeline

            try:
                self._pipe = GuidedMotionPipeline.from_pretrained(self.model_dir, device=self.device)
            except Exception as exc:
                raise BackendError(f"cannot load the model from {self.model_dir}: {exc}") from exc
        return self._pipe

    def check(self) -> dict:
        import torch

        pipe = self.pipeline
        return {"backend": self.kind, "python": sys.executable, "python_version": sys.version.split()[0],
                "torch": torch.__version__, "cuda": bool(torch.cuda.is_available()), "core": True,
                "model": {"model": str(self.model_dir), "device": str(pipe.device)}}

    def parse(self, text: str) -> dict:
        parsed = self.pipeline.parse(text)
        return {"actions": action_dicts(parsed.graph, parsed.lambdas, parsed.known),
                "graph": parsed.graph.to_dict(), "frames": parsed.n_frames}

    def generate(self, text, lambdas=None, seed=0, n_frames=None, steps=(50, 50, 50), local_actions=None,
                 n_variants=None, variants=None, foot_lock=True, placement=None, progress=None,
                 cancel=None, start_motion=None, loop=False, in_place=False) -> GenerationOutput:
        start = check_start_motion(start_motion, loop)
        request = dict(text=text, lambdas=lambdas, seed=seed, n_frames=n_frames, steps=tuple(steps),
                       local_actions=local_actions, n_variants=n_variants, variants=variants, foot_lock=foot_lock,
                       placement=placement, start_motion=start, loop=bool(loop), in_place=bool(in_place))
        picked, n_variants = variant_request(variants, n_variants)
        pipe = self.pipeline
        r = pipe.generate(text, lambdas=lambdas, seed=seed, n_frames=n_frames, steps=tuple(steps),
                          local_actions=local_actions, n_variants=n_variants, variants=picked,
                          foot_lock=bool(foot_lock), placement=placement, start_motion=start, loop=bool(loop),
                          in_place=bool(in_place), callback=progress, cancel=cancel_check(cancel))
        out = self._output(r)
        out.request, out.loop, out.in_place = request, bool(loop), bool(in_place)
        return out

    def _edit(self, take_id, edit, progress=None, cancel=None) -> GenerationOutput:
        held = self._held.get(take_id)
        if held is None:
            raise UnknownTake(take_id)
        r = self.pipeline.edit(held, edit["action"], lambdas=edit["lambdas"], seed=edit["seed"],
                               callback=progress, cancel=cancel_check(cancel))
        return self._output(r)

    def _output(self, r) -> GenerationOutput:
        pipe = self.pipeline
        return GenerationOutput(
            joints=np.asarray(r.joints, dtype=np.float32), lambdas=list(r.lambdas),
            actions=action_dicts(r.graph, r.lambdas, pipe.known_verbs(r.graph)), timings=dict(r.timings),
            action_ranges=[(int(s), int(e)) for s, e in (r.action_ranges or [])],
            local_actions=[None if j is None else np.asarray(j, dtype=np.float32) for j in (r.local_actions or [])],
            variants=used_variants(r.variants), seed=r.seed, fps=r.fps, placement=r.placement,
            take_id=self._hold(r))

    def encode_sentences(self, texts):
        import torch

        with torch.inference_mode():
            return self.pipeline.text_encoder.encode_sentences(list(texts)).cpu().numpy()

    def close(self) -> None:
        self._pipe = None
        self._held.clear()


def get_backend(kind: str = "auto", python=None, model_dir=None, device: str = "auto", runtime=None,
                runtime_python=None) -> Backend:
    """A backend of `kind` ("auto", "inprocess", "worker"); the worker starts on first use. runtime: the
    packages folder of the add-on's Set up runtime, for a worker on runtime_python (None: this Python) when
    `python` is None."""
    if kind not in ("auto", "inprocess", "worker"):
        raise BackendError(f"unknown backend {kind!r}: use 'auto', 'inprocess' or 'worker'")
    if kind == "auto":
        kind = "inprocess" if python is None and not missing_in_process() else "worker"
    if kind == "inprocess":
        return InProcessBackend(model_dir=model_dir, device=device)
    return WorkerBackend(python=python, model_dir=model_dir, device=device, runtime=runtime,
                         runtime_python=runtime_python)
