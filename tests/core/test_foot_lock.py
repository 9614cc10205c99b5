"""core.motion.foot_lock on the real HumanML3D sample: stance feet stop gliding, the body keeps its path."""
from __future__ import annotations

import numpy as np
import pytest

from core.eval.footskate import contacts_from_features, foot_skating_ratio, skating_frames
from core.motion.features import CONTACT, RIC, ROOT, ROT, VEL, _yaw_rotate, facing_angles, features_to_joints
from core.motion.foot_lock import LEGS, MAX_GAP_SPEED_M, MAX_SHIFT_M, MAX_TOE_SHIFT_M, hold_offsets, lock_feet, stance, toe_stance, two_bone_ik

LEG_JOINTS = sorted(j for leg in LEGS for j in leg[1:])      # knees, ankles, toes
BODY_JOINTS = [j for j in range(22) if j not in LEG_JOINTS]


@pytest.fixture(scope="module")
def real(hml3d_ref):
    return np.load(hml3d_ref / "new_joint_vecs" / "012314.npy", allow_pickle=False).astype(np.float64)


def _skate(f):
    return foot_skating_ratio(features_to_joints(f), contacts_from_features(f))


def _restep(f):
    """Joint-velocity channels (T-1, 66) recomputed from f's own joints, in the facing frame of t."""
    j = features_to_joints(f).astype(np.float64)
    ang = facing_angles(f)
    d = j[1:] - j[:-1]
    vx, vz = _yaw_rotate(-ang[:-1, None], d[..., 0], d[..., 2], np.cos, np.sin)
    return np.stack([vx, d[..., 1], vz], axis=-1).reshape(len(f) - 1, -1)


def _drifted(real):
    """The real clip with the root sliding 3 cm a frame more than the legs step: the feet glide."""
    d = real.copy()
    d[:, 1] += 0.03
    d[:-1, VEL] = _restep(d)
    return d


def _bone(j, a, b):
    return np.linalg.norm(j[:, a] - j[:, b], axis=-1)


def test_gliding_feet_are_held_and_the_body_keeps_its_path(real):
    drifted = _drifted(real)
    assert _skate(drifted) > _skate(real) + 0.05
    locked = lock_feet(drifted)
    assert locked.dtype == np.float32 and locked.shape == real.shape
    assert _skate(locked) < 0.5 * _skate(drifted)
    before, after = features_to_joints(drifted), features_to_joints(locked)
    # root path, upper body and arms untouched; the legs keep their bone lengths
    np.testing.assert_array_equal(locked[:, ROOT], drifted[:, ROOT].astype(np.float32))
    np.testing.assert_array_equal(locked[:, ROT], drifted[:, ROT].astype(np.float32))
    np.testing.assert_allclose(after[:, BODY_JOINTS], before[:, BODY_JOINTS], atol=1e-5)
    for hip, knee, ankle, toe in LEGS:
        for a, b in ((hip, knee), (knee, ankle), (ankle, toe)):
            np.testing.assert_allclose(_bone(after, a, b), _bone(before, a, b), atol=1e-4)
    toes = [leg[3] for leg in LEGS]
    floor_shift = np.hypot(*(after[:, toes] - before[:, toes])[..., [0, 2]].transpose(2, 0, 1))
    assert floor_shift.max() <= MAX_TOE_SHIFT_M + 1e-4
    assert np.abs(after[:, LEG_JOINTS] - before[:, LEG_JOINTS]).max() <= MAX_TOE_SHIFT_M + 1e-4
    # the velocity channels are the new joints' own steps
    assert np.abs(locked[:-1, VEL] - _restep(locked.astype(np.float64))).max() < 1e-4


def test_a_held_foot_stays_at_the_mean_of_its_glide():
    xz = np.stack([np.arange(30) * 0.01, np.zeros(30)], axis=-1)   # 1 cm a frame along X
    hold = np.zeros(30, bool)
    hold[10:20] = True
    off = hold_offsets(xz, hold, max_shift=1.0, blend=4)
    held = xz + off
    np.testing.assert_allclose(held[10:20], np.broadcast_to(xz[10:20].mean(0), (10, 2)), atol=1e-12)
    assert np.all(off[:6] == 0) and np.all(off[24:] == 0)           # outside run + blend: as decoded
    assert 0 < np.abs(off[20, 0]) < np.abs(off[19, 0])              # eases out
    capped = hold_offsets(xz, hold, max_shift=0.02, blend=0)
    assert np.hypot(*capped.T).max() == pytest.approx(0.02)


