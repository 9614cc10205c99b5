"""Text -> motion: GuidedMotionPipeline (parse, generate, generate_many) over a model folder.

Order of work in `generate`: parse + encode the prompt (cached per text) -> motion level
(cached per text, seed, steps) -> local actions (each action's `local_description` sampled
unguided at the motion + action levels in one batch of n_variants per action, or a user clip
encoded by VAE_a; cached) -> action level with local-action guidance -> specific level -> VAE_s
decoder -> joints -> each action's frame range (core.alignment: the local actions aligned against
the take). `generate` runs these as numbered steps (1. check inputs ... 9. place); the guidance
policy is core.diffusion.guidance.build_guides. The levels that do not depend on λ (the prompt's
encoding, its motion level, the local actions) live in `GuidedMotionPipeline.cache` (LevelCache,
keyed by text, seed, steps and n_variants), so `regenerate(result, lambdas=...)` with new λ (or
variants, placement, length, foot lock) re-runs only the action and specific levels. Every
level draws its noise from its own generator seeded from (seed, level[, action, variant]);
nothing uses the global RNG.

Local actions are sampled when some lambda is not 0, a clip is given, or the ranges are wanted
(`ranges=True`, the default); with every lambda 0 they only feed the alignment, never the
motion, which stays bit for bit the unguided one. `ranges=False` skips both.
"""
from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import math
import os
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, NamedTuple

import numpy as np
import torch

from .cancel import GenerationCancelled
from .diffusion.guidance import Guides, build_guides, wants_specific_guide
from .diffusion.sampler import derive_seed, initial_noise, sample_level
from .diffusion.scheduler import make_scheduler
from .lambda_args import action_key
from .models.config import PLACEMENTS
from .models.io import LoadedModel, load_model

__all__ = ["GuidedMotionPipeline", "MotionResult", "ParsedPrompt", "GenerationRequest", "LevelCache",
           "LocalReferences", "GenerationCancelled", "resolve_device", "LAMBDA_RANGE"]

DEFAULT_MODEL_DIR = Path(__file__).resolve().parents[1] / "models" / "default"
LEVEL_ID = {"motion": 0, "action": 1, "specific": 2}
LOCAL_STREAM = 1000  # seed offset of the local-action samples: (seed, 1000 + k, variant, level)
CACHE_SIZE = 16
# On CPU, small models run fastest on one thread: the per-step tensors are tiny and extra OpenMP
# threads only add synchronisation (measured: 3-20x slower with 2 threads on a busy 2-core box).
SINGLE_THREAD_MAX_WIDTH = 512


MAX_STEPS = 1000  # DDIM sub-samples the 1,000 training timesteps; more steps than that do not exist
# The sliders' range. The GAT's weights lie in (0, 1); 4 leaves room to push one action hard while
# the guidance stays stable (docs/GUIDANCE.md). Outside it: a ValueError, never a silent NaN.
LAMBDA_RANGE = (0.0, 4.0)
MAX_VARIANTS = 16
MAX_TAKE_FRAMES = 1200  # 60 s at 20 fps: longer than max_frames is made window by window (core.long_takes)
# Auto duration goes past one window only for prompts longer than the training sequences (4 actions)
LONG_AUTO_ACTIONS = 4
LONG_STREAM = 2000  # seed offset of a long take's windows: (seed, 2000, window)
EDIT_MARGIN = 10    # frames either side of an edited action's range that the re-drawn motion may use
# The default λ's floors (explicit λ, 0 included, are kept as given; docs/GUIDANCE.md). An action of
# a sequence pulls with at least 0.5, where its stretch's pull reaches its floor: with the shares
# alone (sum 1) a walk before a wave and a bow got 0.17 and the model stood through it (0.01 m of
# travel, seed 0, shipped model; 1.4-1.9 m at 0.5, seeds 0-7). Kept <= stretch_from, so no default lengthens
# a stretch. A one-action prompt's GAT weight can be ~0 (waves, raises, turns), which reads as
# "off": 0.25 pulls over the first quarter of the steps (one_action_window), below every non-zero
# GAT weight seen (0.28-0.88), so only those prompts change.
SEQUENCE_MIN_LAMBDA = 0.5
ONE_ACTION_MIN_LAMBDA = 0.25
_KEEP = object()  # regenerate: "keep the take's value" (None already means the default)


@dataclass
class ParsedPrompt:
    graph: Any                 # core.graph.SemanticGraph
    lambdas: list[float]       # the sliders' defaults: GAT weight e~_k (a sequence's: shares, sequence_shares +
                               # share_floor), floored at SEQUENCE_MIN_LAMBDA / ONE_ACTION_MIN_LAMBDA
    known: list = field(default_factory=list)  # per action: verb in the model's vocabulary (None: no vocabulary)
    n_frames: int = 0          # the take's length when generate() is given none (the model's length rule)

    @property
    def weights(self) -> list[float]:
        """The default λ under its first name (docs/INTERFACES.md lists `ParsedPrompt.weights`)."""
        return self.lambdas


@dataclass
class GenerationRequest:
    """What one take was asked for: `generate`'s arguments less the callback and cancel, as given
    (kept on the result, so `regenerate` can ask again with some of them changed)."""
    text: str
    lambdas: Any = None
    seed: int = 0
    n_frames: int | None = None
    steps: Any = (50, 50, 50)
    local_actions: dict | None = None
    n_variants: int = 1
    variant: int | None = None
    variants: Any = None
    ranges: bool = True
    foot_lock: bool = True
    placement: str | None = None
    start_motion: Any = field(default=None, compare=False)  # joints (T, 22, 3) the take continues
    loop: bool = False
    in_place: bool = False
    # The action and specific levels' noise stream (None: `seed`'s). edit re-draws an action on a
    # new one while the motion level and the local actions stay the take's (from the cache).
    draw_seed: int | None = None


@dataclass
class MotionResult:
    joints: np.ndarray         # (T, 22, 3) metres, Y up
    features: np.ndarray       # (T, 263) un-normalised HumanML3D features
    graph: Any
    lambdas: list[float]       # the per-action λ actually used
    local_actions: list        # per action: joints (T_k, 22, 3) of its reference (the chosen variant;
                               # variant 0 when averaging), or None when not computed
    timings: dict = field(default_factory=dict)
    seed: int = 0
    text: str = ""
    fps: int = 20
    # per action (start, end) frames in `joints`, end exclusive, in order, covering the take;
    # None with ranges=False
    action_ranges: list | None = None
    variants: list = field(default_factory=list)  # per action: its variant, or None = mean of all
    n_variants: int = 1
    decoded_features: np.ndarray | None = None  # the decoder's own output, before foot locking
    placement: str = "whole"   # where the λ pulled: "whole" take or each action's own stretch ("timed")
    request: GenerationRequest | None = None  # what was asked for: `regenerate` starts from it
    # a take longer than one window: [(action, start, end, the window's GenerationRequest)] in
    # take frames (core.long_takes.layout); None for a one-window take
    windows: list | None = None


