"""Joint positions -> per-bone local rotations + root location for any bone hierarchy (numpy only).

Every bone mapped to a joint gets a world-space rotation E_b (rest -> pose) that turns its rest
"aim" (the head of the next mapped bone down the joint's chain) onto the posed direction:
- a joint with several children (pelvis, spine3) takes a triad: the aim exactly, its twist from
  the left-right pair (hips, collars);
- any other joint takes the shortest swing from its parent's rotated rest aim, so its twist is the
  parent's and nothing flips from frame to frame;
- unmapped bones and leaves keep their rest pose relative to their parent (E_b = E_parent).
Rest-pose differences between source and target (T vs A pose, rolls) vanish because the aims are
read off the target's own rest heads. Blender's pose-bone rotation is then
Q_b = R_b^T E_parent^T E_b R_b with R_b the bone's rest matrix (armature space).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .skeleton import JOINT_INDEX, TWIST_PAIRS, primary_child

_EPS = 1e-9


@dataclass
class RigRest:
    """A rest pose in armature space: bones ordered parents first."""

    names: list[str]
    parents: list[int]  # index into names, -1 for a root
    rest_rot: np.ndarray  # (B, 3, 3) bone matrix_local rotation (columns = bone X, Y, Z axes)
    rest_head: np.ndarray  # (B, 3)
    connected: list[bool] = field(default_factory=list)

    def __post_init__(self):
        if not self.connected:
            self.connected = [False] * len(self.names)
        for b, p in enumerate(self.parents):
            if p >= b:
                raise ValueError(f"bone {self.names[b]!r} comes before its parent; order bones parents first")

    def is_descendant(self, b: int, ancestor: int) -> bool:
        while b >= 0:
            if b == ancestor:
                return True
            b = self.parents[b]
        return False


@dataclass
class PoseSolution:
    quats: np.ndarray  # (T, B, 4) local rotations w, x, y, z (identity for untouched bones)
    root_bone: int | None  # bone keyed with a location (the one mapped to the pelvis), or None
    root_location: np.ndarray | None  # (T, 3) pose-bone location of root_bone
    heads: np.ndarray  # (T, B, 3) posed heads in armature space (the FK of the solution)
    keyed: list[int]  # bones that get rotation keys (the mapped ones)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), _EPS)


def swing(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(T, 3, 3) shortest rotations taking directions a (T, 3) onto b (T, 3)."""
    a, b = _unit(a), _unit(b)
    v = np.cross(a, b)
    c = np.sum(a * b, axis=-1)
    vx = np.zeros(a.shape[:-1] + (3, 3))
    vx[..., 0, 1], vx[..., 0, 2] = -v[..., 2], v[..., 1]
    vx[..., 1, 0], vx[..., 1, 2] = v[..., 2], -v[..., 0]
    vx[..., 2, 0], vx[..., 2, 1] = -v[..., 1], v[..., 0]
    eye = np.broadcast_to(np.eye(3), vx.shape)
    k = 1.0 / np.maximum(1.0 + c, _EPS)
    out = eye + vx + (vx @ vx) * k[..., None, None]
    opposite = c < -1.0 + 1e-6
    if opposite.any():  # half turn about any axis perpendicular to a
        ax = np.cross(a[opposite], np.array([1.0, 0.0, 0.0]))
        weak = np.linalg.norm(ax, axis=-1) < 1e-3
        ax[weak] = np.cross(a[opposite][weak], np.array([0.0, 1.0, 0.0]))
        ax = _unit(ax)
        out[opposite] = 2.0 * ax[:, :, None] * ax[:, None, :] - np.eye(3)
    return out