def test_holds_a_frame_apart_join_without_a_jump():
    xz = np.stack([np.arange(40) * 0.01, np.zeros(40)], axis=-1)
    hold = np.zeros(40, bool)
    hold[5:15] = hold[16:26] = True                                 # one frame of swing between two holds
    off = hold_offsets(xz, hold, max_shift=1.0, blend=4)
    assert np.abs(np.diff(off[:, 0])).max() <= 0.05 + 1e-12         # the held foot's shift changes smoothly
    np.testing.assert_allclose((xz + off)[16:26], np.broadcast_to(xz[16:26].mean(0), (10, 2)), atol=1e-12)


def test_a_long_glide_cut_into_holds_does_not_jump_between_them():
    xz = np.stack([np.arange(40) * 0.03, np.zeros(40)], axis=-1)  # 3 cm a frame: a decoder's glide
    hold = np.zeros(40, bool)
    hold[5:15] = hold[17:27] = True                                 # two frames between two holds
    plain = hold_offsets(xz, hold, max_shift=1.0, blend=4, max_speed=1.0)
    assert np.abs(np.diff(plain[:, 0])).max() > 0.08                # shifts -13.5 cm, then +13.5 cm
    off = hold_offsets(xz, hold, max_shift=1.0, blend=4)
    assert np.abs(np.diff(off[:, 0])).max() <= MAX_GAP_SPEED_M + 1e-12
    mean = lambda a, b: np.broadcast_to(xz[a:b].mean(0), (b - a, 2))  # noqa: E731
    np.testing.assert_allclose((xz + off)[5:9], mean(5, 15)[:4], atol=1e-12)    # far from the gap: held
    np.testing.assert_allclose((xz + off)[23:27], mean(17, 27)[6:], atol=1e-12)


def test_a_toe_that_stops_is_held():
    toe = np.zeros((20, 3))
    toe[:, 2] = np.concatenate([np.arange(8) * 0.1, np.full(5, 0.8), 0.8 + np.arange(1, 8) * 0.1])
    toe[:, 1] = 0.02
    flags = np.ones(20)
    held = toe_stance(toe, flags)
    assert held[8:12].all() and not held[:8].any() and not held[12:].any()  # frame 12 steps on
    assert not toe_stance(toe, np.zeros(20)).any()                  # not flagged
    lifted = toe.copy()
    lifted[:, 1] = 0.2
    assert not toe_stance(lifted, flags).any()
    once = toe.copy()
    once[:, 2] = np.concatenate([np.arange(10) * 0.1, 0.91 + np.arange(10) * 0.1])  # frame 9 steps 1 cm
    assert not toe_stance(once, flags).any()                        # one slow frame is no stance


def test_the_toes_stop_gliding_too(real):
    locked = lock_feet(_drifted(real))
    j, c = features_to_joints(locked), locked[:, CONTACT]
    for toe, flag in ((10, 1), (11, 3)):                            # left, right toe
        step = np.linalg.norm(np.diff(j[:, toe][:, [0, 2]], axis=0), axis=-1)
        sliding = (j[:-1, toe, 1] < 0.05) & (c[:-1, flag] > 0.5) & (step > 0.025)
        assert sliding.mean() < 0.13                                # 0.16-0.17 when only the ankle was held


def test_a_held_foot_keeps_its_heading(real):
    drifted = _drifted(real)
    before, after = features_to_joints(drifted), features_to_joints(lock_feet(drifted))
    for _, _, ankle, toe in LEGS:
        v0 = (before[:, toe] - before[:, ankle])[:, [0, 2]]
        v1 = (after[:, toe] - after[:, ankle])[:, [0, 2]]
        flat = np.linalg.norm(v0, axis=-1) > 0.01                  # a foot seen from above, not end-on
        cos = (v0 * v1).sum(-1) / (np.linalg.norm(v0, axis=-1) * np.linalg.norm(v1, axis=-1) + 1e-12)
        assert cos[flat].min() > 1 - 1e-6                            # heel up about the toe, never turned round


