"""MotionTextDataset on a HumanML3D-layout folder made from the real reference sample, and collate."""
import json
import shutil

import numpy as np
import pytest
import torch

from core.data import DatasetError, MotionTextDataset, collate

SAMPLE = "012314"


@pytest.fixture()
def hml_folder(tmp_path, hml3d_ref):
    """HumanML3D's own layout: no actions/, no meta.json, timed captions as in its texts files."""
    root = tmp_path / "HumanML3D"
    (root / "new_joint_vecs").mkdir(parents=True)
    (root / "texts").mkdir()
    shutil.copy(hml3d_ref / "new_joint_vecs" / f"{SAMPLE}.npy", root / "new_joint_vecs")
    shutil.copy(hml3d_ref / "Mean.npy", root)
    shutil.copy(hml3d_ref / "Std.npy", root)
    (root / "texts" / f"{SAMPLE}.txt").write_text(
        "a person walks forward and stops.#a/DET person/NOUN walk/VERB forward/ADV and/CCONJ stop/VERB#0.0#0.0\n"
        "someone steps ahead.#someone/PRON step/VERB ahead/ADV#0.0#0.0\n"
        "the person waves.#the/DET person/NOUN wave/VERB#2.0#5.0\n"
        "too short to keep.#too/ADV short/ADJ#1.0#2.0\n"
    )
    (root / "train.txt").write_text(f"{SAMPLE}\nmissing_one\n")
    (root / "test.txt").write_text("")
    return root


def test_reads_humanml3d_folder_unchanged(hml_folder, hml3d_ref):
    ds = MotionTextDataset(hml_folder, "train")
    raw = np.load(hml3d_ref / "new_joint_vecs" / f"{SAMPLE}.npy")
    mean, std = np.load(hml3d_ref / "Mean.npy"), np.load(hml3d_ref / "Std.npy")
    assert ds.min_frames == 40 and ds.fps == 20.0  # HumanML3D's defaults when there is no meta.json
    assert ds.skipped == {"missing": 1, "short": 1, "no_text": 0}
    names = sorted(it["name"] for it in ds.items)
    assert names == [SAMPLE, f"{SAMPLE}@40-100"]
    whole = ds[[it["name"] for it in ds.items].index(SAMPLE)]
    assert whole["features"].dtype == torch.float32 and whole["features"].shape == (raw.shape[0], 263)
    assert whole["length"] == raw.shape[0] == 170
    np.testing.assert_allclose(whole["features"].numpy(), (raw - mean) / std, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(ds.denormalize(whole["features"]).numpy(), raw, atol=1e-4)
    assert whole["text"] in ("a person walks forward and stops.", "someone steps ahead.")
    assert whole["actions"] == []
    crop = ds[[it["name"] for it in ds.items].index(f"{SAMPLE}@40-100")]
    assert crop["text"] == "the person waves." and crop["length"] == 60
    np.testing.assert_allclose(crop["features"].numpy(), ((raw - mean) / std)[40:100], atol=1e-5)


def test_random_crop_and_caption_are_deterministic(hml_folder):
    a = MotionTextDataset(hml_folder, "train", max_frames=64, seed=3)
    b = MotionTextDataset(hml_folder, "train", max_frames=64, seed=3)
    i = [it["name"] for it in a.items].index(SAMPLE)
    x, y = a[i], b[i]
    assert x["length"] == 64 and x["text"] == y["text"]
    assert torch.equal(x["features"], y["features"])
    starts = set()
    for e in range(8):
        a.set_epoch(e)
        f = a[i]["features"]
        full = MotionTextDataset(hml_folder, "train")[i]["features"]
        # the crop is a contiguous window of the whole motion
        off = [o for o in range(170 - 64 + 1) if torch.allclose(full[o : o + 64], f)]
        assert len(off) == 1
        starts.add(off[0])
    assert len(starts) > 1
    c = MotionTextDataset(hml_folder, "train", caption_index=1)
    assert c[i]["text"] == "someone steps ahead."


def test_actions_follow_crops(hml_folder):
    (hml_folder / "actions").mkdir()
    (hml_folder / "actions" / f"{SAMPLE}.json").write_text(json.dumps({"actions": [
        {"text": "walks forward", "verb": "walk", "start": 0, "end": 90},
        {"text": "waves", "verb": "wave", "start": 90, "end": 170}]}))
    (hml_folder / "meta.json").write_text(json.dumps({"fps": 20, "min_frames": 10}))
    ds = MotionTextDataset(hml_folder, "train", normalize=False)
    assert ds.min_frames == 10
    by = {it["name"]: k for k, it in enumerate(ds.items)}
    assert ds[by[SAMPLE]]["actions"][1] == {"text": "waves", "verb": "wave", "start": 90, "end": 170}
    crop = ds[by[f"{SAMPLE}@40-100"]]
    assert [(a["verb"], a["start"], a["end"]) for a in crop["actions"]] == [("walk", 0, 50), ("wave", 50, 60)]
    # "too short" (1-2 s = 20 frames) is kept with min_frames 10
    assert f"{SAMPLE}@20-40" in by


def test_collate_pads_and_masks(hml_folder):
    ds = MotionTextDataset(hml_folder, "train", caption_index=0)
    batch = collate([ds[0], ds[1]])
    lengths = sorted([ds[0]["length"], ds[1]["length"]])
    assert batch["features"].shape == (2, 170, 263)
    assert batch["mask"].dtype == torch.bool and batch["mask"].shape == (2, 170)
    assert batch["lengths"].tolist() == [ds[0]["length"], ds[1]["length"]]
    for k, n in enumerate(batch["lengths"].tolist()):
        assert batch["mask"][k, :n].all() and not batch["mask"][k, n:].any()
        assert torch.equal(batch["features"][k, :n], ds[k]["features"])
        assert (batch["features"][k, n:] == 0).all()
    assert sorted(batch["lengths"].tolist()) == lengths
    assert batch["names"] == [ds[0]["name"], ds[1]["name"]] and len(batch["texts"]) == 2
    assert batch["actions"] == [[], []]
    loader = torch.utils.data.DataLoader(ds, batch_size=2, collate_fn=collate)
    assert next(iter(loader))["features"].shape[0] == 2
    with pytest.raises(ValueError, match="at least one"):
        collate([])


def test_clear_errors(tmp_path, hml_folder):
    with pytest.raises(DatasetError, match="not a HumanML3D-layout folder"):
        MotionTextDataset(tmp_path / "nothing", "train")
    with pytest.raises(DatasetError, match="unknown split 'dev'"):
        MotionTextDataset(hml_folder, "dev")
    (hml_folder / "Std.npy").unlink()
    with pytest.raises(DatasetError, match="Std.npy"):
        MotionTextDataset(hml_folder, "train")
    assert len(MotionTextDataset(hml_folder, "train", normalize=False)) == 2
