"""Train/val/test splits by recording, so no clip's variants (windows, mirror) straddle splits."""
from __future__ import annotations

import hashlib

SPLITS = ("train", "val", "test")
DEFAULT_RATIOS = (0.85, 0.05, 0.10)


def _rank_key(seed: int, recording: str) -> bytes:
    return hashlib.sha256(f"{seed}:{recording}".encode()).digest()


def split_recordings(recordings: list[str], seed: int = 0, ratios=DEFAULT_RATIOS) -> dict[str, str]:
    """{recording: split} for every distinct recording key.

    Recordings are ordered by a seeded hash of their key and cut at the ratios; with 3 or more
    recordings val and test get at least one each, so even a tiny build has every split.
    """
    ratios = tuple(float(r) for r in ratios)
    if len(ratios) != 3 or min(ratios) < 0 or abs(sum(ratios) - 1.0) > 1e-6:
        raise ValueError(f"split ratios must be three non-negative numbers summing to 1, got {ratios}")
    keys = sorted(set(recordings), key=lambda r: _rank_key(seed, r))
    n = len(keys)
    n_val, n_test = round(ratios[1] * n), round(ratios[2] * n)
    if n >= 3:
        n_val, n_test = max(n_val, 1 if ratios[1] > 0 else 0), max(n_test, 1 if ratios[2] > 0 else 0)
    out = {}
    for i, r in enumerate(keys):
        out[r] = "val" if i < n_val else "test" if i < n_val + n_test else "train"
    return out
