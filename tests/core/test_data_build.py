"""The Bandai builder on 12 clips streamed from the real archive (one build shared by the tests)."""
import json
import re

import numpy as np
import pytest

from core.data import MotionTextDataset, collate
from core.data.__main__ import main
from core.data.bandai import SourceError
from core.data.build import BuildSettings, build, is_up_to_date
from core.data.dataset import parse_text_file

# 12 clips of varied content whose BVH and JSON lie in the first 13 % of the archive, so the
# one-pass stream stops early (an even spread over the index would decompress all of it)
CLIPS = (
    "dataset-1_bye_sad_001", "dataset-1_walk-right_normal_001", "dataset-1_walk-back_musical_001",
    "dataset-1_dash_tired_001", "dataset-1_walk_sad_002", "dataset-1_bow_masculinity_001",
    "dataset-2_walk_youthful_010", "dataset-2_wave-right-hand_youthful_026", "dataset-2_wave-both-hands_normal_025",
    "dataset-2_raise-up-both-hands_active_050", "dataset-2_walk-turn-right_exhausted_002",
    "dataset-2_raise-up-left-hand_active_066",
)
LIMIT, COMPS = len(CLIPS), 16


@pytest.fixture(scope="module")
def built(tmp_path_factory, bandai_src):
    out = tmp_path_factory.mktemp("bandai12")
    settings = BuildSettings(src=str(bandai_src), out=str(out), clips=CLIPS, compositions=COMPS, workers=2)
    summary = build(settings, log=lambda *_: None)
    return out, settings, summary


def names(root, split):
    return [n for n in (root / f"{split}.txt").read_text().split() if n]


def recording(name):
    """dataset-2_walk_active_001 from Mdataset-2_walk_active_001_w1."""
    return re.sub(r"_w\d+$", "", name[1:] if name.startswith("M") else name)


def test_summary_and_layout(built):
    out, _, summary = built
    assert summary["converted_clips"] == LIMIT and summary["failed_clips"] == []
    assert sum(summary["compositions"].values()) > 0
    everything = names(out, "train") + names(out, "val") + names(out, "test")
    assert len(everything) == len(set(everything)) == sum(summary["items"].values()) + sum(summary["compositions"].values())
    for n in everything:
        f = np.load(out / "new_joint_vecs" / f"{n}.npy", allow_pickle=False)
        j = np.load(out / "new_joints" / f"{n}.npy", allow_pickle=False)
        assert f.dtype == np.float32 and f.shape[1] == 263 and np.isfinite(f).all()
        assert j.shape == (len(f), 22, 3)
        assert 10 <= len(f) <= 196
        lines = parse_text_file(out / "texts" / f"{n}.txt")
        assert len({c for c, *_ in lines}) >= 2
        for cap, tokens, s, e in lines:
            assert (s, e) == (0.0, 0.0)
            assert all(re.fullmatch(r"[a-z]+/[A-Z]+", t) for t in tokens.split())
        acts = json.loads((out / "actions" / f"{n}.json").read_text())["actions"]
        assert acts[0]["start"] == 0 and acts[-1]["end"] == len(f)
        assert all(a["end"] == b["start"] for a, b in zip(acts, acts[1:]))
    lic, readme = (out / "LICENSE").read_text(), (out / "README.md").read_text()
    assert "CC BY-NC 4.0" in lic and "Attribution-NonCommercial" in lic
    assert "2306.08861" in readme and "CC BY-NC 4.0" in readme


def test_splits_by_take_and_compositions_stay_in_their_split(built):
    out, *_ = built
    split_of = {}
    for s in ("train", "val", "test"):
        for n in names(out, s):
            if n.startswith("comp_"):
                assert n.startswith(f"comp_{s}_")
                for src in json.loads((out / "actions" / f"{n}.json").read_text())["sources"]:
                    assert src in names(out, s), f"{n} uses {src} from another split"
            else:
                assert split_of.setdefault(recording(n), s) == s, f"{recording(n)} straddles splits"
    assert set(split_of.values()) == {"train", "val", "test"}
    mirrored = [n for n in names(out, "train") if n.startswith("M")]
    assert mirrored and all(n[1:] in names(out, "train") for n in mirrored)


def test_captions_follow_labels_and_mirror(built):
    out, *_ = built
    caps = lambda n: [c for c, *_ in parse_text_file(out / "texts" / f"{n}.txt")]
    for n in names(out, "train") + names(out, "val") + names(out, "test"):
        if n.startswith("comp_"):
            continue
        first = caps(n)[0]
        assert first.startswith("a person ")
        content = recording(n).split("_")[1]
        side = {"left": "right", "right": "left"} if n.startswith("M") else {"left": "left", "right": "right"}
        if content.startswith(("raise-up-", "wave-")) and not content.endswith("both-hands"):
            hand = side[content.split("-")[-2]]
            assert all(hand in c for c in caps(n)), (n, caps(n))
        if content == "bow":
            assert "bows" in first


