"""core.alignment on real motions: Bandai clips joined as the data builder joins them, and the
builder's own test-split compositions (whose actions/<name>.json hold the true boundaries), each
aligned against *other takes* of its clips (as a model's local actions are other instances of
the action, never the very frames)."""
import json
from pathlib import Path

import numpy as np
import pytest

from core.alignment import (MIN_ACTION_FRAMES, align_actions, boundary_errors, floor_shares, frame_costs,
                            min_action_frames, pose_features, segment)
from core.data.compose import join
from core.data.trajectory import rotate_y

DATA = Path(__file__).resolve().parents[2] / ".cache" / "datasets" / "bandai"


@pytest.fixture(scope="module")
def data() -> Path:
    if not (DATA / "test.txt").is_file():
        pytest.fail(f"built Bandai dataset not found at {DATA}: run python -m core.data build-bandai "
                    f"--src ../shared/data/bandai-namco --out {DATA}")
    return DATA


def _load(data, name):
    return np.load(data / "new_joints" / f"{name}.npy", allow_pickle=False).astype(np.float32)


def _names(data, split):
    return (data / f"{split}.txt").read_text().split()


def _key(name):  # (mirror+dataset, content, style) of e.g. "Mdataset-2_walk_masculine_014_w1"
    return tuple(name.split("_")[:3])


@pytest.fixture(scope="module")
def other_take(data):
    """source clip name -> a train-split take of the same content and style (another recording)."""
    by_key = {}
    for n in sorted(_names(data, "train")):
        if not n.startswith("comp"):
            by_key.setdefault(_key(n), []).append(n)

    def find(src):
        take = src.split("_")[3]
        cands = [n for n in by_key.get(_key(src), []) if n.split("_")[3] != take]
        return cands[0] if cands else None
    return find


def test_pose_features_ignore_place_and_heading(data):
    j = _load(data, "dataset-2_walk-turn-left_masculine_001")
    moved = rotate_y(j, 1.3) + np.array([2.0, 0.0, -5.0])
    np.testing.assert_allclose(pose_features(moved), pose_features(j), atol=1e-4)
    assert pose_features(j).shape == (len(j), 133)


def test_pose_features_carry_the_turning_rate(data):
    """The last column is the heading's turning rate (rad/s): it integrates to a turn clip's heading
    change (left = +, the data's convention) and stays near 0 on a straight walk; heading-invariant
    positions alone cannot tell a turn from a walk."""
    from core.alignment import FPS, YAW_RATE_WEIGHT
    from core.data.trajectory import summarize_path
    for name in ("dataset-2_walk-turn-left_masculine_001", "dataset-2_walk-turn-right_normal_001"):
        j = _load(data, name)
        turned = np.degrees(pose_features(j)[:, -1].sum() / (YAW_RATE_WEIGHT * FPS))
        assert abs(turned - summarize_path(j).turn_deg) <= 20, (name, turned, summarize_path(j).turn_deg)
        assert abs(turned) >= 45
    straight = pose_features(_load(data, "dataset-2_walk_masculine_014"))[:, -1] / YAW_RATE_WEIGHT
    assert np.degrees(abs(straight.sum()) / FPS) < 30


def test_two_joined_clips_split_where_they_meet(data, other_take):
    a, b = "dataset-2_walk_masculine_014", "dataset-2_raise-up-both-hands_exhausted_037"
    ja, jb = _load(data, a), _load(data, b)
    joined, s = join(ja, jb, overlap=10)
    true = s + (len(ja) + len(jb) - len(joined)) // 2  # the builder puts the cut mid-fade
    refs = [_load(data, other_take(a)), _load(data, other_take(b))]
    ranges = align_actions(joined, refs)
    assert ranges[0][0] == 0 and ranges[-1][1] == len(joined) and ranges[0][1] == ranges[1][0]
    assert abs(ranges[1][0] - true) <= 3, (ranges, true)
    # the same take reversed in order: walk after the raise
    joined2, s2 = join(jb, ja, overlap=10)
    true2 = s2 + (len(ja) + len(jb) - len(joined2)) // 2
    assert abs(align_actions(joined2, refs[::-1])[1][0] - true2) <= 3


def test_test_split_compositions(data, other_take):
    """Mean |boundary error| over test compositions whose every action has its own source clip,
    against a length-only split (the prior alone): the poses must do the work."""
    errs, prior_errs, n = [], [], 0
    for name in _names(data, "test"):
        if not name.startswith("comp"):
            continue
        meta = json.loads((data / "actions" / f"{name}.json").read_text())
        if len(meta["sources"]) != len(meta["actions"]):
            continue  # a walk that turns gives two actions from one clip
        refs = [other_take(s) for s in meta["sources"]]
        if None in refs:
            continue
        refs = [_load(data, r) for r in refs]
        joints = _load(data, name)
        true = [(a["start"], a["end"]) for a in meta["actions"]]
        errs += boundary_errors(align_actions(joints, refs), true)
        prior_errs += boundary_errors(align_actions(joints, [None] * len(refs), lengths=[len(r) for r in refs]), true)
        n += 1
        if n == 40:
            break
    assert n == 40
    # 1.32 frames; 2.57 before the turning rate and the lighter length prior (2026-12-21)
    assert np.mean(errs) <= 2.0, np.mean(errs)
    assert np.mean(errs) < 0.5 * np.mean(prior_errs), (np.mean(errs), np.mean(prior_errs))