def triad(primary: np.ndarray, secondary: np.ndarray) -> np.ndarray:
    """(..., 3, 3) orthonormal frames: column 0 along primary, column 2 = primary x secondary."""
    x = _unit(primary)
    z = _unit(np.cross(primary, secondary))
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=-1)


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 4) unit quaternions w, x, y, z with w >= 0."""
    m = np.asarray(m, dtype=np.float64)
    tr = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    # Four candidate forms; each row picks the one with the largest, best-conditioned root.
    cands = np.stack(
        [
            np.stack([1 + tr, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1),
            np.stack([m[..., 2, 1] - m[..., 1, 2], 1 + 2 * m[..., 0, 0] - tr, m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0]], -1),
            np.stack([m[..., 0, 2] - m[..., 2, 0], m[..., 0, 1] + m[..., 1, 0], 1 + 2 * m[..., 1, 1] - tr, m[..., 1, 2] + m[..., 2, 1]], -1),
            np.stack([m[..., 1, 0] - m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1], 1 + 2 * m[..., 2, 2] - tr], -1),
        ],
        axis=-2,
    )
    diag = np.stack([1 + tr, 1 + 2 * m[..., 0, 0] - tr, 1 + 2 * m[..., 1, 1] - tr, 1 + 2 * m[..., 2, 2] - tr], -1)
    best = np.argmax(diag, axis=-1)
    q = np.take_along_axis(cands, best[..., None, None], axis=-2)[..., 0, :]
    q = _unit(q)
    return np.where(q[..., :1] < 0, -q, q)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    q = _unit(np.asarray(q, dtype=np.float64))
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def make_continuous(q: np.ndarray) -> np.ndarray:
    """Flip quaternion signs (T, ..., 4) so consecutive frames lie in the same hemisphere."""
    q = q.copy()
    for t in range(1, q.shape[0]):
        flip = np.sum(q[t] * q[t - 1], axis=-1) < 0
        q[t][flip] *= -1
    return q


def _aim_and_twist(rest: RigRest, bone_of: dict[int, int], b: int, j: int):
    """The (bone, joint) the bone of joint j points at, and the left/right twist pair, or None."""
    aim = None
    c = primary_child(j)
    while c is not None:
        cb = bone_of.get(c)
        if cb is not None and rest.is_descendant(cb, b):
            if np.linalg.norm(rest.rest_head[cb] - rest.rest_head[b]) > 1e-6:
                aim = (cb, c)
                break
        c = primary_child(c)
    twist = None
    for left, right in TWIST_PAIRS.get(j, []):
        lj, rj = JOINT_INDEX[left], JOINT_INDEX[right]
        lb, rb = bone_of.get(lj), bone_of.get(rj)
        if lb is not None and rb is not None and rest.is_descendant(lb, b) and rest.is_descendant(rb, b):
            twist = (lb, lj, rb, rj)
            break
    return aim, twist


def solve_pose(rest: RigRest, bone_of: dict[int, int], joints: np.ndarray) -> PoseSolution:
    """Rotations for the bones in `bone_of` ({joint index: bone index}) reproducing joints (T, 22, 3).

    `joints` must already be in the armature's space and scale.
    """
    joints = np.asarray(joints, dtype=np.float64)
    T, B = joints.shape[0], len(rest.names)
    joint_of = {b: j for j, b in bone_of.items()}
    eye = np.broadcast_to(np.eye(3), (T, 3, 3))
    E = np.empty((T, B, 3, 3))
    for b in range(B):
        p = rest.parents[b]
        Ep = E[:, p] if p >= 0 else eye
        j = joint_of.get(b)
        E[:, b] = Ep
        if j is None:
            continue
        aim, twist = _aim_and_twist(rest, bone_of, b, j)
        if aim is None:
            continue
        ab, aj = aim
        t_rest = rest.rest_head[ab] - rest.rest_head[b]
        t_pose = joints[:, aj] - joints[:, j]
        if twist is not None:
            lb, lj, rb, rj = twist
            s_rest = rest.rest_head[lb] - rest.rest_head[rb]
            s_pose = joints[:, lj] - joints[:, rj]
            if np.linalg.norm(np.cross(_unit(t_rest), _unit(s_rest))) > 1e-3:
                E[:, b] = triad(t_pose, s_pose) @ triad(t_rest, s_rest).T
                continue
        E[:, b] = swing(Ep @ t_rest, t_pose) @ Ep

    # Local rotations relative to the rest pose, as Blender stores them.
    R = rest.rest_rot
    local = np.empty((T, B, 3, 3))
    for b in range(B):
        p = rest.parents[b]
        Ep = E[:, p] if p >= 0 else eye
        local[:, b] = R[b].T @ np.swapaxes(Ep, -1, -2) @ E[:, b] @ R[b]
    quats = make_continuous(matrix_to_quat(local))

    # Root location, then FK of heads (the check the tests compare against Blender's own).
    root_bone = bone_of.get(JOINT_INDEX["pelvis"])
    if root_bone is not None and rest.connected[root_bone]:
        root_bone = None
    heads = np.empty((T, B, 3))
    root_loc = None
    for b in range(B):
        p = rest.parents[b]
        if p < 0:
            base = np.broadcast_to(rest.rest_head[b], (T, 3))
            Ep = eye
        else:
            Ep = E[:, p]
            base = heads[:, p] + np.einsum("tij,j->ti", Ep, rest.rest_head[b] - rest.rest_head[p])
        if b == root_bone:
            target = joints[:, JOINT_INDEX["pelvis"]]
            # pose head = base + Ep R_b loc  ->  loc = R_b^T Ep^T (target - base)
            root_loc = np.einsum("ij,tkj,tk->ti", R[b].T, Ep, target - base)
            heads[:, b] = target
        else:
            heads[:, b] = base
    return PoseSolution(quats, root_bone, root_loc, heads, sorted(joint_of))


def slerp_resample(quats: np.ndarray, src_fps: float, dst_fps: float) -> np.ndarray:
    """Resample (T, ..., 4) continuous quaternions from src_fps to dst_fps (same duration)."""
    T = quats.shape[0]
    n = int(round((T - 1) * dst_fps / src_fps)) + 1
    if T == 1 or n == T and abs(src_fps - dst_fps) < 1e-9:
        return quats.copy() if n == T else np.repeat(quats[:1], n, axis=0)
    s = np.arange(n) * (src_fps / dst_fps)
    i0 = np.clip(np.floor(s).astype(int), 0, T - 2)
    u = np.clip(s - i0, 0.0, 1.0).reshape((n,) + (1,) * (quats.ndim - 1))
    a, b = quats[i0], quats[i0 + 1]
    dot = np.clip(np.sum(a * b, axis=-1, keepdims=True), -1.0, 1.0)
    b = np.where(dot < 0, -b, b)
    dot = np.abs(dot)
    theta = np.arccos(dot)
    sin = np.sin(theta)
    small = sin < 1e-6
    wa = np.where(small, 1.0 - u, np.sin((1.0 - u) * theta) / np.where(small, 1.0, sin))
    wb = np.where(small, u, np.sin(u * theta) / np.where(small, 1.0, sin))
    return _unit(wa * a + wb * b)


def linear_resample(values: np.ndarray, src_fps: float, dst_fps: float) -> np.ndarray:
    """Resample (T, ...) values linearly from src_fps to dst_fps (same duration)."""
    T = values.shape[0]
    n = int(round((T - 1) * dst_fps / src_fps)) + 1
    if T == 1:
        return np.repeat(values[:1], n, axis=0)
    s = np.arange(n) * (src_fps / dst_fps)
    i0 = np.clip(np.floor(s).astype(int), 0, T - 2)
    u = np.clip(s - i0, 0.0, 1.0).reshape((n,) + (1,) * (values.ndim - 1))
    return (1.0 - u) * values[i0] + u * values[i0 + 1]