@dataclass
class _Prompt:
    graph: Any
    V: torch.Tensor            # (B, N, node_dim) GAT node embeddings
    kinds: torch.Tensor        # (B, N) node kinds
    gat_weights: torch.Tensor  # (B, K) e~_k, where the default λ come from


@dataclass
class _Take:
    """A request's per-action arguments read against the prompt's actions (step 2 of generate)."""
    lambdas: list[float]
    placement: str
    variants: list             # per action: the variant it follows, or None (the mean)
    n_frames: int
    clips: dict                # {action index: joints (T, 22, 3)} user clips
    auto: tuple[int, ...]      # the actions whose local action is sampled (no clip)


@dataclass
class LocalReferences:
    """What the action level of a take is guided toward (steps 3 and 4 of generate, every action's
    local action sampled): tensors shared with `GuidedMotionPipeline.cache`, not to be modified."""
    motion: torch.Tensor       # (1, Q, D) z^m of the prompt, the action level's condition
    refs: torch.Tensor         # (K, n_variants, Q, D) the local actions' action-level latents c_k
    lengths: list[int]         # per action: its local action's frames


class MotionKey(NamedTuple):
    """A motion level: the prompt's and its local-action samples' (`auto`: the actions sampled)."""
    text: str
    seed: int
    motion_steps: int
    n_variants: int
    auto: tuple


class LocalKey(NamedTuple):
    """A local-action set: sampled at `local_steps` on that motion level, plus the user clips."""
    text: str
    seed: int
    motion_steps: int
    local_steps: int
    n_variants: int
    clips: tuple               # ((action index, sha1 of the clip's joints), ...)


class _LRU:
    """A dict that keeps its `size` most recently used entries."""

    def __init__(self, size: int):
        self.size, self._d = size, OrderedDict()

    def get(self, key):
        if key in self._d:
            self._d.move_to_end(key)
            return self._d[key]
        return None

    def put(self, key, value):
        self._d[key] = value
        self._d.move_to_end(key)
        while len(self._d) > self.size:
            self._d.popitem(last=False)
        return value

    def __contains__(self, key) -> bool:
        return key in self._d

    def __len__(self) -> int:
        return len(self._d)


class LevelCache:
    """The levels a take shares with every other take of the same text and seed, which
    `regenerate` reuses. None of them depends on λ, the variants picked, the placement, the
    length or the foot lock; each sub-cache keeps its CACHE_SIZE most recent entries.

    - prompts: text -> the prompt's graph and GAT embeddings; (text, auto) -> its local descriptions'
    - motion: MotionKey -> (z^m of the prompt (1, Q, D), z^m of the local-action samples or None)
    - locals: LocalKey -> {"refs" (K, V, Q, D), "lengths", "auto", and, filled on first use,
      "refs_s" (their specific level) and "joints" (decoded)}
    """

    def __init__(self, size: int = CACHE_SIZE):
        self.prompts, self.motion, self.locals = _LRU(size), _LRU(size), _LRU(size)

    def holds(self, motion_key: MotionKey, local_key: LocalKey | None = None) -> bool:
        """Whether a take with these keys finds its motion level (and local-action set) here."""
        return motion_key in self.motion and (local_key is None or local_key in self.locals)


def resolve_device(device: str | torch.device = "auto") -> torch.device:
    """"auto": CUDA when present, else MPS where it works, else CPU."""
    if str(device) != "auto":
        dev = torch.device(device)
        if dev.type == "cuda" and not torch.cuda.is_available():
            raise ValueError("device 'cuda' asked for but torch sees no CUDA GPU; use device='auto' or 'cpu'")
        return dev
    if torch.cuda.is_available():
        return torch.device("cuda")
    mps = getattr(torch.backends, "mps", None)
    if mps is not None and mps.is_available():
        try:
            torch.ones(1, device="mps").sum().item()
            return torch.device("mps")
        except Exception:  # MPS present but unusable (old macOS, missing ops): stay on CPU
            pass
    return torch.device("cpu")


def _diverged(what: str, lambdas=None) -> str:
    said = f" with lambdas {[round(x, 3) for x in lambdas]}" if lambdas is not None else ""
    return (f"the {what} is not finite (NaN or infinite){said}: the model diverged. Try lower lambdas or "
            "another seed; if it persists, the model folder is broken (re-export it)")


def _check_finite(z: torch.Tensor, what: str, lambdas=None) -> None:
    if not bool(torch.isfinite(z).all()):
        raise RuntimeError(_diverged(what, lambdas))


def _clip_digest(joints: np.ndarray) -> str:
    a = np.ascontiguousarray(joints, dtype=np.float32)
    return hashlib.sha1(a.tobytes() + str(a.shape).encode()).hexdigest()


def _continue(prev: np.ndarray, new: np.ndarray) -> np.ndarray:
    from .long_takes import continue_from

    return continue_from(prev, new)


def _features_of(joints: np.ndarray) -> np.ndarray:
    """(T, 263) features of joints that no decoder made (joined or spliced takes): HumanML3D's
    procedure (T-1 rows), the last row repeated."""
    from .motion.features import joints_to_features

    f = joints_to_features(joints)
    return np.concatenate([f, f[-1:]]).astype(np.float32)


