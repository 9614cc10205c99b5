"""core.motion: the HumanML3D/SMPL-22 motion representation and BVH in/out.

Exported here:
- skeleton: JOINT_NAMES, PARENTS, KINEMATIC_CHAIN, RAW_OFFSETS, reference_offsets, FPS, MAX_FRAMES
- features: joints_to_features, features_to_joints, features_to_joints_torch, N_FEATURES
- bvh: load_bvh, load_bvh_text, save_bvh, Motion, BVHError
Submodules: quaternion (numpy quaternion maths), kinematics (HumanML3D IK/FK, uniform skeleton),
bvh_parse (BVH text -> hierarchy + channels, BVH FK and resampling), bvh_write (SMPL-22 BVH
writer, rotations solved from positions), rigs (presets and name matching onto the 22 joints).
Importing core.motion needs numpy only (torch is imported inside features_to_joints_torch).
"""
from .bvh import BVHError, Motion, load_bvh, load_bvh_text, save_bvh
from .features import N_FEATURES, features_to_joints, features_to_joints_torch, joints_to_features
from .skeleton import (
    FPS,
    JOINT_NAMES,
    KINEMATIC_CHAIN,
    MAX_FRAMES,
    PARENTS,
    RAW_OFFSETS,
    reference_offsets,
)

__all__ = [
    "FPS", "JOINT_NAMES", "KINEMATIC_CHAIN", "MAX_FRAMES", "PARENTS", "RAW_OFFSETS",
    "reference_offsets", "N_FEATURES", "joints_to_features", "features_to_joints",
    "features_to_joints_torch", "BVHError", "Motion", "load_bvh", "load_bvh_text", "save_bvh",
]
