"""The 263-D HumanML3D motion features: joints -> features (the dataset's procedure) and back.

Layout of one frame (22 joints):
  [0]        root angular velocity about Y (half-angle, radians per frame)
  [1:3]      root linear velocity in XZ, in the root's facing frame
  [3]        root height
  [4:67]     21 x 3 root-invariant joint positions (relative to the root in XZ, facing +Z)
  [67:193]   21 x 6 continuous 6-D local joint rotations
  [193:259]  22 x 3 joint velocities in the root's facing frame
  [259:263]  foot contacts: left ankle, left foot, right ankle, right foot
"""
from __future__ import annotations

import numpy as np

from .kinematics import facing_rotation, inverse_kinematics, uniform_skeleton
from .quaternion import qinv, qmul, qrot, quat_to_cont6d
from .skeleton import FEET, JOINT_NAMES, N_JOINTS, bone_lengths, reference_offsets

N_FEATURES = 263
FOOT_CONTACT_THRESHOLD = 0.002  # squared per-frame displacement, m^2 (HumanML3D's value)

# channel groups (slices into the 263 features)
ROOT = slice(0, 4)
RIC = slice(4, 4 + (N_JOINTS - 1) * 3)
ROT = slice(RIC.stop, RIC.stop + (N_JOINTS - 1) * 6)
VEL = slice(ROT.stop, ROT.stop + N_JOINTS * 3)
CONTACT = slice(VEL.stop, VEL.stop + 4)
assert CONTACT.stop == N_FEATURES


def _check_joints(joints) -> np.ndarray:
    joints = np.asarray(joints)
    if joints.ndim != 3 or joints.shape[1:] != (N_JOINTS, 3):
        raise ValueError(
            f"joints must have shape (T, 22, 3) in the SMPL-22 order, got {joints.shape}; "
            "map other rigs with core.motion.bvh / core.motion.rigs first"
        )
    if len(joints) < 2:
        raise ValueError(f"joints need at least 2 frames to give velocities, got {len(joints)}")
    if not np.all(np.isfinite(joints)):
        raise ValueError("joints contain NaN or infinite values")
    joints = joints.astype(np.float64)
    lengths = bone_lengths(joints)[:, 1:]
    if lengths.min() <= 1e-8:
        t, j = np.unravel_index(lengths.argmin(), lengths.shape)
        raise ValueError(
            f"bone {JOINT_NAMES[j + 1]} has zero length in frame {t}: two joints coincide; "
            "check the rig mapping"
        )
    return joints


def _check_features(shape) -> None:
    if len(shape) < 2 or shape[-1] != N_FEATURES:
        raise ValueError(f"features must have shape (..., T, 263), got {tuple(shape)}")


def joints_to_features(joints, feet_threshold: float = FOOT_CONTACT_THRESHOLD, floor_quantile: float = 0.0) -> np.ndarray:
    """HumanML3D features (T-1, 263) float32 of joint positions (T, 22, 3), metres, Y up, 20 fps.

    Follows the dataset's procedure: retarget to the uniform skeleton (scaled by leg length), put
    the lowest joint on the floor, move frame 0's root to the origin and turn it to face +Z, then
    compute the root motion, root-invariant positions, 6-D rotations, local velocities, contacts.
    `floor_quantile` > 0 puts that quantile of the per-frame lowest joint on the floor instead of
    the lowest joint of all frames: a capture whose feet sink through the floor for a few frames
    (CMU jump landings, up to 23 cm) would otherwise float for the rest of the clip.
    """
    pos = uniform_skeleton(_check_joints(joints), reference_offsets())

    lowest = pos[:, :, 1].min(axis=1)
    pos[:, :, 1] -= lowest.min() if floor_quantile <= 0 else np.quantile(lowest, floor_quantile)
    first = pos[0].copy()
    pos -= first[0] * np.array([1.0, 0.0, 1.0])
    # the feature code's across vector: right minus left (hips and shoulders)
    across0 = (first[2] - first[1]) + (first[17] - first[16])
    turn = facing_rotation(across0[None])[0]
    pos = qrot(np.broadcast_to(turn, pos.shape[:-1] + (4,)), pos)
    global_pos = pos

    contacts = foot_contacts(pos, feet_threshold)

    quats = inverse_kinematics(pos, smooth_forward=True)
    rot6d = quat_to_cont6d(quats)
    r_rot = quats[:, 0]
    root_vel = qrot(r_rot[1:], pos[1:, 0] - pos[:-1, 0])
    r_turn = qmul(r_rot[1:], qinv(r_rot[:-1]))

    ric = pos.copy()
    ric[..., 0] -= pos[:, :1, 0]
    ric[..., 2] -= pos[:, :1, 2]
    ric = qrot(np.broadcast_to(r_rot[:, None], ric.shape[:-1] + (4,)), ric)

    local_vel = qrot(
        np.broadcast_to(r_rot[:-1, None], (len(pos) - 1, N_JOINTS, 4)), global_pos[1:] - global_pos[:-1]
    )
    t = len(pos) - 1
    out = np.concatenate(
        [
            np.arcsin(np.clip(r_turn[:, 2:3], -1.0, 1.0)),
            root_vel[:, [0, 2]],
            ric[:-1, 0, 1:2],
            ric[:-1, 1:].reshape(t, -1),
            rot6d[:-1, 1:].reshape(t, -1),
            local_vel.reshape(t, -1),
            contacts,
        ],
        axis=-1,
    )
    return out.astype(np.float32)


