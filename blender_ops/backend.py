"""Where the model runs: one interface, two implementations.

- InProcessBackend: calls core.pipeline.GuidedMotionPipeline in this Python (needs torch here,
  e.g. the bpy wheel inside the project's .venv).
- WorkerBackend (blender_ops.worker_client): a persistent `python -m core.worker` process of an
  environment that has torch (default: the project's .venv), for a stock Blender.

get_backend(kind="auto") picks in-process when this Python can import torch and the core, else
the worker. Every failure surfaces as BackendError with a message a user can act on.
"""
from __future__ import annotations

import importlib.util
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import BackendError, GenerationCancelled

__all__ = ["Backend", "BackendError", "GenerationCancelled", "GenerationOutput", "InProcessBackend", "get_backend",
           "default_model_dir", "resolve_model_dir"]

ROOT = Path(__file__).resolve().parents[1]
_NEEDED_IN_PROCESS = ("torch", "numpy", "safetensors", "transformers", "spacy")


@dataclass
class GenerationOutput:
    joints: np.ndarray  # (T, 22, 3) float32, metres, Y up, 20 fps
    lambdas: list[float]  # the per-action weights used
    actions: list[dict] = field(default_factory=list)  # {verb, text, local_description, weight, span}
    timings: dict = field(default_factory=dict)  # seconds per stage
    seed: int = 0
    fps: int = 20


def default_model_dir() -> Path:
    return ROOT / "models" / "default"


def resolve_model_dir(model_dir) -> Path:
    """The model folder to load, checked before anything heavy starts."""
    path = Path(model_dir).expanduser() if model_dir else default_model_dir()
    if not path.is_dir():
        hint = "choose a model folder" if model_dir else "no default model yet: train one or choose a model folder"
        raise BackendError(f"model folder {path} not found ({hint}; it holds config.json and *.safetensors)")
    if not (path / "config.json").is_file():
        raise BackendError(f"{path} is not a model folder: config.json is missing")
    return path


def _actions(graph, weights) -> list[dict]:
    return [{"verb": a.verb, "text": a.text, "local_description": a.local_description,
             "weight": float(w), "span": list(a.span)} for a, w in zip(graph.actions, weights)]


class Backend:
    """The interface: check, parse, generate, close (and encode_sentences for clip search)."""

    kind = "abstract"

    def check(self) -> dict:
        raise NotImplementedError

    def parse(self, text: str) -> dict:
        raise NotImplementedError

    def generate(self, text: str, lambdas=None, seed: int = 0, n_frames=None, steps=(50, 50, 50),
                 local_actions=None, progress=None, cancel=None) -> GenerationOutput:
        raise NotImplementedError

    def encode_sentences(self, texts: list[str]) -> np.ndarray:
        raise NotImplementedError

    def render_preview(self, joints, path, label: str = "", fps: float = 20) -> Path:
        """A PNG strip of stick figures (core.render_preview, matplotlib) of joints (T, 22, 3)."""
        from core.render_preview import render_rows

        return Path(render_rows([np.asarray(joints)], path, labels=[label], fps=fps))

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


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
        return {"actions": _actions(parsed.graph, parsed.weights), "graph": parsed.graph.to_dict()}

    def generate(self, text, lambdas=None, seed=0, n_frames=None, steps=(50, 50, 50), local_actions=None,
                 progress=None, cancel=None) -> GenerationOutput:
        from core.pipeline import GenerationCancelled as CoreCancelled

        should_stop = None
        if cancel is not None:
            should_stop = cancel.is_set if hasattr(cancel, "is_set") else cancel
        try:
            r = self.pipeline.generate(text, lambdas=lambdas, seed=seed, n_frames=n_frames, steps=tuple(steps),
                                       local_actions=local_actions, callback=progress, cancel=should_stop)
        except CoreCancelled:
            raise GenerationCancelled("generation cancelled") from None
        return GenerationOutput(joints=np.asarray(r.joints, dtype=np.float32), lambdas=list(r.lambdas),
                                actions=_actions(r.graph, r.lambdas), timings=dict(r.timings), seed=r.seed, fps=r.fps)

    def encode_sentences(self, texts):
        import torch

        with torch.inference_mode():
            return self.pipeline.text_encoder.encode_sentences(list(texts)).cpu().numpy()

    def close(self) -> None:
        self._pipe = None


def get_backend(kind: str = "auto", python=None, model_dir=None, device: str = "auto") -> Backend:
    """A backend of `kind` ("auto", "inprocess", "worker"); the worker starts on first use."""
    if kind not in ("auto", "inprocess", "worker"):
        raise BackendError(f"unknown backend {kind!r}: use 'auto', 'inprocess' or 'worker'")
    if kind == "auto":
        kind = "inprocess" if python is None and not missing_in_process() else "worker"
    if kind == "inprocess":
        return InProcessBackend(model_dir=model_dir, device=device)
    from .worker_client import WorkerBackend

    return WorkerBackend(python=python, model_dir=model_dir, device=device)
