"""Captions from Bandai-Namco content and style labels (and from what the root really does).

A caption is a subject plus one or more local actions, each in the third person with the style
as its manner: "a person walks forward proudly", "someone waves their right hand in a tired
way", "a man strolls straight ahead, then lifts both of his arms into the air, and takes a deep
bow". Wording is drawn from the phrase tables of `paraphrases` (verb synonyms, hands or arms,
possessives that agree with the subject, KIT-ML-like frames), so each clip gets several
differently worded captions. A phrase may hold `{poss}`, filled per caption from its subject.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .paraphrases import (BACKWARD, DEFAULT_POSSESSIVE, FORWARD, GAITS, GESTURES, IN_PLACE, SIDESTEPS,
                          STYLES, SUBJECT_POSSESSIVES, TURN_JOINS, WALK_CONTENTS, diagonal_backward,
                          diagonal_forward, sideways, turning_travel, turns, turns_around, turns_full)
from .trajectory import PathSummary

SUBJECTS = list(SUBJECT_POSSESSIVES)  # SUBJECTS[0] ("a person") words caption 0

LOCOMOTION = set(GAITS)
# every verb a turn is worded with: a turn is always the end of a locomotion clip that turns
# (clip_actions splits it off its walk), never a clip of its own
TURN_VERBS = frozenset(
    {v for side in ("left", "right") for f in (turns, turns_around, turns_full) for v, _ in f(side)}
    | {v for side in ("left", "right") for vs, _ in turning_travel(side) for v in vs})
TURN_MIN_DEG = 35.0  # below this a heading change is drift, not a turn
MOVE_MIN_M = 0.5  # a locomotion clip that travels less is captioned as stepping in place


class CaptionError(ValueError):
    """A content or style label that the phrase tables do not know."""


class Wording(NamedTuple):
    """One wording of an action: its verb, its phrase (may hold `{poss}`) and the verbs that
    `core.graph.parse` reads off it (two for "walks forward and turns left")."""

    verb: str
    text: str
    parsed: tuple[str, ...]


def _wording(choice) -> Wording:
    return choice if isinstance(choice, Wording) else Wording(choice[0], choice[1], (choice[0],))


@dataclass
class Action:
    """One local action: the verb, its third-person phrase (manner included) and its frames."""

    verb: str
    text: str
    start: int
    end: int  # exclusive
    choices: list[Wording] = field(default_factory=list, repr=False)  # alternative wordings

    def to_json(self) -> dict:
        return {"text": self.text, "verb": self.verb, "start": int(self.start), "end": int(self.end)}


def mirror_label(content: str) -> str:
    """The content label of the left/right mirrored clip."""
    swap = {"left": "right", "right": "left"}
    return "-".join(swap.get(p, p) for p in content.split("-"))


def direction_phrases(move_deg: float) -> list[str]:
    """Travel direction relative to the body's facing (0 forward, +90 left, 180 back)."""
    a, side = abs(move_deg), ("left" if move_deg > 0 else "right")
    if a < 25:
        return list(FORWARD)
    if a < 65:
        return diagonal_forward(side)
    if a < 115:
        return sideways(side)
    if a < 155:
        return diagonal_backward(side)
    return list(BACKWARD)


def turn_phrases(turn_deg: float) -> list[tuple[str, str]]:
    """(verb, phrase) for a heading change; empty when there is no real turn."""
    a, side = abs(turn_deg), ("left" if turn_deg > 0 else "right")
    if a < TURN_MIN_DEG:
        return []
    if a < 135:
        return turns(side)
    if a < 225:
        return turns_around(side)
    return turns_full(side)


def fill_possessive(phrase: str, poss: str = DEFAULT_POSSESSIVE) -> str:
    """'raises {poss} right hand' -> 'raises his right hand'."""
    return phrase.replace("{poss}", poss)


def _action(choices: list, start: int, end: int) -> Action:
    words = [_wording(c) for c in choices]
    return Action(words[0].verb, fill_possessive(words[0].text), start, end, words)


def _manners(style: str) -> list[str]:
    if style not in STYLES:
        raise CaptionError(f"unknown style label {style!r}; add it to core.data.paraphrases.STYLES")
    return STYLES[style]


_PREPOSITIONS = frozenset("with to toward towards into in on at across around along over under through from".split())


def _moved_adverb(text: str, adverb: str) -> list[str]:
    """Where else describers put a one-word manner: before the verb ("proudly waves the left hand")
    and, before a prepositional phrase, right after it ("waves wildly with both arms")."""
    words = text.split()
    if not words or words[0] == "is":
        return []
    out = [f"{adverb} {text}"]
    if len(words) > 1 and words[1] in _PREPOSITIONS:
        out.append(" ".join([words[0], adverb, *words[1:]]))
    return out