def foot_contacts(pos, threshold: float = FOOT_CONTACT_THRESHOLD) -> np.ndarray:
    """The 4 contact flags (T-1, 4) of joint positions (T, 22, 3): a foot joint (FEET order) is in
    contact from t to t+1 when its squared displacement is below `threshold` (the dataset's rule)."""
    disp2 = ((pos[1:, list(FEET)] - pos[:-1, list(FEET)]) ** 2).sum(-1)
    return (disp2 < threshold).astype(np.float64)


def _yaw_rotate(angle, x, z, cos, sin):
    """Rotate XZ by -2*angle about Y: the inverse of the half-angle quaternion (cos a, 0, sin a, 0)."""
    c, s = cos(2 * angle), sin(2 * angle)
    return c * x - s * z, s * x + c * z


def facing_angles(features) -> np.ndarray:
    """The root's facing (half-angle) at every frame, (..., T): frame 0 faces +Z and frame t adds
    the angular velocities of frames 0..t-1, as features_to_joints integrates it."""
    f = np.asarray(features, dtype=np.float64)
    ang = np.zeros(f.shape[:-1])
    ang[..., 1:] = f[..., :-1, 0]
    return np.cumsum(ang, axis=-1)


def features_to_joints(features) -> np.ndarray:
    """Joint positions (T, 22, 3) float32 from HumanML3D features (T, 263) (or (..., T, 263)).

    The root's facing is integrated from the angular velocity and its position from the
    rotated linear velocity; the other joints come from the root-invariant positions.
    """
    f = np.asarray(features, dtype=np.float64)
    _check_features(f.shape)
    ang = facing_angles(f)

    dx = np.zeros_like(ang)
    dz = np.zeros_like(ang)
    dx[..., 1:], dz[..., 1:] = _yaw_rotate(ang[..., 1:], f[..., :-1, 1], f[..., :-1, 2], np.cos, np.sin)
    root = np.stack([np.cumsum(dx, axis=-1), f[..., 3], np.cumsum(dz, axis=-1)], axis=-1)

    ric = f[..., RIC].reshape(f.shape[:-1] + (N_JOINTS - 1, 3))
    a = ang[..., None]
    x, z = _yaw_rotate(a, ric[..., 0], ric[..., 2], np.cos, np.sin)
    rest = np.stack([x + root[..., None, 0], ric[..., 1], z + root[..., None, 2]], axis=-1)
    return np.concatenate([root[..., None, :], rest], axis=-2).astype(np.float32)


def features_to_joints_torch(features):
    """Differentiable, batched `features_to_joints`: Tensor (..., T, 263) -> (..., T, 22, 3)."""
    import torch

    if not isinstance(features, torch.Tensor):
        raise TypeError(f"features_to_joints_torch wants a torch.Tensor, got {type(features).__name__}")
    _check_features(features.shape)
    f = features
    zero = torch.zeros_like(f[..., :1, 0])
    ang = torch.cumsum(torch.cat([zero, f[..., :-1, 0]], dim=-1), dim=-1)

    dx, dz = _yaw_rotate(ang[..., 1:], f[..., :-1, 1], f[..., :-1, 2], torch.cos, torch.sin)
    root_x = torch.cumsum(torch.cat([zero, dx], dim=-1), dim=-1)
    root_z = torch.cumsum(torch.cat([zero, dz], dim=-1), dim=-1)
    root = torch.stack([root_x, f[..., 3], root_z], dim=-1)

    ric = f[..., RIC].reshape(f.shape[:-1] + (N_JOINTS - 1, 3))
    x, z = _yaw_rotate(ang[..., None], ric[..., 0], ric[..., 2], torch.cos, torch.sin)
    rest = torch.stack([x + root[..., None, 0], ric[..., 1], z + root[..., None, 2]], dim=-1)
    return torch.cat([root[..., None, :], rest], dim=-2)
