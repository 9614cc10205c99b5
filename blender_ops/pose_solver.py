"""Joint positions -> per-bone local rotations + root location for any bone hierarchy (numpy only).

Every bone mapped to a joint gets a world-space rotation E_b (reference -> pose) that turns its
reference "aim" (the head of the next mapped bone down the joint's chain) onto the posed direction:
- a joint with several children (pelvis, and whichever spine bone holds the collars: spine3, or
  spine2 on rigs without a third spine bone) takes a triad: the aim exactly, its twist from the
  left-right pair (hips, collars);
- any other joint takes the shortest swing from its parent's rotated reference aim, so its twist is
  the parent's and nothing flips from frame to frame;
- unmapped bones and leaves keep their reference pose relative to their parent (E_b = E_parent);
  the unmapped ones between mapped bones ("held") are keyed with it, so a pose left over from
  another Action cannot bend the chain.
The reference is the rest pose, or a posed frame of the rig (a BVH import's T-pose in frame 1 when
its rest is the zero-rotation bind pose). Differences between source and target (T vs A pose,
rolls) vanish because the aims are read off the target's own reference heads. Blender's pose-bone
rotation is then Q_b = R_b^T R_p P_p^T E_p^T E_b P_b with R the rest and P the reference rotations
(armature space); with the rest as reference, Q_b = R_b^T E_p^T E_b R_b.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .skeleton import JOINT_INDEX, TWIST_PAIRS, primary_child

_EPS = 1e-9


@dataclass
class RigRest:
    """A rest pose in armature space, bones ordered parents first, and the reference pose to solve from."""

    names: list[str]
    parents: list[int]  # index into names, -1 for a root
    rest_rot: np.ndarray  # (B, 3, 3) bone matrix_local rotation (columns = bone X, Y, Z axes)
    rest_head: np.ndarray  # (B, 3)
    connected: list[bool] = field(default_factory=list)
    ref_rot: np.ndarray | None = None  # (B, 3, 3) posed rotations of the reference (None: the rest)

    def __post_init__(self):
        if not self.connected:
            self.connected = [False] * len(self.names)
        if self.ref_rot is None:
            self.ref_rot = np.asarray(self.rest_rot, dtype=np.float64)
        for b, p in enumerate(self.parents):
            if p >= b:
                raise ValueError(f"bone {self.names[b]!r} comes before its parent; order bones parents first")

    def is_descendant(self, b: int, ancestor: int) -> bool:
        while b >= 0:
            if b == ancestor:
                return True
            b = self.parents[b]
        return False

    def ref_heads(self, rot: np.ndarray | None = None) -> np.ndarray:
        """(B, 3) bone heads posed by `rot` (default the reference rotations), rest offsets, no locations."""
        P = self.ref_rot if rot is None else rot
        R, h = self.rest_rot, self.rest_head
        out = np.empty_like(h, dtype=np.float64)
        for b, p in enumerate(self.parents):
            out[b] = h[b] if p < 0 else out[p] + P[p] @ (R[p].T @ (h[b] - h[p]))
        return out


@dataclass
class PoseSolution:
    quats: np.ndarray  # (T, B, 4) local rotations w, x, y, z (identity for untouched bones)
    root_bone: int | None  # bone keyed with a location (the pelvis, or its nearest free ancestor), or None
    root_location: np.ndarray | None  # (T, 3) pose-bone location of root_bone
    heads: np.ndarray  # (T, B, 3) posed heads in armature space (the FK of the solution)
    keyed: list[int]  # bones that get rotation keys for a joint (the mapped ones)
    held: list[int] = field(default_factory=list)  # unmapped bones keyed with their reference pose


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


def _axis_matrix(axis: int, angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    m = np.zeros(np.shape(angle) + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    m[..., axis, axis] = 1.0
    m[..., i, i], m[..., i, j], m[..., j, i], m[..., j, j] = c, -s, s, c
    return m


def euler_to_matrix(eul: np.ndarray, mode: str) -> np.ndarray:
    """(..., 3) radians about X, Y, Z in Blender's `mode` ("XYZ": X applied first) -> (..., 3, 3)."""
    eul = np.asarray(eul, dtype=np.float64)
    axes = ["XYZ".index(c) for c in mode]
    m = _axis_matrix(axes[0], eul[..., axes[0]])
    for a in axes[1:]:
        m = _axis_matrix(a, eul[..., a]) @ m
    return m


