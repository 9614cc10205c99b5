"""The backend interface both backends implement, and what they return.

Kept apart from the implementations (blender_ops.backend: in-process and get_backend;
blender_ops.worker_client: the worker process) so that each imports this and neither imports the
other. Imports nothing heavy: no torch, no bpy.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from core.lambda_args import action_key

from .errors import BackendError, GenerationCancelled

__all__ = ["Backend", "BackendError", "GenerationCancelled", "GenerationOutput", "ROOT", "UnknownTake",
           "cancel_check", "check_start_motion", "default_model_dir", "edit_request", "resolve_model_dir",
           "used_variants", "variant_request"]

MAX_HELD_TAKES = 8  # results a backend keeps for edit (the oldest goes first)


class UnknownTake(KeyError):
    """The backend does not hold that take (restarted, or dropped it): Backend.edit makes it again."""

ROOT = Path(__file__).resolve().parents[1]


@dataclass
class GenerationOutput:
    joints: np.ndarray  # (T, 22, 3) float32, metres, Y up, 20 fps
    lambdas: list[float]  # the per-action λ used
    # {verb, text, local_description, lambda, span, known} (+ "weight", lambda's protocol-2 name)
    actions: list[dict] = field(default_factory=list)
    timings: dict = field(default_factory=dict)  # seconds per stage
    # per action, its frames [start, end) in `joints` (20 fps, end exclusive); empty when unknown
    action_ranges: list[tuple[int, int]] = field(default_factory=list)
    # per action, the joints (T_k, 22, 3) of the local action that guided it (None: not computed)
    local_actions: list = field(default_factory=list)
    variants: dict[int, int] = field(default_factory=dict)  # {action index: variant} used (absent: the mean)
    seed: int = 0
    fps: int = 20
    placement: str = "whole"  # where the λ pulled: the "whole" take or each action's own stretch ("timed")
    # what the take was asked for: generate's keyword arguments less progress / cancel (start_motion
    # as an array), so Backend.edit can make it again where the backend no longer holds it
    request: dict = field(default_factory=dict, repr=False)
    edits: list = field(default_factory=list)  # [{action, seed, lambdas}] applied since generate, in order
    take_id: str = ""  # the backend's handle of the result it holds for edit ("" none)
    loop: bool = False
    in_place: bool = False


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


def cancel_check(cancel):
    """`cancel` (None, a threading.Event or a callable -> bool) as a callable -> bool, or None."""
    if cancel is None:
        return None
    if hasattr(cancel, "is_set"):
        return cancel.is_set
    if callable(cancel):
        return cancel
    raise TypeError(f"cancel must be a threading.Event or a callable returning bool, not {type(cancel).__name__}")


def variant_request(variants, n_variants) -> tuple[dict | None, int]:
    """({action index or verb: variant} or None, n_variants) from what a caller passed.

    `variants`: None, {action index or verb: variant} or a list aligned with the actions (None
    entries: that action's mean over its variants).
    `n_variants` None means as many as the highest variant asked for needs. Which actions exist
    and how many variants are allowed is checked by the core, whose errors name the action and
    the allowed values."""
    if variants is None:
        picked = None
    elif isinstance(variants, dict):
        picked = {}
        for k, v in variants.items():
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                raise ValueError(f"variants: action {k!r} needs a whole variant number, got {v!r}")
            picked[action_key(k, "variants")] = int(v)
    elif isinstance(variants, (str, bytes)) or not hasattr(variants, "__len__"):
        raise ValueError(f"variants must be a dict {{action index or verb: variant}} or a list, got {variants!r}")
    else:
        picked = {i: int(v) for i, v in enumerate(variants) if v is not None}  # None: the mean
    if n_variants is None:
        n_variants = max([1] + [v + 1 for v in (picked or {}).values()])
    return picked, int(n_variants)


def used_variants(per_action) -> dict[int, int]:
    """{action index: variant} from a per-action list (None: that action used the mean of all)."""
    return {i: int(v) for i, v in enumerate(per_action or []) if v is not None}


def check_start_motion(start_motion, loop: bool = False):
    """start_motion as float32 (T, 22, 3) or None; ValueError (what to give instead) when it is not
    one, or with `loop` (core refuses a loop that continues a motion)."""
    if start_motion is None:
        return None
    arr = np.asarray(start_motion, dtype=np.float32)
    if arr.ndim != 3 or arr.shape[1:] != (22, 3):
        raise ValueError(f"start_motion must be joints (frames, 22, 3) in SMPL-22 order, got shape {arr.shape}")
    if len(arr) < 2:
        raise ValueError(f"start_motion has {len(arr)} frame(s): a take continues from at least 2 frames")
    if not np.isfinite(arr).all():
        raise ValueError("start_motion holds NaN or infinite positions")
    if loop:
        raise ValueError("Loop cannot be combined with continuing a motion: a loop ends on its own first frame, "
                         "a continued take starts on the motion's last; switch one of them off")
    return arr


def edit_request(action, seed=None, lambdas=None) -> dict:
    """One edit as plain data ({action, seed, lambdas}), checked: a whole action index >= 0, a seed >= 0."""
    if isinstance(action, bool) or not isinstance(action, (int, np.integer)) or int(action) < 0:
        raise ValueError(f"edit: action must be an action's index (0, 1, ...), got {action!r}")
    if seed is not None and (isinstance(seed, bool) or int(seed) != seed or int(seed) < 0):
        raise ValueError(f"edit: seed must be a whole number of 0 or more, got {seed!r}")
    if lambdas is not None and not isinstance(lambdas, (int, float, list, tuple, dict)):
        raise ValueError(f"edit: lambdas must be a number for that action, a list or a dict, got {lambdas!r}")
    if isinstance(lambdas, tuple):
        lambdas = list(lambdas)
    return {"action": int(action), "seed": None if seed is None else int(seed), "lambdas": lambdas}


class Backend:
    """The interface: check, parse, generate, encode_sentences, render_preview, close.

    generate(text, lambdas, seed, n_frames, steps, local_actions, n_variants, variants, foot_lock,
    placement, progress, cancel) -> GenerationOutput, the same arguments on every backend:
      lambdas: None (the GAT weights) | list aligned with the actions | {verb or index: λ};
      local_actions: {action index: joints (T, 22, 3)} user clips;
      n_variants: local-action samples per action (None: as many as `variants` needs);
      variants: {action index: variant} (an action left out: the mean over its variants);
      foot_lock: True (default) holds each stance foot in place by bending its leg (core.motion.foot_lock); False gives the decoder's own output;
      placement: None (the model's setting) | "whole" (an action's λ pulls the whole take) | "timed" (only its own stretch, in prompt order);
      progress(level, step, total) is called from the calling thread;
      cancel: a threading.Event or callable -> bool; a cancelled call raises GenerationCancelled;
      start_motion: joints (T >= 2, 22, 3) the take continues (its frame 0 is their last frame);
      loop: the take ends where it starts (not with start_motion: ValueError);
      in_place: the pelvis stays where it starts on the floor.
    n_frames runs up to 1,200 (60 s): past 196 the core makes the take window by window.

    edit(take, action, seed=None, lambdas=None, progress, cancel) -> GenerationOutput: `take` (a
    GenerationOutput of this backend) with action `action` drawn again at a new seed (None: the
    take's seed + 1) and/or λ; the frames away from that action are kept. A backend that no longer
    holds the take (restarted) makes it again from `take.request` and `take.edits` first.
    """

    kind = "abstract"

    def check(self) -> dict:
        raise NotImplementedError

    def parse(self, text: str) -> dict:
        """{"actions": [{verb, text, local_description, lambda, weight, span, known}], "graph": {...},
        "frames": the model's length for the prompt (None from a worker that does not say)}."""
        raise NotImplementedError

    def generate(self, text: str, lambdas=None, seed: int = 0, n_frames=None, steps=(50, 50, 50),
                 local_actions=None, n_variants=None, variants=None, foot_lock=True, placement=None,
                 progress=None, cancel=None, start_motion=None, loop=False, in_place=False) -> GenerationOutput:
        raise NotImplementedError

    def _edit(self, take_id: str, edit: dict, progress=None, cancel=None) -> GenerationOutput:
        """Edit the held result `take_id`; UnknownTake when this backend does not hold it."""
        raise NotImplementedError

    def edit(self, take: GenerationOutput, action, seed=None, lambdas=None, progress=None,
             cancel=None) -> GenerationOutput:
        edit = edit_request(action, seed, lambdas)
        if not isinstance(take, GenerationOutput):
            raise ValueError(f"edit takes a GenerationOutput from generate, got {type(take).__name__}")
        n = len(take.actions) or len(take.action_ranges)
        if n and edit["action"] >= n:
            raise ValueError(f"edit: the take has {n} action(s) (0 to {n - 1}); got action {edit['action']}")
        try:
            if not take.take_id:
                raise UnknownTake(take.take_id)
            out = self._edit(take.take_id, edit, progress, cancel)
        except UnknownTake:
            if not take.request:
                raise BackendError("this take cannot be edited: the backend no longer holds it and its request "
                                   "was not kept; generate it again") from None
            again = self.generate(**take.request, progress=progress, cancel=cancel)
            for earlier in take.edits:
                again = self._edit(again.take_id, earlier, progress, cancel)
            out = self._edit(again.take_id, edit, progress, cancel)
        out.request, out.edits = dict(take.request), list(take.edits) + [edit]
        out.loop, out.in_place = take.loop, take.in_place
        return out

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
