"""Controllability: does raising λ_k pull the generated motion toward local action k?

For a prompt with K local actions and one action k, λ_k takes `n_values` values from 0 to
`max_value` (0, 0.5, 1, 1.5, 2: the slider's range up to its soft maximum), the others stay at
their defaults (the GAT weights). Absolute values, not multiples of the default: a GAT weight near
0 (a first "walk" often gets ~0.001) would otherwise sweep nothing. For each
setting we encode the generated motion with VAE_a and measure the ℓ2 distance of its action-level
latent to c_k, the VAE_a latent of local action k (the same encoder on both sides). A working
guidance gives a distance that falls as λ_k grows: Spearman(λ, distance) near -1 (target <= -0.9).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy import stats

from core.eval.metrics import mean_ci

TARGET_SPEARMAN = -0.9


def lambda_sweep(n_values: int = 5, max_value: float = 2.0) -> list[float]:
    """[0, ..., max_value], evenly spaced."""
    if n_values < 2:
        raise ValueError(f"a sweep needs at least 2 values, got {n_values}")
    if not max_value > 0:
        raise ValueError(f"the sweep's largest λ must be positive, got {max_value}")
    return [float(v) for v in np.linspace(0.0, float(max_value), n_values)]


def spearman(x, y) -> float:
    """Spearman rank correlation; NaN when either side is constant (no ranking to compare)."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 1 or len(x) < 2:
        raise ValueError(f"spearman needs two 1-D sequences of the same length >= 2, got {x.shape} and {y.shape}")
    if np.ptp(x) == 0 or np.ptp(y) == 0:
        return float("nan")
    return float(stats.spearmanr(x, y).statistic)


@torch.no_grad()
def action_latent(pipe, features: np.ndarray) -> np.ndarray:
    """VAE_a posterior mean (scaled, flattened) of un-normalised (T, 263) features."""
    f = torch.as_tensor(np.asarray(features, dtype=np.float32)[: pipe.cfg.max_frames], device=pipe.device)
    x = (f - pipe.mean) / pipe.std
    mask = torch.ones(1, len(f), dtype=torch.bool, device=pipe.device)
    return pipe.model.encode("action", x[None], mask)[0].flatten().double().cpu().numpy()


def joints_latent(pipe, joints: np.ndarray) -> np.ndarray:
    from core.motion.features import joints_to_features

    return action_latent(pipe, joints_to_features(np.asarray(joints, dtype=np.float32)))


def timed_local_latents(pipe, local_joints: list[np.ndarray], lambdas=None) -> tuple[torch.Tensor, torch.Tensor]:
    """The local actions' VAE_a latents re-timed to their stretches of the take, as `timed`
    guidance places them (core.diffusion.guidance.timed_references: the actions in prompt order,
    each as long as its local action, longer where its λ > stretch_from (0.75;
    `stretch_lengths`: n_k · max(1, λ_k / stretch_from)^stretch_growth): `lambdas`, the take's;
    None: every λ <= stretch_from): references (K, Q, D) and token weights (K, Q)."""
    return _retime(pipe, _local_latents(pipe, local_joints), local_joints, lambdas)


def _local_latents(pipe, local_joints: list[np.ndarray]) -> torch.Tensor:
    """(K, 1, Q, D): each local action's VAE_a latent (`joints_latent`), as tokens."""
    d = pipe.cfg.denoiser("action")
    return torch.stack([torch.from_numpy(joints_latent(pipe, j)).view(d.num_tokens, d.latent_dim)
                        for j in local_joints])[:, None]


def _retime(pipe, refs: torch.Tensor, local_joints, lambdas) -> tuple[torch.Tensor, torch.Tensor]:
    from core.diffusion.guidance import stretch_lengths, timed_references

    lengths = [len(j) for j in local_joints]
    if lambdas is not None:
        g = pipe.cfg.guidance
        lengths = stretch_lengths(lengths, lambdas, g.stretch_growth, g.stretch_from)
    timed, w = timed_references(refs, lengths)
    return timed[:, 0], w


def take_lambdas(takes) -> list:
    """Per take (MotionResult) the λ that placed its stretches: its own under `timed`, else None."""
    return [t.lambdas if t.placement == "timed" else None for t in takes]


def stretch_distance(latent: np.ndarray, timed: torch.Tensor, weights: torch.Tensor, action: int) -> float:
    """`timed`'s form of the distance: a take's VAE_a latent (`action_latent`, flattened) against
    action `action`'s re-timed local action (`timed_local_latents`), each token weighted by its
    share of that action's stretch, scaled to the whole take's Q tokens (so a longer stretch is
    not a larger distance). With one action it is the plain distance."""
    z = torch.from_numpy(latent).view(timed.shape[1:])
    w = weights[action]
    return float(((z - timed[action]).pow(2).sum(-1) * w).sum().mul(len(w) / w.sum().clamp_min(1e-12)).sqrt())


