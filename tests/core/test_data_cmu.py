"""The CMU builder on a few real trials (one build shared by the tests) and its joint placement."""
import json

import numpy as np
import pytest

from core.data import MotionTextDataset
from core.data.__main__ import main
from core.data.build import data_identity
from core.data.cmu import (CMUSettings, build_cmu, collar, is_up_to_date, polyline_points, recording_of, resample,
                           smpl22_from_cmu20, swap_sides, SPINE_FRACTIONS)
from core.data.combine import combine
from core.data.dataset import parse_text_file
from core.motion.features import features_to_joints, joints_to_features
from core.motion.skeleton import REFERENCE_BONE_LENGTHS, bone_lengths

WALK_12, WALK_6, JUMP = "02_01", "141_19", "122_47"  # a 12-fps walk, a 6-fps (60-fps capture) walk, a jump forward
TRIALS = (WALK_12, WALK_6, JUMP, "13_18", "18_01", "19_01", "105_39", "143_32")


@pytest.fixture(scope="module")
def cmu_src(shared_data):
    return shared_data / "cmu-mocap"


@pytest.fixture(scope="module")
def built(tmp_path_factory, cmu_src):
    out = tmp_path_factory.mktemp("cmu8")
    settings = CMUSettings(src=str(cmu_src), out=str(out), trials=TRIALS, workers=1)
    return out, settings, build_cmu(settings, log=lambda *_: None)


def names(root, split):
    return (root / f"{split}.txt").read_text().split()


def items_of(root, trial):
    return sorted(n for s in ("train", "val", "test") for n in names(root, s) if n.lstrip("M").startswith(f"cmu_{trial}_"))


# --------------------------------------------------------------------------- joint placement

def test_collar_rule_on_the_real_humanml3d_skeleton(ref_joints):
    """The collar rule, fed SMPL's own neck, spine3 and shoulders of the real sample, lands within
    3 cm of SMPL's collars on average and 6 cm in every frame."""
    for c, s in ((13, 16), (14, 17)):
        placed = collar(ref_joints[:, 12], ref_joints[:, 9], ref_joints[:, s])
        err = np.linalg.norm(placed - ref_joints[:, c], axis=-1)
        assert err.mean() < 0.03 and err.max() < 0.06, (c, err.mean(), err.max())


def test_spine_at_smpl_rest_fractions():
    a, b, c = np.zeros(3), np.array([0.0, 0.35, 0.0]), np.array([0.0, 0.53, 0.0])
    pts = polyline_points(a, b, c, SPINE_FRACTIONS)
    ys = [float(p[1]) for p in pts]
    assert ys == sorted(ys) and 0 < ys[0] < ys[-1] < 0.53
    # the placed bones have SMPL's ratios: pelvis-spine1 : spine1-spine2 : spine2-spine3 : spine3-neck
    bones = np.diff([0.0, *ys, 0.53])
    want = REFERENCE_BONE_LENGTHS[[3, 6, 9, 12]]
    np.testing.assert_allclose(bones / bones.sum(), want / want.sum(), atol=2e-3)


def test_placement_on_a_real_trial(cmu_src):
    j20 = np.load(cmu_src / "joints" / f"{WALK_12}.npy")
    j = smpl22_from_cmu20(j20)
    assert j.shape == (len(j20), 22, 3)
    np.testing.assert_array_equal(j[:, 0], j20[:, 0])  # pelvis, hips, wrists ... as they are
    np.testing.assert_array_equal(j[:, 21], j20[:, 10])
    lengths = bone_lengths(j)[:, 1:]
    assert lengths.min() > 0.03  # no joint placed on top of another
    # spine joints between pelvis and neck, collars between neck and their shoulder (height-wise)
    assert (j[:, 0, 1] < j[:, 3, 1]).all() and (j[:, 3, 1] < j[:, 6, 1]).all() and (j[:, 9, 1] < j[:, 12, 1]).all()
    for c, s in ((13, 16), (14, 17)):
        d_neck, d_sh = np.linalg.norm(j[:, c] - j[:, 12], axis=-1), np.linalg.norm(j[:, c] - j[:, s], axis=-1)
        assert (d_neck < np.linalg.norm(j[:, s] - j[:, 12], axis=-1)).all() and (d_sh > 0.05).all()
    with pytest.raises(ValueError, match=r"\(T, 20, 3\)"):
        smpl22_from_cmu20(j20[:, :19])


def test_resample_keeps_duration_and_source_frames():
    x = np.random.default_rng(0).normal(size=(13, 2, 3))
    y = resample(x, 12.0)  # 1 s at 12 fps -> 21 frames at 20 fps
    assert y.shape == (21, 2, 3)
    np.testing.assert_allclose(y[0], x[0]) and np.testing.assert_allclose(y[-1], x[-1])
    np.testing.assert_allclose(y[5], x[3])  # 0.25 s is source frame 3 and output frame 5
    z = resample(x, 6.0)  # 2 s at 6 fps -> 41 frames
    assert z.shape == (41, 2, 3)
    np.testing.assert_allclose(z[10], x[3])
    with pytest.raises(ValueError):
        resample(x, 0)


