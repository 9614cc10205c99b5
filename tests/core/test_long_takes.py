"""Long takes, continuing a motion, loops, in place and re-drawing one action (core.long_takes and
GuidedMotionPipeline.generate / edit) on a tiny random-weight model."""
import numpy as np
import pytest

from core import long_takes as lt
from core.models import save_random_model
from core.pipeline import MAX_TAKE_FRAMES, GuidedMotionPipeline

TEXT = "a person walks forward then sits down slowly"
FAST = (4, 4, 4)
FPS = 20


@pytest.fixture(scope="module")
def pipe(tmp_path_factory):
    return GuidedMotionPipeline.from_pretrained(save_random_model(tmp_path_factory.mktemp("model"), preset="tiny",
                                                                  seed=0), device="cpu")


@pytest.fixture(scope="module")
def long_take(pipe):
    return pipe.generate(TEXT, n_frames=500, steps=FAST, seed=3)


def _rr(j):
    """Root-relative joints in the facing frame."""
    j = np.asarray(j, dtype=np.float64)
    return lt.rotate_y(j - j[:, :1] * lt.XZ, -lt.facing_yaw(j))


# ------------------------------------------------------------------ layout and joins (numpy)
def test_layout_covers_the_take_in_windows_the_model_can_make():
    ranges, windows = lt.layout([144, 138, 83, 93, 49, 82], 600, 196)
    assert ranges[0][0] == 0 and ranges[-1][1] == 600
    assert all(a[1] == b[0] for a, b in zip(ranges, ranges[1:]))
    assert [w[1] for w in windows[1:]] == [w[2] for w in windows[:-1]]
    assert all(hi - lo + 1 <= 196 for _, lo, hi in windows)
    assert sorted({w[0] for w in windows}) == list(range(6))
    ranges, windows = lt.layout([100], 1200, 196)
    assert len(windows) == 7 and windows[-1][2] == 1200
    with pytest.raises(ValueError, match="at least 12 frames"):
        lt.layout([1] * 6, 10, 196)


def test_layout_gives_each_action_a_second():
    """Short actions beside long ones get 1 s (20 frames) each where the take has room, the long
    ones sharing the rest by their lengths; with more actions than seconds, equal shares."""
    ranges, windows = lt.layout([144] * 3 + [10] * 9, 300, 196)
    frames = [e - s for s, e in ranges]
    assert frames == [40] * 3 + [20] * 9 and ranges[-1][1] == 300
    assert sorted({w[0] for w in windows}) == list(range(12))
    # nobody short: 600 * l / 589 = 146.7, 140.6, 84.6, 94.7, 49.9, 83.5, rounded by largest remainders
    ranges, _ = lt.layout([144, 138, 83, 93, 49, 82], 600, 196)
    assert [e - s for s, e in ranges] == [147, 141, 84, 95, 50, 83]
    ranges, _ = lt.layout([144, 5, 5, 5], 60, 196)                  # 4 actions in 3 s: 15 frames each
    assert [e - s for s, e in ranges] == [15] * 4


def _walk(n, speed=0.05, turn=0.0, seed=0):
    rng = np.random.default_rng(seed)
    base = rng.normal(0, 0.3, (22, 3))
    base[1], base[2], base[16], base[17] = [0.1, 0, 0], [-0.1, 0, 0], [0.2, 0.5, 0], [-0.2, 0.5, 0]
    t = np.arange(n)[:, None, None]
    j = base[None] + 0.05 * np.sin(t / 5.0 + np.arange(22)[None, :, None])
    j = lt.rotate_y(j, turn)
    return j + t * np.array([speed, 0, 0.02])


def test_continue_from_matches_pose_and_velocity():
    prev, new = _walk(50, turn=0.7, seed=1), _walk(80, speed=0.0, seed=2)
    out = lt.continue_from(prev, new)
    assert np.abs(out[0] - prev[-1]).max() < 1e-9
    assert np.linalg.norm((out[1] - out[0]) - (prev[-1] - prev[-2]), axis=-1).max() * FPS <= 0.5
    # past the blend: the new take, turned and moved (rigidly)
    tail = _rr(out[lt.BLEND_FRAMES:])
    assert np.abs(tail - _rr(new[lt.BLEND_FRAMES:])).max() < 1e-6