class GuidedMotionPipeline:
    def __init__(self, loaded: LoadedModel, text_encoder, device: torch.device, num_threads: int | None = None):
        self.loaded = loaded
        self.model = loaded.model
        self.cfg = loaded.config
        self.device = device
        self.text_encoder = text_encoder
        self.mean, self.std = loaded.mean, loaded.std
        # {"verbs": {verb: count}, "content": {label: count}, "source": ...} of the training data, or None
        self.vocabulary = getattr(loaded, "vocabulary", None)
        self.schedulers = {lvl: make_scheduler(self.cfg.scheduler) for lvl in LEVEL_ID}
        self.local_scheduler = make_scheduler(self.cfg.scheduler)  # the local actions' action level
        width = max(self.cfg.denoiser(l).width for l in LEVEL_ID)
        if num_threads is None and device.type == "cpu" and width <= SINGLE_THREAD_MAX_WIDTH:
            num_threads = 1
        self.num_threads = num_threads  # None: leave torch's setting alone
        self.clear_cache()

    @contextlib.contextmanager
    def _threads(self):
        if self.num_threads is None:
            yield
            return
        before = torch.get_num_threads()
        torch.set_num_threads(self.num_threads)
        try:
            yield
        finally:
            torch.set_num_threads(before)

    # ------------------------------------------------------------------ loading
    @classmethod
    def from_pretrained(cls, path: str | Path | None = None, device: str = "auto",
                        num_threads: int | None = None) -> "GuidedMotionPipeline":
        from .text import TextEncoder

        dev = resolve_device(device)
        loaded = load_model(DEFAULT_MODEL_DIR if path is None else path, device=dev)
        encoder = TextEncoder(loaded.config.text_encoder, device=str(dev))
        if encoder.dim != loaded.config.text_dim:
            raise ValueError(f"text encoder {loaded.config.text_encoder!r} gives {encoder.dim}-d features but the "
                             f"model was trained with {loaded.config.text_dim}-d ones")
        return cls(loaded, encoder, dev, num_threads)

    def clear_cache(self) -> None:
        """Forget every cached level (the next take computes them again, to the same bits)."""
        self.cache = LevelCache()

    # ------------------------------------------------------------------ text
    def _embed_graphs(self, graphs) -> _Prompt:
        from .models.gat import GraphBatch

        feats = [self.text_encoder.encode(g) for g in graphs]
        batch = GraphBatch.from_graphs(graphs, feats)
        batch = batch.to(self.device) if hasattr(batch, "to") else batch
        V, kinds = self.model.embed_nodes(batch)
        return _Prompt(graphs, V, kinds.to(self.device), self.model.guiding_weights(batch))

    def _prompt(self, text: str) -> _Prompt:
        from .graph import parse

        if not isinstance(text, str) or not text.strip():
            raise ValueError("text must be a non-empty description, e.g. 'a person walks forward then sits down'")
        hit = self.cache.prompts.get(text)
        if hit is None:
            graph = parse(text)
            hit = self._embed_graphs([graph])
            hit.graph = graph
            self.cache.prompts.put(text, hit)
        return hit

    def _default_lambdas(self, prompt: _Prompt) -> list[float]:
        """Each action's λ when the caller gives none: its GAT weight ẽ_k; a sequence's are
        renormalised over its actions (`GuidanceConfig.sequence_shares`) and mixed with equal
        shares (`share_floor`). Then floored: an action of a sequence at SEQUENCE_MIN_LAMBDA (at
        most `stretch_from`), a one-action prompt at ONE_ACTION_MIN_LAMBDA."""
        gat = [float(x) for x in prompt.gat_weights[0, :len(prompt.graph.actions)].cpu()]
        total, g = sum(gat), self.cfg.guidance
        if g.sequence_shares and len(gat) > 1 and total > 0:
            gat = [(1.0 - g.share_floor) * x / total + g.share_floor / len(gat) for x in gat]
        least = min(SEQUENCE_MIN_LAMBDA, g.stretch_from) if len(gat) > 1 else ONE_ACTION_MIN_LAMBDA
        return [max(x, least) for x in gat]

    def parse(self, text: str) -> ParsedPrompt:
        with torch.inference_mode():
            p = self._prompt(text)
        return ParsedPrompt(p.graph, self._default_lambdas(p), self.known_verbs(p.graph), self._take_frames(p.graph, None))

    def known_verbs(self, graph) -> list:
        """Per action: whether the training data had its verb (None: the model has no vocabulary.json)."""
        if self.vocabulary is None:
            return [None] * len(graph.actions)
        verbs = self.vocabulary.get("verbs", {})
        return [a.verb in verbs for a in graph.actions]

    # ------------------------------------------------------------------ arguments
    @staticmethod
    def _action_indices(graph, key, what: str) -> list[int]:
        """The actions a per-action argument's key names (core.lambda_args.action_key): an index,
        or a verb (every action with it)."""
        k = len(graph.actions)
        verbs = [a.verb for a in graph.actions]
        try:
            name = action_key(key, what)
        except ValueError:
            name = None
        if isinstance(name, int):
            if not 0 <= name < k:
                raise ValueError(f"{what}: action index {name} out of range; the prompt has {k} action(s): {verbs}")
            return [name]
        if name in verbs:
            return [i for i, v in enumerate(verbs) if v == name]
        raise ValueError(f"{what}: {key!r} is neither an action index nor a verb of the prompt; "
                         f"its actions are {verbs}")

    def _resolve_lambdas(self, graph, defaults: list[float], lambdas) -> list[float]:
        k = len(graph.actions)
        verbs = [a.verb for a in graph.actions]
        given: dict[int, Any] = {}
        if lambdas is None:
            pass
        elif isinstance(lambdas, dict):
            for key, value in lambdas.items():
                for i in self._action_indices(graph, key, "lambdas"):
                    given[i] = value
        else:
            if isinstance(lambdas, (str, bytes)) or not hasattr(lambdas, "__len__"):
                raise ValueError(f"lambdas must be a list with one λ per action or a dict "
                                 f"{{verb or index: λ}}, got {lambdas!r}")
            if len(lambdas) != k:
                raise ValueError(f"lambdas has {len(lambdas)} value(s) but the prompt has {k} action(s) "
                                 f"{verbs}; give one λ per action or a dict")
            given = dict(enumerate(lambdas))
        out = list(defaults)
        lo, hi = LAMBDA_RANGE
        for i, value in given.items():
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"lambdas: the λ of action {i} ({verbs[i]!r}) must be a number "
                                 f"from {lo:g} to {hi:g}, got {value!r}") from None
            if not (math.isfinite(value) and lo <= value <= hi):
                raise ValueError(f"lambdas: the λ of action {i} ({verbs[i]!r}) is {value:g}; allowed range is "
                                 f"{lo:g} to {hi:g} (0 switches its guidance off)")
            out[i] = value
        return out

    def _placement(self, placement) -> str:
        if placement is None:
            return self.cfg.guidance.placement
        if placement not in PLACEMENTS:
            raise ValueError(f"placement must be one of {', '.join(PLACEMENTS)} (None: the model's "
                             f"{self.cfg.guidance.placement!r}), got {placement!r}")
        return placement

    @staticmethod
    def _n_variants(n_variants) -> int:
        if isinstance(n_variants, bool) or not isinstance(n_variants, (int, np.integer)) \
                or not 1 <= n_variants <= MAX_VARIANTS:
            raise ValueError(f"n_variants must be a whole number from 1 to {MAX_VARIANTS}, got {n_variants!r}")
        return int(n_variants)

    def _resolve_variants(self, graph, variant, variants, n_variants: int) -> list:
        """Per action: the variant index whose local action guides it, or None (mean of all)."""
        k = len(graph.actions)
        verbs = [a.verb for a in graph.actions]

        def check(v, who: str):
            if v is None:
                return None
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 0 <= v < n_variants:
                raise ValueError(f"{who}: variant must be None (the mean of all) or 0..{n_variants - 1} "
                                 f"(n_variants={n_variants}), got {v!r}")
            return int(v)

        out = [check(variant, "variant")] * k
        if variants is None:
            return out
        if isinstance(variants, dict):
            for key, v in variants.items():
                for i in self._action_indices(graph, key, "variants"):
                    out[i] = check(v, f"variants[{i}] ({verbs[i]!r})")
        elif isinstance(variants, (list, tuple)):
            if len(variants) != k:
                raise ValueError(f"variants has {len(variants)} entries but the prompt has {k} action(s) {verbs}; "
                                 "give one per action (None = the mean) or a dict {verb or index: variant}")
            out = [check(v, f"variants[{i}] ({verbs[i]!r})") for i, v in enumerate(variants)]
        else:
            raise ValueError(f"variants must be a dict {{verb or index: variant}} or a list, got {variants!r}")
        return out

    def _take_frames(self, graph, n_frames) -> int:
        """A take's length: up to MAX_TAKE_FRAMES (made window by window past max_frames). Auto
        (None) is the model's length rule; for a prompt of more than LONG_AUTO_ACTIONS actions the
        rule's sum is not cut at max_frames."""
        mx = self.cfg.max_frames
        if n_frames is None:
            if len(graph.actions) > LONG_AUTO_ACTIONS:
                n = dataclasses.replace(self.cfg.length, max_frames=MAX_TAKE_FRAMES).predict_graph(graph)
                if n > mx:
                    return n
            return self._n_frames(graph, None)
        try:
            n = int(n_frames)
        except (TypeError, ValueError):
            n = None
        if isinstance(n_frames, bool) or n is None or n != n_frames or not 1 <= n <= MAX_TAKE_FRAMES:
            raise ValueError(f"n_frames must be a whole number of frames from 1 to {MAX_TAKE_FRAMES} "
                             f"({MAX_TAKE_FRAMES / self.cfg.fps:.0f} s at {self.cfg.fps} fps; past {mx} the take "
                             f"is made window by window), got {n_frames!r}")
        return n

    def _start_motion(self, start_motion) -> np.ndarray | None:
        if start_motion is None:
            return None
        raw = getattr(start_motion, "joints", start_motion)
        try:
            joints = np.asarray(raw, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError("start_motion must be joints (T, 22, 3) (or a core.motion.bvh.Motion), got "
                             f"{type(start_motion).__name__}") from None
        if joints.ndim != 3 or joints.shape[1:] != (22, 3):
            raise ValueError(f"start_motion must be joints (T, 22, 3) in SMPL-22 order, metres, {self.cfg.fps} fps; "
                             f"got shape {joints.shape}")
        if len(joints) < 2:
            raise ValueError(f"start_motion has {len(joints)} frame(s); give at least its last 2 frames "
                             "(the join matches the last frame's velocity too)")
        if not np.isfinite(joints).all():
            raise ValueError("start_motion has NaN or infinite joint positions; clean the motion first")
        return joints

    def _n_frames(self, graph, n_frames) -> int:
        mx = self.cfg.max_frames
        if n_frames is None:
            return min(mx, self.cfg.length.predict_graph(graph))
        n = int(n_frames)
        if n != n_frames or not 1 <= n <= mx:
            raise ValueError(f"n_frames must be a whole number of frames from 1 to {mx} "
                             f"({mx / self.cfg.fps:.1f} s at {self.cfg.fps} fps), got {n_frames}")
        return n

    @staticmethod
    def _steps(steps) -> tuple[int, int, int]:
        try:
            s = tuple(int(x) for x in steps)
        except TypeError:
            raise ValueError(f"steps must be three step counts (motion, action, specific), got {steps!r}") from None
        if len(s) != 3 or min(s) < 1:
            raise ValueError(f"steps must be three positive step counts (motion, action, specific), got {steps!r}")
        if max(s) > MAX_STEPS:
            raise ValueError(f"steps must be at most {MAX_STEPS} per level (the scheduler's training steps); "
                             f"got {steps!r} — 50/50/50 is the paper's setting")
        return s

    def _user_clips(self, graph, local_actions) -> dict[int, np.ndarray]:
        """{action index: joints (T, 22, 3)} from Motions, joint arrays or .bvh paths."""
        if not local_actions:
            return {}
        if not isinstance(local_actions, dict):
            raise ValueError("local_actions must be a dict {action index or verb: clip}, the clip a "
                             "core.motion.bvh.Motion, joints (T, 22, 3) or the path of a .bvh file")
        clips = {}
        for key, clip in local_actions.items():
            for i in self._action_indices(graph, key, "local_actions"):
                clips[i] = self._clip_joints(clip, f"local_actions[{i}] ({graph.actions[i].verb!r})")
        return clips

    def _clip_joints(self, clip, label: str) -> np.ndarray:
        from .motion.bvh import Motion, load_bvh

        if isinstance(clip, (str, os.PathLike)):
            path = Path(clip)
            if not path.is_file():
                raise ValueError(f"{label}: no BVH file at {path}")
            try:
                clip = load_bvh(path, rig="auto")
            except (ValueError, OSError, UnicodeDecodeError) as exc:
                raise ValueError(f"{label}: cannot load {path}: {exc}") from exc
        if isinstance(clip, Motion) and abs(float(clip.fps) - self.cfg.fps) > 1e-6:
            raise ValueError(f"{label}: the clip runs at {clip.fps} fps; load it with core.motion.bvh.load_bvh, "
                             f"which resamples to {self.cfg.fps} fps")
        raw = getattr(clip, "joints", clip)
        try:
            joints = np.asarray(raw, dtype=np.float32)
        except (TypeError, ValueError):
            raise ValueError(f"{label}: expected a core.motion.bvh.Motion, joints (T, 22, 3) or a .bvh path, "
                             f"got {type(clip).__name__}") from None
        if joints.ndim != 3 or joints.shape[1:] != (22, 3) or len(joints) < 2:
            raise ValueError(f"{label}: joints must be (T, 22, 3) with T >= 2 frames (SMPL-22 order, metres, "
                             f"{self.cfg.fps} fps), got shape {joints.shape}")
        if not np.isfinite(joints).all():
            raise ValueError(f"{label}: the clip has NaN or infinite joint positions")
        return joints

    # ------------------------------------------------------------------ levels
    def _cfg_sample(self, level, prompt_V, kinds, prev, z_T, steps, scheduler, guide=None,
                    name=None, callback=None, cancel=None):
        cond, uncond = self.model.cfg_conditions(level, prompt_V, kinds, prev)
        return sample_level(self.model.denoisers[level], cond, uncond, z_T, scheduler=scheduler, steps=steps,
                            cfg_scale=self.cfg.guidance_scale(level), cfg_interval=self.cfg.guidance_interval(level),
                            eta=self.cfg.scheduler.eta, guide=guide,
                            level=name or level, callback=callback, cancel=cancel,
                            prediction_type=self.cfg.prediction_type)

    def _noise(self, level: str, seeds: list[int]) -> torch.Tensor:
        d = self.cfg.denoiser(level)
        return initial_noise(seeds, (d.num_tokens, d.latent_dim), self.device)

    def _decode(self, level: str, z: torch.Tensor, lengths: list[int]) -> list[np.ndarray]:
        """Scaled latents (B, Q, D) -> un-normalised features per row, cut to its length."""
        T = max(lengths)
        mask = torch.arange(T, device=self.device)[None] < torch.tensor(lengths, device=self.device)[:, None]
        feats = self.model.decode(level, z, mask) * self.std + self.mean
        return [feats[i, :n].float().cpu().numpy() for i, n in enumerate(lengths)]

    def _encode_clip(self, joints: np.ndarray, level: str = "action") -> tuple[torch.Tensor, int]:
        from .motion.features import joints_to_features

        f = joints_to_features(joints)[: self.cfg.max_frames]
        x = (torch.from_numpy(f).to(self.device) - self.mean) / self.std
        mask = torch.ones(1, len(f), dtype=torch.bool, device=self.device)
        return self.model.encode(level, x[None], mask)[0], len(f)

    def _local_prompts(self, text: str, prompt: _Prompt, auto: tuple[int, ...]) -> _Prompt | None:
        """Graphs + GAT embeddings of the local descriptions of actions `auto` (one batch)."""
        from .graph import parse

        if not auto:
            return None
        key = (text, auto)
        hit = self.cache.prompts.get(key)
        if hit is None:
            acts = prompt.graph.actions
            graphs = [parse(acts[i].local_description or acts[i].text) for i in auto]
            hit = self.cache.prompts.put(key, self._embed_graphs(graphs))
        return hit

    def _motion_level(self, text, prompt, locals_prompt, auto, seed, steps, n_variants, callback, cancel):
        """Motion level of the prompt and of every auto local-action sample, in one batch:
        returns (z^m of the prompt (1, Q, D), z^m of the samples (len(auto) * n_variants, Q, D) or None).
        The batch is the same whatever the lambdas, so the cached result equals a fresh one."""
        key = MotionKey(text, seed, steps[0], n_variants, auto)
        hit = self.cache.motion.get(key)
        if hit is not None:
            return hit
        V, kinds = [prompt.V], [prompt.kinds]
        seeds = [derive_seed(seed, LEVEL_ID["motion"])]
        if locals_prompt is not None:
            V.append(locals_prompt.V.repeat_interleave(n_variants, 0))
            kinds.append(locals_prompt.kinds.repeat_interleave(n_variants, 0))
            seeds += [derive_seed(seed, LOCAL_STREAM + i, v, 0) for i in auto for v in range(n_variants)]
        n = max(x.shape[1] for x in V)
        V = torch.cat([torch.nn.functional.pad(x, (0, 0, 0, n - x.shape[1])) for x in V])
        kinds = torch.cat([torch.nn.functional.pad(x, (0, n - x.shape[1]), value=-1) for x in kinds])
        z = self._cfg_sample("motion", V, kinds, None, self._noise("motion", seeds), steps[0],
                             self.schedulers["motion"], callback=callback, cancel=cancel)
        return self.cache.motion.put(key, (z[:1], z[1:] if locals_prompt is not None else None))

    def local_action_steps(self, steps) -> int:
        return max(1, round(steps[1] * self.cfg.guidance.local_steps))

    def _local_set(self, text, prompt, locals_prompt, z_m_locals, auto, seed, steps, n_variants, clips,
                   callback, cancel):
        """References c (K, n_variants, Q, D) (user clips repeated over the variants) and lengths."""
        graph = prompt.graph
        k = len(graph.actions)
        n_la = self.local_action_steps(steps)
        key = self._local_key(text, seed, steps, n_variants, clips)
        hit = self.cache.locals.get(key)
        if hit is not None:
            return hit
        d = self.cfg.denoiser("action")
        refs = torch.zeros(k, n_variants, d.num_tokens, d.latent_dim, device=self.device)
        lengths = [0] * k
        if auto:
            lp = locals_prompt
            V = lp.V.repeat_interleave(n_variants, 0)
            kinds = lp.kinds.repeat_interleave(n_variants, 0)
            seeds_a = [derive_seed(seed, LOCAL_STREAM + i, v, 1) for i in auto for v in range(n_variants)]
            z_a = self._cfg_sample("action", V, kinds, z_m_locals, self._noise("action", seeds_a), n_la,
                                   self.local_scheduler, name="local_action", callback=callback, cancel=cancel)
            refs[list(auto)] = z_a.view(len(auto), n_variants, d.num_tokens, d.latent_dim)
            for j, i in enumerate(auto):
                # inside a sequence an action lasts its share of one (a walk ~40 frames, not its 144 alone):
                # the timed stretches, the local action's frames and the aligner all read this length
                lengths[i] = self.cfg.length.action_frames(lp.graph[j], in_sequence=k > 1)
        for i, joints in clips.items():
            try:
                z, n = self._encode_clip(joints)
            except ValueError as exc:  # e.g. two joints on top of each other: not a usable skeleton
                raise ValueError(f"local_actions[{i}] ({graph.actions[i].verb!r}): {exc}") from None
            refs[i] = z[None].expand(n_variants, -1, -1)
            lengths[i] = n
        return self.cache.locals.put(key, {"refs": refs, "lengths": lengths, "auto": auto, "joints": None})

    def _local_key(self, text, seed, steps, n_variants, clips) -> LocalKey:
        digests = tuple(sorted((i, _clip_digest(c)) for i, c in clips.items()))
        return LocalKey(text, seed, steps[0], self.local_action_steps(steps), n_variants, digests)

    def _local_specific(self, local, locals_prompt, seed, steps, clips, callback, cancel) -> torch.Tensor:
        """Specific-level references (K, n_variants, Q, D) for the timed specific-level pull: each
        auto local action's specific level (same local description, conditioned on its action-level
        sample, as many steps as that sample), a user clip encoded by VAE_s. Sampled once per local
        set, so a cached result equals a fresh one whatever the lambdas."""
        if local.get("refs_s") is not None:
            return local["refs_s"]
        refs, auto = local["refs"], local["auto"]
        k, n_var = refs.shape[:2]
        d = self.cfg.denoiser("specific")
        refs_s = torch.zeros(k, n_var, d.num_tokens, d.latent_dim, device=self.device)
        if auto:
            lp = locals_prompt
            seeds_s = [derive_seed(seed, LOCAL_STREAM + i, v, 2) for i in auto for v in range(n_var)]
            z_s = self._cfg_sample("specific", lp.V.repeat_interleave(n_var, 0), lp.kinds.repeat_interleave(n_var, 0),
                                   refs[list(auto)].reshape(len(auto) * n_var, *refs.shape[2:]),
                                   self._noise("specific", seeds_s), self.local_action_steps(steps),
                                   self.local_scheduler, name="local_specific", callback=callback, cancel=cancel)
            refs_s[list(auto)] = z_s.view(len(auto), n_var, d.num_tokens, d.latent_dim)
        if self.model.parts["vae_specific"] == "full":  # else a clip's action pulls at the action level only
            for i, joints in clips.items():
                refs_s[i] = self._encode_clip(joints, "specific")[0][None].expand(n_var, -1, -1)
        local["refs_s"] = refs_s
        return refs_s

    def _local_joints(self, local) -> list[list[np.ndarray]]:
        """Decoded joints of every local action: [action][variant] (a user clip has one entry).
        All rows are decoded in one batch whose make-up depends only on the cached set, so a
        result never depends on which variants earlier calls asked for."""
        from .motion.features import features_to_joints

        if local["joints"] is None:
            refs, lengths = local["refs"], local["lengths"]
            k, n_var = refs.shape[:2]
            rows = [(i, v) for i in range(k) for v in (range(n_var) if i in local["auto"] else (0,))]
            out: list[list] = [[] for _ in range(k)]
            if rows:
                z = torch.stack([refs[i, v] for i, v in rows])
                feats = self._decode("action", z, [lengths[i] for i, _ in rows])
                for (i, _), f in zip(rows, feats):
                    out[i].append(features_to_joints(f))
            local["joints"] = out
        return local["joints"]

    # ------------------------------------------------------------------ generation
    def generate(self, text: str, *, lambdas=None, seed: int = 0, n_frames: int | None = None,
                 steps=(50, 50, 50), local_actions: dict | None = None, n_variants: int = 1,
                 variant: int | None = None, variants=None, ranges: bool = True, foot_lock: bool = True,
                 placement: str | None = None, start_motion=None, loop: bool = False, in_place: bool = False,
                 callback: Callable | None = None, cancel=None) -> MotionResult:
        """One take. `variants` {verb or index: i} (or a list, one per action) picks variant i of
        that action's local action; actions not listed use `variant` (None: the mean of the
        n_variants). `ranges=False` skips the action ranges (and, with every lambda 0, the local
        actions they need). `foot_lock` (on by default) holds each stance foot in place by bending its leg
        (core.motion.foot_lock; the root path is kept); the decoder's own features stay in
        `decoded_features`. `placement` ("whole" or "timed"; None: the model's setting) says where
        an action's λ pulls: the whole take toward its local action, or only its own stretch, in
        prompt order (docs/GUIDANCE.md: "timed" keeps the other actions of a sequence).
        `n_frames` up to MAX_TAKE_FRAMES: past the model's max_frames the actions are laid out over
        the whole take and made window by window (core.long_takes). `start_motion` (T, 22, 3): the
        take starts at its last frame, pose, place and velocity. `loop`: the last frame's pose and
        velocity are the first's. `in_place`: the pelvis stays put on the floor."""
        request = GenerationRequest(text, lambdas, seed, n_frames, steps, local_actions, n_variants, variant,
                                    variants, ranges, foot_lock, placement, start_motion, bool(loop), bool(in_place))
        return self._generate(request, callback, cancel)

    def regenerate(self, take: MotionResult | GenerationRequest, *, lambdas=_KEEP, variant=_KEEP, variants=_KEEP,
                   placement=_KEEP, n_frames=_KEEP, foot_lock=_KEEP, ranges=_KEEP,
                   callback: Callable | None = None, cancel=None) -> MotionResult:
        """`take` (a MotionResult, or the GenerationRequest it was made from) again with new λ, or
        other variants, placement, length, foot lock or ranges; an argument not given keeps the
        take's (`lambdas=None`: the GAT defaults, as in generate). Text, seed, steps, n_variants
        and the user clips stay, so the prompt's encoding, its motion level and the local actions
        come from `self.cache` (LevelCache: MotionKey, LocalKey) and only the action and specific
        levels run; the result is the one `generate` gives for the same arguments, bit for bit
        (an entry the cache has dropped is computed again, to the same bits)."""
        request = take.request if isinstance(take, MotionResult) else take
        if not isinstance(request, GenerationRequest):
            raise ValueError("regenerate takes a MotionResult from generate (or a GenerationRequest); "
                             f"got {type(take).__name__}" + (" without its request" if request is None else ""))
        changes = {name: value for name, value in (("lambdas", lambdas), ("variant", variant), ("variants", variants),
                                                   ("placement", placement), ("n_frames", n_frames),
                                                   ("foot_lock", foot_lock), ("ranges", ranges)) if value is not _KEEP}
        return self._generate(dataclasses.replace(request, **changes), callback, cancel)

    def edit(self, result: MotionResult, action, *, lambdas=None, seed: int | None = None,
             callback: Callable | None = None, cancel=None) -> MotionResult:
        """`result` with action `action` (index or verb) drawn again: at a new seed (`seed`; None:
        the take's seed + 1 when no λ is given, else the take's; the action and specific levels
        are drawn on it, the take's motion level and local actions kept) and/or a new λ
        (`lambdas`: that action's λ as a number, or as generate takes them). Every frame more than EDIT_MARGIN
        frames outside the action's range is kept as it was; the new stretch joins the kept frames
        in pose and velocity (core.long_takes.splice)."""
        from .long_takes import splice

        req = result.request if isinstance(result, MotionResult) else None
        if req is None:
            raise ValueError("edit takes a MotionResult from generate (with its request)")
        if not result.action_ranges:
            raise ValueError("edit needs the take's action_ranges: generate it with ranges=True")
        with torch.inference_mode():
            prompt = self._prompt(req.text)
        graph = prompt.graph
        ks = self._action_indices(graph, action, "edit: action")
        if len(ks) != 1:
            raise ValueError(f"edit: {action!r} names {len(ks)} actions; give the action's index")
        k = ks[0]
        if lambdas is not None and not isinstance(lambdas, (dict, list, tuple)):
            lambdas = {k: lambdas}
        new_seed = (int(result.seed) + (1 if lambdas is None else 0)) if seed is None else int(seed)
        T = len(result.joints)
        start, end = result.action_ranges[k]
        if result.windows is None:
            full = self._resolve_lambdas(graph, result.lambdas, lambdas) if lambdas is not None else result.lambdas
            # The take's motion level and local actions stay (cached): only the action and specific
            # levels are drawn again, on the new seed's noise, so an edit costs a λ regeneration.
            again = self._generate(dataclasses.replace(req, lambdas=full, draw_seed=new_seed, start_motion=None,
                                                       loop=False), callback, cancel)
            a, b = max(0, start - EDIT_MARGIN), min(T, end + EDIT_MARGIN)
            seg = again.joints[a:b]
        else:
            # only the windows of action k are made again, each at its own new seed
            mine = [(w, win) for w, win in enumerate(result.windows) if win[0] == k]
            a, b = mine[0][1][1], mine[-1][1][2]
            lam = None if lambdas is None else [self._resolve_lambdas(graph, result.lambdas, lambdas)[k]]
            seg = None
            for w, (_, lo, hi, sub) in mine:
                sub = dataclasses.replace(sub, draw_seed=self._window_seed(new_seed, w),
                                          lambdas=lam if lam is not None else sub.lambdas)
                r = self._generate_one(sub, callback, cancel)
                seg = r.joints if seg is None else np.concatenate([seg, _continue(seg, r.joints)[1:]])
            if a > 0:  # the windows after the first carry the frame they continue from
                seg = seg[1:]
        joints = splice(result.joints, seg, a, b).astype(np.float32)
        new_lambdas = list(result.lambdas)
        if lambdas is not None:
            new_lambdas[k] = self._resolve_lambdas(graph, result.lambdas, lambdas)[k]
        return dataclasses.replace(result, joints=joints, features=_features_of(joints), lambdas=new_lambdas,
                                   timings={})

    def _generate(self, req: GenerationRequest, callback, cancel) -> MotionResult:
        """A take of any length: one window, or (past max_frames) window by window; then the join
        to `start_motion` and the loop closure."""
        from .long_takes import close_loop

        self._steps(req.steps), self._n_variants(req.n_variants)
        start = self._start_motion(req.start_motion)
        if req.loop and start is not None:
            raise ValueError("loop=True with start_motion is not supported: a loop's first frame is its last, "
                             "a continued take's first frame is the start motion's; drop one of them")
        with torch.inference_mode():
            prompt = self._prompt(req.text)
        n = self._take_frames(prompt.graph, req.n_frames)
        if n > self.cfg.max_frames:
            result = self._generate_long(req, prompt, n, callback, cancel)
        else:
            result = self._generate_one(dataclasses.replace(req, start_motion=None, loop=False), callback, cancel)
            result.request = req
        if start is None and not req.loop:
            return result
        joints = result.joints.astype(np.float64)
        if start is not None:
            joints = _continue(start, joints)
        if req.loop:
            joints = close_loop(joints)
        result.joints = joints.astype(np.float32)
        result.features = _features_of(result.joints)
        return result

    @staticmethod
    def _window_seed(seed: int, window: int) -> int:
        return derive_seed(seed, LONG_STREAM, window) % 2 ** 31

    def _generate_long(self, req: GenerationRequest, prompt: _Prompt, n_frames: int, callback, cancel) -> MotionResult:
        """Past max_frames: every action in its own windows (core.long_takes.layout), each window a
        take of its local description (the prompt itself for a one-action prompt) at its own seed,
        each continuing the one before."""
        from .long_takes import layout

        t0 = time.perf_counter()
        graph = prompt.graph
        acts = graph.actions
        texts = [req.text] if len(acts) <= 1 else [a.local_description or a.text for a in acts]
        n_variants = self._n_variants(req.n_variants)
        with torch.inference_mode():
            subs = [self._prompt(t).graph for t in texts]
            lambdas = (None if req.lambdas is None else
                       self._resolve_lambdas(graph, self._default_lambdas(prompt), req.lambdas))
            variants = self._resolve_variants(graph, req.variant, req.variants, n_variants)
            clips = self._user_clips(graph, req.local_actions)
        lengths = [self.cfg.length.predict_graph(g) if g.actions else self.cfg.length.min_frames for g in subs]
        ranges, windows = layout(lengths, n_frames, self.cfg.max_frames)
        joints, decoded, results, out_windows = None, [], {}, []
        for w, (i, lo, hi) in enumerate(windows):
            one = len(subs[i].actions) == 1 and len(acts) >= 1
            sub = GenerationRequest(
                texts[i], lambdas=[lambdas[i]] if (one and lambdas is not None) else None,
                seed=self._window_seed(int(req.seed), w), n_frames=hi - lo + (1 if w else 0), steps=req.steps,
                local_actions={0: clips[i]} if (one and i in clips) else None, n_variants=n_variants,
                variant=variants[i] if (one and variants) else None, ranges=req.ranges, foot_lock=req.foot_lock,
                placement=req.placement, in_place=req.in_place)
            r = self._generate_one(sub, callback, cancel)
            results.setdefault(i, r)
            out_windows.append((i, lo, hi, sub))
            if joints is None:
                joints, decoded = r.joints.astype(np.float64), [r.decoded_features]
            else:
                joints = np.concatenate([joints, _continue(joints, r.joints)[1:]])
                decoded.append(r.decoded_features[1:])
        joints = joints.astype(np.float32)
        k = len(acts)
        first = [results[i] for i in range(len(texts))]
        used = [r.lambdas[0] if r.lambdas else 0.0 for r in first][:k]
        return MotionResult(
            joints=joints, features=_features_of(joints), graph=graph, lambdas=used,
            local_actions=[r.local_actions[0] if r.local_actions else None for r in first][:k],
            timings={"total": time.perf_counter() - t0}, seed=int(req.seed), text=req.text,
            fps=self.cfg.fps, action_ranges=([tuple(x) for x in ranges][:k] if req.ranges else None),
            variants=[r.variants[0] if r.variants else None for r in first][:k], n_variants=n_variants,
            decoded_features=np.concatenate(decoded), placement=first[0].placement, request=req,
            windows=out_windows)

    def _generate_one(self, req: GenerationRequest, callback, cancel) -> MotionResult:
        """One window (at most max_frames): steps 1-9."""
        t0 = time.perf_counter()
        timings: dict[str, float] = {}
        # 1. check inputs (those that need no prompt)
        steps, n_variants, seed = self._steps(req.steps), self._n_variants(req.n_variants), int(req.seed)
        draw = seed if req.draw_seed is None else int(req.draw_seed)
        with torch.inference_mode(), self._threads():
            # 2. parse and encode (cached per text); the per-action arguments read against its actions
            prompt = self._prompt(req.text)
            take = self._take(prompt, req, n_variants)
            timings["text"] = time.perf_counter() - t0

            # 3. motion level: the prompt's and its local-action samples' (cached per text and seed)
            t = time.perf_counter()
            locals_prompt = self._local_prompts(req.text, prompt, take.auto)
            z_m, z_m_locals = self._motion_level(req.text, prompt, locals_prompt, take.auto, seed, steps, n_variants,
                                                 callback, cancel)
            _check_finite(z_m, "motion level")
            timings["motion"] = time.perf_counter() - t

            # 4. local actions (cached), when some λ is not 0, a clip is given or the ranges are wanted
            t = time.perf_counter()
            local = None
            if take.lambdas and (any(x != 0.0 for x in take.lambdas) or take.clips or req.ranges):
                local = self._local_set(req.text, prompt, locals_prompt, z_m_locals, take.auto, seed, steps,
                                        n_variants, take.clips, callback, cancel)
                self._local_joints(local)

            # 5. guides (core.diffusion.guidance.build_guides)
            guides = self._guides(local, locals_prompt, take, seed, steps, callback, cancel)
            timings["local"] = time.perf_counter() - t

            # 6. action level, guided by the local actions
            t = time.perf_counter()
            z_a = self._level("action", prompt, z_m, draw, steps[1], guides.action, callback, cancel)
            _check_finite(z_a, "action level", take.lambdas)
            timings["action"] = time.perf_counter() - t

            # 7. specific level (guided too under timed placement, GuidanceConfig.specific_rho)
            t = time.perf_counter()
            z_s = self._level("specific", prompt, z_a, draw, steps[2], guides.specific, callback, cancel)
            _check_finite(z_s, "specific level", take.lambdas)
            timings["specific"] = time.perf_counter() - t

            # 8. decode: VAE_s -> features -> foot lock -> joints
            t = time.perf_counter()
            decoded, feats, joints = self._decode_take(z_s, take, req.foot_lock, req.in_place)
            timings["decode"] = time.perf_counter() - t

        # 9. place: each action's frames in the take (the local actions aligned against it)
        action_ranges = None
        if req.ranges:
            t = time.perf_counter()
            action_ranges = self._place(joints, local, take, guides.stretch)
            timings["ranges"] = time.perf_counter() - t
        timings["total"] = time.perf_counter() - t0
        local_joints = [None] * len(take.lambdas) if local is None else \
            [js[0 if v is None or len(js) == 1 else v] for js, v in zip(local["joints"], take.variants)]
        return MotionResult(joints=joints, features=feats, graph=prompt.graph, lambdas=take.lambdas,
                            local_actions=local_joints, timings=timings, seed=seed, text=req.text, fps=self.cfg.fps,
                            action_ranges=action_ranges, variants=take.variants, n_variants=n_variants,
                            decoded_features=decoded, placement=take.placement, request=req)

    def _take(self, prompt: _Prompt, req: GenerationRequest, n_variants: int) -> _Take:
        graph = prompt.graph
        lambdas = self._resolve_lambdas(graph, self._default_lambdas(prompt), req.lambdas)
        placement = self._placement(req.placement)
        chosen = self._resolve_variants(graph, req.variant, req.variants, n_variants)
        n_frames = self._n_frames(graph, req.n_frames)
        clips = self._user_clips(graph, req.local_actions)
        auto = tuple(i for i in range(len(graph.actions)) if i not in clips)
        return _Take(lambdas, placement, chosen, n_frames, clips, auto)

    def _guides(self, local, locals_prompt, take: _Take, seed, steps, callback, cancel) -> Guides:
        """Step 5: the guides of the action and specific levels from the local actions (none
        without them). The specific level's references are sampled only when that level is pulled."""
        if local is None:
            return Guides()
        refs_s, turns = None, ()
        if wants_specific_guide(self.cfg.guidance, take.placement, take.lambdas):
            refs_s = self._local_specific(local, locals_prompt, seed, steps, take.clips, callback, cancel)
            if not self.cfg.guidance.specific_turns:  # which local actions are turns (their specific pull is off)
                turn_verbs = set(self.cfg.length.turn_verbs)
                turns = [i for j, i in enumerate(local["auto"])
                         if locals_prompt.graph[j].actions[0].verb in turn_verbs]
        return build_guides(local["refs"], local["lengths"], take.lambdas, take.variants, self.cfg.guidance,
                            placement=take.placement, refs_specific=refs_s, turns=turns, clips=list(take.clips),
                            clip_specific=self.model.parts["vae_specific"] == "full", n_frames=take.n_frames)

    def _level(self, level: str, prompt: _Prompt, prev, seed: int, n_steps: int, guide, callback, cancel):
        """Steps 6 and 7: one level of the prompt, on its own noise stream (seed, level)."""
        return self._cfg_sample(level, prompt.V, prompt.kinds, prev,
                                self._noise(level, [derive_seed(seed, LEVEL_ID[level])]), n_steps,
                                self.schedulers[level], guide=guide, callback=callback, cancel=cancel)

    def _decode_take(self, z_s: torch.Tensor, take: _Take, foot_lock, in_place: bool = False
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Step 8: (the decoder's features, the features after foot locking, joints). `in_place`:
        the root's floor velocity is zeroed after the foot lock (the pelvis stays at the origin, the
        turning stays): the travelling take with its root motion taken out, as a game engine reads an
        in-place cycle, so the feet slide back under the body only as the floor would move them."""
        from .motion.features import features_to_joints
        from .motion.foot_lock import lock_feet

        decoded = self._decode("specific", z_s, [take.n_frames])[0]
        feats = lock_feet(decoded) if foot_lock else decoded  # NaN passes through: checked below
        if in_place:
            # Locking the feet of a body held still instead makes the walk shuffle: its stance foot
            # is pinned while the leg swings through (foot skating 0.59 against 0.37 travelling).
            feats = feats.copy()
            feats[:, 1:3] = 0.0  # ROOT: angular velocity, x and z velocity, height
        joints = features_to_joints(feats)
        if not (np.isfinite(feats).all() and np.isfinite(joints).all()):
            raise RuntimeError(_diverged("decoded motion", take.lambdas))
        return decoded, feats, joints

    @staticmethod
    def _place(joints, local, take: _Take, stretch) -> list:
        """Step 9: each action's (start, end) frames, its local action (the variant it followed, or
        all of them) aligned against the take at its stretch's length ([] for no actions), each
        range at least 1 s where the take has room (`min_action_frames`; the same floor as the
        stretches')."""
        from .alignment import align_actions, floor_shares, min_action_frames

        if local is None:
            return []  # no actions
        refs = [js if v is None or len(js) == 1 else [js[v]] for js, v in zip(local["joints"], take.variants)]
        least = min_action_frames(len(joints), len(refs))
        lengths = [max(1, n) for n in (stretch or local["lengths"])]
        if stretch is None:  # "whole": the prior by the local actions' lengths, floored as a timed stretch is
            lengths = floor_shares(lengths, least / len(joints))
        return align_actions(joints, refs, lengths=lengths, min_length=least)

    # ------------------------------------------------------------------ single levels
    # generate's own steps, one at a time, for tools that re-run one level under other settings
    # (core.eval.calibrate): the same calls, noise streams and cache, so the same bits.
    def threads(self):
        """A context in which torch uses the pipeline's thread count (generate sets it itself)."""
        return self._threads()

    def local_references(self, text: str, *, seed: int = 0, steps=(50, 50, 50),
                         n_variants: int = 1) -> LocalReferences:
        """Steps 2-4 of generate for `text` with no user clips: the prompt's motion level and
        every action's local action (from `self.cache` when generate has made them)."""
        steps, n_variants, seed = self._steps(steps), self._n_variants(n_variants), int(seed)
        with torch.inference_mode(), self._threads():
            prompt = self._prompt(text)
            auto = tuple(range(len(prompt.graph.actions)))
            locals_prompt = self._local_prompts(text, prompt, auto)
            z_m, z_m_locals = self._motion_level(text, prompt, locals_prompt, auto, seed, steps, n_variants,
                                                 None, None)
            local = self._local_set(text, prompt, locals_prompt, z_m_locals, auto, seed, steps, n_variants, {},
                                    None, None)
        return LocalReferences(z_m, local["refs"], list(local["lengths"]))

    def sample_level(self, level: str, text: str, prev: torch.Tensor, *, seed: int = 0, n_steps: int = 50,
                     guide=None) -> torch.Tensor:
        """Step 6 or 7 of generate alone: the "action" or "specific" level of `text` conditioned on
        `prev` (the latent of the level above), on generate's noise stream for (seed, level), with
        `guide` (a core.diffusion.guidance guide, or None: unguided)."""
        if level not in ("action", "specific"):
            raise ValueError(f"sample_level samples the 'action' or 'specific' level, got {level!r}")
        with torch.inference_mode(), self._threads():
            return self._level(level, self._prompt(text), prev, int(seed), int(n_steps), guide, None, None)

    def generate_many(self, texts, **kw) -> list[MotionResult]:
        """One result per text, each identical to `generate(text, **kw)`."""
        if isinstance(texts, str):
            raise ValueError("generate_many takes a list of texts; use generate for one")
        return [self.generate(t, **kw) for t in texts]
