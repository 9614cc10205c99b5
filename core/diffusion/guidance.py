"""Local-action energy guidance at the action level (paper Eq. 4-5).

    z_{t-1} = z~_{t-1} - sum_k lambda_t^k grad_{z_t} E(c_k, z_t),   lambda_t^k = rho_t * w_k

E is the squared l2 distance (summed over the Q x D' latent) between c_k and either the
predicted clean latent z0_hat(z_t) ("x0", the default) or z_t itself ("zt"). For "x0" the
noise prediction is held constant in the gradient (no backward pass through the denoiser):
grad = 2 (z0_hat - c_k) / sqrt(a_bar_t). rho_t = rho * s(t) * 50 / n_steps inside the step window,
0 outside; s = 1, a_bar_t or sqrt(a_bar_t). The 50 / n_steps factor keeps the total pull of a
draft (fewer steps) like that of the default 50 steps. With `lambda_window` L > 0, reference k
pulls only during the first min(1, |lambda_k| / L) of that window: lambda sets how much of the
denoising the local action shapes. docs/GUIDANCE.md has the measurements.

Guard: one step moves z0_hat (x0) or z_t (zt) toward the weighted mean of the references by the
fraction f = 2 rho_t sum_k |w_k| (/ a_bar_t for x0, an upper bound). Past f = 1 it overshoots, past
2 it diverges (how lambdas=[100, 100] gave NaN). The update is scaled so f <= MAX_PULL: any rho and
lambda give a bounded latent, and settings with f <= MAX_PULL (the default rho at lambda <= 4 and
50 steps has f <= 0.16 for two actions) are untouched bit for bit.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch

from ..alignment import floor_shares, min_action_frames
from ..models.config import GuidanceConfig
from .scheduler import predict_x0


def energy(z: torch.Tensor, refs: torch.Tensor) -> torch.Tensor:
    """z (B, Q, D), refs (B, K, Q, D) -> E (B, K) = ||z - c_k||^2."""
    return (z[:, None] - refs).pow(2).flatten(2).sum(-1)


def timed_references(refs: torch.Tensor, lengths) -> tuple[torch.Tensor, torch.Tensor]:
    """Place K sequential actions on the take's Q latent tokens.

    refs (K, V, Q, D): each action's reference latents (V variants), which span that action alone;
    lengths: K frame counts (the actions' shares of the take, in order). Returns the references
    re-timed to the take's tokens (K, V, Q, D) and the token weights (K, Q): the share of token q's
    time segment that falls inside action k. Token q of the take, inside action k, is compared
    with action k's reference read at the same relative time (linear between its tokens: the
    VAE's segment prior keeps token q about the q-th time segment). One action: refs unchanged,
    weights 1."""
    K, V, Q, D = refs.shape
    n = torch.tensor([max(1.0, float(x)) for x in lengths], dtype=torch.float64)
    if len(n) != K:
        raise ValueError(f"timed_references: {K} references but {len(n)} lengths")
    if K == 1:
        return refs, torch.ones(1, Q, dtype=refs.dtype, device=refs.device)
    edges = torch.cat([torch.zeros(1, dtype=torch.float64), torch.cumsum(n, 0) / n.sum()])     # (K+1,)
    seg_lo = torch.arange(Q, dtype=torch.float64) / Q
    seg_hi = seg_lo + 1.0 / Q
    overlap = (torch.minimum(seg_hi[None], edges[1:, None]) - torch.maximum(seg_lo[None], edges[:-1, None]))
    weights = (overlap.clamp_min(0.0) * Q)                                                      # (K, Q)
    centre = (seg_lo + seg_hi) / 2
    rel = ((centre[None] - edges[:-1, None]) / (edges[1:, None] - edges[:-1, None])).clamp(0, 1)
    pos = (rel * Q - 0.5).clamp(0, Q - 1)                                                       # (K, Q) in ref tokens
    lo = pos.floor().long()
    hi = (lo + 1).clamp(max=Q - 1)
    frac = (pos - lo.to(pos.dtype)).to(refs.dtype)[:, None, :, None]
    idx = lambda i: i[:, None, :, None].expand(K, V, Q, D).to(refs.device)  # noqa: E731
    timed = refs.gather(2, idx(lo)) * (1 - frac.to(refs.device)) + refs.gather(2, idx(hi)) * frac.to(refs.device)
    return timed, weights.to(refs.dtype).to(refs.device)


def stretch_lengths(lengths, lambdas, growth: float, start: float = 1.0) -> list[float]:
    """Each action's share of the take under `timed` guidance, in frames: its local action's
    length n_k, times (λ_k / start) ** growth where λ_k > start (GuidanceConfig.stretch_growth,
    stretch_from), so a slider dragged past `start` gives its action more of the take; λ <= start
    keeps n_k."""
    if len(lengths) != len(lambdas):
        raise ValueError(f"stretch_lengths: {len(lengths)} lengths but {len(lambdas)} weights")
    if not start > 0:
        raise ValueError(f"stretch_lengths: start must be > 0, got {start}")
    return [float(n) * max(1.0, float(x) / start) ** growth for n, x in zip(lengths, lambdas)]


def take_stretches(lengths, lambdas, cfg: GuidanceConfig, n_frames: int | None = None) -> list[float]:
    """Each action's stretch under `timed` guidance, in the local actions' frames: `stretch_lengths`
    (a λ past `stretch_from` lengthens its action), then, in an `n_frames` take, each of K >= 2
    actions raised to at least `min_action_frames` of it (1 s; an equal share when the take has
    fewer seconds than actions), the others shrunk in proportion (`floor_shares`). With every
    action at 1 s or more already, or `n_frames` None, `stretch_lengths` bit for bit."""
    stretch = stretch_lengths(lengths, lambdas, cfg.stretch_growth, cfg.stretch_from)
    if n_frames is None or len(stretch) < 2:
        return stretch
    return floor_shares(stretch, min_action_frames(n_frames, len(stretch)) / float(n_frames))


REFERENCE_STEPS = 50
MAX_PULL = 1.0  # most of the gap to the references' weighted mean one step may close (see above)


def rho_at(cfg: GuidanceConfig, step: int, n_steps: int, a_bar: float) -> float:
    """rho_t for sampling step `step` (0 = the noisiest) of `n_steps`."""
    frac = step / max(n_steps, 1)
    if not (cfg.start <= frac < cfg.end):
        return 0.0
    scale = {"constant": 1.0, "alpha_bar": a_bar, "sqrt_alpha_bar": a_bar ** 0.5}[cfg.schedule]
    return cfg.rho * scale * REFERENCE_STEPS / n_steps


def window_end(cfg: GuidanceConfig, lambdas: torch.Tensor) -> torch.Tensor:
    """Where each reference's pull stops, as a fraction of the sampling steps: the guided window
    [start, end) cut to its first min(1, |lambda| / lambda_window) (lambda_window 0: all of it)."""
    share = (torch.ones_like(lambdas) if cfg.lambda_window == 0
             else (lambdas.abs() / cfg.lambda_window).clamp(max=1.0))
    return cfg.start + (cfg.end - cfg.start) * share


@dataclass
class LocalActionGuide:
    """References c_k (B, K, Q, D), per-reference weights w_k (B, K) and, optionally, per-token
    weights (B, K, Q) that confine reference k to its tokens (`timed_references`) and each
    reference's action lambda (B, K) that sets its window (`window_end`; None: the weights, which
    are the lambdas unless an action's weight is shared among its variants)."""
    refs: torch.Tensor
    weights: torch.Tensor
    cfg: GuidanceConfig
    token_weights: torch.Tensor | None = None
    lambdas: torch.Tensor | None = None

    def __post_init__(self):
        if self.refs.dim() != 4 or self.weights.shape != self.refs.shape[:2]:
            raise ValueError(f"guide: refs must be (B, K, Q, D) and weights (B, K), got "
                             f"{tuple(self.refs.shape)} and {tuple(self.weights.shape)}")
        if self.token_weights is not None and self.token_weights.shape != self.refs.shape[:3]:
            raise ValueError(f"guide: token_weights must be (B, K, Q) = {tuple(self.refs.shape[:3])}, "
                             f"got {tuple(self.token_weights.shape)}")
        if self.lambdas is not None and self.lambdas.shape != self.weights.shape:
            raise ValueError(f"guide: lambdas must be (B, K) = {tuple(self.weights.shape)}, got {tuple(self.lambdas.shape)}")
        lambdas = self.weights if self.lambdas is None else self.lambdas
        # None: no per-reference window (lambda_window 0), so a step adds no mask to the hot loop
        self._end = window_end(self.cfg, lambdas.detach().double().cpu()) if self.cfg.lambda_window > 0 else None

    def _weights(self, dtype, frac: float | None = None) -> torch.Tensor:
        """(B, K, Q or 1, 1): w_k, times the token weights when given; at step fraction `frac`,
        0 for the references whose window has ended."""
        w = self.weights
        if frac is not None and self._end is not None:
            w = w * (frac < self._end).to(w.device, w.dtype)  # w * 1 == w bit for bit
        w = w.to(dtype)[..., None, None]
        if self.token_weights is not None:
            w = w * self.token_weights.to(dtype)[..., None]
        return w

    def gradient(self, z_t: torch.Tensor, eps: torch.Tensor, a_bar: float, frac: float | None = None) -> torch.Tensor:
        """sum_k w_k grad_{z_t} E(c_k, z_t) (B, Q, D), rho not applied (`frac`: see `_weights`)."""
        if self.cfg.energy == "zt":
            diff = z_t[:, None] - self.refs
            dz = 1.0
        else:
            diff = predict_x0(z_t, eps, a_bar)[:, None] - self.refs
            dz = 1.0 / a_bar ** 0.5
        return (2.0 * dz) * (self._weights(z_t.dtype, frac) * diff).sum(1)

    def step_fraction(self, rho: float, a_bar: float, frac: float | None = None) -> torch.Tensor:
        """(B,) fraction of the way to the references' weighted mean that one step with rho_t = rho
        moves z0_hat ("x0", bounded above: the exact value has sqrt(a_bar_t a_bar_t-1)) or z_t ("zt")."""
        total = self._weights(torch.float32, frac).abs().sum(1).amax(dim=(1, 2))   # the most-pulled token
        return 2.0 * rho * total / (a_bar if self.cfg.energy == "x0" else 1.0)

    def apply(self, z_prev: torch.Tensor, z_t: torch.Tensor, eps: torch.Tensor, a_bar: float,
              step: int, n_steps: int) -> torch.Tensor:
        rho = rho_at(self.cfg, step, n_steps, a_bar)
        if rho == 0.0:
            return z_prev
        at = step / max(n_steps, 1)
        update = rho * self.gradient(z_t, eps, a_bar, at)
        frac = self.step_fraction(rho, a_bar, at).to(z_prev.device)
        if bool((frac > MAX_PULL).any()):  # scaled only where it would overshoot: others stay bit-equal
            scale = torch.where(frac > MAX_PULL, MAX_PULL / frac.clamp_min(1e-30), torch.ones_like(frac))
            update = update * scale.to(update.dtype)[:, None, None]
        # Zero weights give an exact zero update (z - 0 == z bit for bit): w = 0 is unguided.
        return z_prev - update


# ------------------------------------------------------------------ the pipeline's guidance policy

@dataclass
class Guides:
    """What `build_guides` gives the sampler: the action level's guide, the specific level's
    (None: that level runs unguided) and, under timed placement, each action's stretch in frames
    (None: the local actions' own lengths place them)."""
    action: LocalActionGuide | None = None
    specific: LocalActionGuide | None = None
    stretch: list[float] | None = None


def make_guide(refs: torch.Tensor, ref_lambdas: torch.Tensor, cfg: GuidanceConfig, lengths=None,
               lambdas: torch.Tensor | None = None) -> LocalActionGuide:
    """The guide over one level's references (K, V, Q, D) with each reference's λ (K, V); with
    `lengths` (timed) each reference is re-timed to, and confined to, its action's stretch.
    `lambdas` (K,): each action's λ, which sets how long its variants pull (`lambda_window`)."""
    k, n_var, q, d = refs.shape
    per_ref = None if lambdas is None else lambdas.reshape(k, 1).expand(k, n_var).reshape(1, k * n_var)
    token_w = None
    if lengths is not None:
        refs, token_w = timed_references(refs, lengths)
        token_w = token_w[:, None].expand(k, n_var, -1).reshape(1, k * n_var, -1)
    return LocalActionGuide(refs.reshape(1, k * n_var, q, d), ref_lambdas.reshape(1, k * n_var), cfg, token_w,
                            per_ref)


def reference_lambdas(lambdas: torch.Tensor, variants, n_variants: int) -> torch.Tensor:
    """(K, n_variants): action k's λ on the variant it picked, or spread evenly over all of its
    variants when it picked none (the pull then goes to their mean)."""
    out = torch.zeros(len(variants), n_variants, device=lambdas.device)
    for i, v in enumerate(variants):
        if v is None:
            out[i] = lambdas[i] / n_variants
        else:
            out[i, v] = lambdas[i]
    return out


def wants_specific_guide(cfg: GuidanceConfig, placement: str, lambdas) -> bool:
    """Whether the specific level is pulled too: timed placement, `specific_rho` > 0, some λ not 0
    and at least two actions (with one, timed is whole and the action level's pull is enough)."""
    return placement == "timed" and cfg.specific_rho > 0 and len(lambdas) > 1 and any(x != 0.0 for x in lambdas)


def build_guides(refs: torch.Tensor, lengths, lambdas, variants, cfg: GuidanceConfig, *, placement: str = "whole",
                 refs_specific: torch.Tensor | None = None, turns=(), clips=(), clip_specific: bool = True,
                 n_frames: int | None = None) -> Guides:
    """The guidance policy of one take (docs/GUIDANCE.md), from its local actions.

    refs (K, V, Q, D): the action-level references (V variants each); lengths: K frame counts
    (each local action's); lambdas: K λ; variants: K entries, the variant each action follows or
    None (the mean of its V); placement "whole" | "timed". Every λ 0: no guides (the take is the
    unguided one bit for bit). A one-action prompt pulls for `one_action_window` when that is set;
    under "timed" each action pulls on its own stretch (`take_stretches`: a λ past
    `stretch_from` lengthens it; in an `n_frames` take each stretch lasts at least 1 s where the
    take has room). With `wants_specific_guide`, `refs_specific` (K, V, Q', D') pull
    the specific level at `specific_rho`, except the actions in `turns` (local actions that are
    turns, unless `specific_turns`: a turn drawn alone is not the end of a walk) and, when
    `clip_specific` is False (no VAE_s encoder), the actions in `clips` (user clips)."""
    if not any(x != 0.0 for x in lambdas):
        return Guides()
    k, n_variants = refs.shape[:2]
    lam = torch.tensor(list(lambdas), dtype=torch.float32, device=refs.device)
    ref_lambdas = reference_lambdas(lam, variants, n_variants)
    gs, timed = cfg, placement == "timed"
    if k == 1 and gs.one_action_window > 0:
        gs = dataclasses.replace(gs, lambda_window=gs.one_action_window)
    # one action: its stretch is the whole take, whatever the length
    stretch = take_stretches(lengths, lambdas, gs, n_frames) if timed else None
    guides = Guides(make_guide(refs, ref_lambdas, gs, stretch, lam), None, stretch)
    if wants_specific_guide(gs, placement, lambdas):
        if refs_specific is None:
            raise ValueError("build_guides: the specific level is pulled (timed, specific_rho > 0, >= 2 actions) "
                             "but no refs_specific were given")
        ref_lambdas_s = ref_lambdas.clone()
        if not gs.specific_turns:
            for i in turns:
                ref_lambdas_s[i] = 0.0
        if not clip_specific:  # no VAE_s encoder: a clip has no specific-level reference
            ref_lambdas_s[list(clips)] = 0.0
        guides.specific = make_guide(refs_specific, ref_lambdas_s, dataclasses.replace(gs, rho=gs.specific_rho),
                                     stretch, lam)
    return guides