def test_close_loop_closes_pose_and_velocity():
    j = lt.close_loop(_walk(100, seed=3))
    rr = _rr(j)
    assert np.abs(rr[-1] - rr[0]).max() < 1e-6
    assert np.linalg.norm((rr[-1] - rr[-2]) - (rr[1] - rr[0]), axis=-1).max() * FPS < 0.05


def test_splice_keeps_frames_outside_and_joins_inside():
    old, seg = _walk(120, seed=4), _walk(40, speed=0.01, turn=1.0, seed=5)
    out = lt.splice(old, seg, 30, 70)
    assert np.array_equal(out[:30], old[:30]) and np.array_equal(out[70:], old[70:])
    for i in (30, 69):
        assert np.abs(out[i] - old[i]).max() < 1e-9
    steps = np.linalg.norm(np.diff(out, axis=0), axis=-1).max()
    assert steps < 0.25


# ------------------------------------------------------------------ pipeline
def test_long_take_length_windows_and_ranges(pipe, long_take):
    r = long_take
    assert r.joints.shape == (500, 22, 3) and r.features.shape == (500, 263) and r.decoded_features.shape == (500, 263)
    assert r.action_ranges[0][0] == 0 and r.action_ranges[-1][1] == 500 and len(r.action_ranges) == 2
    assert all(hi - lo + (1 if lo else 0) <= pipe.cfg.max_frames for _, lo, hi, _ in r.windows)
    assert np.isfinite(r.joints).all()
    # the joins: no frame-to-frame jump of the body
    assert np.linalg.norm(np.diff(r.joints, axis=0), axis=-1).max() < 0.25


def test_long_take_is_deterministic_and_regenerates(pipe, long_take):
    again = pipe.generate(TEXT, n_frames=500, steps=FAST, seed=3)
    assert np.array_equal(again.joints, long_take.joints)
    other = pipe.regenerate(long_take, lambdas=[2.0, 0.5])
    assert other.joints.shape == long_take.joints.shape and other.lambdas == [2.0, 0.5]
    assert not np.array_equal(other.joints, long_take.joints)
    assert np.array_equal(pipe.regenerate(other, lambdas=[2.0, 0.5]).joints, other.joints)


def test_auto_duration_goes_long_for_many_actions(pipe):
    text = ("a person walks forward, then waves with his right hand, then jumps, then bows, "
            "then raises both arms, then turns left")
    parsed = pipe.parse(text)
    assert len(parsed.graph.actions) == 6 and parsed.n_frames > pipe.cfg.max_frames
    short = pipe.parse(TEXT)
    assert short.n_frames <= pipe.cfg.max_frames


def test_start_motion_joins(pipe, long_take):
    start = long_take.joints[-40:]
    r = pipe.generate("a person waves", n_frames=80, steps=FAST, start_motion=start)
    assert r.joints.shape == (80, 22, 3) and r.features.shape == (80, 263)
    assert np.linalg.norm(r.joints[0, 0] - start[-1, 0]) <= 0.02
    assert np.abs(_rr(r.joints[:1]) - _rr(start[-1:])).max() <= 0.03
    jump = np.linalg.norm((r.joints[1] - r.joints[0]) - (start[-1] - start[-2]), axis=-1).max() * FPS
    assert jump <= 0.5
    again = pipe.generate("a person waves", n_frames=80, steps=FAST, start_motion=start)
    assert np.array_equal(again.joints, r.joints)


def test_loop_closes(pipe):
    r = pipe.generate("a person waves", n_frames=80, steps=FAST, loop=True)
    rr = _rr(r.joints)
    assert np.abs(rr[-1] - rr[0]).max() <= 0.05
    assert np.linalg.norm((rr[-1] - rr[-2]) - (rr[1] - rr[0]), axis=-1).max() * FPS <= 0.5


