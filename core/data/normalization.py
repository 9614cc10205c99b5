"""Mean/Std of the features over the train split, with HumanML3D's per-group std.

HumanML3D (cal_mean_variance) replaces each channel's std by the mean std of its feature group
(root angular velocity, root linear velocity, root height, ric positions, 6-D rotations, local
velocities, foot contacts), so that no single near-constant channel is blown up by the
normalisation. We follow it so models and evaluators keep HumanML3D's scaling. A group whose
std is ~0 (e.g. a tiny build where the feet never leave the floor) gets std 1 instead of a
division by zero.
"""
from __future__ import annotations

import numpy as np

MIN_STD = 1e-5


def feature_groups(dim: int) -> list[tuple[int, int]]:
    """Channel ranges of the HumanML3D feature groups for a feature width (263: 22 joints, 251: KIT's 21)."""
    if (dim - 4 - 4) % 12 != 3:
        raise ValueError(f"{dim} is not a HumanML3D-style feature width (4 + 12*(J-1) + 3 + 4)")
    j = (dim - 4 - 4 - 3) // 12 + 1
    cuts = [0, 1, 3, 4, 4 + (j - 1) * 3, 4 + (j - 1) * 9, 4 + (j - 1) * 9 + j * 3, dim]
    return list(zip(cuts[:-1], cuts[1:]))


class RunningMoments:
    """Channel sums over many (T, D) arrays, in float64."""

    def __init__(self, dim: int):
        self.n = 0
        self.s = np.zeros(dim)
        self.ss = np.zeros(dim)

    def add(self, x: np.ndarray) -> None:
        x = np.asarray(x, dtype=np.float64)
        self.n += len(x)
        self.s += x.sum(0)
        self.ss += (x * x).sum(0)

    def mean_std(self, grouped: bool = True) -> tuple[np.ndarray, np.ndarray]:
        if self.n < 2:
            raise ValueError("Mean/Std need at least 2 train frames; build with more clips (--limit)")
        mean = self.s / self.n
        std = np.sqrt(np.maximum(self.ss / self.n - mean * mean, 0.0))
        if grouped:
            for a, b in feature_groups(len(std)):
                std[a:b] = std[a:b].mean()
        std = np.where(std < MIN_STD, 1.0, std)
        return mean.astype(np.float32), std.astype(np.float32)
