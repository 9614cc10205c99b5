"""Model configuration as data: one dataclass per model, JSON round trip, presets.

`GuidedMotionConfig` is what `config.json` of a model folder holds: the three VAEConfigs
(`core.models.vae`), the three DenoiserConfigs, the GAT and text-encoder settings, the DDIM
scheduler, classifier-free guidance, local-action guidance and the length rule.
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from ..dataclass_dict import check_keys, from_dict as _from_dict
from .vae import VAEConfig, vae_preset

LEVELS = ("motion", "action", "specific")
# Node kinds each level's denoiser reads (0 motion, 1 action, 2 specific; paper Eq. 10-12).
LEVEL_NODE_KINDS = {"motion": (0,), "action": (0, 1), "specific": (0, 1, 2)}
# The level whose latent conditions the next one (teacher-forced in training).
PREVIOUS_LEVEL = {"motion": None, "action": "motion", "specific": "action"}
PREDICTION_TYPES = ("epsilon", "v_prediction", "sample")
# Where an action's guidance pulls (GuidanceConfig.placement, generate(placement=)): "whole" take,
# or "timed", each action's own stretch in prompt order.
PLACEMENTS = ("whole", "timed")


def _per_level(value) -> dict:
    """A setting given once or as {level: value} (cfg_scale, cfg_interval), as {level: value}."""
    return value if isinstance(value, dict) else {lvl: value for lvl in LEVELS}


def _is_span(v) -> bool:
    """[lo, hi] with 0 <= lo <= hi <= 1."""
    return (isinstance(v, (list, tuple)) and len(v) == 2 and all(isinstance(x, (int, float)) for x in v)
            and 0.0 <= v[0] <= v[1] <= 1.0)




@dataclass
class DenoiserConfig:
    level: str = "motion"        # motion / action / specific: which nodes and previous latent it sees
    num_tokens: int = 2          # Q of this level's latent
    latent_dim: int = 256        # D' of this level's latent
    prev_tokens: int = 0         # Q of the conditioning latent (0 at the motion level)
    prev_latent_dim: int = 0     # D' of the conditioning latent
    node_dim: int = 384          # width of the GAT's node embeddings
    width: int = 256
    layers: int = 4
    heads: int = 4
    ff: int = 512
    dropout: float = 0.1
    max_actions: int = 8         # action-order embeddings; later actions share the last one
    flip_sin_to_cos: bool = True
    freq_shift: float = 0.0
    # The node kinds this denoiser reads, a superset of the paper's LEVEL_NODE_KINDS (None: those). [0, 1] at the
    # motion level lets it read the action nodes, in order, besides the motion node: the GAT's
    # motion node can collapse onto one action of three (docs/experiments/2026-12-21-model.md).
    reads: list[int] | None = None

    def __post_init__(self):
        own = set(LEVEL_NODE_KINDS.get(self.level, ()))
        if self.reads is not None:
            self.reads = sorted({int(k) for k in self.reads})
        checks = [
            (self.level in LEVELS, f"level must be one of {LEVELS}, got {self.level!r}"),
            (self.width % self.heads == 0, f"width {self.width} must be divisible by heads {self.heads}"),
            (self.width % 2 == 0, "width must be even (sinusoidal timestep embedding)"),
            (self.layers >= 1 and self.num_tokens >= 1, "layers and num_tokens must be >= 1"),
            ((self.prev_tokens > 0) == (PREVIOUS_LEVEL[self.level] is not None),
             f"level {self.level!r} {'needs' if PREVIOUS_LEVEL[self.level] else 'takes no'} previous-level latent tokens"),
            (self.max_actions >= 1, "max_actions must be >= 1"),
            (self.reads is None or (set(self.reads) <= {0, 1, 2} and own <= set(self.reads)),
             f"reads must be node kinds among 0 (motion), 1 (action), 2 (specific) that include the "
             f"{self.level} level's own {sorted(own)}, got {self.reads}"),
        ]
        for ok, msg in checks:
            if not ok:
                raise ValueError(f"DenoiserConfig: {msg}")

    @property
    def node_kinds(self) -> tuple[int, ...]:
        return LEVEL_NODE_KINDS[self.level] if self.reads is None else tuple(self.reads)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "DenoiserConfig":
        return _from_dict(cls, d, "DenoiserConfig")


@dataclass
class SchedulerConfig:
    """diffusers DDIMScheduler settings (GraphMotion's released values)."""
    num_train_timesteps: int = 1000
    beta_start: float = 0.00085
    beta_end: float = 0.012
    beta_schedule: str = "scaled_linear"
    clip_sample: bool = False
    set_alpha_to_one: bool = False
    steps_offset: int = 1
    eta: float = 0.0

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "SchedulerConfig":
        return _from_dict(cls, d, "SchedulerConfig")


@dataclass
class GuidanceConfig:
    """Local-action guidance (Eq. 4-5) at the action level. See docs/GUIDANCE.md."""
    rho: float = 0.01              # base step size; lambda_t^k = rho_t * w_k (docs/GUIDANCE.md)
    energy: str = "x0"             # "x0": ||z0_hat(z_t) - c_k||^2, "zt": ||z_t - c_k||^2
    schedule: str = "alpha_bar"    # rho_t = rho * {1 | alpha_bar_t | sqrt(alpha_bar_t)}
    start: float = 0.0             # guided window, as fractions of the sampling steps [start, end)
    end: float = 1.0
    local_steps: float = 0.5       # action-level steps of the local-action samples, x the main steps
    # "timed": action k pulls only the latent tokens of its own stretch of the take (the actions
    # follow each other, each as long as its local action), toward its reference re-timed to that
    # stretch; "whole": every token toward every reference (the paper's Eq. 4 read literally).
    # "timed" keeps the rest of a sequence when one action's λ is raised (docs/GUIDANCE.md; chosen
    # 2026-12-21, docs/experiments/2026-12-21-guidance.md).
    placement: str = "timed"
    # "timed" with two or more actions only: rho of the same pull one level down, each stretch of
    # the specific level toward its action's specific-level local action (the action level alone
    # cannot draw a short gesture between two others, docs/GUIDANCE.md); the same lambda_k, so
    # lambda = 0 stays unguided. 0: off.
    specific_rho: float = 0.05
    # With specific_rho: whether a turn of a sequence (LengthConfig.turn_verbs) pulls at the specific
    # level too. In the data a turn is the end of a walk clip, never a clip of its own, so a turn
    # drawn alone gives the action level its shape but not the fine detail of that walk's end:
    # pulled at the specific level too, the 102 test clips of one walk that turns got guided FID
    # 0.339 against 0.146 without (unguided 0.123; docs/GUIDANCE.md; docs/experiments/2026-12-24.md).
    # False: turns pull at the action level only; walks, gestures and user clips at both.
    specific_turns: bool = False
    # > 0: the λ at which an action's pull lasts the whole guided window; a smaller λ_k pulls only
    # during the first λ_k / lambda_window of it (the noisy steps, which set the motion's shape),
    # so the slider keeps moving the take up to that λ instead of reaching the pull's floor by
    # λ ≈ 0.5. It costs the guidance's gain on multi-action prompts at the GAT weights, which
    # needs the whole window, so it is off (docs/experiments/2026-12-22.md). 0: every λ
    # pulls over the whole window.
    lambda_window: float = 0.0
    # > 0: the lambda_window of a one-action prompt (which then ignores lambda_window). Its local
    # action is another draw of the prompt, so a pull over every step averages two draws and
    # narrows the seeds' spread (MModality 0.431 unguided, 0.391 at 0); at 1 the GAT weight
    # (0.4-0.8) pulls only in the noisy steps (0.415) and λ >= 1 is the whole window as before.
    # Multi-action prompts, whose gain needs the whole window, keep lambda_window
    # (docs/experiments/2026-12-22.md). 0: as lambda_window.
    one_action_window: float = 1.0
    # Two or more actions: their default λ are the GAT weights renormalised over the actions. The
    # motion node's attention to itself is no action's share, and the raw weights can leave every
    # action of a sequence near 0 (e.g. wave 0.00002, bow 0.08), i.e. unguided. One action keeps
    # its raw weight: its local action is a draw of the prompt itself, and a full pull toward it
    # narrows the seeds' spread (docs/experiments/2026-12-21-guidance.md, docs/experiments/2026-12-22.md).
    sequence_shares: bool = True
    # With sequence_shares: each of K actions gets at least share_floor / K of the sequence's
    # whole pull, λ_k = (1 - share_floor) ẽ_k / Σ ẽ_j + share_floor / K (the shares still sum to
    # 1). The GAT can leave an action of a sequence near 0 (wave 0.0002 beside a bow 0.9998), so
    # that action is unguided unless its slider is dragged. 0: the GAT's shares alone.
    share_floor: float = 0.5
    # timed, two or more actions: a λ_k above stretch_from also lengthens action k's stretch of the
    # take, length_k = n_k · (λ_k / stretch_from) ** stretch_growth (n_k: its local action's
    # frames), the others sharing what is left. The stretch's pull is at its floor by λ ≈ 0.5, so
    # past that a slider buys time. 0: λ sets the pull's strength only (docs/GUIDANCE.md, 'What a
    # slider does'; docs/experiments/2026-12-24.md).
    stretch_growth: float = 1.25
    # 0.75 is the largest default λ of a sequence (share_floor 0.5, two actions): every default take
    # keeps n_k, while λ 0.75 -> 1 already buys time. From 1, λ 0.5 and 1 gave the same take.
    stretch_from: float = 0.75

    def __post_init__(self):
        if self.energy not in ("x0", "zt"):
            raise ValueError(f"GuidanceConfig: energy must be 'x0' or 'zt', got {self.energy!r}")
        if self.schedule not in ("constant", "alpha_bar", "sqrt_alpha_bar"):
            raise ValueError("GuidanceConfig: schedule must be 'constant', 'alpha_bar' or 'sqrt_alpha_bar', "
                             f"got {self.schedule!r}")
        if not (0.0 <= self.start <= self.end <= 1.0):
            raise ValueError(f"GuidanceConfig: need 0 <= start <= end <= 1, got {self.start}, {self.end}")
        if not all(math.isfinite(x) and x >= 0 for x in (self.rho, self.specific_rho, self.lambda_window,
                                                        self.one_action_window)):
            raise ValueError("GuidanceConfig: rho, specific_rho, lambda_window and one_action_window must be finite and >= 0")
        if not (math.isfinite(self.stretch_growth) and self.stretch_growth >= 0):
            raise ValueError(f"GuidanceConfig: stretch_growth must be finite and >= 0, got {self.stretch_growth}")
        if not (math.isfinite(self.stretch_from) and self.stretch_from > 0):
            raise ValueError(f"GuidanceConfig: stretch_from must be finite and > 0, got {self.stretch_from}")
        if not (math.isfinite(self.share_floor) and 0.0 <= self.share_floor <= 1.0):
            raise ValueError(f"GuidanceConfig: share_floor must be in [0, 1], got {self.share_floor}")
        if not 0.0 < self.local_steps <= 1.0:
            raise ValueError("GuidanceConfig: local_steps must be in (0, 1]")
        if self.placement not in PLACEMENTS:
            raise ValueError(f"GuidanceConfig: placement must be 'timed' or 'whole', got {self.placement!r}")
        if not isinstance(self.sequence_shares, bool):
            raise ValueError(f"GuidanceConfig: sequence_shares must be true or false, got {self.sequence_shares!r}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "GuidanceConfig":
        return _from_dict(cls, d, "GuidanceConfig")


def sequence_key(verbs) -> str:
    """The `LengthConfig.per_sequence` key of a verb sequence: "walk>turn"."""
    return ">".join(verbs)


@dataclass
class LengthConfig:
    """Frames predicted from the graph when n_frames is None. With `per_verb` (median frames of one
    action of that verb in the training set, fitted by the diffusion stage) a take lasts the sum of
    its actions' typical lengths (raise ~ 49 frames, bow ~ 93, walk ~ 149 in the Bandai data).
    `per_sequence` ("walk>turn": frames) comes first for prompts of several actions whose verb
    sequence the training captions hold: the data describes one walk-turn clip (~106 frames) as
    "walks forward, then turns left", and the sum of a walk and a turn (196) decodes the clip's
    turning rate over twice its time, a 200-degree spin. Verbs the tables lack, or old model
    folders without them, fall back to the linear rule in the number of actions and specifics.

    `per_verb_in_sequence` (median frames of one action of that verb inside a training take of
    several actions) is an action's typical share of a sequence: the data's compositions keep a
    gesture whole but crop a walk to what the gestures leave (walk ~ 40 frames there, 144 alone).
    `timed` guidance lays a sequence's actions out by these lengths (`action_frames`)."""
    intercept: float = 60.0
    per_action: float = 40.0
    per_specific: float = 0.0
    min_frames: int = 40
    max_frames: int = 196
    per_verb: dict = field(default_factory=dict)
    overlap: float = 0.0        # frames shared by consecutive actions (cross-fades in compositions)
    per_sequence: dict = field(default_factory=dict)
    per_verb_in_sequence: dict = field(default_factory=dict)
    # the turn verbs of the training sequences (core.data.captions.TURN_VERBS); see
    # GuidanceConfig.specific_turns
    turn_verbs: list = field(default_factory=list)

    def action_frames(self, graph, in_sequence: bool) -> int:
        """Frames of the one action of `graph` (a local description's graph): inside a sequence of
        several actions its `per_verb_in_sequence` length where the table has the verb, else
        (alone, or a verb the table lacks) `predict_graph`."""
        n = self.per_verb_in_sequence.get(graph.actions[0].verb) if in_sequence and graph.actions else None
        if n is None:
            return self.predict_graph(graph)
        return int(min(self.max_frames, max(1, round(float(n)))))

    def predict(self, n_actions: int, n_specifics: int, verbs=None) -> int:
        seq = self.per_sequence.get(sequence_key(verbs)) if verbs and len(verbs) > 1 else None
        if seq is not None:
            n = float(seq)
        elif verbs and self.per_verb:
            fallback = self.intercept + self.per_action
            n = sum(float(self.per_verb.get(v, fallback)) for v in verbs) - self.overlap * (len(verbs) - 1)
        else:
            n = self.intercept + self.per_action * n_actions + self.per_specific * n_specifics
        return int(min(self.max_frames, max(self.min_frames, round(n))))

    def predict_graph(self, graph) -> int:
        """Frames for a SemanticGraph (its actions' verbs; at least one action)."""
        verbs = [a.verb for a in graph.actions]
        return self.predict(max(1, len(verbs)), len(graph.specifics), verbs)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "LengthConfig":
        return _from_dict(cls, d, "LengthConfig")


@dataclass
class GuidedMotionConfig:
    vae_motion: VAEConfig
    vae_action: VAEConfig
    vae_specific: VAEConfig
    denoiser_motion: DenoiserConfig
    denoiser_action: DenoiserConfig
    denoiser_specific: DenoiserConfig
    gat: dict = field(default_factory=lambda: {"in_dim": 384, "out_dim": 256})
    text_encoder: str = "minilm"
    text_dim: int = 384
    scheduler: SchedulerConfig = field(default_factory=SchedulerConfig)
    guidance: GuidanceConfig = field(default_factory=GuidanceConfig)
    length: LengthConfig = field(default_factory=LengthConfig)
    cfg_scale: float | dict = 7.5   # one scale, or {level: scale} for motion / action / specific
    # Where CFG applies, as [lo, hi] of t / T (one pair, or {level: pair}); outside it a step uses the
    # conditional prediction alone. Skipping the noisiest steps spreads the seeds but costs FID and
    # Top-3 (docs/experiments/2026-12-23.md); [0, 1] is CFG at every step.
    cfg_interval: list | dict = field(default_factory=lambda: [0.0, 1.0])
    cond_drop: float = 0.1
    nfeats: int = 263
    fps: int = 20
    preset: str = "custom"
    # What the denoisers predict: "epsilon" (the noise; the 2026-12-12 model), "v_prediction"
    # (sqrt(a) eps - sqrt(1 - a) z0) or "sample" (z0). The sampler turns any of them into the
    # noise estimate, so CFG and the local-action guidance read the same quantity.
    prediction_type: str = "epsilon"
    # Teacher forcing: Gaussian noise of std ~ U(0, prev_noise) on the true previous-level latent
    # in training, so a level cannot just copy the level above and must read the text.
    prev_noise: float = 0.0
    # Exposure to the previous level's own errors: in a share `prev_pred` of the training rows the
    # previous-level latent is that level's denoiser's one-step estimate of it from a noised copy
    # (timestep ~ U(0, prev_pred_t * T)), not the truth. At sampling time a level reads the level
    # above's sample, which is less sharp than the truth (measured 2026-12-21: a walk before gestures lost
    # half its travel at each level down, not with the true latent above).
    prev_pred: float = 0.0
    prev_pred_t: float = 0.5
    # Trainable bag of words beside the frozen text features (left/right/both... reach the model).
    words: list = field(default_factory=list)

    def __post_init__(self):
        for lvl in LEVELS:
            v, d = self.vae(lvl), self.denoiser(lvl)
            if d.level != lvl:
                raise ValueError(f"GuidedMotionConfig: denoiser_{lvl}.level is {d.level!r}")
            if (d.num_tokens, d.latent_dim) != (v.num_tokens, v.latent_dim):
                raise ValueError(f"GuidedMotionConfig: denoiser_{lvl} latent {d.num_tokens}x{d.latent_dim} "
                                 f"does not match vae_{lvl} {v.num_tokens}x{v.latent_dim}")
            prev = PREVIOUS_LEVEL[lvl]
            if prev is not None:
                pv = self.vae(prev)
                if (d.prev_tokens, d.prev_latent_dim) != (pv.num_tokens, pv.latent_dim):
                    raise ValueError(f"GuidedMotionConfig: denoiser_{lvl} previous latent "
                                     f"{d.prev_tokens}x{d.prev_latent_dim} does not match vae_{prev}")
            if d.node_dim != self.gat.get("out_dim"):
                raise ValueError(f"GuidedMotionConfig: denoiser_{lvl}.node_dim {d.node_dim} != gat out_dim "
                                 f"{self.gat.get('out_dim')}")
        if self.gat.get("in_dim") != self.text_dim:
            raise ValueError(f"GuidedMotionConfig: gat in_dim {self.gat.get('in_dim')} != text_dim {self.text_dim}")
        if not 0.0 <= self.cond_drop < 1.0:
            raise ValueError("GuidedMotionConfig: cond_drop must be in [0, 1)")
        scales = _per_level(self.cfg_scale)
        if set(scales) != set(LEVELS) or not all(isinstance(v, (int, float)) and v > 0 for v in scales.values()):
            raise ValueError(f"GuidedMotionConfig: cfg_scale must be a positive number or one per level "
                             f"{{{', '.join(repr(lvl) + ': ...' for lvl in LEVELS)}}}, got {self.cfg_scale!r}")
        spans = _per_level(self.cfg_interval)
        if set(spans) != set(LEVELS) or not all(_is_span(v) for v in spans.values()):
            raise ValueError(f"GuidedMotionConfig: cfg_interval must be [lo, hi] with 0 <= lo <= hi <= 1 (fractions of "
                             f"the diffusion's timesteps), or one such pair per level "
                             f"{{{', '.join(repr(lvl) + ': [lo, hi]' for lvl in LEVELS)}}}, got {self.cfg_interval!r}")
        if self.prediction_type not in PREDICTION_TYPES:
            raise ValueError(f"GuidedMotionConfig: prediction_type must be one of {PREDICTION_TYPES}, "
                             f"got {self.prediction_type!r}")
        if self.prev_noise < 0:
            raise ValueError("GuidedMotionConfig: prev_noise must be >= 0")
        if not 0.0 <= self.prev_pred <= 1.0 or not 0.0 < self.prev_pred_t <= 1.0:
            raise ValueError(f"GuidedMotionConfig: prev_pred must be in [0, 1] and prev_pred_t in (0, 1], "
                             f"got {self.prev_pred!r}, {self.prev_pred_t!r}")

    def vae(self, level: str) -> VAEConfig:
        return getattr(self, f"vae_{level}")

    def guidance_scale(self, level: str) -> float:
        """The classifier-free guidance scale of `level`."""
        return float(_per_level(self.cfg_scale)[level])

    def guidance_interval(self, level: str) -> tuple[float, float]:
        """[lo, hi] of t / T where `level` applies classifier-free guidance."""
        lo, hi = _per_level(self.cfg_interval)[level]
        return float(lo), float(hi)

    def denoiser(self, level: str) -> DenoiserConfig:
        return getattr(self, f"denoiser_{level}")

    @property
    def max_frames(self) -> int:
        return min(self.vae(lvl).max_frames for lvl in LEVELS)

    def to_dict(self) -> dict:
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = v.to_dict() if hasattr(v, "to_dict") else v
        return out

    @classmethod
    def from_dict(cls, d: dict) -> "GuidedMotionConfig":
        check_keys(cls, d, "GuidedMotionConfig")
        missing = [f"{k}_{lvl}" for k in ("vae", "denoiser") for lvl in LEVELS if f"{k}_{lvl}" not in d]
        if missing:
            raise ValueError(f"GuidedMotionConfig: missing {missing}")
        kw = dict(d)
        for lvl in LEVELS:
            kw[f"vae_{lvl}"] = VAEConfig.from_dict(d[f"vae_{lvl}"])
            kw[f"denoiser_{lvl}"] = DenoiserConfig.from_dict(d[f"denoiser_{lvl}"])
        for name, sub in (("scheduler", SchedulerConfig), ("guidance", GuidanceConfig), ("length", LengthConfig)):
            if name in d:
                kw[name] = sub.from_dict(d[name])
        return cls(**kw)

    def to_json(self, path: str | Path | None = None) -> str:
        text = json.dumps(self.to_dict(), indent=2) + "\n"
        if path is not None:
            Path(path).write_text(text)
        return text

    @classmethod
    def from_json(cls, source: str | Path) -> "GuidedMotionConfig":
        """From a JSON string or the path of a JSON file."""
        p = Path(source) if not str(source).lstrip().startswith("{") else None
        if p is not None:
            if not p.is_file():
                raise FileNotFoundError(f"config file not found: {p}")
            source = p.read_text()
        try:
            d = json.loads(source)
        except json.JSONDecodeError as e:
            raise ValueError(f"config is not valid JSON ({p or 'string'}): {e}") from e
        return cls.from_dict(d)


# Denoiser sizes per preset. `small` is sized for the 2-core CPU targets (bench/bench_generation.py);
# `paper` is GraphMotion's released denoiser.
DENOISER_PRESETS = {
    "tiny": dict(width=32, layers=1, heads=2, ff=64, dropout=0.0),
    "small": dict(width=256, layers=3, heads=4, ff=512, dropout=0.1),
    "paper": dict(width=1024, layers=17, heads=16, ff=4096, dropout=0.1),
}
GAT_OUT = {"tiny": 32, "small": 256, "paper": 768}
TEXT_DIM = 384  # all-MiniLM-L6-v2


def denoiser_config(level: str, vae_cfgs: dict[str, VAEConfig], node_dim: int, **sizes) -> DenoiserConfig:
    v = vae_cfgs[level]
    prev = PREVIOUS_LEVEL[level]
    pv = vae_cfgs[prev] if prev else None
    return DenoiserConfig(level=level, num_tokens=v.num_tokens, latent_dim=v.latent_dim,
                          prev_tokens=pv.num_tokens if pv else 0, prev_latent_dim=pv.latent_dim if pv else 0,
                          node_dim=node_dim, **sizes)


def preset(name: str, vae_cfgs: dict[str, VAEConfig] | None = None, **overrides) -> GuidedMotionConfig:
    """A whole-model config: "tiny" (tests), "small" (2 CPU cores), "paper" (GPUs).
    ``vae_cfgs`` replaces the preset's VAEs (e.g. the trained ones, with their latent_scale)."""
    if name not in DENOISER_PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {sorted(DENOISER_PRESETS)}")
    vaes = vae_cfgs or {lvl: vae_preset(name, lvl) for lvl in LEVELS}
    node_dim = GAT_OUT[name]
    kw: dict[str, Any] = {f"vae_{lvl}": vaes[lvl] for lvl in LEVELS}
    for lvl in LEVELS:
        kw[f"denoiser_{lvl}"] = denoiser_config(lvl, vaes, node_dim, **DENOISER_PRESETS[name])
    kw["gat"] = {"in_dim": TEXT_DIM, "out_dim": node_dim}
    kw["text_dim"] = TEXT_DIM
    kw["preset"] = name
    kw.update(overrides)
    return GuidedMotionConfig(**kw)
