"""The HumanML3D representation, checked against the real reference sample 012314."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from core.motion import skeleton
from core.motion.features import (
    CONTACT, RIC, ROOT, ROT, VEL, features_to_joints, features_to_joints_torch, joints_to_features,
)
from core.motion.quaternion import qrot


@pytest.fixture(scope="module")
def ref(hml3d_ref):
    joints = np.load(hml3d_ref / "new_joints" / "012314.npy", allow_pickle=False)
    vecs = np.load(hml3d_ref / "new_joint_vecs" / "012314.npy", allow_pickle=False)
    return joints, vecs


def test_skeleton_tables_are_consistent():
    assert len(skeleton.JOINT_NAMES) == 22 and skeleton.JOINT_NAMES[9] == "spine3"
    assert skeleton.PARENTS[0] == -1
    assert skeleton.PARENTS[15] == 12 and skeleton.PARENTS[13] == 9 and skeleton.PARENTS[21] == 19
    assert sorted(j for chain in skeleton.KINEMATIC_CHAIN for j in chain[1:]) == list(range(1, 22))
    assert np.allclose(np.linalg.norm(skeleton.RAW_OFFSETS[1:], axis=1), 1.0)
    assert skeleton.reference_offsets().shape == (22, 3)


def test_reference_offsets_match_the_sample_skeleton(ref):
    joints, _ = ref
    lengths = skeleton.bone_lengths(joints)  # every frame carries the uniform skeleton
    assert np.abs(lengths - skeleton.REFERENCE_BONE_LENGTHS).max() < 1e-5
    offsets = skeleton.reference_offsets()
    assert np.allclose(np.linalg.norm(offsets, axis=1), skeleton.REFERENCE_BONE_LENGTHS)
    # the offsets point where the sample's rest directions do: left hip along +X, knee down
    assert offsets[1, 0] > 0 and offsets[2, 0] < 0 and offsets[4, 1] < 0 and offsets[15, 2] > 0


def test_features_to_joints_reproduces_new_joints(ref):
    joints, vecs = ref
    out = features_to_joints(vecs)
    assert out.shape == joints.shape and out.dtype == np.float32
    assert np.abs(out - joints).max() <= 1e-5


def test_joints_to_features_matches_new_joint_vecs(ref):
    joints, vecs = ref
    feats = joints_to_features(joints)
    assert feats.shape == (len(joints) - 1, 263) and feats.dtype == np.float32
    want = vecs[: len(feats)]
    for name, group in [("root", ROOT), ("ric", RIC), ("rot", ROT), ("vel", VEL)]:
        err = np.abs(feats[:, group] - want[:, group])
        assert err.mean() <= 5e-4, (name, err.mean())
        assert err.max() <= 5e-2, (name, err.max())
    assert np.array_equal(feats[:, CONTACT], want[:, CONTACT])


def test_features_are_invariant_to_placement_facing_and_scale(ref):
    joints, _ = ref
    yaw = np.radians(73.0)
    q = np.array([np.cos(yaw / 2), 0.0, np.sin(yaw / 2), 0.0])
    moved = qrot(np.broadcast_to(q, joints.shape[:-1] + (4,)), joints.astype(np.float64))
    moved = moved * 1.2 + np.array([3.0, 0.4, -2.0])
    a, b = joints_to_features(joints), joints_to_features(moved)
    # contacts use absolute displacements, so a larger body crosses the threshold elsewhere
    assert np.abs(a[:, :CONTACT.start] - b[:, :CONTACT.start]).max() < 1e-4


def test_round_trip_recovers_the_canonical_motion(ref):
    joints, _ = ref
    back = features_to_joints(joints_to_features(joints))
    # the sample already stands on the floor at the origin facing +Z: it comes back as it was
    assert np.abs(back - joints[:-1]).max() < 1e-4
    assert np.abs(skeleton.bone_lengths(back) - skeleton.REFERENCE_BONE_LENGTHS).max() < 1e-4


def test_foot_contacts_follow_the_threshold(ref):
    joints, _ = ref
    still = np.repeat(joints[:1], 10, axis=0)
    assert np.all(joints_to_features(still)[:, CONTACT] == 1.0)
    sliding = still + np.arange(10)[:, None, None] * np.array([0.1, 0.0, 0.0])  # 0.01 m^2 per frame
    assert np.all(joints_to_features(sliding)[:, CONTACT] == 0.0)


def test_torch_recovery_equals_numpy_and_is_differentiable(ref):
    _, vecs = ref
    batch = np.stack([vecs[:120], vecs[10:130] * 0.8])
    t = torch.tensor(batch, requires_grad=True)
    out = features_to_joints_torch(t)
    assert out.shape == (2, 120, 22, 3)
    for i in range(2):
        assert np.abs(out[i].detach().numpy() - features_to_joints(batch[i])).max() < 1e-5
    out.square().mean().backward()
    assert torch.isfinite(t.grad).all() and t.grad[..., 0].abs().sum() > 0
    assert np.array_equal(features_to_joints(batch)[1], features_to_joints(batch[1]))  # numpy batches too
    double = features_to_joints_torch(torch.tensor(vecs, dtype=torch.float64))
    assert double.dtype == torch.float64


def test_bad_input_is_refused_with_a_clear_message():
    with pytest.raises(ValueError, match=r"\(T, 22, 3\)"):
        joints_to_features(np.zeros((10, 24, 3)))
    with pytest.raises(ValueError, match="at least 2 frames"):
        joints_to_features(np.zeros((1, 22, 3)))
    bad = np.ones((5, 22, 3))
    bad[2, 3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        joints_to_features(bad)
    with pytest.raises(ValueError, match="zero length"):
        joints_to_features(np.zeros((5, 22, 3)))
    with pytest.raises(ValueError, match="263"):
        features_to_joints(np.zeros((10, 251)))
    with pytest.raises(TypeError, match="torch.Tensor"):
        features_to_joints_torch(np.zeros((10, 263)))


def test_gaussian_smoothing_equals_scipy():
    from scipy.ndimage import gaussian_filter1d

    from core.motion.kinematics import gaussian_smooth

    for n in (1, 7, 300):
        x = np.random.default_rng(n).normal(size=(n, 3))
        want = gaussian_filter1d(x, 20, axis=0, mode="nearest")
        assert np.abs(gaussian_smooth(x, 20.0) - want).max() < 1e-12


def test_core_motion_needs_neither_scipy_nor_torch_to_import():
    """Blender's own Python has numpy only; the add-on reads BVH clips through core.motion."""
    code = "import sys, core.motion, core.motion.bvh; print(sorted({'scipy', 'torch'} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                         cwd=Path(__file__).resolve().parents[2])
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
