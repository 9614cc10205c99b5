"""The T2M text-to-motion metrics (Guo et al. 2022) on evaluator embeddings.

All functions take plain numpy arrays of embeddings (N, D) so they can be checked against
closed-form cases without any model. Randomness comes only from the `rng` passed in.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy import linalg

R_PRECISION_BATCH = 32  # 1 true + 31 mismatched descriptions
DIVERSITY_PAIRS = 300
MMODALITY_PAIRS = 10


def _as_2d(name: str, x) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 2:
        raise ValueError(f"{name} must be a 2-D array (N, D) of embeddings, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or inf; check the evaluator inputs")
    return a


def euclidean_distance_matrix(a, b) -> np.ndarray:
    """(N, D) x (M, D) -> (N, M) Euclidean distances."""
    a = _as_2d("a", a)
    b = _as_2d("b", b)
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"embedding widths differ: {a.shape[1]} vs {b.shape[1]}")
    sq = (a * a).sum(1)[:, None] - 2.0 * a @ b.T + (b * b).sum(1)[None, :]
    return np.sqrt(np.clip(sq, 0.0, None))


# ----------------------------------------------------------------------------- FID
def gaussian_stats(feats) -> tuple[np.ndarray, np.ndarray]:
    f = _as_2d("features", feats)
    if f.shape[0] < 2:
        raise ValueError(f"FID needs at least 2 samples per set, got {f.shape[0]}")
    return f.mean(0), np.cov(f, rowvar=False)


def frechet_distance(mu1, sigma1, mu2, sigma2, eps: float = 1e-6) -> float:
    """Fréchet distance between N(mu1, sigma1) and N(mu2, sigma2):
    |mu1 - mu2|^2 + tr(S1 + S2 - 2 (S1 S2)^1/2)."""
    mu1, mu2 = np.atleast_1d(mu1).astype(np.float64), np.atleast_1d(mu2).astype(np.float64)
    s1, s2 = np.atleast_2d(sigma1).astype(np.float64), np.atleast_2d(sigma2).astype(np.float64)
    if mu1.shape != mu2.shape or s1.shape != s2.shape or s1.shape != (mu1.size, mu1.size):
        raise ValueError(f"shape mismatch: mu {mu1.shape}/{mu2.shape}, sigma {s1.shape}/{s2.shape}")
    diff = mu1 - mu2
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        covmean = linalg.sqrtm(s1 @ s2)
    if caught or not np.all(np.isfinite(covmean)):
        # singular product (fewer samples than dimensions): regularise the diagonal, as T2M's code does
        off = np.eye(s1.shape[0]) * eps
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            covmean = linalg.sqrtm((s1 + off) @ (s2 + off))
    covmean = np.real(covmean)  # tiny imaginary parts come from round-off
    return float(diff @ diff + np.trace(s1) + np.trace(s2) - 2.0 * np.trace(covmean))


def fid(feats_a, feats_b) -> float:
    """FID between two sets of evaluator motion embeddings (e.g. generated vs real)."""
    mu1, s1 = gaussian_stats(feats_a)
    mu2, s2 = gaussian_stats(feats_b)
    return frechet_distance(mu1, s1, mu2, s2)


# ----------------------------------------------------------------------------- R-Precision / MM-Dist
@dataclass
class MatchingScores:
    top_k: np.ndarray  # (k,) share of motions whose true text is within the top 1..k
    mm_dist: float     # mean distance between each motion and its own text
    n_used: int        # motions scored (whole batches only)
    batch_size: int


def r_precision(motion_emb, text_emb, *, top_k: int = 3, batch_size: int = R_PRECISION_BATCH,
                rng: np.random.Generator | None = None, query: str = "motion") -> MatchingScores:
    """Each motion ranks the descriptions of its batch (its own + batch_size-1 others) by
    Euclidean distance; Top-k = share whose own description is among the k nearest.
    `query="text"` ranks the other way (each description ranks the motions), as T2M's code does;
    the T2M paper's wording is the motion-side one used by default.

    Row i of `motion_emb` belongs with row i of `text_emb`. Samples are shuffled with `rng`
    (None: kept in order) and cut into whole batches as T2M does (the remainder is dropped).
    When there are fewer samples than one batch, the batch shrinks to all samples.
    """
    m = _as_2d("motion_emb", motion_emb)
    t = _as_2d("text_emb", text_emb)
    if m.shape != t.shape:
        raise ValueError(f"motion and text embeddings must pair up row by row: {m.shape} vs {t.shape}")
    n = m.shape[0]
    if n < 2:
        raise ValueError(f"R-Precision needs at least 2 motion-text pairs, got {n}")
    if query not in ("motion", "text"):
        raise ValueError(f"query must be 'motion' or 'text', got {query!r}")
    bs = min(batch_size, n)
    order = rng.permutation(n) if rng is not None else np.arange(n)
    n_batches = n // bs
    hits = np.zeros(top_k)
    dists = []
    for b in range(n_batches):
        idx = order[b * bs:(b + 1) * bs]
        d = euclidean_distance_matrix(m[idx], t[idx])  # rows: motions, cols: descriptions
        if query == "text":
            d = d.T
        own = np.diag(d)
        dists.append(own)
        # rank of the true description as a stable argsort gives it (T2M's ordering): descriptions
        # strictly nearer, plus equally near ones earlier in the (shuffled) batch. Collapsed,
        # all-equal embeddings so score chance level, never 1.0.
        earlier = np.tril(np.ones((bs, bs), dtype=bool), -1)
        rank = (d < own[:, None]).sum(1) + ((d == own[:, None]) & earlier).sum(1)
        for k in range(top_k):
            hits[k] += (rank <= k).sum()
    used = n_batches * bs
    return MatchingScores(hits / used, float(np.concatenate(dists).mean()), used, bs)


def mm_dist(motion_emb, text_emb) -> float:
    """Multimodal distance: mean Euclidean distance between paired motion and text embeddings."""
    m = _as_2d("motion_emb", motion_emb)
    t = _as_2d("text_emb", text_emb)
    if m.shape != t.shape:
        raise ValueError(f"motion and text embeddings must pair up row by row: {m.shape} vs {t.shape}")
    return float(np.linalg.norm(m - t, axis=1).mean())


# ----------------------------------------------------------------------------- Diversity / MModality
def diversity(feats, *, n_pairs: int = DIVERSITY_PAIRS, rng: np.random.Generator) -> tuple[float, int]:
    """Mean distance between two equal random subsets (drawn without replacement).
    Returns (diversity, pairs used): pairs = min(n_pairs, N) when the set is small."""
    f = _as_2d("features", feats)
    n = f.shape[0]
    if n < 2:
        raise ValueError(f"Diversity needs at least 2 motions, got {n}")
    k = min(n_pairs, n)
    i = rng.choice(n, k, replace=False)
    j = rng.choice(n, k, replace=False)
    return float(np.linalg.norm(f[i] - f[j], axis=1).mean()), k


def multimodality(feats, *, n_pairs: int = MMODALITY_PAIRS, rng: np.random.Generator) -> float:
    """feats (n_texts, n_generations, D): for each text, mean distance between two random
    subsets of its generations; averaged over texts (T2M's MModality)."""
    f = np.asarray(feats, dtype=np.float64)
    if f.ndim != 3:
        raise ValueError(f"MModality needs (n_texts, n_generations, D) embeddings, got shape {f.shape}")
    n_gen = f.shape[1]
    if n_gen < 2:
        raise ValueError(f"MModality needs at least 2 generations per text, got {n_gen}")
    k = min(n_pairs, n_gen)
    i = np.stack([rng.choice(n_gen, k, replace=False) for _ in range(f.shape[0])])
    j = np.stack([rng.choice(n_gen, k, replace=False) for _ in range(f.shape[0])])
    rows = np.arange(f.shape[0])[:, None]
    return float(np.linalg.norm(f[rows, i] - f[rows, j], axis=-1).mean())


def same_caption_spread(feats, keys) -> tuple[float, float, int]:
    """Real data's own MModality: feats (N, D) of real clips, keys (N,) their caption; for every
    caption that two or more clips share, the mean distance over all pairs of them. Returns the
    mean over those captions, its 95 % half-width over them, and how many there are (0: no
    caption is shared, mean NaN). What the model's seed spread for one text can be read against."""
    f = np.asarray(feats, dtype=np.float64)
    if f.ndim != 2 or len(f) != len(keys):
        raise ValueError(f"same_caption_spread needs (N, D) embeddings and N keys, got {f.shape} and {len(keys)}")
    groups: dict = {}
    for i, k in enumerate(keys):
        groups.setdefault(k, []).append(i)
    per = []
    for idx in groups.values():
        if len(idx) >= 2:
            g = f[idx]
            d = np.linalg.norm(g[:, None] - g[None], axis=-1)
            per.append(d[np.triu_indices(len(idx), 1)].mean())
    if not per:
        return float("nan"), 0.0, 0
    mean, ci = mean_ci(per)
    return mean, ci, len(per)


# ----------------------------------------------------------------------------- repetitions
def mean_ci(values) -> tuple[float, float]:
    """Mean and 95% confidence half-width over repetitions: 1.96 * std / sqrt(n) (T2M, ddof=0)."""
    v = np.asarray(values, dtype=np.float64).ravel()
    if v.size == 0:
        raise ValueError("no values to summarise")
    return float(v.mean()), float(1.96 * v.std() / np.sqrt(v.size))
