"""Text -> motion: GuidedMotionPipeline (parse, generate, generate_many) over a model folder.

Order of work in `generate`: parse + encode the prompt (cached per text) -> motion level
(cached per text, seed, steps) -> local actions (each action's `local_description` sampled
unguided at the motion + action levels in one batch of n_variants per action, or a user clip
encoded by VAE_a; cached) -> action level with local-action guidance -> specific level -> VAE_s
decoder -> joints -> each action's frame range (core.alignment: the local actions aligned against
the take). Changing only the lambdas (or the chosen variants) re-runs the last two levels. Every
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
from typing import Any, Callable

import numpy as np
import torch

from .diffusion.guidance import LocalActionGuide, stretch_lengths, timed_references
from .cancel import GenerationCancelled
from .diffusion.sampler import derive_seed, initial_noise, sample_level
from .diffusion.scheduler import make_scheduler
from .models.config import PLACEMENTS
from .models.io import LoadedModel, load_model

__all__ = ["GuidedMotionPipeline", "MotionResult", "ParsedPrompt", "GenerationCancelled", "resolve_device",
           "LAMBDA_RANGE"]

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
MAX_VARIANTS = 16  # local-action samples per action; each one costs a row of the local batch


@dataclass
class ParsedPrompt:
    graph: Any                 # core.graph.SemanticGraph
    weights: list[float]       # the sliders' defaults: GAT weight e~_k (a sequence's: shares, sequence_shares + share_floor)
    known: list = field(default_factory=list)  # per action: verb in the model's vocabulary (None: no vocabulary)
    n_frames: int = 0          # the take's length when generate() is given none (the model's length rule)


@dataclass
class MotionResult:
    joints: np.ndarray         # (T, 22, 3) metres, Y up
    features: np.ndarray       # (T, 263) un-normalised HumanML3D features
    graph: Any
    lambdas: list[float]       # the per-action weights w_k actually used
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


@dataclass
class _Prompt:
    graph: Any
    V: torch.Tensor            # (B, N, node_dim) GAT node embeddings
    kinds: torch.Tensor        # (B, N) node kinds
    weights: torch.Tensor      # (B, K) e~_k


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


def _make_guide(refs: torch.Tensor, ref_w: torch.Tensor, cfg, lengths=None, lambdas=None) -> LocalActionGuide:
    """The guide over one level's references (K, V, Q, D) with weights (K, V); with `lengths`
    (timed) each reference is re-timed to, and confined to, its action's stretch. `lambdas` (K,):
    each action's λ, which sets how long its variants pull (`GuidanceConfig.lambda_window`)."""
    k, n_var, q, d = refs.shape
    lam = None if lambdas is None else lambdas.reshape(k, 1).expand(k, n_var).reshape(1, k * n_var)
    token_w = None
    if lengths is not None:
        refs, token_w = timed_references(refs, lengths)
        token_w = token_w[:, None].expand(k, n_var, -1).reshape(1, k * n_var, -1)
    return LocalActionGuide(refs.reshape(1, k * n_var, q, d), ref_w.reshape(1, k * n_var), cfg, token_w, lam)


def _lru_put(cache: OrderedDict, key, value):
    cache[key] = value
    cache.move_to_end(key)
    while len(cache) > CACHE_SIZE:
        cache.popitem(last=False)


def _lru_get(cache: OrderedDict, key):
    if key in cache:
        cache.move_to_end(key)
        return cache[key]
    return None


def _diverged(what: str, weights=None) -> str:
    lam = f" with lambdas {[round(w, 3) for w in weights]}" if weights is not None else ""
    return (f"the {what} is not finite (NaN or infinite){lam}: the model diverged. Try lower lambdas or "
            "another seed; if it persists, the model folder is broken (re-export it)")


def _check_finite(z: torch.Tensor, what: str, weights=None) -> None:
    if not bool(torch.isfinite(z).all()):
        raise RuntimeError(_diverged(what, weights))