def _euler_pair(m: np.ndarray, mode: str) -> tuple[np.ndarray, np.ndarray]:
    """Both Euler solutions (..., 3) of rotation matrices for Blender's `mode`."""
    i, j, k = ["XYZ".index(c) for c in mode]  # m = R_k(c) R_j(b) R_i(a)
    sign = 1.0 if (j - i) % 3 == 1 else -1.0
    b = np.arcsin(np.clip(-sign * m[..., k, i], -1.0, 1.0))
    a = np.arctan2(sign * m[..., k, j], m[..., k, k])
    c = np.arctan2(sign * m[..., j, i], m[..., i, i])
    locked = np.abs(np.cos(b)) < 1e-7
    if np.any(locked):  # gimbal lock: the whole turn on the first axis
        c = np.where(locked, 0.0, c)
        a = np.where(locked, np.arctan2(-sign * m[..., j, k], m[..., j, j]), a)
    one = np.zeros(m.shape[:-2] + (3,))
    one[..., i], one[..., j], one[..., k] = a, b, c
    two = np.zeros_like(one)
    two[..., i], two[..., j], two[..., k] = a + np.pi, np.pi - b, c + np.pi
    return one, two


def _near(e: np.ndarray, ref: np.ndarray) -> np.ndarray:
    return e + 2.0 * np.pi * np.round((ref - e) / (2.0 * np.pi))


def quat_to_euler(q: np.ndarray, mode: str) -> np.ndarray:
    """(T, ..., 4) quaternions -> (T, ..., 3) Euler angles in Blender's `mode`, each frame the
    equivalent closest to the frame before (as mathutils' to_euler(mode, compat) picks)."""
    one, two = _euler_pair(quat_to_matrix(q), mode)
    out = np.empty_like(one)
    out[0] = np.where((np.abs(one[0]).sum(-1) <= np.abs(_near(two[0], 0.0)).sum(-1))[..., None], one[0],
                      _near(two[0], 0.0))
    for t in range(1, len(out)):
        a, b = _near(one[t], out[t - 1]), _near(two[t], out[t - 1])
        pick_a = np.abs(a - out[t - 1]).sum(-1) <= np.abs(b - out[t - 1]).sum(-1)
        out[t] = np.where(pick_a[..., None], a, b)
    return out