def take_distances(pipe, features: list[np.ndarray], local_joints: list[np.ndarray],
                   action: int, lambdas=None) -> tuple[list[float], list[float]]:
    """Each take's distance to local action `action` (`local_joints`: every action's, as the
    pipeline returned them), read on the whole take (‖VAE_a(take) − c_k‖) and on that action's own
    stretch (`stretch_distance`, each take's stretches from its λ: `lambdas`, one list per take;
    None: the local actions' own lengths); each take is encoded once."""
    latents = [action_latent(pipe, f) for f in features]
    if lambdas is None:
        lambdas = [None] * len(latents)
    if len(lambdas) != len(latents):
        raise ValueError(f"take_distances: {len(latents)} takes but {len(lambdas)} λ lists")
    refs = _local_latents(pipe, local_joints)  # encoded once, re-timed per take
    c_k = refs[action, 0].flatten().numpy()
    stretch = [stretch_distance(z, *_retime(pipe, refs, local_joints, lam), action) for z, lam in zip(latents, lambdas)]
    return [float(np.linalg.norm(z - c_k)) for z in latents], stretch


@dataclass
class Curve:
    text: str
    action: int
    verb: str
    lambdas: list[float]
    distances: list[float]
    stretch: list[float] | None = None   # `stretch_distance` per λ (two or more actions)

    @property
    def spearman(self) -> float:
        return spearman(self.lambdas, self.distances)

    @property
    def stretch_spearman(self) -> float:
        return spearman(self.lambdas, self.stretch) if self.stretch else float("nan")


def controllability_curve(pipe, text: str, action: int, *, seed: int = 0, steps=(50, 50, 50),
                          n_frames: int | None = None, n_values: int = 5, max_value: float = 2.0) -> Curve:
    parsed = pipe.parse(text)
    k = len(parsed.graph.actions)
    if not 0 <= action < k:
        raise ValueError(f"action {action} out of range: {text!r} has {k} local action(s)")
    # c_k from a run with default weights (the local action set does not depend on the lambdas)
    ref = pipe.generate(text, seed=seed, steps=steps, n_frames=n_frames)
    if ref.local_actions[action] is None:
        raise ValueError(f"the pipeline returned no local action {action} for {text!r}")
    lams = lambda_sweep(n_values, max_value)
    takes = [pipe.generate(text, lambdas={action: lam}, seed=seed, steps=steps, n_frames=n_frames) for lam in lams]
    dists, stretch = take_distances(pipe, [t.features for t in takes], ref.local_actions, action, take_lambdas(takes))
    # one action: its stretch is the whole take, nothing more to read
    return Curve(text, action, parsed.graph.actions[action].verb, lams, dists, stretch if k > 1 else None)


def _spearman_mean_ci(s: np.ndarray) -> tuple[float, float]:
    s = s[np.isfinite(s)]  # a flat sweep (NaN) is left out of the mean ...
    return mean_ci(s) if s.size else (float("nan"), float("nan"))


def _share_on_target(s: np.ndarray) -> float:
    # ... and counts as a miss
    return float(np.mean(np.nan_to_num(s, nan=1.0) <= TARGET_SPEARMAN)) if s.size else float("nan")


def _relative_by_step(d: np.ndarray) -> list[float]:
    return list((d / np.maximum(d[:, :1], 1e-12)).mean(0)) if d.size else []


@dataclass
class ControllabilitySummary:
    """The sweeps, read on the take (`distances`) and on each action's own stretch (`stretch`,
    what `timed` guidance pulls toward; curves of two or more actions)."""
    curves: list[Curve]

    @property
    def spearmans(self) -> np.ndarray:
        return np.array([c.spearman for c in self.curves])

    def mean_ci(self) -> tuple[float, float]:
        return _spearman_mean_ci(self.spearmans)

    @property
    def share_on_target(self) -> float:
        return _share_on_target(self.spearmans)

    def mean_distance_by_step(self) -> list[float]:
        """Mean distance at each sweep position (λ_k = 0, 0.5, 1, 1.5, 2), relative to λ=0."""
        return _relative_by_step(np.array([c.distances for c in self.curves]))

    def _stretch_spearmans(self) -> np.ndarray:
        return np.array([c.stretch_spearman for c in self.curves if c.stretch])

    def stretch_mean_ci(self) -> tuple[float, float]:
        return _spearman_mean_ci(self._stretch_spearmans())

    @property
    def stretch_share_on_target(self) -> float:
        return _share_on_target(self._stretch_spearmans())

    def stretch_distance_by_step(self) -> list[float]:
        return _relative_by_step(np.array([c.stretch for c in self.curves if c.stretch]))


def controllability(pipe, prompts, *, seed: int = 0, steps=(50, 50, 50), n_frames=None,
                    max_actions: int = 2, n_values: int = 5, max_value: float = 2.0) -> ControllabilitySummary:
    """Curves for the first `max_actions` local actions of each (text, n_frames) prompt."""
    curves = []
    for item in prompts:
        text, frames = (item, n_frames) if isinstance(item, str) else item
        k = len(pipe.parse(text).graph.actions)
        for a in range(min(k, max_actions)):
            curves.append(controllability_curve(pipe, text, a, seed=seed, steps=steps, n_frames=frames,
                                                n_values=n_values, max_value=max_value))
    if not curves:
        raise ValueError("no prompt with a local action to sweep; give prompts with at least one action verb")
    return ControllabilitySummary(curves)
