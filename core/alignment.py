"""Where each action lands in a take: a monotone segmentation of a motion into its actions.

Given the generated joints (T, 22, 3) and, per action in temporal order, the joints of its local
action (one clip, several variants, or None), `align_actions` returns one (start, end) frame range
per action (end exclusive) that together cover 0..T in order.

Method: every frame becomes a root-invariant pose vector (joint positions relative to the pelvis
in the body's facing frame, heights kept, joint velocities in that frame, and the rate at which
the heading turns), so a take and a local action compare whatever their place and heading on the
floor, and a turn still differs from a straight walk. A frame's cost for action k
is its squared distance to the nearest frame of k's local action (any variant), as a log-ratio to
the frame's mean over the actions, so only the *relative* fit matters. A dynamic programme then picks the cut frames that minimise the summed costs plus a
length prior: each segment should last about its share of T, in proportion to the local actions'
lengths. Identical neighbours (walk, then walk) therefore split by length, distinct ones by pose.
`min_length` makes a floor of it: the pipeline asks every action for at least 1 s
(`min_action_frames`: MIN_ACTION_FRAMES, or an equal share of a take too short for that), and
`floor_shares` lays out the guidance's stretches and the long takes' windows by the same floor.

numpy only (no torch): the Blender side and the evaluation import it too.
"""
from __future__ import annotations

import numpy as np

__all__ = ["pose_features", "frame_costs", "segment", "align_actions", "boundary_errors", "MIN_ACTION_FRAMES",
           "min_action_frames", "floor_shares"]

PELVIS, L_HIP, R_HIP, L_SHOULDER, R_SHOULDER = 0, 1, 2, 16, 17
FPS = 20.0
# Chosen on 100 val-split compositions aligned against the shipped model's own local actions
# (2026-12-21; mean boundary error 9.3 -> 6.1 frames; docs/MODEL_NOTES.md): without the yaw
# rate a turn looks like a walk, and a strong length prior overrules the poses, since a
# composition's walk is cropped to any length. Against other takes of the clips (181 test
# compositions) the error was 1.8 frames with the earlier 0.5 length weight and no yaw rate.
VELOCITY_WEIGHT = 0.5    # metres per second count half as much as metres of pose
YAW_RATE_WEIGHT = 3.0    # radians per second of heading change, against metres of pose
YAW_RATE_FRAMES = 9      # the yaw rate averaged over this window: a gait sways a few degrees a step
LENGTH_WEIGHT = 0.15     # strength of the length prior (per frame of expected length)
# 1 s at 20 fps: the least an action of a multi-action take gets (its range, its guided stretch, its
# long-take windows) when the take has that much room; shorter, an action does not read as done.
MIN_ACTION_FRAMES = 20
_EPS = 1e-6