def test_descriptions_without_a_letter_are_left_out():
    from core.data.cmu import clean_text

    assert clean_text("180.0") == "" and clean_text("  Jump   Sideways ") == "Jump Sideways"
    assert clean_text("a#b") == "a b"  # '#' separates the text files' fields


def test_swap_sides_and_recordings():
    assert swap_sides("Turns left, then raises the right hand clockwise") == \
        "Turns right, then raises the left hand counterclockwise"
    assert swap_sides("a person leftover brightly") == "a person leftover brightly"  # whole words only
    assert recording_of("18_01") == recording_of("19_01") != recording_of("18_02")
    assert recording_of("02_01") == "02_01"


# --------------------------------------------------------------------------- the build

def test_summary_layout_and_captions(built, cmu_src):
    out, settings, summary = built
    assert summary["failed_trials"] == [] and summary["converted_trials"] == len(TRIALS)
    everything = names(out, "train") + names(out, "val") + names(out, "test")
    assert len(everything) == len(set(everything)) == sum(summary["items"].values())
    for n in everything:
        f = np.load(out / "new_joint_vecs" / f"{n}.npy", allow_pickle=False)
        j = np.load(out / "new_joints" / f"{n}.npy", allow_pickle=False)
        assert f.shape[1] == 263 and np.isfinite(f).all() and j.shape == (len(f), 22, 3)
        assert settings.min_frames <= len(f) <= settings.max_frames
        lines = parse_text_file(out / "texts" / f"{n}.txt")
        assert lines and all((s, e) == (0.0, 0.0) for *_, s, e in lines)
    # HumanML3D's segments keep their own sentences, as written; the mirror swaps the sides
    src = [json.loads(l) for l in (cmu_src / "texts.jsonl").read_text().splitlines()]
    want = {l["text"] for l in src if l["trial"] == WALK_12 and l["source"] == "humanml3d"}
    got = {c for c, *_ in parse_text_file(out / "texts" / f"cmu_{WALK_12}_h0.txt")}
    assert got == want
    mirrored = {c for c, *_ in parse_text_file(out / "texts" / f"Mcmu_{WALK_12}_h0.txt")}
    assert mirrored == {swap_sides(c) for c in want}
    # the two performers' HumanML3D lines are left out (which one they describe is not known)
    assert not any(n.lstrip("M").startswith("cmu_18_01_h") for n in everything)
    assert (out / "LICENSE").read_text().count("mocap.cs.cmu.edu") == 1


def test_splits_by_trial(built):
    out, _, _ = built
    split_of = {n: s for s in ("train", "val", "test") for n in names(out, s)}
    for t in TRIALS:
        its = items_of(out, t)
        assert len({split_of[n] for n in its}) == 1, t  # windows, segments and mirrors of a trial together
    assert split_of[items_of(out, "18_01")[0]] == split_of[items_of(out, "19_01")[0]]


def test_features_recover_the_joints(built, cmu_src):
    """The stored features decode to the stored joints, and those follow the trial's own motion: the
    same root path (after HumanML3D's canonicalisation) and the same root-relative pose, up to the
    uniform skeleton's proportions."""
    out, _, _ = built
    name = f"cmu_{WALK_12}_h0"
    feats = np.load(out / "new_joint_vecs" / f"{name}.npy")
    stored = np.load(out / "new_joints" / f"{name}.npy")
    np.testing.assert_allclose(features_to_joints(feats), stored, atol=1e-5)
    src = resample(smpl22_from_cmu20(np.load(cmu_src / "joints" / f"{WALK_12}.npy")), 12.0)[: len(stored) + 1]
    again = features_to_joints(joints_to_features(src, floor_quantile=0.1))
    np.testing.assert_allclose(again, stored, atol=1e-4)  # the build is this procedure, no more
    # travelled distance and path shape match the source's (scaled by the leg-length ratio)
    scale = REFERENCE_BONE_LENGTHS[[5, 8]].sum() / bone_lengths(src)[:, [5, 8]].sum(-1).mean()
    d_src = np.linalg.norm(np.diff(src[:-1, 0, [0, 2]], axis=0), axis=-1).sum() * scale
    d_out = np.linalg.norm(np.diff(stored[:, 0, [0, 2]], axis=0), axis=-1).sum()
    assert abs(d_out - d_src) / d_src < 0.05, (d_src, d_out)
    rel_src = (src[:-1] - src[:-1, :1]) * scale
    rel_out = stored - stored[:, :1]
    h_src, h_out = rel_src[..., 1], rel_out[..., 1]  # heights about the pelvis do not depend on the facing
    assert np.abs(h_src - h_out).mean() < 0.04


def _travel_and_left(j):
    v = j[-1, 0, [0, 2]] - j[0, 0, [0, 2]]
    fwd = np.array([v[0], 0.0, v[1]]) / np.linalg.norm(v)
    left = np.cross([0.0, 1.0, 0.0], fwd)  # Y up: up x forward points to the walker's left
    return fwd, left


