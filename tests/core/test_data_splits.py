"""Splits by recording, and Mean/Std with HumanML3D's per-group std."""
import numpy as np
import pytest

from core.data.normalization import RunningMoments, feature_groups
from core.data.splits import split_recordings


def test_split_by_recording_is_deterministic_and_complete():
    recs = [f"dataset-2_walk_{s}_{t:03d}" for s in ("active", "normal", "elderly") for t in range(1, 41)]
    a = split_recordings(recs + recs[:5], seed=0)  # duplicates are one recording
    assert set(a) == set(recs)
    assert a == split_recordings(list(reversed(recs)), seed=0)
    counts = {s: sum(v == s for v in a.values()) for s in ("train", "val", "test")}
    assert counts == {"train": 102, "val": 6, "test": 12}
    assert split_recordings(recs, seed=1) != a
    small = split_recordings(["a", "b", "c"])
    assert sorted(small.values()) == ["test", "train", "val"]
    with pytest.raises(ValueError, match="summing to 1"):
        split_recordings(recs, ratios=(0.5, 0.2, 0.2))


def test_group_std_matches_humanml3d_layout(hml3d_ref):
    std = np.load(hml3d_ref / "Std.npy")
    groups = feature_groups(263)
    assert groups[0] == (0, 1) and groups[-1] == (259, 263)
    for a, b in groups:  # HumanML3D's own Std is constant inside each group
        assert np.ptp(std[a:b]) < 1e-6
    assert feature_groups(251)[3] == (4, 64)  # KIT-ML, 21 joints
    with pytest.raises(ValueError, match="feature width"):
        feature_groups(100)


def test_mean_std_from_frames_with_zero_std_guard(hml3d_ref):
    x = np.load(hml3d_ref / "new_joint_vecs" / "012314.npy").astype(np.float64)
    m = RunningMoments(263)
    m.add(x[:100])
    m.add(x[100:])
    mean, std = m.mean_std(grouped=True)
    np.testing.assert_allclose(mean, x.mean(0), atol=1e-5)
    assert mean.dtype == np.float32 and std.shape == (263,) and np.isfinite(std).all() and (std > 0).all()
    raw = x.std(0)
    np.testing.assert_allclose(std[4:67], raw[4:67].mean(), rtol=1e-5)
    const = RunningMoments(263)
    const.add(np.ones((10, 263)))
    assert (const.mean_std()[1] == 1.0).all()  # no division by zero later
    with pytest.raises(ValueError, match="at least 2"):
        RunningMoments(263).mean_std()