def test_in_place_keeps_the_pelvis(pipe):
    r = pipe.generate("a person walks forward", n_frames=100, steps=FAST, in_place=True)
    pelvis = r.joints[:, 0, [0, 2]]
    assert np.linalg.norm(pelvis - pelvis[0], axis=-1).max() <= 0.05
    free = pipe.generate("a person walks forward", n_frames=100, steps=FAST)
    assert np.array_equal(free.decoded_features, r.decoded_features)  # the same take, held in place
    # its root motion taken out: the pose about the pelvis is the travelling take's, foot lock included
    assert np.abs(_rr(r.joints) - _rr(free.joints)).max() <= 1e-4
    travel = np.linalg.norm(free.joints[-1, 0, [0, 2]] - free.joints[0, 0, [0, 2]])
    assert travel > 0.05   # the free take does travel, so the comparison above means something
    long = pipe.generate(TEXT, n_frames=400, steps=FAST, in_place=True)
    pelvis = long.joints[:, 0, [0, 2]]
    assert np.linalg.norm(pelvis - pelvis[0], axis=-1).max() <= 0.05


@pytest.mark.parametrize("n", [150, 500])
def test_edit_keeps_frames_outside_the_action(pipe, n):
    r = pipe.generate(TEXT, n_frames=n, steps=FAST, seed=3)
    e = pipe.edit(r, 1, seed=9)
    lo, hi = r.action_ranges[1]
    outside = np.r_[0:max(0, lo - 10), min(n, hi + 10):n]
    assert np.abs(e.joints[outside] - r.joints[outside]).max() <= 0.01
    assert not np.allclose(e.joints[lo:hi], r.joints[lo:hi])
    assert np.linalg.norm(np.diff(e.joints, axis=0), axis=-1).max() < 0.25
    assert np.array_equal(pipe.edit(r, 1, seed=9).joints, e.joints)
    by_lambda = pipe.edit(r, "sit down", lambdas=2.5)
    assert by_lambda.lambdas[1] == 2.5 and by_lambda.lambdas[0] == r.lambdas[0]


@pytest.mark.parametrize("n", [150, 500])
def test_edit_draws_only_the_lower_levels_again(pipe, n):
    """An edit at a new seed keeps the take's motion level and local actions (cached): it runs the
    action and specific levels alone, as a λ regeneration does, so it costs less than the take."""
    r = pipe.generate(TEXT, n_frames=n, steps=FAST, seed=4)
    levels = []
    e = pipe.edit(r, 0, seed=11, callback=lambda level, i, total: levels.append(level))
    assert set(levels) == {"action", "specific"}
    assert not np.allclose(e.joints, r.joints)
    again = []
    pipe.generate(TEXT, n_frames=n, steps=FAST, seed=11, callback=lambda level, i, total: again.append(level))
    assert "motion" in again  # a take at that seed draws its own motion level


def test_bad_input_says_what_to_do(pipe, long_take):
    with pytest.raises(ValueError, match=f"1 to {MAX_TAKE_FRAMES}"):
        pipe.generate(TEXT, n_frames=MAX_TAKE_FRAMES + 1, steps=FAST)
    with pytest.raises(ValueError, match=r"\(T, 22, 3\)"):
        pipe.generate(TEXT, steps=FAST, start_motion=np.zeros((10, 21, 3)))
    with pytest.raises(ValueError, match="at least its last 2 frames"):
        pipe.generate(TEXT, steps=FAST, start_motion=np.zeros((1, 22, 3)))
    bad = long_take.joints[:5].copy()
    bad[2, 3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        pipe.generate(TEXT, steps=FAST, start_motion=bad)
    with pytest.raises(ValueError, match="not supported"):
        pipe.generate(TEXT, steps=FAST, loop=True, start_motion=long_take.joints[-5:])
    with pytest.raises(ValueError, match="ranges=True"):
        pipe.edit(pipe.generate(TEXT, n_frames=60, steps=FAST, ranges=False), 0)
    with pytest.raises(ValueError, match="out of range"):
        pipe.edit(long_take, 5)