@pytest.mark.parametrize("mirrored", [False, True])
def test_a_walkers_left_side_is_the_left(built, mirrored):
    out, _, _ = built
    j = np.load(out / "new_joints" / f"{'M' if mirrored else ''}cmu_{WALK_12}_h0.npy")
    _, left = _travel_and_left(j)
    for l, r in ((1, 2), (16, 17), (7, 8), (20, 21)):  # hips, shoulders, ankles, wrists
        side = ((j[:, l] - j[:, r]) @ left)
        assert (side > 0).mean() > 0.8, (l, r, (side > 0).mean())
    # HumanML3D's canonical frame: frame 0 faces +Z, so the left is +X
    assert j[0, 1, 0] > j[0, 2, 0]


def _speed_and_cadence(j):
    """Pelvis speed (m/s) while moving, and steps per second (sign changes of the ankles' lead)."""
    v = np.gradient(j[:, 0, [0, 2]], axis=0) * 20.0
    sp = np.linalg.norm(v, axis=-1)
    moving = sp > 0.3
    head = v / np.maximum(sp[:, None], 1e-6)
    lead = ((j[:, 7] - j[:, 8])[:, [0, 2]] * head).sum(-1)
    lead = np.convolve(lead, np.ones(3) / 3, mode="same")  # the Catmull-Rom ripple is not a step
    steps = np.sum((np.sign(lead[1:]) != np.sign(lead[:-1])) & moving[1:] & moving[:-1])
    return sp[moving].mean(), steps / (moving.sum() / 20.0)


@pytest.mark.parametrize("trial", [WALK_12, WALK_6])
def test_walking_speed_and_step_rhythm_at_both_frame_rates(built, trial):
    """frame_rates.json's 12 fps (120-fps captures) and 6 fps (60-fps captures) both give human walks
    at 20 fps; a 6-fps trial read as 12 would walk at twice the speed and cadence."""
    out, _, _ = built
    j = np.load(out / "new_joints" / f"cmu_{trial}_h0.npy")
    speed, cadence = _speed_and_cadence(j)
    assert 0.5 < speed < 1.8, speed
    assert 1.0 < cadence < 2.4, cadence


def test_a_jump_leaves_the_ground(built):
    out, _, _ = built
    j = np.load(out / "new_joints" / f"cmu_{JUMP}_w0.npy")
    feet = j[:, [7, 8, 10, 11], 1]
    lowest = feet.min(axis=1)  # the lowest foot joint: on the floor unless both feet are off it
    assert lowest[:5].max() < 0.08  # standing on the floor at the start (the landing sinks 23 cm in the capture)
    assert lowest.max() > lowest[:5].max() + 0.15, lowest.max()
    assert j[:, 0, 1].max() > j[0, 0, 1] + 0.1  # the pelvis rises above its standing height


def test_identity_cache_dataset_and_combine(built, tmp_path, cmu_src):
    out, settings, _ = built
    assert is_up_to_date(out, settings)
    meta = json.loads((out / "meta.json").read_text())
    ident = data_identity(meta)
    assert "seconds" not in ident["summary"] and "src" not in ident["settings"]
    assert all(isinstance(v, int) for v in ident["settings"]["source"].values())  # sizes, not mtimes
    ds = MotionTextDataset(out, "train")
    assert len(ds) > 0 and ds[0]["features"].shape[1] == 263 and ds.fps == 20.0
    # two builds joined: items of both, each part's splits kept, Mean/Std over the joined train split
    other = tmp_path / "other"
    assert main(["build-cmu", "--src", str(cmu_src), "--out", str(other), "--trials", "05_01,07_01", "--workers", "1"]) == 0
    both = tmp_path / "both"
    combine([out, other], both, log=lambda *_: None)
    for s in ("train", "val", "test"):
        got = names(both, s)
        assert sorted(got) == sorted(names(out, s) + names(other, s))
        assert [n for n in got if n in set(names(out, s))] == names(out, s)  # each part's order kept
    first = names(both, "train")[: len(names(both, "train")) // 2]  # interleaved: half of each part in the first half
    assert abs(sum(n in set(names(other, "train")) for n in first) - len(names(other, "train")) / 2) <= 1
    assert MotionTextDataset(both, "train").dim == 263
    with pytest.raises(ValueError, match="both"):
        combine([out, out], tmp_path / "clash", log=lambda *_: None)


def test_weights_licence_names_cmu_when_trained_on_it(built, tmp_path):
    from core.train.export import MODEL_LICENSE, model_licence

    out, _, _ = built
    text = model_licence(out)
    assert "mocap.cs.cmu.edu" in text and "NSF EIA-0196217" in text and "HumanML3D" in text
    assert text.startswith(MODEL_LICENSE.split("\nThe model implements:")[0]) and "Jin, P." in text
    assert model_licence(tmp_path) == MODEL_LICENSE == model_licence(None)  # no CMU, the Bandai terms alone


def test_bad_source(tmp_path):
    assert main(["build-cmu", "--src", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
