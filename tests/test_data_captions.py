"""Captions from Bandai labels: wording, manner, variety, direction and turns read off the path."""
import csv

import numpy as np
import pytest

from core.data.captions import (
    GAITS,
    GESTURES,
    STYLES,
    CaptionError,
    clip_actions,
    join_actions,
    make_captions,
    mirror_label,
)
from core.data.trajectory import summarize_path


def walking_joints(turn_deg: float, n: int = 120, speed: float = 1.2, move_deg: float = 0.0) -> np.ndarray:
    """A rigid stick figure that walks at `speed` m/s, travelling `move_deg` off its facing, turning evenly."""
    # body in its own frame (facing +Z, left = +X): pelvis, hips, shoulders; the rest at the pelvis
    body = np.zeros((22, 3))
    body[:, 1] = 0.9
    body[1] = [0.1, 0.85, 0]
    body[2] = [-0.1, 0.85, 0]
    body[16] = [0.18, 1.4, 0]
    body[17] = [-0.18, 1.4, 0]
    heading = np.radians(np.linspace(0, turn_deg, n))
    out, pos = [], np.zeros(2)
    for h in heading:
        c, s = np.cos(h), np.sin(h)
        rot = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
        d = h + np.radians(move_deg)
        pos = pos + speed / 20.0 * np.array([np.sin(d), np.cos(d)])
        out.append(body @ rot.T + [pos[0], 0, pos[1]])
    return np.asarray(out, dtype=np.float32)


def test_every_label_in_the_index_has_phrases(bandai_src):
    rows = list(csv.DictReader(open(bandai_src / "index.csv")))
    contents = {r["content"] for r in rows}
    styles = {r["style"] for r in rows}
    assert contents <= set(GESTURES) | set(GAITS)
    assert styles <= set(STYLES)
    assert {mirror_label(c) for c in contents} <= set(GESTURES) | set(GAITS)


def test_style_is_the_manner_and_captions_vary():
    acts = clip_actions("wave-right-hand", "tired", 100)
    caps = make_captions(acts, np.random.default_rng(0), n=4)
    assert caps[0] == "a person waves the right hand in a tired way"
    assert len(set(caps)) == 4
    assert all("right" in c for c in caps)
    assert all(any(m in c for m in STYLES["tired"]) for c in caps)
    assert acts[0].to_json() == {"text": "waves the right hand in a tired way", "verb": "wave", "start": 0, "end": 100}


def test_walk_forward_proudly_from_the_path():
    j = walking_joints(0.0)
    acts = clip_actions("walk", "proud", len(j), summarize_path(j))
    assert [a.verb for a in acts] == ["walk"]
    assert acts[0].text == "walks forward proudly"


def test_turn_read_off_the_path_not_the_label():
    # labelled a right turn but turning 260 degrees to the left (as dataset-2_walk-turn-right_masculine_006)
    j = walking_joints(260.0, n=160)
    path = summarize_path(j)
    assert path.turn_deg == pytest.approx(260.0, abs=3)
    acts = clip_actions("walk-turn-right", "normal", len(j), path)
    text = " ".join(a.text for a in acts)
    assert "left" in text and "right" not in text
    assert "around" in text
    j = walking_joints(-90.0)
    text = " ".join(a.text for a in clip_actions("walk-turn-left", "normal", len(j), summarize_path(j)))
    assert "turns right" in text or "right turn" in text or "to the right" in text


def test_diagonal_and_backward_walks():
    j = walking_joints(0.0, move_deg=45.0)
    assert "diagonally forward to the left" in clip_actions("walk-left", "normal", len(j), summarize_path(j))[0].text
    j = walking_joints(0.0, move_deg=-45.0)
    assert "to the right" in clip_actions("walk-right", "normal", len(j), summarize_path(j))[0].text
    j = walking_joints(0.0, move_deg=180.0)
    assert "backward" in clip_actions("walk-back", "sad", len(j), summarize_path(j))[0].text


def test_a_turn_after_straight_walking_is_two_actions_covering_the_clip():
    straight = walking_joints(0.0, n=60)
    turning = walking_joints(90.0, n=60)
    turning = turning - turning[0, 0] * [1, 0, 1] + straight[-1, 0] * [1, 0, 1]  # continue from the end
    j = np.concatenate([straight, turning[1:]])
    acts = clip_actions("walk-turn-left", "happy", len(j), summarize_path(j))
    assert [a.verb for a in acts] == ["walk", "turn"]
    assert acts[0].start == 0 and acts[0].end == acts[1].start and acts[1].end == len(j)
    assert 50 <= acts[1].start <= 75


def test_multi_action_wording():
    rng = np.random.default_rng(0)
    assert join_actions(["walks forward"], rng) == "walks forward"
    three = {join_actions(["walks forward", "raises both hands", "bows"], np.random.default_rng(s)) for s in range(30)}
    assert "walks forward, then raises both hands, and bows" in three
    for t in three:
        assert t.index("walks") < t.index("raises") < t.index("bows")


def test_mirror_label_and_unknown_labels():
    assert mirror_label("raise-up-left-hand") == "raise-up-right-hand"
    assert mirror_label("walk-turn-right") == "walk-turn-left"
    assert mirror_label("bow") == "bow"
    with pytest.raises(CaptionError, match="unknown content label 'backflip'"):
        clip_actions("backflip", "normal", 50)
    with pytest.raises(CaptionError, match="unknown style label 'sleepy'"):
        clip_actions("bow", "sleepy", 50)
    with pytest.raises(CaptionError, match="root path"):
        clip_actions("walk", "normal", 50)
