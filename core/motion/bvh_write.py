"""Writing SMPL-22 joint positions as a BVH: rest offsets plus per-joint rotations solved from positions.

Rotations: a joint with one child gets the shortest swing (in its parent's frame) that points the
bone at the child; pelvis and spine3 (three children) get the rotation that carries their rest
"up" child and left-right axis onto the current ones. For rigid motions (bone lengths constant,
as in mocap) forward kinematics of the file gives the input positions back exactly.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .quaternion import matrix_to_euler, qbetween_robust, quat_to_matrix
from .skeleton import FPS, JOINT_NAMES, N_JOINTS, PARENTS, children, reference_offsets

_ORDER = "ZXY"  # rotation channel order written for every joint
# (primary child, left child, right child) of the joints with three children
_BRANCHES = {0: (3, 1, 2), 9: (12, 13, 14)}
_END_SITE = {10: 0.05, 11: 0.05, 15: 0.10, 20: 0.08, 21: 0.08}  # metres past each leaf joint


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _triad(primary: np.ndarray, across: np.ndarray) -> np.ndarray:
    """Orthonormal frames (..., 3, 3) whose first column is `primary` and second is normal to both."""
    e1 = _unit(primary)
    e2 = _unit(np.cross(primary, across))
    return np.stack([e1, e2, np.cross(e1, e2)], axis=-1)


def solve_rotations(joints: np.ndarray, rest: np.ndarray) -> np.ndarray:
    """Local rotation matrices (T, 22, 3, 3) posing `rest` offsets (22, 3) like `joints` (T, 22, 3)."""
    t = len(joints)
    glob = np.zeros((t, N_JOINTS, 3, 3))
    local = np.zeros_like(glob)
    eye = np.broadcast_to(np.eye(3), (t, 3, 3))
    for j in range(N_JOINTS):  # parents come first in the SMPL order
        parent = glob[:, PARENTS[j]] if PARENTS[j] >= 0 else eye
        kids = children(j)
        if not kids:
            glob[:, j] = parent
        elif j in _BRANCHES:
            up, left, right = _BRANCHES[j]
            now = _triad(joints[:, up] - joints[:, j], joints[:, left] - joints[:, right])
            then = _triad(rest[up], rest[left] - rest[right])
            glob[:, j] = now @ then.T
        else:
            (c,) = kids
            predicted = np.einsum("tij,j->ti", parent, rest[c])
            swing = quat_to_matrix(qbetween_robust(predicted, joints[:, c] - joints[:, j]))
            glob[:, j] = swing @ parent
        local[:, j] = np.swapaxes(parent, -1, -2) @ glob[:, j]
    return local


def _check(joints) -> np.ndarray:
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (N_JOINTS, 3):
        raise ValueError(f"save_bvh wants SMPL-22 joints of shape (T, 22, 3), got {joints.shape}")
    if len(joints) == 0:
        raise ValueError("save_bvh got zero frames; there is nothing to write")
    if not np.all(np.isfinite(joints)):
        raise ValueError("save_bvh got NaN or infinite joint positions")
    return joints


def bvh_text(joints, fps: float = FPS, offsets: str | np.ndarray = "frame0") -> str:
    """BVH text of an SMPL-22 motion (T, 22, 3) in metres.

    offsets: "frame0" (bone vectors of the first frame: exact positions for rigid motions),
    "reference" (HumanML3D's T-posed uniform skeleton; positions then follow its bone lengths),
    or a (22, 3) array of rest offsets (child minus parent, metres).
    """
    joints = _check(joints)
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    if isinstance(offsets, str):
        if offsets == "frame0":
            rest = joints[0] - joints[0][np.maximum(PARENTS, 0)]
        elif offsets == "reference":
            rest = reference_offsets()
        else:
            raise ValueError(f"offsets must be 'frame0', 'reference' or a (22, 3) array, got {offsets!r}")
    else:
        rest = np.asarray(offsets, dtype=np.float64)
        if rest.shape != (N_JOINTS, 3):
            raise ValueError(f"offsets array must be (22, 3), got {rest.shape}")
    rest = rest.copy()
    rest[0] = joints[0, 0]
    short = [JOINT_NAMES[j] for j in range(1, N_JOINTS) if np.linalg.norm(rest[j]) < 1e-6]
    if short:
        raise ValueError(f"bones of zero length in the rest pose: {', '.join(short)}")

    with np.errstate(invalid="ignore", divide="ignore"):  # coinciding joints are reported below
        euler = matrix_to_euler(solve_rotations(joints, rest), _ORDER)  # (T, 22, 3) degrees
    if not np.all(np.isfinite(euler)):
        bad = int(np.argwhere(~np.isfinite(euler))[0, 0])
        raise ValueError(f"joints coincide in frame {bad}, so a bone has no direction; check the motion")
    lines = ["HIERARCHY"]
    written: list[int] = []  # frame columns follow the hierarchy's depth-first order
    _write_joint(lines, 0, rest, 0, written)
    lines += ["MOTION", f"Frames: {len(joints)}", f"Frame Time: {1.0 / fps:.8f}"]
    cols = np.concatenate([joints[:, 0], euler[:, written].reshape(len(joints), -1)], axis=1)
    lines += [" ".join(f"{v:.6f}" for v in row) for row in cols]
    return "\n".join(lines) + "\n"


def _write_joint(lines: list[str], j: int, rest: np.ndarray, depth: int, written: list[int]) -> None:
    written.append(j)
    pad = "  " * depth
    rot = " ".join(f"{a}rotation" for a in _ORDER)
    if j == 0:
        lines.append(f"ROOT {JOINT_NAMES[j]}")
        channels = f"CHANNELS 6 Xposition Yposition Zposition {rot}"
    else:
        lines.append(f"{pad}JOINT {JOINT_NAMES[j]}")
        channels = f"CHANNELS 3 {rot}"
    lines.append(f"{pad}{{")
    lines.append(f"{pad}  OFFSET {rest[j, 0]:.6f} {rest[j, 1]:.6f} {rest[j, 2]:.6f}")
    lines.append(f"{pad}  {channels}")
    kids = children(j)
    for c in kids:
        _write_joint(lines, c, rest, depth + 1, written)
    if not kids:
        tip = _unit(rest[j]) * _END_SITE[j]
        lines += [f"{pad}  End Site", f"{pad}  {{", f"{pad}    OFFSET {tip[0]:.6f} {tip[1]:.6f} {tip[2]:.6f}",
                  f"{pad}  }}"]
    lines.append(f"{pad}}}")


def save_bvh(path, joints, fps: float = FPS, offsets: str | np.ndarray = "frame0") -> Path:
    """Write SMPL-22 joints (T, 22, 3), metres, as a BVH (metres, Y up); returns the path."""
    path = Path(path)
    path.write_text(bvh_text(joints, fps, offsets), encoding="utf-8")
    return path