def _clip_digest(joints: np.ndarray) -> str:
    a = np.ascontiguousarray(joints, dtype=np.float32)
    return hashlib.sha1(a.tobytes() + str(a.shape).encode()).hexdigest()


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
        self._prompts: OrderedDict = OrderedDict()
        self._motion: OrderedDict = OrderedDict()
        self._locals: OrderedDict = OrderedDict()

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
        hit = _lru_get(self._prompts, text)
        if hit is None:
            graph = parse(text)
            hit = self._embed_graphs([graph])
            hit.graph = graph
            _lru_put(self._prompts, text, hit)
        return hit

    def _default_lambdas(self, prompt: _Prompt) -> list[float]:
        """Each action's λ when the caller gives none: its GAT weight ẽ_k; a sequence's are
        renormalised over its actions (`GuidanceConfig.sequence_shares`) and mixed with equal
        shares (`share_floor`)."""
        w = [float(x) for x in prompt.weights[0, :len(prompt.graph.actions)].cpu()]
        total, g = sum(w), self.cfg.guidance
        if g.sequence_shares and len(w) > 1 and total > 0:
            w = [(1.0 - g.share_floor) * x / total + g.share_floor / len(w) for x in w]
        return w

    def parse(self, text: str) -> ParsedPrompt:
        with torch.inference_mode():
            p = self._prompt(text)
        return ParsedPrompt(p.graph, self._default_lambdas(p), self.known_verbs(p.graph), self._n_frames(p.graph, None))

    def known_verbs(self, graph) -> list:
        """Per action: whether the training data had its verb (None: the model has no vocabulary.json)."""
        if self.vocabulary is None:
            return [None] * len(graph.actions)
        verbs = self.vocabulary.get("verbs", {})
        return [a.verb in verbs for a in graph.actions]

    # ------------------------------------------------------------------ arguments
    @staticmethod
    def _action_indices(graph, key, what: str) -> list[int]:
        """The actions a per-action argument's key names: an index, or a verb (every action with it)."""
        k = len(graph.actions)
        verbs = [a.verb for a in graph.actions]
        if isinstance(key, (int, np.integer)) and not isinstance(key, bool):
            if not 0 <= key < k:
                raise ValueError(f"{what}: action index {key} out of range; the prompt has {k} action(s): {verbs}")
            return [int(key)]
        if isinstance(key, str) and key in verbs:
            return [i for i, v in enumerate(verbs) if v == key]
        raise ValueError(f"{what}: {key!r} is neither an action index nor a verb of the prompt; "
                         f"its actions are {verbs}")

    def _resolve_lambdas(self, graph, defaults: list[float], lambdas) -> list[float]:
        k = len(graph.actions)
        verbs = [a.verb for a in graph.actions]
        given: dict[int, Any] = {}
        if lambdas is None:
            pass
        elif isinstance(lambdas, dict):
            for key, w in lambdas.items():
                for i in self._action_indices(graph, key, "lambdas"):
                    given[i] = w
        else:
            if isinstance(lambdas, (str, bytes)) or not hasattr(lambdas, "__len__"):
                raise ValueError(f"lambdas must be a list with one weight per action or a dict "
                                 f"{{verb or index: weight}}, got {lambdas!r}")
            if len(lambdas) != k:
                raise ValueError(f"lambdas has {len(lambdas)} weight(s) but the prompt has {k} action(s) "
                                 f"{verbs}; give one weight per action or a dict")
            given = dict(enumerate(lambdas))
        out = list(defaults)
        lo, hi = LAMBDA_RANGE
        for i, w in given.items():
            try:
                w = float(w)
            except (TypeError, ValueError):
                raise ValueError(f"lambdas: the weight of action {i} ({verbs[i]!r}) must be a number "
                                 f"from {lo:g} to {hi:g}, got {w!r}") from None
            if not (math.isfinite(w) and lo <= w <= hi):
                raise ValueError(f"lambdas: the weight of action {i} ({verbs[i]!r}) is {w:g}; allowed range is "
                                 f"{lo:g} to {hi:g} (0 switches its guidance off)")
            out[i] = w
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
        hit = _lru_get(self._prompts, key)
        if hit is None:
            acts = prompt.graph.actions
            graphs = [parse(acts[i].local_description or acts[i].text) for i in auto]
            hit = self._embed_graphs(graphs)
            _lru_put(self._prompts, key, hit)
        return hit

    def _motion_level(self, text, prompt, locals_prompt, auto, seed, steps, n_variants, callback, cancel):
        """Motion level of the prompt and of every auto local-action sample, in one batch:
        returns (z^m of the prompt (1, Q, D), z^m of the samples (len(auto) * n_variants, Q, D) or None).
        The batch is the same whatever the lambdas, so the cached result equals a fresh one."""
        key = (text, seed, steps[0], n_variants, auto)
        hit = _lru_get(self._motion, key)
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
        hit = (z[:1], z[1:] if locals_prompt is not None else None)
        _lru_put(self._motion, key, hit)
        return hit

    def local_action_steps(self, steps) -> int:
        return max(1, round(steps[1] * self.cfg.guidance.local_steps))

    def _local_set(self, text, prompt, locals_prompt, z_m_locals, auto, seed, steps, n_variants, clips,
                   callback, cancel):
        """References c (K, n_variants, Q, D) (user clips repeated over the variants) and lengths."""
        graph = prompt.graph
        k = len(graph.actions)
        n_la = self.local_action_steps(steps)
        key = (text, seed, steps[0], n_la, n_variants, tuple(sorted((i, _clip_digest(c)) for i, c in clips.items())))
        hit = _lru_get(self._locals, key)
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
        local = {"refs": refs, "lengths": lengths, "auto": auto, "joints": None}
        _lru_put(self._locals, key, local)
        return local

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
                 placement: str | None = None, callback: Callable | None = None, cancel=None) -> MotionResult:
        """One take. `variants` {verb or index: i} (or a list, one per action) picks variant i of
        that action's local action; actions not listed use `variant` (None: the mean of the
        n_variants). `ranges=False` skips the action ranges (and, with every lambda 0, the local
        actions they need). `foot_lock` (on by default) holds each stance foot in place by bending its leg
        (core.motion.foot_lock; the root path is kept); the decoder's own features stay in
        `decoded_features`. `placement` ("whole" or "timed"; None: the model's setting) says where
        an action's λ pulls: the whole take toward its local action, or only its own stretch, in
        prompt order (docs/GUIDANCE.md: "timed" keeps the other actions of a sequence)."""
        from .alignment import align_actions
        from .motion.features import features_to_joints
        from .motion.foot_lock import lock_feet

        t0 = time.perf_counter()
        timings: dict[str, float] = {}
        steps = self._steps(steps)
        n_variants = self._n_variants(n_variants)
        seed = int(seed)
        with torch.inference_mode(), self._threads():
            prompt = self._prompt(text)
            graph = prompt.graph
            k = len(graph.actions)
            weights = self._resolve_lambdas(graph, self._default_lambdas(prompt), lambdas)
            placement = self._placement(placement)
            chosen = self._resolve_variants(graph, variant, variants, n_variants)
            T = self._n_frames(graph, n_frames)
            clips = self._user_clips(graph, local_actions)
            timings["text"] = time.perf_counter() - t0

            t = time.perf_counter()
            auto = tuple(i for i in range(k) if i not in clips)
            locals_prompt = self._local_prompts(text, prompt, auto)
            z_m, z_m_locals = self._motion_level(text, prompt, locals_prompt, auto, seed, steps, n_variants,
                                                 callback, cancel)
            _check_finite(z_m, "motion level")
            timings["motion"] = time.perf_counter() - t

            # Local actions: when some action is guided (w != 0), a clip is given, or ranges are wanted.
            t = time.perf_counter()
            guided = any(w != 0.0 for w in weights)
            guide, guide_s, local_joints, all_joints, local = None, None, [None] * k, None, None
            stretch = None  # each action's share of the take under timed guidance (its frames)
            if k and (guided or clips or ranges):
                local = self._local_set(text, prompt, locals_prompt, z_m_locals, auto, seed, steps, n_variants,
                                        clips, callback, cancel)
                if guided:
                    w = torch.tensor(weights, dtype=torch.float32, device=self.device)
                    ref_w = torch.zeros(k, n_variants, device=self.device)
                    for i, v in enumerate(chosen):
                        if v is None:  # the pull goes to the mean of the variants
                            ref_w[i] = w[i] / n_variants
                        else:
                            ref_w[i, v] = w[i]
                    gs, timed = self.cfg.guidance, placement == "timed"
                    if k == 1 and gs.one_action_window > 0:
                        gs = dataclasses.replace(gs, lambda_window=gs.one_action_window)
                    if timed:  # one action: its stretch is the whole take, whatever the length
                        stretch = stretch_lengths(local["lengths"], weights, gs.stretch_growth, gs.stretch_from)
                    guide = _make_guide(local["refs"], ref_w, gs, stretch, w)
                    if timed and gs.specific_rho > 0 and k > 1:  # one action: timed == whole
                        refs_s = self._local_specific(local, locals_prompt, seed, steps, clips, callback, cancel)
                        ref_w_s = ref_w.clone()
                        if not gs.specific_turns:  # a turn drawn alone is not the end of a walk
                            turns = set(self.cfg.length.turn_verbs)
                            for j, i in enumerate(local["auto"]):
                                if locals_prompt.graph[j].actions[0].verb in turns:
                                    ref_w_s[i] = 0.0
                        if self.model.parts["vae_specific"] != "full":  # no VAE_s encoder: a clip has no reference
                            ref_w_s[list(clips)] = 0.0
                        guide_s = _make_guide(refs_s, ref_w_s, dataclasses.replace(gs, rho=gs.specific_rho),
                                              stretch, w)
                all_joints = self._local_joints(local)
                local_joints = [js[0 if v is None or len(js) == 1 else v] for js, v in zip(all_joints, chosen)]
            timings["local"] = time.perf_counter() - t

            t = time.perf_counter()
            z_a = self._cfg_sample("action", prompt.V, prompt.kinds, z_m,
                                   self._noise("action", [derive_seed(seed, LEVEL_ID["action"])]), steps[1],
                                   self.schedulers["action"], guide=guide, callback=callback, cancel=cancel)
            _check_finite(z_a, "action level", weights)
            timings["action"] = time.perf_counter() - t
            t = time.perf_counter()
            z_s = self._cfg_sample("specific", prompt.V, prompt.kinds, z_a,
                                   self._noise("specific", [derive_seed(seed, LEVEL_ID["specific"])]), steps[2],
                                   self.schedulers["specific"], guide=guide_s, callback=callback, cancel=cancel)
            _check_finite(z_s, "specific level", weights)
            timings["specific"] = time.perf_counter() - t
            t = time.perf_counter()
            decoded = self._decode("specific", z_s, [T])[0]
            feats = lock_feet(decoded) if foot_lock else decoded  # NaN passes through: checked below
            joints = features_to_joints(feats)
            if not (np.isfinite(feats).all() and np.isfinite(joints).all()):
                raise RuntimeError(_diverged("decoded motion", weights))
            timings["decode"] = time.perf_counter() - t

        action_ranges = None
        if ranges:
            t = time.perf_counter()
            if all_joints is None:
                action_ranges = []  # no actions
            else:
                refs = [js if v is None or len(js) == 1 else [js[v]] for js, v in zip(all_joints, chosen)]
                action_ranges = align_actions(joints, refs, lengths=[max(1, n) for n in (stretch or local["lengths"])])
            timings["ranges"] = time.perf_counter() - t
        timings["total"] = time.perf_counter() - t0
        return MotionResult(joints=joints, features=feats, graph=graph, lambdas=weights,
                            local_actions=local_joints, timings=timings, seed=seed, text=text, fps=self.cfg.fps,
                            action_ranges=action_ranges, variants=chosen, n_variants=n_variants,
                            decoded_features=decoded, placement=placement)

    def generate_many(self, texts, **kw) -> list[MotionResult]:
        """One result per text, each identical to `generate(text, **kw)`."""
        if isinstance(texts, str):
            raise ValueError("generate_many takes a list of texts; use generate for one")
        return [self.generate(t, **kw) for t in texts]
