"""Quaternion helpers (numpy, float64), scalar-first (w, x, y, z), Hamilton product.

The HumanML3D representation is defined through these operations, so they follow the same
conventions the dataset used: `qbetween` is the shortest-arc rotation taking one vector onto
another, `qrot` rotates vectors, rotations compose right to left (`qmul(a, b)` applies b first).
"""
from __future__ import annotations

import numpy as np

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def qnormalize(q: np.ndarray) -> np.ndarray:
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def qinv(q: np.ndarray) -> np.ndarray:
    """Inverse of a unit quaternion (its conjugate)."""
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def qmul(q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Hamilton product q * r, broadcasting over leading axes."""
    w1, x1, y1, z1 = np.moveaxis(q, -1, 0)
    w2, x2, y2, z2 = np.moveaxis(r, -1, 0)
    return np.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        axis=-1,
    )


def qrot(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4), broadcasting."""
    qv = q[..., 1:]
    uv = np.cross(qv, v)
    uuv = np.cross(qv, uv)
    return v + 2.0 * (q[..., :1] * uv + uuv)


def qbetween(v0: np.ndarray, v1: np.ndarray) -> np.ndarray:
    """Shortest-arc rotation taking direction v0 onto v1 (any lengths, not antiparallel)."""
    axis = np.cross(v0, v1)
    w = np.sqrt((v0**2).sum(-1, keepdims=True) * (v1**2).sum(-1, keepdims=True)) + (v0 * v1).sum(
        -1, keepdims=True
    )
    return qnormalize(np.concatenate([w, axis], axis=-1))


def qbetween_robust(v0: np.ndarray, v1: np.ndarray) -> np.ndarray:
    """Like `qbetween`, but a half turn about an axis orthogonal to v0 where v0 and v1 are antiparallel."""
    axis = np.cross(v0, v1)
    n0n1 = np.sqrt((v0**2).sum(-1, keepdims=True) * (v1**2).sum(-1, keepdims=True))
    w = n0n1 + (v0 * v1).sum(-1, keepdims=True)
    q = np.concatenate([w, axis], axis=-1)
    bad = np.linalg.norm(q, axis=-1) < 1e-9 * np.maximum(n0n1[..., 0], 1e-30)
    if np.any(bad):
        a = v0[bad]
        helper = np.where(np.abs(a[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        ortho = np.cross(a, helper)
        q[bad] = np.concatenate([np.zeros((len(a), 1)), ortho], axis=-1)
    return qnormalize(q)


def slerp(q0: np.ndarray, q1: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Spherical interpolation between unit quaternions along the shorter arc; w (...,) in [0, 1]."""
    d = (q0 * q1).sum(-1, keepdims=True)
    q1 = np.where(d < 0, -q1, q1)
    theta = np.arccos(np.clip(np.abs(d), 0.0, 1.0))
    w = np.asarray(w, dtype=np.float64)[..., None]
    sin_t = np.sin(theta)
    near = sin_t < 1e-9  # (almost) the same rotation: linear weights are exact enough
    safe = np.where(near, 1.0, sin_t)
    a = np.where(near, 1 - w, np.sin((1 - w) * theta) / safe)
    b = np.where(near, w, np.sin(w * theta) / safe)
    return qnormalize(a * q0 + b * q1)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4)."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ],
        axis=-1,
    ).reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """Unit quaternions (w >= 0) of rotation matrices (..., 3, 3), stable for every angle."""
    m = np.asarray(m, dtype=np.float64)
    flat = m.reshape(-1, 3, 3)
    out = np.empty((len(flat), 4))
    tr = flat[:, 0, 0] + flat[:, 1, 1] + flat[:, 2, 2]
    diag = np.stack([flat[:, 0, 0], flat[:, 1, 1], flat[:, 2, 2]], axis=-1)
    # pick the largest of w, x, y, z to divide by, so no case loses precision
    case = np.argmax(np.concatenate([tr[:, None], diag], axis=-1), axis=-1)
    for c in range(4):
        sel = case == c
        if not np.any(sel):
            continue
        r = flat[sel]
        if c == 0:
            s = np.sqrt(1.0 + tr[sel]) * 2
            q = [0.25 * s, (r[:, 2, 1] - r[:, 1, 2]) / s, (r[:, 0, 2] - r[:, 2, 0]) / s,
                 (r[:, 1, 0] - r[:, 0, 1]) / s]
        else:
            i = c - 1
            j, k = (i + 1) % 3, (i + 2) % 3
            s = np.sqrt(1.0 + r[:, i, i] - r[:, j, j] - r[:, k, k]) * 2
            q = [None] * 4
            q[0] = (r[:, k, j] - r[:, j, k]) / s
            q[1 + i] = 0.25 * s
            q[1 + j] = (r[:, j, i] + r[:, i, j]) / s
            q[1 + k] = (r[:, k, i] + r[:, i, k]) / s
        out[sel] = np.stack(q, axis=-1)
    out *= np.where(out[:, :1] < 0, -1.0, 1.0)
    return qnormalize(out).reshape(m.shape[:-2] + (4,))


def quat_to_cont6d(q: np.ndarray) -> np.ndarray:
    """Continuous 6-D rotation (Zhou et al. 2019): the first two matrix columns, concatenated."""
    m = quat_to_matrix(q)
    return np.concatenate([m[..., 0], m[..., 1]], axis=-1)


def matrix_to_euler(m: np.ndarray, order: str) -> np.ndarray:
    """Degrees (..., 3), angle k about axis order[k], with m = R_order[0] @ R_order[1] @ R_order[2].

    Only Tait-Bryan orders (three different axes), which is what BVH files use.
    """
    order = order.upper()
    axes = ["XYZ".index(c) for c in order]
    if sorted(axes) != [0, 1, 2]:
        raise ValueError(f"Euler order {order!r} must name X, Y and Z once each")
    i, j, k = axes
    # sign of the permutation decides the sign pattern of the closed-form solution
    sign = 1.0 if (j - i) % 3 == 1 else -1.0
    sin_b = np.clip(sign * m[..., i, k], -1.0, 1.0)
    b = np.arcsin(sin_b)
    a = np.arctan2(-sign * m[..., j, k], m[..., k, k])
    c = np.arctan2(-sign * m[..., i, j], m[..., i, i])
    # gimbal lock: the first and last axes coincide; put the whole turn on the first
    locked = np.abs(sin_b) > 1 - 1e-9
    if np.any(locked):
        c = np.where(locked, 0.0, c)
        a = np.where(locked, np.arctan2(sign * m[..., k, j], m[..., j, j]), a)
    return np.degrees(np.stack([a, b, c], axis=-1))


def axis_angle_matrix(axis: str, degrees: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) about a principal axis "X", "Y" or "Z"."""
    t = np.radians(np.asarray(degrees, dtype=np.float64))
    c, s = np.cos(t), np.sin(t)
    o, z = np.ones_like(t), np.zeros_like(t)
    if axis == "X":
        rows = [o, z, z, z, c, -s, z, s, c]
    elif axis == "Y":
        rows = [c, z, s, z, o, z, -s, z, c]
    elif axis == "Z":
        rows = [c, -s, z, s, c, z, z, z, o]
    else:
        raise ValueError(f"axis must be X, Y or Z, got {axis!r}")
    return np.stack(rows, axis=-1).reshape(t.shape + (3, 3))


def euler_to_matrix(degrees: np.ndarray, order: str) -> np.ndarray:
    """Inverse of `matrix_to_euler`: R = R_order[0](a0) @ R_order[1](a1) @ R_order[2](a2)."""
    degrees = np.asarray(degrees, dtype=np.float64)
    m = axis_angle_matrix(order[0], degrees[..., 0])
    for n in (1, 2):
        m = m @ axis_angle_matrix(order[n], degrees[..., n])
    return m
