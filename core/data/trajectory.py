"""What the root does: facing, turning and the direction of travel, read off SMPL-22 joints.

Used to caption what a locomotion clip really does (labels can be wrong: Bandai's
`dataset-2_walk-turn-right_masculine_006` turns 260 degrees to the left) and to align clips
when they are joined. Conventions: Y up; heading 0 = facing +Z; positive angles turn left
(towards +X, the character's left when facing +Z), as in HumanML3D.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PELVIS, L_HIP, R_HIP, L_SHOULDER, R_SHOULDER = 0, 1, 2, 16, 17
FPS = 20.0


def facing_headings(joints: np.ndarray) -> np.ndarray:
    """Per-frame heading (radians, unwrapped) from the hip and shoulder lines, as HumanML3D faces."""
    j = np.asarray(joints, dtype=np.float64)
    across = (j[:, R_HIP] - j[:, L_HIP]) + (j[:, R_SHOULDER] - j[:, L_SHOULDER])
    # forward = up x across, projected on the floor
    fx, fz = across[:, 2], -across[:, 0]
    return np.unwrap(np.arctan2(fx, fz))


def rotate_y(points: np.ndarray, angle) -> np.ndarray:
    """Rotate points (..., 3) about +Y by `angle` radians (positive: +Z towards +X, a left turn).

    `angle` is a number or an array over the leading axes (e.g. one angle per frame of (T, 22, 3)).
    """
    angle = np.asarray(angle, dtype=np.float64)
    angle = angle.reshape(angle.shape + (1,) * (np.ndim(points) - 1 - angle.ndim))
    c, s = np.cos(angle), np.sin(angle)
    out = np.array(points, dtype=np.float64, copy=True)
    x, z = out[..., 0].copy(), out[..., 2].copy()
    out[..., 0] = c * x + s * z
    out[..., 2] = -s * x + c * z
    return out


@dataclass(frozen=True)
class PathSummary:
    turn_deg: float  # total heading change, + = left
    move_deg: float  # mean travel direction relative to the current facing, 0 fwd, +90 left, 180 back
    distance: float  # metres travelled on the floor (path length)
    speed: float  # metres per second
    turn_start: int  # first frame where the turn is under way (15 % of it done); 0 without a turn
    turn_end: int  # frame where 85 % of the turn is done; len-1 without a turn


def summarize_path(joints: np.ndarray, fps: float = FPS) -> PathSummary:
    """Turn, travel direction, distance and speed of a clip's root on the floor."""
    j = np.asarray(joints, dtype=np.float64)
    if j.ndim != 3 or j.shape[1:] != (22, 3) or len(j) < 2:
        raise ValueError(f"summarize_path needs joints of shape (T>=2, 22, 3), got {j.shape}")
    heading = facing_headings(j)
    # a light smoothing: the shoulder line sways with every step
    k = min(9, len(heading) // 2 * 2 - 1)
    if k >= 3:
        # odd reflection keeps a steady turn's end values (edge padding would shave them)
        pad = np.pad(heading, (k // 2, k // 2), mode="reflect", reflect_type="odd")
        heading = np.convolve(pad, np.ones(k) / k, mode="valid")
    root = j[:, PELVIS, [0, 2]]
    vel = np.diff(root, axis=0)
    step = np.linalg.norm(vel, axis=1)
    distance = float(step.sum())
    # velocity in the facing frame of each frame: forward = facing, left = facing rotated +90 degrees
    h = 0.5 * (heading[:-1] + heading[1:])
    fwd = vel[:, 0] * np.sin(h) + vel[:, 1] * np.cos(h)
    left = vel[:, 0] * np.cos(h) - vel[:, 1] * np.sin(h)
    move = float(np.degrees(np.arctan2(left.sum(), fwd.sum()))) if distance > 1e-6 else 0.0
    turn = float(np.degrees(heading[-1] - heading[0]))
    start, end = 0, len(j) - 1
    if abs(turn) > 1e-6:
        frac = (heading - heading[0]) / (heading[-1] - heading[0])
        start = int(np.argmax(frac >= 0.15))
        end = int(np.argmax(frac >= 0.85))
    return PathSummary(
        turn_deg=turn,
        move_deg=move,
        distance=distance,
        speed=distance / ((len(j) - 1) / fps),
        turn_start=start,
        turn_end=end,
    )