def test_two_bone_ik_reaches_and_keeps_the_bones():
    hip = np.array([[0.0, 0.8, 0.0]] * 3)
    knee = np.array([[0.0, 0.45, 0.06]] * 3)
    ankle = np.array([[0.0, 0.1, 0.0]] * 3)
    target = np.array([[0.0, 0.15, 0.15], [0.0, 0.15, -0.1], [0.0, 0.1, 2.0]])   # ahead, behind, out of reach
    k, a = two_bone_ik(hip, knee, ankle, target)
    for i in range(3):
        assert np.linalg.norm(k[i] - hip[i]) == pytest.approx(np.linalg.norm(knee[i] - hip[i]))
        assert np.linalg.norm(a[i] - k[i]) == pytest.approx(np.linalg.norm(ankle[i] - knee[i]))
    np.testing.assert_allclose(a[:2], target[:2], atol=1e-9)
    direction = (target[2] - hip[2]) / np.linalg.norm(target[2] - hip[2])
    np.testing.assert_allclose((a[2] - hip[2]) / np.linalg.norm(a[2] - hip[2]), direction, atol=1e-9)
    assert k[0, 2] > a[0, 2] * 0.5 and k[1, 2] > a[1, 2]               # the knee still bends forward


def test_the_real_clip_is_barely_moved(real):
    locked = lock_feet(real)
    assert _skate(locked) <= _skate(real)
    shift = np.linalg.norm(features_to_joints(locked) - features_to_joints(real), axis=-1)
    assert shift.mean() < 0.01 and shift.max() <= MAX_SHIFT_M + 1e-4  # metres: mocap stance feet hardly glide


def test_no_contact_or_a_lifted_foot_is_left_alone(real):
    airborne = real.copy()
    airborne[:, CONTACT] = 0.0
    np.testing.assert_array_equal(lock_feet(airborne), airborne.astype(np.float32))
    high = real.copy()
    high[:, 3] += 1.0               # the whole body a metre up (root height, and the joints' own heights)
    ric = high[:, RIC].reshape(len(high), -1, 3)
    ric[..., 1] += 1.0
    high[:, RIC] = ric.reshape(len(high), -1)
    assert not stance(features_to_joints(high).astype(np.float64), high[:, CONTACT]).any()
    np.testing.assert_array_equal(lock_feet(high), high.astype(np.float32))


def test_a_swinging_foot_is_not_held(real):
    j = features_to_joints(real).astype(np.float64)
    flags = np.ones((len(j), 4))                                   # the decoder says contact everywhere
    held = stance(j, flags)
    ankle = j[:, [7, 8]][..., [0, 2]]
    fast = np.zeros_like(held)
    fast[1:] = np.linalg.norm(np.diff(ankle, axis=0), axis=-1) > 0.05
    assert not (held & fast).any()


def test_bad_features_say_what_is_expected():
    with pytest.raises(ValueError, match=r"\(T, 263\)"):
        lock_feet(np.zeros((10, 200)))
    one = np.zeros((1, 263), dtype=np.float32)
    np.testing.assert_array_equal(lock_feet(one), one)


def test_the_pipeline_locks_by_default_and_keeps_the_decoders_output(tmp_path):
    from core.models import save_random_model
    from core.pipeline import GuidedMotionPipeline

    pipe = GuidedMotionPipeline.from_pretrained(save_random_model(tmp_path / "m", preset="tiny", seed=0), device="cpu")
    kw = dict(seed=2, n_frames=40, steps=(2, 2, 2))
    on = pipe.generate("a person walks forward", **kw)
    off = pipe.generate("a person walks forward", foot_lock=False, **kw)
    np.testing.assert_array_equal(off.features, off.decoded_features)
    np.testing.assert_array_equal(on.decoded_features, off.features)
    np.testing.assert_array_equal(on.features, lock_feet(off.features))
    np.testing.assert_array_equal(on.joints, features_to_joints(on.features))
    assert skating_frames(on.joints, on.features[:, CONTACT]).mean() <= skating_frames(
        off.joints, off.features[:, CONTACT]).mean()
