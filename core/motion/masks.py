"""Frame masks: where a per-frame condition holds, as runs of frames."""
from __future__ import annotations

import numpy as np


def true_runs(mask) -> list[tuple[int, int]]:
    """(start, end) of each run of True in a 1-D mask, end exclusive."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    d = np.diff(m.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def drop_short_runs(mask, min_len: int) -> np.ndarray:
    """A copy of the 1-D bool `mask` without its True runs shorter than `min_len`."""
    out = np.array(mask, bool)
    for a, b in true_runs(out):
        if b - a < min_len:
            out[a:b] = False
    return out
