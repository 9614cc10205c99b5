"""Captions from Bandai-Namco content and style labels (and from what the root really does).

A caption is a subject plus one or more local actions, each in the third person with the style
as its manner: "a person walks forward proudly", "someone waves their right hand in a tired
way", "a person walks forward, then raises both hands, and bows". Wording is drawn from phrase
tables so each clip gets several differently worded captions.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .trajectory import PathSummary

SUBJECTS = ["a person", "someone", "the person", "a character", "a figure", "a human"]

# content label -> list of (verb lemma, third-person phrase); `{side}` is filled with left/right
GESTURES: dict[str, list[tuple[str, str]]] = {
    "bow": [("bow", "bows"), ("bow", "bows politely"), ("bow", "bows from the waist"), ("bow", "bows deeply")],
    "bye": [("wave", "waves goodbye"), ("wave", "waves a hand to say goodbye"), ("wave", "waves goodbye with one hand")],
    "byebye": [
        ("wave", "waves bye-bye"),
        ("wave", "waves goodbye, moving a hand from side to side"),
        ("say", "says bye-bye with a wave of the hand"),
    ],
    "guide": [
        ("guide", "guides someone with a sweeping arm gesture"),
        ("show", "shows the way with an open hand"),
        ("gesture", "gestures the way with one arm"),
    ],
    "respond": [("respond", "responds with a gesture"), ("reply", "replies with a hand gesture"), ("respond", "responds to someone")],
    "call": [("call", "calls out to someone"), ("call", "calls someone over"), ("beckon", "beckons someone to come")],
    "punch": [("punch", "punches"), ("throw", "throws punches"), ("punch", "punches forward with the fists")],
    "kick": [("kick", "kicks"), ("kick", "kicks with one leg"), ("throw", "throws a kick")],
    "slash": [
        ("slash", "slashes as if holding a sword"),
        ("swing", "swings an imaginary sword"),
        ("slash", "makes slashing strikes with the arms"),
    ],
    "dance-short": [("dance", "dances"), ("dance", "does a short dance"), ("dance", "dances to a rhythm")],
    "dance-long": [("dance", "dances"), ("dance", "performs a dance"), ("dance", "dances to a rhythm")],
    "raise-up-both-hands": [
        ("raise", "raises both hands"),
        ("raise", "raises both arms up"),
        ("lift", "lifts both hands above the head"),
        ("put up", "puts both hands up"),
    ],
    "raise-up-left-hand": [
        ("raise", "raises the left hand"),
        ("raise", "raises their left hand"),
        ("lift", "lifts the left arm up"),
        ("put up", "puts the left hand up"),
    ],
    "raise-up-right-hand": [
        ("raise", "raises the right hand"),
        ("raise", "raises their right hand"),
        ("lift", "lifts the right arm up"),
        ("put up", "puts the right hand up"),
    ],
    "wave-both-hands": [("wave", "waves both hands"), ("wave", "waves with both arms"), ("wave", "waves both hands in the air")],
    "wave-left-hand": [("wave", "waves the left hand"), ("wave", "waves their left hand"), ("wave", "waves with the left hand")],
    "wave-right-hand": [("wave", "waves the right hand"), ("wave", "waves their right hand"), ("wave", "waves with the right hand")],
}

# locomotion content -> gait verb forms (lemma, third person); the direction comes from the path
GAITS: dict[str, list[tuple[str, str]]] = {
    "walk": [("walk", "walks")],
    "walk-back": [("walk", "walks")],
    "walk-left": [("walk", "walks")],
    "walk-right": [("walk", "walks")],
    "walk-turn-left": [("walk", "walks")],
    "walk-turn-right": [("walk", "walks")],
    "run": [("run", "runs"), ("jog", "jogs")],
    "dash": [("dash", "dashes"), ("sprint", "sprints")],
}

# style label -> manners; "" = no manner (normal clips are mostly captioned plainly)
STYLES: dict[str, list[str]] = {
    "normal": ["", "", "normally"],
    "active": ["energetically", "in an energetic way", "actively"],
    "angry": ["angrily", "in an angry way", "furiously"],
    "childish": ["in a childish way", "like a child", "playfully like a child"],
    "chimpira": ["like a thug", "in a swaggering, thuggish way", "with a cocky swagger"],
    "feminine": ["in a feminine way", "femininely", "gracefully in a feminine manner"],
    "giant": ["like a giant", "heavily like a giant", "in a big, lumbering way"],
    "happy": ["happily", "cheerfully", "in a happy way"],
    "masculinity": ["in a masculine way", "in a manly way", "with masculine confidence"],
    "masculine": ["in a masculine way", "in a manly way", "with masculine confidence"],
    "musical": ["theatrically, like in a musical", "in a musical, showy way", "with theatrical flair"],
    "not-confident": ["timidly", "without confidence", "hesitantly"],
    "old": ["like an old person", "in an elderly way", "slowly like an old man"],
    "elderly": ["like an elderly person", "in an elderly way", "like an old person"],
    "proud": ["proudly", "in a proud way", "with pride"],
    "sad": ["sadly", "in a sad way", "sorrowfully"],
    "tired": ["in a tired way", "wearily", "tiredly"],
    "exhausted": ["as if exhausted", "in an exhausted way", "wearily"],
    "youthful": ["youthfully", "in a youthful way", "with youthful energy"],
}

LOCOMOTION = set(GAITS)
TURN_MIN_DEG = 35.0  # below this a heading change is drift, not a turn
MOVE_MIN_M = 0.5  # a locomotion clip that travels less is captioned as stepping in place


class CaptionError(ValueError):
    """A content or style label that the phrase tables do not know."""


@dataclass
class Action:
    """One local action: the verb, its third-person phrase (manner included) and its frames."""

    verb: str
    text: str
    start: int
    end: int  # exclusive
    choices: list[tuple[str, str]] = field(default_factory=list, repr=False)  # alternative wordings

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
        return ["forward", "straight ahead", "forwards"]
    if a < 65:
        return [f"diagonally forward to the {side}", f"forward and to the {side}", f"diagonally to the {side}"]
    if a < 115:
        return [f"sideways to the {side}", f"to the {side} side", f"sideways to their {side}"]
    if a < 155:
        return [f"diagonally backward to the {side}", f"backward and to the {side}"]
    return ["backward", "backwards"]


def turn_phrases(turn_deg: float) -> list[tuple[str, str]]:
    """(verb, phrase) for a heading change; empty when there is no real turn."""
    a, side = abs(turn_deg), ("left" if turn_deg > 0 else "right")
    if a < TURN_MIN_DEG:
        return []
    if a < 135:
        return [("turn", f"turns {side}"), ("turn", f"turns to the {side}"), ("turn", f"makes a {side} turn")]
    if a < 225:
        return [("turn", f"turns around to the {side}"), ("turn", f"turns around to their {side}")]
    return [("turn", f"turns all the way around to the {side}"), ("turn", f"makes a full turn to the {side}")]


def _manners(style: str) -> list[str]:
    if style not in STYLES:
        raise CaptionError(f"unknown style label {style!r}; add it to core.data.captions.STYLES")
    return STYLES[style]


def _with_manner(phrases: list[tuple[str, str]], manners: list[str]) -> list[tuple[str, str]]:
    return [(v, f"{p} {m}".strip()) for v, p in phrases for m in manners]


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
        choices = _with_manner(GESTURES[content], manners)
        return [Action(choices[0][0], choices[0][1], 0, n_frames, choices)]
    if content not in GAITS:
        raise CaptionError(f"unknown content label {content!r}; add it to core.data.captions.GESTURES or GAITS")
    if path is None:
        raise CaptionError(f"locomotion clip ({content}) needs its root path to be captioned")
    gaits = GAITS[content]
    if path.distance < MOVE_MIN_M:
        moves = [(v, f"{p} in place") for v, p in gaits]
    else:
        moves = [(v, f"{p} {d}") for v, p in gaits for d in direction_phrases(path.move_deg)]
    turns = turn_phrases(path.turn_deg)
    if not turns:
        choices = _with_manner(moves, manners)
        return [Action(choices[0][0], choices[0][1], 0, n_frames, choices)]
    split = path.turn_start
    if split >= 10 and n_frames - split >= 10:
        first = _with_manner(moves, manners)
        second = turns
        return [
            Action(first[0][0], first[0][1], 0, split, first),
            Action(second[0][0], second[0][1], split, n_frames, second),
        ]
    both = [(mv, f"{mp} and {tp}") for mv, mp in moves for _, tp in turns]
    choices = _with_manner(both, manners)
    return [Action(choices[0][0], choices[0][1], 0, n_frames, choices)]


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
    seen: list[str] = []
    tries = 0
    while len(seen) < n and tries < 12 * n:
        first = tries == 0
        tries += 1
        subject = SUBJECTS[0] if first else SUBJECTS[rng.integers(len(SUBJECTS))]
        texts = [a.text if first or not a.choices else a.choices[rng.integers(len(a.choices))][1] for a in actions]
        cap = f"{subject} {join_actions(texts, rng)}"
        if cap not in seen:
            seen.append(cap)
    return seen
