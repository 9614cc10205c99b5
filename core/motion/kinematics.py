"""HumanML3D's swing inverse kinematics, forward kinematics and uniform-skeleton retargeting.

These reproduce how the dataset computed its rotation features, quirks included, so features
made here line up with real HumanML3D features.
"""
from __future__ import annotations

import numpy as np

from .quaternion import IDENTITY, qbetween, qinv, qmul, qrot
from .skeleton import KINEMATIC_CHAIN, LEG_JOINTS, N_JOINTS, RAW_OFFSETS, offsets_from_joints

_UP = np.array([[0.0, 1.0, 0.0]])
_FORWARD = np.array([[0.0, 0.0, 1.0]])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def gaussian_smooth(x: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian filter along axis 0, edges extended with the end values, kernel cut at 4 sigma.

    The same numbers as scipy.ndimage.gaussian_filter1d(x, sigma, axis=0, mode="nearest"); written
    out with numpy so that core.motion runs inside a stock Blender, which has no scipy.
    """
    radius = int(4.0 * sigma + 0.5)
    taps = np.arange(-radius, radius + 1)
    kernel = np.exp(-0.5 * (taps / sigma) ** 2)
    kernel /= kernel.sum()
    padded = np.concatenate([np.repeat(x[:1], radius, 0), x, np.repeat(x[-1:], radius, 0)], axis=0)
    out = np.zeros_like(x, dtype=np.float64)
    for k, w in enumerate(kernel):
        out += w * padded[k : k + len(x)]
    return out


def facing_rotation(across: np.ndarray) -> np.ndarray:
    """Y-axis rotations (T, 4) turning the forward direction (up x across) onto +Z."""
    forward = _unit(np.cross(_UP, _unit(across)))
    return qbetween(forward, np.broadcast_to(_FORWARD, forward.shape))


def inverse_kinematics(joints: np.ndarray, smooth_forward: bool = False) -> np.ndarray:
    """Local joint rotations (T, 22, 4) whose FK reproduces the bone directions of `joints` (T, 22, 3).

    Each bone gets the shortest-arc rotation from its raw rest direction; the root gets the
    facing rotation. HumanML3D's skeleton code reads the face-joint indices in another order than
    its feature code, so its across vector is (left hip - right hip) + (right shoulder - left
    shoulder); its frame-0 root rotation is the identity. Both are kept: the dataset's rotation and
    angular-velocity features were made this way.
    """
    joints = np.asarray(joints, dtype=np.float64)
    across = (joints[:, 1] - joints[:, 2]) + (joints[:, 17] - joints[:, 16])
    forward = np.cross(_UP, _unit(across))
    if smooth_forward:
        forward = gaussian_smooth(forward, 20.0)
    forward = _unit(forward)
    root = qbetween(forward, np.broadcast_to(_FORWARD, forward.shape)).copy()
    root[0] = IDENTITY

    quats = np.zeros(joints.shape[:-1] + (4,))
    quats[:, 0] = root
    for chain in KINEMATIC_CHAIN:
        parent_global = root
        for a, b in zip(chain[:-1], chain[1:]):
            rest = np.broadcast_to(RAW_OFFSETS[b], (len(joints), 3))
            swing = qbetween(rest, _unit(joints[:, b] - joints[:, a]))
            quats[:, b] = qmul(qinv(parent_global), swing)
            parent_global = swing
    return quats


def forward_kinematics(quats: np.ndarray, root_pos: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Joint positions (T, 22, 3) from local rotations (T, 22, 4), root positions (T, 3), offsets (22, 3)."""
    joints = np.zeros(quats.shape[:-1] + (3,))
    joints[:, 0] = root_pos
    for chain in KINEMATIC_CHAIN:
        rot = quats[:, 0]
        for a, b in zip(chain[:-1], chain[1:]):
            rot = qmul(rot, quats[:, b])
            joints[:, b] = qrot(rot, np.broadcast_to(offsets[b], (len(quats), 3))) + joints[:, a]
    return joints


def leg_length(offsets: np.ndarray) -> float:
    return float(sum(np.abs(offsets[j]).max() for j in LEG_JOINTS))


def uniform_skeleton(joints: np.ndarray, target_offsets: np.ndarray) -> np.ndarray:
    """Retarget a motion (T, 22, 3) onto `target_offsets`: IK, then FK with the target bones.

    The root trajectory is scaled by the ratio of leg lengths (frame 0), as HumanML3D does.
    """
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (N_JOINTS, 3):
        raise ValueError(f"joints must have shape (T, 22, 3), got {joints.shape}")
    src_leg = leg_length(offsets_from_joints(joints[0]))
    if not src_leg > 1e-6:
        raise ValueError("the right leg (hip-knee-ankle) has zero length in frame 0; is the rig mapped?")
    scale = leg_length(target_offsets) / src_leg
    quats = inverse_kinematics(joints)
    return forward_kinematics(quats, joints[:, 0] * scale, target_offsets)