def _with_manner(phrases: list, manners: list[str]) -> list[Wording]:
    words = list(map(_wording, phrases))
    end = [w._replace(text=f"{w.text} {m}".strip()) for w in words for m in manners]
    moved = [w._replace(text=t) for w in words for m in dict.fromkeys(manners)
             if m.endswith("ly") and " " not in m for t in _moved_adverb(w.text, m)]
    return end + [w for w in moved if w not in end]   # the end position first: caption 0 is unchanged


def clip_actions(
    content: str, style: str, n_frames: int, path: PathSummary | None = None, manner: bool = True
) -> list[Action]:
    """The local actions of one clip (or window), worded from its labels and, for locomotion, its path.

    A locomotion clip that turns after a stretch of straight travel becomes two actions, split
    where the turn gets under way; a turn from the first frames is one "walks ... and turns" action.
    `manner=False` leaves the style out of the wording (a composition says it once per style run).
    """
    manners = _manners(style) if manner else [""]
    if content in GESTURES:
        return [_action(_with_manner(GESTURES[content], manners), 0, n_frames)]
    if content not in GAITS:
        raise CaptionError(f"unknown content label {content!r}; add it to core.data.paraphrases.GESTURES or GAITS")
    if path is None:
        raise CaptionError(f"locomotion clip ({content}) needs its root path to be captioned")
    moves = locomotion_phrases(content, path)
    turn = turn_phrases(path.turn_deg)
    if not turn:
        return [_action(_with_manner(moves, manners), 0, n_frames)]
    split = path.turn_start
    if split >= 10 and n_frames - split >= 10:
        return [_action(_with_manner(moves, manners), 0, split), _action(turn, split, n_frames)]
    both = [Wording(mv, j.format(mp, tp), (mv, tv)) for mv, mp in moves for tv, tp in turn for j in TURN_JOINS]
    if abs(path.turn_deg) < 135:
        side = "left" if path.turn_deg > 0 else "right"
        both += [Wording(mv, f"{mp} {suffix}", (mv, *tv)) for mv, mp in moves for tv, suffix in turning_travel(side)]
    # the first wording stays "walks ... and turns ..." (caption 0 of older builds)
    return [_action(_with_manner(both, manners), 0, n_frames)]


def locomotion_phrases(content: str, path: PathSummary) -> list[tuple[str, str]]:
    """(verb, phrase) for the travel of a locomotion clip: gait verb + direction read off the path."""
    gaits = list(GAITS[content])
    if path.distance < MOVE_MIN_M:
        dirs = list(IN_PLACE)
    else:
        dirs = direction_phrases(path.move_deg)
        if content in WALK_CONTENTS and 65 <= abs(path.move_deg) < 115:
            gaits += SIDESTEPS
    return [(v, p.replace("{dir}", d)) for v, p in gaits for d in dirs]


def join_actions(texts: list[str], rng: np.random.Generator) -> str:
    """'A', 'A, then B', 'A, then B, and C' and other orderly wordings of a sequence."""
    if len(texts) == 1:
        return texts[0]
    if len(texts) == 2:
        forms = ["{0}, then {1}", "{0} and then {1}", "{0}, after that {1}", "first {0}, then {1}"]
        return forms[rng.integers(len(forms))].format(*texts)
    head, last = texts[:-1], texts[-1]
    style = rng.integers(3)
    if style == 0:
        return ", then ".join(head) + f", and {last}"
    if style == 1:
        return ", ".join(head) + f", and then {last}"
    return f"first {head[0]}, " + "".join(f"then {t}, " for t in head[1:]) + f"and finally {last}"


def make_captions(actions: list[Action], rng: np.random.Generator, n: int = 4) -> list[str]:
    """Up to `n` distinct captions of the action sequence, each a differently drawn wording.

    The first caption uses each action's first wording, so `Action.text` matches caption 0.
    """
    return [cap for cap, _ in draw_captions(actions, rng, n)]


def draw_captions(actions: list[Action], rng: np.random.Generator, n: int = 4) -> list[tuple[str, list[str]]]:
    """`make_captions` with, for each caption, the verbs the parser should read off it, in order."""
    seen: dict[str, list[str]] = {}
    tries = 0
    while len(seen) < n and tries < 12 * n:
        first = tries == 0
        tries += 1
        subject = SUBJECTS[0] if first else SUBJECTS[rng.integers(len(SUBJECTS))]
        options = SUBJECT_POSSESSIVES[subject]
        poss = DEFAULT_POSSESSIVE if first else options[rng.integers(len(options))]
        picked = [_wording((a.verb, a.text)) if not a.choices else
                  a.choices[0] if first else a.choices[rng.integers(len(a.choices))] for a in actions]
        texts = [a.text if first else fill_possessive(w.text, poss) for a, w in zip(actions, picked)]
        cap = f"{subject} {join_actions(texts, rng)}"
        if cap not in seen:
            seen[cap] = [v for w in picked for v in w.parsed]
    return list(seen.items())