def test_segment_follows_costs_and_lengths():
    T = 30
    costs = np.zeros((T, 2))
    costs[:12, 1] = costs[12:, 0] = 1.0  # frames 0..11 fit action 0, the rest action 1
    assert segment(costs, [1, 1]) == [(0, 12), (12, 30)]
    # flat costs: the lengths decide (1:2 of 30 frames)
    assert segment(np.zeros((T, 2)), [10, 20]) == [(0, 10), (10, 30)]
    assert segment(np.zeros((T, 3)), [1, 1, 1]) == [(0, 10), (10, 20), (20, 30)]
    # more actions than frames: one frame each while they last, then empty ranges
    assert segment(np.zeros((2, 3)), [1, 1, 1]) == [(0, 1), (1, 2), (2, 2)]
    assert segment(np.zeros((5, 0)), []) == []
    with pytest.raises(ValueError, match="positive lengths"):
        segment(np.zeros((T, 2)), [1, 0])


def test_segment_gives_every_action_its_floor():
    """min_length: the poses want action 1 for 3 frames only, but it gets its 1 s; a take with no
    room for that (6 actions in 100 frames) gives each an equal share, 100 // 6."""
    T = 196
    costs = np.full((T, 3), 10.0)
    costs[:90, 0] = costs[90:93, 1] = costs[93:, 2] = -10.0
    s1, e1 = segment(costs, [40, 103, 86])[1]
    assert e1 - s1 <= 5 and s1 <= 90 and e1 >= 93  # without the floor: the few frames it fits
    cuts = segment(costs, [40, 103, 86], min_length=MIN_ACTION_FRAMES)
    s1, e1 = cuts[1]
    assert e1 - s1 == 20 and s1 <= 90 and e1 >= 93, cuts  # as short as allowed, over the frames it fits
    assert cuts[0][0] == 0 and cuts[-1][1] == T and all(a[1] == b[0] for a, b in zip(cuts, cuts[1:]))
    rng = np.random.default_rng(0)
    for k in range(2, 7):
        noisy = rng.normal(0, 3, (T, k))
        cuts = segment(noisy, rng.uniform(10, 150, k), min_length=min_action_frames(T, k))
        assert min(e - s for s, e in cuts) >= 20 and cuts[-1][1] == T, (k, cuts)
    short = segment(rng.normal(0, 3, (100, 6)), [1] * 6, min_length=min_action_frames(100, 6))
    assert min(e - s for s, e in short) == 16 and short[-1][1] == 100


def test_min_action_frames_and_floor_shares():
    assert MIN_ACTION_FRAMES == 20
    assert [min_action_frames(196, k) for k in (1, 2, 6, 9, 10, 20)] == [20, 20, 20, 20, 19, 9]
    assert min_action_frames(5, 6) == 0 and min_action_frames(196, 0) == 0
    # nobody under the floor: the lengths themselves, bit for bit
    assert floor_shares([40, 103, 86], 20 / 196) == [40.0, 103.0, 86.0]
    # a walk of 40 among long gestures: raised to 20 / 196 of the sum, the rest in proportion
    lengths = [40, 103, 114, 144, 128, 86]
    out = floor_shares(lengths, 20 / 196)
    assert sum(out) == pytest.approx(sum(lengths))
    assert out[0] == pytest.approx(sum(lengths) * 20 / 196) and min(out) >= out[0] * (1 - 1e-12)
    free = [i for i in range(1, 6)]
    assert [out[i] / lengths[i] for i in free] == pytest.approx([out[1] / lengths[1]] * 5)
    # raising one can push another under: repeated until none is
    out = floor_shares([1, 30, 1000], 0.2)
    assert out[0] == pytest.approx(0.2 * 1031) and out[1] == pytest.approx(0.2 * 1031)
    assert floor_shares([1, 2, 3], 0.5) == [2.0, 2.0, 2.0]  # no room: equal shares
    with pytest.raises(ValueError, match="positive"):
        floor_shares([1, 0], 0.1)


def test_frame_costs_without_references_are_flat(data):
    j = _load(data, "dataset-2_walk_masculine_014")
    c = frame_costs(j, [None, None])
    assert c.shape == (len(j), 2) and not c.any()


def test_bad_input(data):
    j = _load(data, "dataset-2_walk_masculine_014")
    with pytest.raises(ValueError, match=r"\(T, 22, 3\)"):
        align_actions(j[:, :21], [j])
    with pytest.raises(ValueError, match="local action 1"):
        align_actions(j, [j, np.full((5, 22, 3), np.nan)])
    with pytest.raises(ValueError, match="2 local actions but 1 lengths"):
        align_actions(j, [j, j], lengths=[10])
    with pytest.raises(ValueError, match="2 predicted vs 3"):
        boundary_errors([(0, 1), (1, 2)], [(0, 1), (1, 2), (2, 3)])
    assert align_actions(j, []) == []