def quat_to_axis_angle(q: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions -> (..., 4) Blender axis-angle (angle, x, y, z)."""
    q = _unit(np.asarray(q, dtype=np.float64))
    w = np.clip(q[..., 0], -1.0, 1.0)
    angle = 2.0 * np.arccos(w)
    s = np.sqrt(np.maximum(1.0 - w * w, 0.0))
    axis = np.where(s[..., None] > 1e-8, q[..., 1:] / np.maximum(s, 1e-8)[..., None], [0.0, 1.0, 0.0])
    return np.concatenate([angle[..., None], axis], axis=-1)


def make_continuous(q: np.ndarray) -> np.ndarray:
    """Flip quaternion signs (T, ..., 4) so consecutive frames lie in the same hemisphere."""
    q = q.copy()
    for t in range(1, q.shape[0]):
        flip = np.sum(q[t] * q[t - 1], axis=-1) < 0
        q[t][flip] *= -1
    return q


_SPINE_UP = [JOINT_INDEX[n] for n in ("spine1", "spine2", "spine3")]
_COLLARS = TWIST_PAIRS[JOINT_INDEX["spine3"]]


def _pair_below(rest: RigRest, bone_of: dict[int, int], b: int, pairs) -> tuple | None:
    for left, right in pairs:
        lj, rj = JOINT_INDEX[left], JOINT_INDEX[right]
        lb, rb = bone_of.get(lj), bone_of.get(rj)
        if lb is not None and rb is not None and rest.is_descendant(lb, b) and rest.is_descendant(rb, b):
            return lb, lj, rb, rj
    return None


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
    if j in TWIST_PAIRS and j not in _SPINE_UP:
        twist = _pair_below(rest, bone_of, b, TWIST_PAIRS[j])
    elif j in _SPINE_UP:
        # the collars turn the spine bone that holds them: spine3, or the top mapped spine bone
        pair = _pair_below(rest, bone_of, b, _COLLARS)
        deeper = [bone_of[k] for k in _SPINE_UP[_SPINE_UP.index(j) + 1:] if k in bone_of]
        if pair is not None and not any(rest.is_descendant(pair[0], d) and rest.is_descendant(d, b) for d in deeper):
            twist = pair
    if aim is None and twist is not None:
        # a pelvis bone that holds only the legs (the spine hangs off its parent): still aim it at
        # the spine so the hips turn with the body
        c = primary_child(j)
        while c is not None and bone_of.get(c) is None:
            c = primary_child(c)
        if c is not None:
            aim = (bone_of[c], c)
    return aim, twist


def _root_mover(rest: RigRest, bone_of: dict[int, int]) -> int | None:
    """The bone that carries the root motion: the pelvis bone, or its nearest ancestor that is not
    connected (a connected bone ignores its location; BVH imports connect Hip to BoneRoot)."""
    b = bone_of.get(JOINT_INDEX["pelvis"])
    while b is not None and rest.connected[b]:
        b = rest.parents[b] if rest.parents[b] >= 0 else None
    return b


def solve_pose(rest: RigRest, bone_of: dict[int, int], joints: np.ndarray) -> PoseSolution:
    """Rotations for the bones in `bone_of` ({joint index: bone index}) reproducing joints (T, 22, 3).

    `joints` must already be in the armature's space and scale.
    """
    joints = np.asarray(joints, dtype=np.float64)
    T, B = joints.shape[0], len(rest.names)
    joint_of = {b: j for j, b in bone_of.items()}
    H = rest.ref_heads()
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
        t_rest = H[ab] - H[b]
        t_pose = joints[:, aj] - joints[:, j]
        if twist is not None:
            lb, lj, rb, rj = twist
            s_rest = H[lb] - H[rb]
            s_pose = joints[:, lj] - joints[:, rj]
            if np.linalg.norm(np.cross(_unit(t_rest), _unit(s_rest))) > 1e-3:
                E[:, b] = triad(t_pose, s_pose) @ triad(t_rest, s_rest).T
                continue
        E[:, b] = swing(Ep @ t_rest, t_pose) @ Ep

    # Local rotations as Blender stores them: Q_b = R_b^T R_p P_p^T E_p^T E_b P_b.
    R, P = rest.rest_rot, rest.ref_rot
    local = np.empty((T, B, 3, 3))
    for b in range(B):
        p = rest.parents[b]
        if p >= 0:
            local[:, b] = R[b].T @ R[p] @ P[p].T @ np.swapaxes(E[:, p], -1, -2) @ E[:, b] @ P[b]
        else:
            local[:, b] = R[b].T @ E[:, b] @ P[b]
    quats = make_continuous(matrix_to_quat(local))

    # FK of heads (the check the tests compare against Blender's own), then the root location
    # that puts the pelvis on its joint.
    heads = np.empty((T, B, 3))
    for b in range(B):
        p = rest.parents[b]
        if p < 0:
            heads[:, b] = rest.rest_head[b]
        else:
            M = E[:, p] @ P[p]  # the parent's posed rotation
            heads[:, b] = heads[:, p] + np.einsum("tij,j->ti", M, R[p].T @ (rest.rest_head[b] - rest.rest_head[p]))
    root_bone = _root_mover(rest, bone_of)
    root_loc = None
    if root_bone is not None:
        delta = joints[:, JOINT_INDEX["pelvis"]] - heads[:, bone_of[JOINT_INDEX["pelvis"]]]
        p = rest.parents[root_bone]
        # pose head = parent head + M_p R_p^T ((h_b - h_p) + R_b loc)  ->  loc = R_b^T R_p M_p^T delta
        to_parent = np.swapaxes(E[:, p] @ P[p], -1, -2) if p >= 0 else eye
        Rp = R[p] if p >= 0 else np.eye(3)
        root_loc = np.einsum("ij,jk,tkl,tl->ti", R[root_bone].T, Rp, to_parent, delta)
        moved = [b for b in range(B) if rest.is_descendant(b, root_bone)]
        heads[:, moved] += delta[:, None]
    mapped = set(joint_of)
    held = sorted(b for b in range(B) if b not in mapped and (
        b == root_bone or any(rest.is_descendant(m, b) for m in mapped)))
    return PoseSolution(quats, root_bone, root_loc, heads, sorted(joint_of), held)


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