def min_action_frames(n_frames: int, n_actions: int, floor: int = MIN_ACTION_FRAMES) -> int:
    """The fewest frames each of `n_actions` actions gets in an `n_frames` take: `floor` (1 s), or,
    in a take of fewer seconds than actions, an equal share (n_frames // n_actions, 0 when the take
    has fewer frames than actions); 0 with no actions."""
    if n_actions <= 0 or n_frames <= 0:
        return 0
    return max(0, min(int(floor), int(n_frames) // int(n_actions)))


def floor_shares(lengths, min_share: float) -> list[float]:
    """`lengths` (K positive numbers, the actions' shares of a take in any unit) with each raised to
    at least `min_share` of their sum and the others shrunk in proportion, the sum kept: an action
    whose proportional share falls below gets exactly `min_share`, the rest share what is left by
    their lengths (repeated until none falls below). No action below: the lengths as they are, bit
    for bit. min_share * K >= 1: equal shares."""
    n = [float(x) for x in lengths]
    if not n or min_share <= 0:
        return n
    if min(n) <= 0 or not np.isfinite(n).all():
        raise ValueError(f"floor_shares: lengths must be positive and finite, got {n}")
    total, k = sum(n), len(n)
    if min_share * k >= 1.0:
        return [total / k] * k
    fixed: set[int] = set()
    while True:
        free = [i for i in range(k) if i not in fixed]
        scale = total * (1.0 - min_share * len(fixed)) / sum(n[i] for i in free)
        low = {i for i in free if n[i] * scale < min_share * total}
        if not low:
            break
        fixed |= low
    if not fixed:
        return n
    return [min_share * total if i in fixed else n[i] * scale for i in range(k)]


def _check(joints, what: str) -> np.ndarray:
    j = np.asarray(joints, dtype=np.float64)
    if j.ndim != 3 or j.shape[1:] != (22, 3) or len(j) < 1:
        raise ValueError(f"{what}: joints must be (T, 22, 3) with T >= 1, got {j.shape}")
    if not np.isfinite(j).all():
        raise ValueError(f"{what}: joints contain NaN or infinite values")
    return j


def pose_features(joints: np.ndarray, fps: float = FPS) -> np.ndarray:
    """(T, 133) root-invariant frame vectors: 22 positions relative to the pelvis on the floor,
    turned into the facing frame (heights kept), 22 velocities (m/s) in the same frame, and the
    heading's turning rate (rad/s, averaged over YAW_RATE_FRAMES)."""
    j = _check(joints, "pose_features")
    across = (j[:, R_HIP] - j[:, L_HIP]) + (j[:, R_SHOULDER] - j[:, L_SHOULDER])
    heading = np.arctan2(across[:, 2], -across[:, 0])  # forward = up x across, on the floor
    c, s = np.cos(heading)[:, None], np.sin(heading)[:, None]

    def to_body(v):  # rotate (T, 22, 3) by -heading about +Y
        out = v.copy()
        out[..., 0] = c * v[..., 0] - s * v[..., 2]
        out[..., 2] = s * v[..., 0] + c * v[..., 2]
        return out

    rel = j.copy()
    rel[..., 0] -= j[:, None, PELVIS, 0]
    rel[..., 2] -= j[:, None, PELVIS, 2]
    vel = np.zeros_like(j)
    if len(j) > 1:
        vel[:-1] = (j[1:] - j[:-1]) * fps
        vel[-1] = vel[-2]
    turn = np.zeros(len(j))
    if len(j) > 1:
        turn = np.gradient(np.unwrap(heading)) * fps
        if len(j) >= YAW_RATE_FRAMES:
            half = YAW_RATE_FRAMES // 2
            turn = np.convolve(np.pad(turn, half, mode="edge"), np.ones(YAW_RATE_FRAMES) / YAW_RATE_FRAMES, mode="valid")
    feats = np.concatenate([to_body(rel), VELOCITY_WEIGHT * to_body(vel)], axis=1).reshape(len(j), -1)
    return np.concatenate([feats, YAW_RATE_WEIGHT * turn[:, None]], axis=1)


def _nearest_sq(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """For each row of a (T, F): squared distance to the nearest row of b (M, F)."""
    d = (a * a).sum(1)[:, None] - 2.0 * a @ b.T + (b * b).sum(1)[None]
    return np.maximum(d.min(1), 0.0)


def frame_costs(motion: np.ndarray, references: list) -> np.ndarray:
    """(T, K) normalised cost of frame t belonging to action k (lower = fits better); an action
    without a reference (None) costs the same as the frame's mean, i.e. only its length counts."""
    f = pose_features(motion)
    K = len(references)
    raw = np.full((len(f), K), np.nan)
    for k, ref in enumerate(references):
        clips = [] if ref is None else ([ref] if np.ndim(ref) == 3 else list(ref))
        if clips:
            feats = np.concatenate([pose_features(_check(r, f"local action {k}")) for r in clips])
            raw[:, k] = _nearest_sq(f, feats)
    have = ~np.isnan(raw[0]) if len(f) else np.zeros(K, bool)
    cost = np.zeros_like(raw)
    if have.any():
        logc = np.log(raw[:, have] + _EPS)
        cost[:, have] = logc - logc.mean(1, keepdims=True)  # relative fit only
    return cost


def segment(costs: np.ndarray, lengths, length_weight: float = LENGTH_WEIGHT,
            min_length: int = 1) -> list[tuple[int, int]]:
    """Monotone cuts of T frames into K consecutive segments minimising the summed frame costs
    plus length_weight * e_k * log(n_k / e_k)^2, e_k = T * lengths[k] / sum(lengths), with every
    segment at least `min_length` frames (cut to T // K where T has no room for that, at least 1)."""
    costs = np.asarray(costs, dtype=np.float64)
    T, K = costs.shape
    lengths = np.asarray(lengths, dtype=np.float64)
    if lengths.shape != (K,) or not np.all(lengths > 0) or not np.isfinite(lengths).all():
        raise ValueError(f"segment: need {K} positive lengths, got {lengths.tolist()}")
    if K == 0:
        return []
    if T < K:  # fewer frames than actions: one frame each while they last
        return [(min(k, T), min(k + 1, T)) for k in range(K - 1)] + [(min(K - 1, T), T)]
    expected = T * lengths / lengths.sum()
    shortest = max(1, min(int(min_length), T // K))
    C = np.vstack([np.zeros((1, K)), np.cumsum(costs, 0)])  # C[t] = sum of frames < t
    s_idx, e_idx = np.arange(T + 1)[:, None], np.arange(T + 1)[None]
    n = (e_idx - s_idx).astype(np.float64)
    valid = n >= shortest
    D = np.full(T + 1, np.inf)
    D[0] = 0.0
    back = np.zeros((K, T + 1), dtype=np.int64)
    for k in range(K):
        with np.errstate(divide="ignore", invalid="ignore"):
            prior = length_weight * expected[k] * np.log(np.where(valid, n, 1.0) / expected[k]) ** 2
        total = D[:, None] + (C[None, :, k] - C[:, None, k]) + prior
        total[~valid] = np.inf
        back[k] = total.argmin(0)
        D = total.min(0)
    cuts, e = [], T
    for k in range(K - 1, -1, -1):
        s = int(back[k, e])
        cuts.append((s, e))
        e = s
    return cuts[::-1]


def align_actions(joints: np.ndarray, local_actions: list, lengths=None,
                  length_weight: float = LENGTH_WEIGHT, min_length: int = 1) -> list[tuple[int, int]]:
    """(start, end) frames of each action in `joints` (T, 22, 3), in order, covering the take.

    local_actions: per action its local action as joints (T_k, 22, 3), a list of variants, or
    None. lengths: per action its expected length in frames (default: the local action's length,
    the mean over variants; an action without a local action counts as the mean of the others).
    min_length: the fewest frames a range may have (`segment`; the pipeline passes
    `min_action_frames`)."""
    T = len(_check(joints, "align_actions"))
    K = len(local_actions)
    if K == 0:
        return []
    if lengths is None:
        own = []
        for ref in local_actions:
            clips = [] if ref is None else ([ref] if np.ndim(ref) == 3 else list(ref))
            own.append(float(np.mean([len(c) for c in clips])) if clips else np.nan)
        own = np.asarray(own)
        fill = np.nanmean(own) if np.isfinite(own).any() else 1.0
        lengths = np.where(np.isfinite(own), own, fill)
    if len(lengths) != K:
        raise ValueError(f"align_actions: {K} local actions but {len(lengths)} lengths")
    return segment(frame_costs(joints, local_actions), np.maximum(np.asarray(lengths, float), 1.0), length_weight,
                   min_length)


def boundary_errors(pred: list[tuple[int, int]], true: list[tuple[int, int]]) -> list[int]:
    """|frame difference| of each inner boundary (the start of action 2..K) of two segmentations."""
    if len(pred) != len(true):
        raise ValueError(f"boundary_errors: {len(pred)} predicted vs {len(true)} true ranges")
    return [abs(int(p[0]) - int(t[0])) for p, t in zip(pred[1:], true[1:])]
