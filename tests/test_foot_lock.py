"""core.motion.foot_lock on the real HumanML3D sample: planted feet stop drifting, the pose does not change."""
from __future__ import annotations

import numpy as np
import pytest

from core.eval.footskate import contacts_from_features, foot_skating_ratio, skating_frames
from core.motion.features import CONTACT, RIC, ROT, VEL, _yaw_rotate, facing_angles, features_to_joints
from core.motion.foot_lock import FOOT_JOINTS, LOCK_HEIGHT_M, drift_correction, lock_feet, planted


@pytest.fixture(scope="module")
def real(hml3d_ref):
    return np.load(hml3d_ref / "new_joint_vecs" / "012314.npy", allow_pickle=False).astype(np.float64)


def _skate(f):
    return foot_skating_ratio(features_to_joints(f), contacts_from_features(f))


def _restep(f):
    """Joint-velocity channels (T-1, 66) recomputed from f's own joints, in the facing frame of t (so a
    hand-made drift is consistent)."""
    j = features_to_joints(f).astype(np.float64)
    ang = facing_angles(f)
    d = j[1:] - j[:-1]
    vx, vz = _yaw_rotate(-ang[:-1, None], d[..., 0], d[..., 2], np.cos, np.sin)
    vel = np.stack([vx, d[..., 1], vz], axis=-1)
    return vel.reshape(len(f) - 1, -1)


def _vel_consistent(f):
    """How far the joint-velocity channels are from the joints' own steps (X and Z)."""
    err = np.abs(f[:-1, VEL] - _restep(f)).reshape(len(f) - 1, -1, 3)
    return max(err[..., 0].max(), err[..., 2].max())


def test_a_drifting_take_is_held_and_the_pose_is_kept(real):
    drifted = real.copy()
    drifted[:, 1] += 0.02            # 2 cm a frame of root slide, in the facing frame
    drifted[:, 2] -= 0.01
    drifted[:-1, VEL] = _restep(drifted)
    assert _skate(drifted) > _skate(real) + 0.02
    locked = lock_feet(drifted)
    assert locked.dtype == np.float32 and locked.shape == real.shape
    assert _skate(locked) <= _skate(real)
    # only the root's XZ velocity and the joint velocities change
    for ch in (0, 3, RIC, ROT, CONTACT):
        np.testing.assert_array_equal(locked[:, ch], drifted[:, ch].astype(np.float32))
    assert _vel_consistent(locked.astype(np.float64)) < 1e-4
    # a foot that holds the floor for a whole transition no longer moves over it
    j = features_to_joints(locked).astype(np.float64)
    hold = planted(j, locked[:, CONTACT])
    for t in range(len(j) - 1):
        for foot in (0, 1):
            if hold[t, foot].all() and not hold[t, 1 - foot].any():
                step = j[t + 1, FOOT_JOINTS[foot], :][:, [0, 2]] - j[t, FOOT_JOINTS[foot], :][:, [0, 2]]
                assert np.abs(step.mean(0)).max() < 1e-4


def test_the_real_clip_is_barely_moved(real):
    locked = lock_feet(real)
    assert _skate(locked) <= _skate(real)
    shift = np.abs(features_to_joints(locked) - features_to_joints(real)).max()
    assert shift < 0.25  # metres over the whole 8.5 s clip: mocap feet slide only a little


def test_no_contact_or_a_lifted_foot_is_left_alone(real):
    airborne = real.copy()
    airborne[:, CONTACT] = 0.0
    np.testing.assert_array_equal(lock_feet(airborne), airborne.astype(np.float32))
    high = real.copy()
    high[:, 3] += 1.0               # the whole body a metre up (root height, and the joints' own heights)
    ric = high[:, RIC].reshape(len(high), -1, 3)
    ric[..., 1] += 1.0
    high[:, RIC] = ric.reshape(len(high), -1)
    j = features_to_joints(high).astype(np.float64)
    assert not planted(j, high[:, CONTACT]).any()
    assert np.abs(drift_correction(j, high[:, CONTACT])).max() == 0.0
    assert LOCK_HEIGHT_M < 0.1


def test_bad_features_say_what_is_expected():
    with pytest.raises(ValueError, match=r"\(T, 263\)"):
        lock_feet(np.zeros((10, 200)))
    one = np.zeros((1, 263), dtype=np.float32)
    np.testing.assert_array_equal(lock_feet(one), one)


def test_the_pipeline_locks_on_request_and_keeps_the_decoders_output(tmp_path):
    from core.models import save_random_model
    from core.pipeline import GuidedMotionPipeline

    pipe = GuidedMotionPipeline.from_pretrained(save_random_model(tmp_path / "m", preset="tiny", seed=0), device="cpu")
    kw = dict(seed=2, n_frames=40, steps=(2, 2, 2))
    on = pipe.generate("a person walks forward", foot_lock=True, **kw)
    off = pipe.generate("a person walks forward", **kw)
    np.testing.assert_array_equal(off.features, off.decoded_features)
    np.testing.assert_array_equal(on.decoded_features, off.features)
    np.testing.assert_array_equal(on.features, lock_feet(off.features))
    np.testing.assert_array_equal(on.joints, features_to_joints(on.features))
    assert skating_frames(on.joints, on.features[:, CONTACT]).mean() <= skating_frames(
        off.joints, off.features[:, CONTACT]).mean()
