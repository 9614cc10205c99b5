"""The numpy maths under the retargeting: rotations, quaternions, resampling, and the solver's own FK."""
from __future__ import annotations

import numpy as np
import pytest

from blender_ops.pose_solver import (RigRest, euler_to_matrix, linear_resample, make_continuous, matrix_to_quat,
                                     quat_to_axis_angle, quat_to_euler, quat_to_matrix, slerp_resample, solve_pose,
                                     swing, triad)
from blender_ops.skeleton import JOINT_INDEX

rng = np.random.default_rng(0)


def _random_rotations(n):
    q = rng.normal(size=(n, 4))
    return quat_to_matrix(q / np.linalg.norm(q, axis=-1, keepdims=True))


def test_swing_takes_a_onto_b_including_opposite_directions():
    a = rng.normal(size=(50, 3))
    b = rng.normal(size=(50, 3))
    b[0], b[1] = -a[0], -a[1] * 3  # exactly opposite
    a[1] = [1e-3, 0, 0]
    b[1] = [-1, 0, 0]
    R = swing(a, b)
    unit = lambda v: v / np.linalg.norm(v, axis=-1, keepdims=True)  # noqa: E731
    np.testing.assert_allclose(np.einsum("nij,nj->ni", R, unit(a)), unit(b), atol=1e-9)
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-9)


def test_triad_is_a_rotation_with_its_first_axis_on_the_primary():
    p, s = rng.normal(size=(20, 3)), rng.normal(size=(20, 3))
    F = triad(p, s)
    np.testing.assert_allclose(np.linalg.det(F), 1.0, atol=1e-9)
    np.testing.assert_allclose(F[..., 0], p / np.linalg.norm(p, axis=-1, keepdims=True), atol=1e-12)


def test_quaternion_round_trip_and_continuity():
    R = _random_rotations(200)
    q = matrix_to_quat(R)
    assert (q[:, 0] >= 0).all()
    np.testing.assert_allclose(quat_to_matrix(q), R, atol=1e-9)
    flipped = q.copy()
    flipped[1::2] *= -1
    cont = make_continuous(flipped[:, None])[:, 0]
    assert (np.sum(cont[1:] * cont[:-1], axis=-1) >= 0).all()  # consecutive frames in one hemisphere
    np.testing.assert_allclose(np.abs(np.sum(cont * q, axis=-1)), 1.0, atol=1e-9)  # same rotations


def test_resampling_keeps_endpoints_and_midpoints():
    q = matrix_to_quat(_random_rotations(2))
    q = make_continuous(q)
    out = slerp_resample(q[:, None], 20, 40)[:, 0]
    assert len(out) == 3
    np.testing.assert_allclose(out[0], q[0], atol=1e-12)
    np.testing.assert_allclose(out[2], q[1], atol=1e-12)
    half = np.arccos(np.clip(np.sum(out[1] * q[0]), -1, 1))
    np.testing.assert_allclose(half, np.arccos(np.clip(np.sum(out[1] * q[1]), -1, 1)), atol=1e-9)
    v = np.arange(5.0)[:, None]
    np.testing.assert_allclose(linear_resample(v, 20, 30)[:, 0], np.linspace(0, 4, 7))
    assert linear_resample(v[:1], 20, 30).shape == (1, 1)


def _spine_chain(T):
    """(T, 22, 3) random pelvis paths with spine1 0.1 and spine2 0.2 above in random directions."""
    joints = np.zeros((T, 22, 3))
    joints[:, 0] = rng.normal(size=(T, 3))
    d1, d2 = rng.normal(size=(T, 3)), rng.normal(size=(T, 3))
    joints[:, JOINT_INDEX["spine1"]] = joints[:, 0] + 0.1 * d1 / np.linalg.norm(d1, axis=-1, keepdims=True)
    joints[:, JOINT_INDEX["spine2"]] = joints[:, JOINT_INDEX["spine1"]] + 0.2 * d2 / np.linalg.norm(d2, axis=-1,
                                                                                                   keepdims=True)
    return joints


def test_solver_fk_on_a_chain_with_rolls_and_an_unmapped_bone():
    """pelvis -> spine1 -> (unmapped 'extra') -> spine2 bones, random rest rolls, random poses."""
    heads = np.array([[0, 0, 1.0], [0, 0, 1.1], [0, 0, 1.2], [0, 0, 1.3]])
    rest = RigRest(["pelvis", "spine1", "extra", "spine2"], [-1, 0, 1, 2], _random_rotations(4), heads)
    bone_of = {JOINT_INDEX["pelvis"]: 0, JOINT_INDEX["spine1"]: 1, JOINT_INDEX["spine2"]: 3}
    T = 6
    joints = _spine_chain(T)
    sol = solve_pose(rest, bone_of, joints)
    assert sol.keyed == [0, 1, 3] and sol.root_bone == 0
    for j, b in bone_of.items():
        np.testing.assert_allclose(sol.heads[:, b], joints[:, j], atol=1e-9)
    np.testing.assert_allclose(sol.quats[:, 2], np.broadcast_to([1, 0, 0, 0], (T, 4)), atol=1e-9)  # left alone
    with pytest.raises(ValueError, match="before its parent"):
        RigRest(["a", "b"], [1, -1], _random_rotations(2), heads[:2])


