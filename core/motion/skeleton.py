"""The 22-joint HumanML3D / SMPL skeleton: names, hierarchy, chains and the dataset's target offsets."""
from __future__ import annotations

import numpy as np

FPS = 20
MAX_FRAMES = 196
N_JOINTS = 22

JOINT_NAMES = [
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar",
    "right_collar", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist",
]

# HumanML3D's t2m chains: right leg, left leg, spine to head, right arm, left arm.
KINEMATIC_CHAIN = [
    [0, 2, 5, 8, 11],
    [0, 1, 4, 7, 10],
    [0, 3, 6, 9, 12, 15],
    [9, 14, 17, 19, 21],
    [9, 13, 16, 18, 20],
]

PARENTS = [-1] * N_JOINTS
for _chain in KINEMATIC_CHAIN:
    for _a, _b in zip(_chain[:-1], _chain[1:]):
        PARENTS[_b] = _a
del _chain, _a, _b

# Rest-pose bone directions (unit vectors, child minus parent) of the t2m skeleton:
# X = the body's left, Y = up, Z = forward.
RAW_OFFSETS = np.array(
    [
        [0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, -1, 0], [0, 1, 0],
        [0, -1, 0], [0, -1, 0], [0, 1, 0], [0, 0, 1], [0, 0, 1], [0, 1, 0], [1, 0, 0],
        [-1, 0, 0], [0, 0, 1], [0, -1, 0], [0, -1, 0], [0, -1, 0], [0, -1, 0], [0, -1, 0],
        [0, -1, 0],
    ],
    dtype=np.float64,
)

# Bone lengths (metres, child to parent) of HumanML3D's uniform skeleton. Every `new_joints`
# sample is posed on that skeleton, so these were read once off frame 0 of the reference sample
# 012314 (../shared/data/humanml3d-reference/new_joints); tests/core/test_motion_features.py checks them
# against it. Keeping them here means the core never needs the shared folder at run time.
REFERENCE_BONE_LENGTHS = np.array(
    [
        0.0000000, 0.1030740, 0.1098834, 0.1315682, 0.3936233, 0.3901882, 0.1431902,
        0.4324330, 0.4256433, 0.0573647, 0.1433818, 0.1494190, 0.2193600, 0.1374869,
        0.1433829, 0.1030392, 0.1316140, 0.1229844, 0.2568399, 0.2630918, 0.2660118,
        0.2698765,
    ]
)

# Joint groups used by the representation.
FACE_JOINTS = (2, 1, 17, 16)  # right hip, left hip, right shoulder, left shoulder
FEET_LEFT = (7, 10)  # left ankle, left foot
FEET_RIGHT = (8, 11)
FEET = FEET_LEFT + FEET_RIGHT  # the order of HumanML3D's 4 contact channels
WRISTS = (20, 21)  # left wrist, right wrist
LEG_JOINTS = (5, 8)  # right knee, right ankle: their bones give the leg length used for scaling


def reference_offsets() -> np.ndarray:
    """(22, 3) float64 rest offsets in metres of HumanML3D's uniform skeleton (bone length x raw direction)."""
    return RAW_OFFSETS * REFERENCE_BONE_LENGTHS[:, None]


def bone_lengths(joints: np.ndarray) -> np.ndarray:
    """Bone lengths (..., 22) of joint positions (..., 22, 3); 0 for the root."""
    joints = np.asarray(joints, dtype=np.float64)
    out = np.zeros(joints.shape[:-1])
    for j in range(1, N_JOINTS):
        out[..., j] = np.linalg.norm(joints[..., j, :] - joints[..., PARENTS[j], :], axis=-1)
    return out


def offsets_from_joints(joints: np.ndarray) -> np.ndarray:
    """Rest offsets (22, 3) with the bone lengths of one pose (22, 3) along the raw directions."""
    return RAW_OFFSETS * bone_lengths(joints)[:, None]


def children(joint: int) -> list[int]:
    return [j for j, p in enumerate(PARENTS) if p == joint]
