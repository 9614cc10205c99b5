"""Captions from Bandai labels: wording, manner, variety, direction and turns read off the path."""
import csv

import numpy as np
import pytest

from core.data import paraphrases as P
from core.data.captions import (
    GAITS,
    GESTURES,
    STYLES,
    SUBJECT_POSSESSIVES,
    SUBJECTS,
    CaptionError,
    clip_actions,
    direction_phrases,
    draw_captions,
    fill_possessive,
    join_actions,
    make_captions,
    mirror_label,
)
from core.data.trajectory import summarize_path
from core.graph import parse, parse_many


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


def test_one_word_manners_also_before_the_verb_and_before_the_hands():
    (act,) = clip_actions("wave-both-hands", "happy", 100)
    texts = [w.text for w in act.choices]
    assert texts[0] == "waves both hands happily"            # caption 0 as before
    assert "happily waves both hands" in texts and "waves happily with both arms" in texts
    assert "is waving both hands happily" in texts and not any(t.startswith("happily is ") for t in texts)
    for text in ("a person happily waves both hands", "a person waves happily with both arms"):
        (a,) = parse(text).actions
        assert a.verb == "wave" and ("ARGM-MNR", "happily") in [(s.role, s.text) for s in a.specifics], text
    (plain,) = clip_actions("wave-both-hands", "chimpira", 100)    # no one-word manner: nothing moved
    first_words = tuple({phrase.split()[0] for _, phrase in P._WAVE})   # the table's own verbs
    assert all(w.text.startswith(first_words) for w in plain.choices)
    assert not any(w.text.startswith("like ") for w in plain.choices)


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
    every = [w.text for a in acts for w in a.choices]   # every wording the captions may draw
    assert len(every) > 100 and all("right" not in w for w in every)
    assert all("left" in w.text for a in acts if a.verb.startswith(("turn", "spin")) for w in a.choices)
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


# ---- human wording: every table phrase and every drawn caption must parse into its actions

def _locomotion_paths():
    """(label, path) pairs covering every direction class, in place, turns and turns around."""
    out = []
    for move in (0.0, 45.0, -45.0, 90.0, -90.0, 135.0, -135.0, 180.0):
        j = walking_joints(0.0, move_deg=move)
        out.append(("walk-left" if move > 0 else "walk-right" if move < 0 else "walk", summarize_path(j)))
    out.append(("walk", summarize_path(walking_joints(0.0, speed=0.1))))   # in place
    for turn in (90.0, -90.0, 180.0, -180.0, 300.0):
        out.append(("walk-turn-left" if turn > 0 else "walk-turn-right", summarize_path(walking_joints(turn, n=160))))
    straight, turning = walking_joints(0.0, n=60), walking_joints(-90.0, n=60)
    turning = turning - turning[0, 0] * [1, 0, 1] + straight[-1, 0] * [1, 0, 1]
    out.append(("walk-turn-right", summarize_path(np.concatenate([straight, turning[1:]]))))  # two actions
    for label in ("run", "dash"):
        out.append((label, summarize_path(walking_joints(0.0, speed=3.0))))
        out.append((label, summarize_path(walking_joints(90.0, speed=3.0, n=160))))
    return out


def _all_wordings():
    """Every (expected verbs, phrase) the tables can produce, manner left out."""
    out = [((v,), p) for table in GESTURES.values() for v, p in table]
    dirs = sorted({d for deg in (0, 45, -45, 90, -90, 135, -135, 180) for d in direction_phrases(deg)} | set(P.IN_PLACE))
    for table in (P.GAITS["walk"], P.GAITS["run"], P.GAITS["dash"], P.SIDESTEPS):
        out += [((v,), p.replace("{dir}", d)) for v, p in table for d in dirs]
    for side in ("left", "right"):
        for make in (P.turns, P.turns_around, P.turns_full):
            out += [((v,), p) for v, p in make(side)]
        out += [(("walk",) + tv, f"walks forward {suffix}") for tv, suffix in P.turning_travel(side)]
    return out


def test_every_table_wording_parses_to_its_verb():
    items = _all_wordings()
    assert len(items) > 1500
    texts = []
    for k, (_, phrase) in enumerate(items):
        subject = SUBJECTS[k % len(SUBJECTS)]
        poss = SUBJECT_POSSESSIVES[subject][k % len(SUBJECT_POSSESSIVES[subject])]
        texts.append(f"{subject} {fill_possessive(phrase, poss)}")
    bad = [(t, list(v), [a.verb for a in g.actions])
           for (v, _), t, g in zip(items, texts, parse_many(texts)) if [a.verb for a in g.actions] != list(v)]
    assert not bad, f"{len(bad)} of {len(items)} wordings misparsed, e.g. {bad[:5]}"


