"""The SMPL-22 skeleton constants (from core.motion.skeleton) and the Y-up -> Z-up axis change.

A stock Blender has numpy but neither scipy nor torch, and `core.motion`'s package import pulls
both in; skeleton.py itself needs only numpy, so it is loaded straight from its file when the
package import fails. Nothing here is duplicated from the core.
"""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np


def _load_core_skeleton():
    try:
        from core.motion import skeleton  # made relative in the extension zip (scripts/build_extension.py)

        return skeleton
    except ImportError:
        path = Path(__file__).resolve().parents[1] / "core" / "motion" / "skeleton.py"
        # Named below this package: a top-level module from the extension's folder is a policy violation.
        spec = importlib.util.spec_from_file_location(f"{__package__}._core_skeleton", path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module
        spec.loader.exec_module(module)
        return module


_sk = _load_core_skeleton()
JOINT_NAMES: list[str] = list(_sk.JOINT_NAMES)
PARENTS: list[int] = list(_sk.PARENTS)
FPS: int = int(_sk.FPS)
N_JOINTS = len(JOINT_NAMES)
reference_offsets = _sk.reference_offsets
JOINT_INDEX = {name: i for i, name in enumerate(JOINT_NAMES)}

# The child a joint's bone points to where it has several (pelvis -> spine1, spine3 -> neck), and
# the left/right pair that fixes its twist about that direction.
PRIMARY_CHILD = {JOINT_INDEX["pelvis"]: JOINT_INDEX["spine1"], JOINT_INDEX["spine3"]: JOINT_INDEX["neck"]}
TWIST_PAIRS = {
    JOINT_INDEX["pelvis"]: [("left_hip", "right_hip")],
    JOINT_INDEX["spine3"]: [("left_collar", "right_collar"), ("left_shoulder", "right_shoulder")],
}
LEGS = [("left_hip", "left_knee", "left_ankle"), ("right_hip", "right_knee", "right_ankle")]


def children(j: int) -> list[int]:
    return [c for c, p in enumerate(PARENTS) if p == j]


def primary_child(j: int) -> int | None:
    kids = children(j)
    if not kids:
        return None
    return PRIMARY_CHILD.get(j, kids[0])


# HumanML3D is Y up, facing +Z; Blender is Z up, a character faces -Y. (x, y, z) -> (x, -z, y) is
# a proper rotation (90 deg about X), the same one Blender's BVH importer applies by default.
HML_TO_BLENDER = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def to_blender(points: np.ndarray) -> np.ndarray:
    """HumanML3D Y-up coordinates (..., 3) -> Blender Z-up coordinates, float64."""
    return np.asarray(points, dtype=np.float64) @ HML_TO_BLENDER.T


def to_hml(points: np.ndarray) -> np.ndarray:
    """Blender Z-up coordinates (..., 3) -> HumanML3D Y-up coordinates, float64."""
    return np.asarray(points, dtype=np.float64) @ HML_TO_BLENDER


def check_joints(joints) -> np.ndarray:
    """Validate a (T, 22, 3) joint array; returns float64. Raises MotionError saying what is wrong."""
    from .errors import MotionError

    arr = np.asarray(joints)
    if arr.ndim != 3 or arr.shape[1:] != (N_JOINTS, 3):
        raise MotionError(f"joints must have shape (frames, {N_JOINTS}, 3) in metres; got {arr.shape}")
    if arr.shape[0] == 0:
        raise MotionError("the motion has no frames (zero-length); generate at least one frame")
    arr = arr.astype(np.float64)
    if not np.isfinite(arr).all():
        bad = int((~np.isfinite(arr)).any(axis=(1, 2)).sum())
        raise MotionError(f"the motion holds NaN or infinite values in {bad} frame(s); regenerate it")
    return arr
