"""Foot skating: the share of frames in which a foot that should be planted slides.

A foot joint (ankle or toe) is in contact at frame t when it is below `height` metres (and, when
contact flags are given, its HumanML3D contact flag is on); it skates when, while in contact, it
moves more than `slide` metres horizontally from t to t+1. A frame skates when any foot joint
skates. Defaults follow the controllable-motion papers: 5 cm height, 2.5 cm per frame at 20 fps.
"""
from __future__ import annotations

import numpy as np

from core.motion.features import CONTACT
from core.motion.skeleton import FEET

# SMPL-22 indices, in the order of HumanML3D's 4 contact channels (features[..., 259:263])
FOOT_JOINTS = FEET  # left_ankle, left_foot, right_ankle, right_foot
CONTACT_SLICE = CONTACT
HEIGHT_M = 0.05
SLIDE_M = 0.025
FPS = 20


def skating_frames(joints, contacts=None, *, height: float = HEIGHT_M, slide: float = SLIDE_M,
                   fps: float = FPS) -> np.ndarray:
    """Bool (T-1,): frame t skates. `joints` (T, 22, 3) metres, Y up. `contacts` optional (T, 4)
    or (T-1, 4) flags in FOOT_JOINTS order (> 0.5 = contact). `slide` is per frame at 20 fps and is
    rescaled for other frame rates (a slower clip moves further per frame)."""
    j = np.asarray(joints, dtype=np.float64)
    if j.ndim != 3 or j.shape[1:] != (22, 3):
        raise ValueError(f"joints must be (T, 22, 3), got {j.shape}")
    if j.shape[0] < 2:
        raise ValueError("foot skating needs at least 2 frames")
    feet = j[:, FOOT_JOINTS]                                     # (T, 4, 3)
    step = np.linalg.norm(feet[1:, :, [0, 2]] - feet[:-1, :, [0, 2]], axis=-1)  # (T-1, 4)
    low = feet[:-1, :, 1] < height
    if contacts is not None:
        c = np.asarray(contacts, dtype=np.float64)
        if c.ndim != 2 or c.shape[1] != 4 or c.shape[0] not in (j.shape[0], j.shape[0] - 1):
            raise ValueError(f"contacts must be (T, 4) or (T-1, 4) for T={j.shape[0]}, got {c.shape}")
        low &= c[: j.shape[0] - 1] > 0.5
    limit = slide * FPS / fps
    return (low & (step > limit)).any(axis=1)


def foot_skating_ratio(joints, contacts=None, **kw) -> float:
    """Share of a clip's frames (T-1 transitions) with a skating foot."""
    return float(skating_frames(joints, contacts, **kw).mean())


def mean_foot_skating(motions, contacts=None, **kw) -> float:
    """Mean of the per-clip ratios over a list of (T, 22, 3) motions (clips weigh equally)."""
    if len(motions) == 0:
        raise ValueError("no motions given")
    cs = contacts if contacts is not None else [None] * len(motions)
    return float(np.mean([foot_skating_ratio(m, c, **kw) for m, c in zip(motions, cs)]))


def contacts_from_features(features) -> np.ndarray:
    """The 4 HumanML3D contact flags (T, 4) of un-normalised (T, 263) features."""
    f = np.asarray(features)
    if f.ndim != 2 or f.shape[1] != 263:
        raise ValueError(f"features must be (T, 263), got {f.shape}")
    return f[:, CONTACT_SLICE]