def _sampled_captions(seed: int = 0):
    """(content, caption, expected verbs) drawn as the build draws them, single clips and sequences."""
    rng = np.random.default_rng(seed)
    styles = sorted(STYLES)
    out = []
    for k, content in enumerate(sorted(GESTURES)):
        for style in (styles[k % len(styles)], styles[(k + 7) % len(styles)], "normal"):
            acts = clip_actions(content, style, 80)
            out += [(content, c, v) for c, v in draw_captions(acts, rng, 4)]
    for k, (content, path) in enumerate(_locomotion_paths()):
        acts = clip_actions(content, styles[k % len(styles)], 150, path)
        out += [(content, c, v) for c, v in draw_captions(acts, rng, 6)]
    paths = _locomotion_paths()
    labels = sorted(GESTURES)
    for k in range(50):   # sequences as compositions word them: a manner only where the style changes
        acts, prev_style = [], None
        for _ in range(int(rng.integers(2, 4))):
            style = styles[int(rng.integers(len(styles)))]
            if rng.random() < 0.5:
                content, path = paths[int(rng.integers(len(paths)))]
                new = clip_actions(content, style, 150, path, manner=style != prev_style)
            else:
                content = labels[int(rng.integers(len(labels)))]
                new = clip_actions(content, style, 80, manner=style != prev_style)
            acts += new
            prev_style = style
        out += [("sequence", c, v) for c, v in draw_captions(acts, rng, 3)]
    return out


def test_sampled_captions_parse_into_their_actions():
    # three draws pooled: one draw holds 150 sequences, so one misparse moves its rate 0.007
    samples = [s for seed in range(3) for s in _sampled_captions(seed)]
    assert len(samples) > 1350
    graphs = parse_many([c for _, c, _ in samples])
    right = np.array([[a.verb for a in g.actions] == v for (_, _, v), g in zip(samples, graphs)])
    single = np.array([k != "sequence" for k, _, _ in samples])
    bad = [(c, v, [a.verb for a in g.actions]) for (_, c, v), g, ok in zip(samples, graphs, right) if not ok]
    # spaCy's small model sometimes tags a rarer verb after "human" as a noun and hangs its words
    # on the next verb ("the human first marches forwards ..., then turns right" -> turn, turn):
    # a bound, measured at 0.999 (one clip) and 0.98 (sequences of 2-5 actions) over 6 seeds;
    # seeds 0-2 pooled, sequences: 0.971 with the caption tables of the morning of 2026-12-21, 0.967 with the
    # later wave wordings of that day (other captions drawn; the misses lost the action after "then <adverb> <verb>",
    # whichever verb came before it), 0.976 since the parser reads "then (adverbs) <verb>s" as a verb
    # (2026-12-21; the bound back at 0.97, after the wave wordings had needed 0.965)
    assert right[single].mean() >= 0.995, f"single-clip parse accuracy {right[single].mean():.3f}; e.g. {bad[:5]}"
    assert right[~single].mean() >= 0.97, f"sequence parse accuracy {right[~single].mean():.3f}; e.g. {bad[:5]}"
    for (_, c, _), g in zip(samples, graphs):   # sequences keep their order
        assert all(r == "then" for _, _, r in g.order if " while " not in c), c


@pytest.mark.parametrize("content", ["raise-up-left-hand", "raise-up-right-hand", "wave-left-hand", "wave-right-hand"])
def test_hand_side_always_spelled_out_and_mirrored(content):
    side = "left" if "left" in content else "right"
    other = {"left": "right", "right": "left"}[side]
    for label, want, avoid in ((content, side, other), (mirror_label(content), other, side)):
        acts = clip_actions(label, "happy", 60)
        wordings = [w.text for w in acts[0].choices]
        assert len(wordings) > 60
        assert all(want in w and avoid not in w for w in wordings)
        caps = make_captions(acts, np.random.default_rng(3), 12)
        assert all(want in c and avoid not in c for c in caps)


@pytest.mark.parametrize("content", ["raise-up-both-hands", "wave-both-hands"])
def test_both_hands_say_both_or_two(content):
    (act,) = clip_actions(content, "normal", 60)
    assert all(("both" in w.text or "two" in w.text) and "left" not in w.text and "right" not in w.text
               for w in act.choices)


def test_possessives_agree_with_the_subject():
    acts = clip_actions("raise-up-right-hand", "proud", 60)
    for seed in range(40):
        for cap in make_captions(acts, np.random.default_rng(seed), 4):
            assert "{" not in cap
            if cap.startswith(("a man ", "the man ", "a guy ")):
                assert " her " not in cap and " their " not in cap
            if cap.startswith(("a woman ", "the woman ")):
                assert " his " not in cap and " their " not in cap


def test_verb_synonyms_reach_the_captions():
    """The words users write (and KIT-ML describers use) are in the training captions."""
    path = summarize_path(walking_joints(0.0))
    drawn = {c for s in range(200) for c in make_captions(clip_actions("walk", "normal", 120, path),
                                                          np.random.default_rng(s), 4)}
    for word in ("strolls", "ambles", "marches", "paces", "wanders", "treads", "saunters", "steps"):
        assert any(word in c for c in drawn), word
    bows = {w.text for w in clip_actions("bow", "normal", 90)[0].choices}
    assert {"bows", "takes a deep bow", "bends forward at the waist"} <= bows
    raises = " ".join(w.text for w in clip_actions("raise-up-left-hand", "normal", 60)[0].choices)
    for phrase in ("lifts", "puts up", "holds up", "reaches up with", "throws", "sticks", "above {poss} head"):
        assert phrase in raises, phrase
    walks = {w.verb for w in clip_actions("walk", "normal", 120, path)[0].choices}
    assert {"walk", "stroll", "amble", "march"} <= walks   # the user's verb, not a canonical one
