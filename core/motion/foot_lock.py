"""Foot locking: a planted foot stays where it landed.

A decoded take's root velocity and its poses disagree a little, so a foot that the features flag
as in contact drifts over the floor (foot skating). `lock_feet` moves the whole body, frame by
frame, by the opposite of the planted foot's drift: only the root's XZ velocity (and the joint
velocities, which include it) change; the pose, the height and the turning are untouched.

A foot is planted at frame t when one of its joints (ankle, toe) has its contact flag on and is
near the floor; with both feet planted the body follows their mean drift.
"""
from __future__ import annotations

import numpy as np

from .features import CONTACT, N_FEATURES, VEL, _yaw_rotate, facing_angles, features_to_joints

# SMPL-22 joints of each foot, in the order of the 4 contact channels (left ankle, left toe, right ...)
FOOT_JOINTS = ((7, 10), (8, 11))
LOCK_HEIGHT_M = 0.07   # a flagged joint higher than this is lifting off: it is not held


def planted(joints: np.ndarray, contacts: np.ndarray, height: float = LOCK_HEIGHT_M) -> np.ndarray:
    """Bool (T, 2, 2): joint j of foot f (left, right) holds the floor at frame t."""
    heights = joints[:, [j for foot in FOOT_JOINTS for j in foot], 1].reshape(-1, 2, 2)
    return (np.asarray(contacts).reshape(-1, 2, 2) > 0.5) & (heights < height)


def drift_correction(joints: np.ndarray, contacts: np.ndarray, height: float = LOCK_HEIGHT_M) -> np.ndarray:
    """(T-1, 2) world XZ shift to add to the root's step t -> t+1 so the planted feet stay put."""
    hold = planted(joints, contacts, height)[:-1]                       # (T-1, 2, 2)
    idx = np.array(FOOT_JOINTS)
    step = joints[1:, idx][..., [0, 2]] - joints[:-1, idx][..., [0, 2]]  # (T-1, 2, 2, 2)
    n = hold.sum(-1)                                                     # (T-1, 2) held joints per foot
    foot_drift = (step * hold[..., None]).sum(2) / np.maximum(n, 1)[..., None]
    feet = n > 0
    k = feet.sum(-1, keepdims=True)
    drift = (foot_drift * feet[..., None]).sum(1) / np.maximum(k, 1)
    return -drift


def lock_feet(features, *, height: float = LOCK_HEIGHT_M) -> np.ndarray:
    """Features (T, 263), un-normalised, with the planted feet's drift taken out of the root motion.

    Returns a float32 copy; `features_to_joints` of it gives the locked take."""
    f = np.array(features, dtype=np.float64)
    if f.ndim != 2 or f.shape[1] != N_FEATURES:
        raise ValueError(f"features must be (T, 263), got {f.shape}")
    if len(f) < 2:
        return f.astype(np.float32)
    joints = features_to_joints(f).astype(np.float64)
    cx, cz = drift_correction(joints, f[:, CONTACT], height).T
    ang = facing_angles(f)
    # the root step t -> t+1 is stored in frame t in the facing of t+1; joint velocities in the facing of t
    lx, lz = _yaw_rotate(-ang[1:], cx, cz, np.cos, np.sin)
    f[:-1, 1] += lx
    f[:-1, 2] += lz
    vx, vz = _yaw_rotate(-ang[:-1], cx, cz, np.cos, np.sin)
    vel = f[:-1, VEL].reshape(len(f) - 1, -1, 3)
    vel[..., 0] += vx[:, None]
    vel[..., 2] += vz[:, None]
    f[:-1, VEL] = vel.reshape(len(f) - 1, -1)
    return f.astype(np.float32)
