"""Bandai-Namco source: index, one-pass tar streaming, unpacked folders, labels."""
import numpy as np
import pytest

from core.data.bandai import SourceError, decode_label, iter_clips, read_index, source_kind

FIRST_IN_ARCHIVE = "dataset-1_bye_feminine_001"  # the archive's first BVH: streaming stops right after it


@pytest.fixture(scope="module")
def index(bandai_src):
    return read_index(bandai_src)


def test_index(index):
    assert len(index) == 3076
    c = next(c for c in index if c.name == "dataset-2_walk-turn-right_masculine_006")
    assert (c.dataset, c.content, c.style, c.take) == ("dataset-2", "walk-turn-right", "masculine", "006")
    assert c.recording == "dataset-2_walk-turn-right_masculine_006"
    assert c.member.endswith("/data/dataset-2_walk-turn-right_masculine_006.bvh")


def test_tar_stream_and_unpacked_folder_agree(index, bandai_src, tmp_path):
    clip = next(c for c in index if c.name == FIRST_IN_ARCHIVE)
    labels = {}
    got = list(iter_clips(bandai_src, [clip], labels))
    assert [c.name for c, _ in got] == [FIRST_IN_ARCHIVE]
    text = got[0][1]
    assert text.startswith("HIERARCHY") and "MOTION" in text
    # the same clip as an unpacked folder
    folder = tmp_path / "unpacked"
    member = folder / clip.member
    member.parent.mkdir(parents=True)
    member.write_text(text)
    member.with_suffix(".json").write_text('{"content": 7, "style": 3}')
    cfg = folder / clip.member.split("/")[0] / "cfg"
    cfg.mkdir()
    (cfg / "content_label.txt").write_text("\n".join(f"dataset-1_{x}" for x in
        ["walk", "run", "dash", "walk-back", "walk-left", "walk-right", "bow", "bye"]))
    (cfg / "style_label.txt").write_text("\n".join(f"dataset-1_{x}" for x in ["normal", "happy", "sad", "angry"]))
    (folder / "index.csv").write_text((bandai_src / "index.csv").read_text())
    assert source_kind(folder) == "folder"
    labels = {}
    again = list(iter_clips(folder, [clip], labels))
    assert again[0][1] == text
    assert labels == {FIRST_IN_ARCHIVE: ("bye", "angry")}


def test_decode_label_and_errors(tmp_path, index):
    assert decode_label({"content": 1, "style": 0}, ["dataset-2_walk", "dataset-2_walk-turn-left"], ["dataset-2_active"]) == (
        "walk-turn-left", "active")
    with pytest.raises(SourceError, match="index.csv"):
        read_index(tmp_path)
    with pytest.raises(SourceError, match="neither"):
        source_kind(tmp_path)
    (tmp_path / "Bandai-Namco-Research-Motiondataset-1" / "data").mkdir(parents=True)
    with pytest.raises(SourceError, match="none of the 1"):
        list(iter_clips(tmp_path, index[:1]))


@pytest.mark.slow
def test_mislabelled_turn_is_captioned_from_the_path(index, bandai_src, tmp_path):
    """dataset-2_walk-turn-right_masculine_006 turns ~260 degrees to the left (streams most of the archive)."""
    from core.data.convert import convert_clip

    clip = next(c for c in index if c.name == "dataset-2_walk-turn-right_masculine_006")
    (_, text), = list(iter_clips(bandai_src, [clip]))
    for d in ("new_joints", "new_joint_vecs"):
        (tmp_path / d).mkdir()
    fields = {**clip.__dict__, "recording": clip.recording}
    settings = {"out": str(tmp_path), "mirror": True, "max_frames": 196, "min_frames": 10, "seed": 0, "captions_per_clip": 4}
    res = convert_clip((fields, text, settings))
    assert "turns 261 degrees to the left" in res["note"] or "to the left" in res["note"]
    plain = next(it for it in res["items"] if it.name == clip.name)
    mirrored = next(it for it in res["items"] if it.name == "M" + clip.name)
    assert all("left" in c and "right" not in c for c in plain.captions)
    assert all("right" in c and "left" not in c for c in mirrored.captions)
    assert np.load(tmp_path / "new_joint_vecs" / f"{clip.name}.npy").shape[1] == 263