def test_compositions_are_continuous(built):
    out, *_ = built
    comps = [n for s in ("train", "val", "test") for n in names(out, s) if n.startswith("comp_")]
    for n in comps:
        j = np.load(out / "new_joints" / f"{n}.npy")
        acts = json.loads((out / "actions" / f"{n}.json").read_text())["actions"]
        assert 2 <= len(acts) <= 4
        step = np.linalg.norm(np.diff(j[:, 0, [0, 2]], axis=0), axis=1)
        assert step.max() < 0.45, n  # no teleport anywhere (a dash at 8 m/s is 0.4 m/frame)
        for a in acts[1:]:
            b = a["start"]
            # the speed ramps, it does not jump: a few cm per frame of change at most
            accel = np.abs(np.diff(step[max(b - 8, 0) : b + 8]))
            assert accel.max() <= 0.05, (n, b, accel.max())
        cap = parse_text_file(out / "texts" / f"{n}.txt")[0][0]
        at = 0
        for a in acts:  # each action's wording appears in the caption, in order
            at = cap.find(a["text"], at)
            assert at >= 0, (cap, acts)
            at += len(a["text"])


def test_mean_std(built):
    out, *_ = built
    mean, std = np.load(out / "Mean.npy"), np.load(out / "Std.npy")
    assert mean.shape == std.shape == (263,) and np.isfinite(mean).all() and (std > 0).all()
    train = np.concatenate([np.load(out / "new_joint_vecs" / f"{n}.npy") for n in names(out, "train")])
    np.testing.assert_allclose(mean, train.mean(0), atol=1e-4)
    np.testing.assert_allclose(std[4:67], train.std(0)[4:67].mean(), rtol=1e-3)


def test_loader_and_collate_on_the_build(built):
    out, *_ = built
    ds = MotionTextDataset(out, "train")
    assert ds.min_frames == 10 and len(ds) == len(names(out, "train"))
    batch = collate([ds[i] for i in range(4)])
    assert batch["features"].shape[0] == 4 and batch["features"].shape[2] == 263
    assert batch["mask"].sum(1).tolist() == batch["lengths"].tolist()
    assert all(len(a) >= 1 for a in batch["actions"])


def test_cache_and_cli(built, capsys, bandai_src):
    out, settings, summary = built
    stamp = (out / "meta.json").stat().st_mtime_ns
    assert build(settings, log=lambda *_: None) == summary
    assert (out / "meta.json").stat().st_mtime_ns == stamp  # a no-op: nothing rewritten
    changed = BuildSettings(**{**settings.__dict__, "compositions": COMPS + 1})
    assert is_up_to_date(out, settings) and not is_up_to_date(out, changed)
    # the by-content draw is on by default; off, the key is that of the builds made before it existed
    uniform = BuildSettings(**{**settings.__dict__, "comp_by_content": False})
    assert settings.comp_by_content and settings.cache_key()["comp_by_content"] is True
    assert "comp_by_content" not in uniform.cache_key()
    assert not is_up_to_date(out, uniform)
    assert main(["build-bandai", "--src", str(bandai_src), "--out", str(out), "--clips", ",".join(reversed(CLIPS)),
                 "--compositions", str(COMPS)]) == 0
    text = capsys.readouterr().out
    assert "up to date" in text and "compositions" in text
    assert main(["stats", str(out)]) == 0
    text = capsys.readouterr().out
    for word in ("clips", "frames", "hours", "captions", "actions per caption", "composition frames"):
        assert word in text


def test_bad_source_and_settings(tmp_path, bandai_src):
    with pytest.raises(SourceError, match="bandai-namco.tar.xz"):
        build(BuildSettings(src=str(tmp_path), out=str(tmp_path / "o")))
    with pytest.raises(ValueError, match="not in index.csv: dataset-3_fly"):
        build(BuildSettings(src=str(bandai_src), out=str(tmp_path / "o"), clips=("dataset-3_fly_normal_001",)))
    with pytest.raises(ValueError, match="comp-min-actions"):
        build(BuildSettings(src=str(tmp_path), out=str(tmp_path / "o"), comp_min_actions=1))
    assert main(["build-bandai", "--src", str(tmp_path), "--out", str(tmp_path / "o")]) == 2


def test_train_compositions_leave_val_and_test_as_they_are(built, tmp_path, bandai_src):
    out, settings, summary = built
    more = BuildSettings(**{**settings.__dict__, "out": str(tmp_path / "more"), "train_compositions": 40})
    assert "train_compositions" not in settings.cache_key() and more.cache_key()["train_compositions"] == 40
    assert not is_up_to_date(out, more)
    summary2 = build(more, log=lambda *_: None)
    assert summary2["compositions"]["train"] == 40 > summary["compositions"]["train"]
    for split in ("val", "test"):
        assert summary2["compositions"][split] == summary["compositions"][split]
        assert names(tmp_path / "more", split) == names(out, split)
    # each composition is drawn from its own name: the base build's are the first ones, unchanged
    base = [n for n in names(out, "train") if n.startswith("comp_")]
    assert base and set(base) < set(names(tmp_path / "more", "train"))
    for n in base + [n for n in names(out, "test") if n.startswith("comp_")]:
        a = np.load(out / "new_joints" / f"{n}.npy")
        b = np.load(tmp_path / "more" / "new_joints" / f"{n}.npy")
        assert np.array_equal(a, b), n
    with pytest.raises(ValueError, match="train-compositions"):
        build(BuildSettings(src=str(tmp_path), out=str(tmp_path / "o"), train_compositions=-1))