def _fk_blender(rest: RigRest, quats, root_bone, root_loc):
    """Blender's pose evaluation in numpy: pose_b = pose_p (R_p^-1 R_b) T(loc) Q_b, heads out."""
    T, B = quats.shape[:2]
    M = np.empty((T, B, 3, 3))
    heads = np.empty((T, B, 3))
    for b, p in enumerate(rest.parents):
        loc = root_loc if b == root_bone else np.zeros((T, 3))
        Q = quat_to_matrix(quats[:, b])
        if p < 0:
            M[:, b] = rest.rest_rot[b] @ Q
            heads[:, b] = rest.rest_head[b] + np.einsum("ij,tj->ti", rest.rest_rot[b], loc)
        else:
            rel = rest.rest_rot[p].T @ rest.rest_rot[b]
            off = rest.rest_rot[p].T @ (rest.rest_head[b] - rest.rest_head[p]) + np.einsum("ij,tj->ti", rel, loc)
            M[:, b] = M[:, p] @ rel @ Q
            heads[:, b] = heads[:, p] + np.einsum("tij,tj->ti", M[:, p], off)
    return heads


def test_reference_pose_connected_root_and_held_bones():
    """A bind-pose rest (the chain laid out along X), a T-pose reference, an unmapped connected
    root above the pelvis and an unmapped bone inside the chain: Blender's FK of the solution
    reaches every mapped joint, the root motion goes on the free root, the held bones are keyed."""
    names = ["root", "pelvis", "spine1", "extra", "spine2"]
    rest_heads = np.array([[0, 0, 0], [1.0, 0, 0], [1.1, 0, 0], [1.2, 0, 0], [1.3, 0, 0]])
    rest = RigRest(names, [-1, 0, 1, 2, 3], _random_rotations(5), rest_heads, [False, True, False, False, False])
    # reference: the same bones standing up (rotate the whole chain 90 deg about Y)
    up = np.array([[0, 0, -1.0], [0, 1, 0], [1, 0, 0]])
    rest.ref_rot = np.einsum("ij,bjk->bik", up, rest.rest_rot)
    ref = rest.ref_heads()
    np.testing.assert_allclose(ref[4], up @ rest_heads[4], atol=1e-12)
    bone_of = {JOINT_INDEX["pelvis"]: 1, JOINT_INDEX["spine1"]: 2, JOINT_INDEX["spine2"]: 4}
    T = 5
    joints = _spine_chain(T)
    sol = solve_pose(rest, bone_of, joints)
    assert sol.root_bone == 0 and sol.held == [0, 3] and sol.keyed == [1, 2, 4]
    heads = _fk_blender(rest, sol.quats, sol.root_bone, sol.root_location)
    np.testing.assert_allclose(heads, sol.heads, atol=1e-9)
    for j, b in bone_of.items():
        np.testing.assert_allclose(heads[:, b], joints[:, j], atol=1e-9)
    # the held in-chain bone keeps its reference pose relative to its parent, every frame
    hold = rest.rest_rot[3].T @ rest.rest_rot[2] @ rest.ref_rot[2].T @ rest.ref_rot[3]
    np.testing.assert_allclose(quat_to_matrix(sol.quats[:, 3]), np.broadcast_to(hold, (T, 3, 3)), atol=1e-9)


@pytest.mark.parametrize("mode", ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"])
def test_euler_conversion_round_trips_and_stays_continuous(mode):
    t = np.linspace(0, 6, 120)[:, None]
    path = np.concatenate([np.sin(t), 1.7 * np.cos(0.7 * t), 1.5 * t], 1)  # winds past +-pi
    q = make_continuous(matrix_to_quat(euler_to_matrix(path, mode)))
    eul = quat_to_euler(q, mode)
    np.testing.assert_allclose(euler_to_matrix(eul, mode), euler_to_matrix(path, mode), atol=1e-9)
    assert np.abs(np.diff(eul, axis=0)).max() < 0.2  # no 2 pi jumps between frames
    aa = quat_to_axis_angle(q)
    back = np.concatenate([np.cos(aa[:, :1] / 2), np.sin(aa[:, :1] / 2) * aa[:, 1:]], axis=1)
    np.testing.assert_allclose(quat_to_matrix(back), quat_to_matrix(q), atol=1e-9)
