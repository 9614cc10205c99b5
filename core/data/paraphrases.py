"""Phrase tables for the Bandai captions: human wordings of each content and style label.

The wordings follow the patterns real describers use in KIT-ML ("waves with the right hand",
"raises both arms above his head", "takes a few steps forward", "makes a left turn", "takes a
deep bow"), widened with verb synonyms so a user's own verb ("strolls", "lifts", "bends forward
at the waist") is one the model has read. Placeholders: `{dir}` a travel direction (filled from
the root path), `{poss}` a possessive that agrees with the caption's subject (his / her / their /
its). The side of a hand is always spelled out from the label, so a mirrored clip (its label
swapped by `mirror_label`) gets the other side in every wording.

Each entry is (verb, phrase): the verb is what `core.graph.parse` reads off the phrase (the
user's own verb, particle included: "put up", "hold up"), which the add-on shows as a slider.
Held-out probe wordings (core/eval/probes.py) are kept out of these tables on purpose.
"""
from __future__ import annotations

# subject -> possessives that agree with it (KIT-ML describers write "a person ... his", "its")
SUBJECT_POSSESSIVES: dict[str, tuple[str, ...]] = {
    "a person": ("their", "his", "her"),
    "someone": ("their", "his"),
    "the person": ("their", "his", "her"),
    "a man": ("his",),
    "a woman": ("her",),
    "the man": ("his",),
    "the woman": ("her",),
    "a human": ("its", "his", "their"),
    "the human": ("its", "his"),
    "a character": ("their", "his", "her"),
    "a figure": ("its", "their"),
    "somebody": ("their", "his"),
    "a guy": ("his",),
    "an actor": ("his",),
    "the subject": ("its", "their"),
}
DEFAULT_POSSESSIVE = "their"  # Action.text (the stored action wording) uses this one

# ---- locomotion: `{dir}` is the travel direction ("forward", "sideways to the left", "in place")
_WALK = [
    ("walk", "walks {dir}"),
    ("stroll", "strolls {dir}"),
    ("walk", "is walking {dir}"),
    ("pace", "paces {dir}"),
    ("amble", "ambles {dir}"),
    ("march", "marches {dir}"),
    ("tread", "treads {dir}"),
    ("wander", "wanders {dir}"),
    ("saunter", "saunters {dir}"),
    ("trudge", "trudges {dir}"),
    ("step", "takes several steps {dir}"),
    ("step", "takes small steps {dir}"),
    ("walk", "walks a few steps {dir}"),
    ("walk", "walks {dir} at a steady pace"),
    ("stroll", "is strolling {dir}"),
]
_RUN = [
    ("run", "runs {dir}"),
    ("jog", "jogs {dir}"),
    ("run", "is running {dir}"),
    ("jog", "is jogging {dir}"),
    ("trot", "trots {dir}"),
    ("run", "runs {dir} at an easy pace"),
    ("jog", "jogs a few steps {dir}"),
]
_DASH = [
    ("dash", "dashes {dir}"),
    ("sprint", "sprints {dir}"),
    ("race", "races {dir}"),
    ("run", "runs {dir} at full speed"),
    ("rush", "rushes {dir}"),
    ("run", "runs {dir} very fast"),
    ("sprint", "is sprinting {dir}"),
]
GAITS: dict[str, list[tuple[str, str]]] = {
    "walk": _WALK, "walk-back": _WALK, "walk-left": _WALK, "walk-right": _WALK,
    "walk-turn-left": _WALK, "walk-turn-right": _WALK, "run": _RUN, "dash": _DASH,
}
# extra wordings for a walk whose travel is sideways ({dir} = "to the left" ...)
SIDESTEPS: list[tuple[str, str]] = [("sidestep", "sidesteps {dir}"), ("shuffle", "shuffles {dir}")]
WALK_CONTENTS = frozenset(c for c, g in GAITS.items() if g is _WALK)

FORWARD = ["forward", "straight ahead", "forwards", "straight forward", "in a straight line"]
BACKWARD = ["backward", "backwards", "in reverse"]
IN_PLACE = ["in place", "on the spot"]


def diagonal_forward(side: str) -> list[str]:
    return [f"diagonally forward to the {side}", f"forward and to the {side}", f"diagonally to the {side}",
            f"forward at an angle to the {side}"]


def sideways(side: str) -> list[str]:
    return [f"sideways to the {side}", f"to the {side} side", f"sideways to {{poss}} {side}", f"to the {side}",
            f"sideways toward the {side}"]


def diagonal_backward(side: str) -> list[str]:
    return [f"diagonally backward to the {side}", f"backward and to the {side}", f"backwards to the {side}"]


def turns(side: str) -> list[tuple[str, str]]:
    return [
        ("turn", f"turns {side}"), ("turn", f"turns to the {side}"), ("turn", f"makes a {side} turn"),
        ("turn", f"turns to {{poss}} {side}"), ("turn", f"takes a {side} turn"), ("turn", f"turns toward the {side}"),
        ("veer", f"veers {side}"), ("veer", f"veers toward the {side}"), ("curve", f"curves to the {side}"),
        ("pivot", f"pivots to the {side}"), ("turn", f"does a quarter turn to the {side}"),
    ]


def turns_around(side: str) -> list[tuple[str, str]]:
    return [
        ("turn around", f"turns around to the {side}"), ("turn around", f"turns around to {{poss}} {side}"),
        ("turn", f"makes a half turn to the {side}"), ("turn", f"makes a turn to the {side}"),
        ("spin around", f"spins around to the {side}"),
    ]


def turns_full(side: str) -> list[tuple[str, str]]:
    return [
        ("turn around", f"turns all the way around to the {side}"), ("turn", f"makes a full turn to the {side}"),
        ("turn", f"turns in a full circle to the {side}"), ("spin around", f"spins all the way around to the {side}"),
    ]


# how a walk and its turn are joined inside one action ("walks forward and turns left")
TURN_JOINS = ["{0} and {1}", "{0} and then {1}", "{0}, then {1}"]


def turning_travel(side: str) -> list[tuple[tuple[str, ...], str]]:
    """KIT-ML's other wordings of a walk that turns as it goes: (verbs the parser reads, suffix)."""
    return [(("turn",), f"while turning {side}"), (("turn",), f"while turning to the {side}"),
            ((), f"in a {side} curve"), ((), f"in a curve to the {side}"), ((), f"along a {side} bend")]

# ---- gestures: raise / wave with a side; `{obj}` is the hand or arm
def _hands(side: str) -> list[str]:
    return [f"the {side} hand", f"{{poss}} {side} hand", f"the {side} arm", f"{{poss}} {side} arm"]


_BOTH_HANDS = ["both hands", "both arms", "both {poss} hands", "both of {poss} arms", "two hands",
               "both of {poss} hands", "both {poss} arms"]

_RAISE = [
    ("raise", "raises {obj}"),
    ("raise", "raises {obj} upward"),
    ("raise", "raises {obj} above {poss} head"),
    ("raise", "raises {obj} over {poss} head"),
    ("raise", "raises {obj} into the air"),
    ("raise", "raises {obj} high"),
    ("raise", "raises {obj} straight up"),
    ("lift", "lifts {obj}"),
    ("lift", "lifts {obj} above {poss} head"),
    ("lift", "lifts {obj} into the air"),
    ("lift", "lifts {obj} high"),
    ("put up", "puts {obj} up"),
    ("put up", "puts up {obj}"),
    ("put", "puts {obj} in the air"),
    ("hold up", "holds up {obj}"),
    ("hold", "holds {obj} high in the air"),
    ("reach up", "reaches up with {obj}"),
    ("stick", "sticks {obj} high in the air"),
    ("stick", "sticks {obj} in the air"),
    ("throw", "throws {obj} into the air"),
    ("stretch", "stretches {obj} upward"),
    ("extend", "extends {obj} upward"),
    ("raise", "is raising {obj}"),
]
_WAVE = [
    ("wave", "waves {obj}"),
    ("wave", "waves with {obj}"),
    ("wave", "waves {obj} in greeting"),
    ("wave", "waves hello with {obj}"),
    ("wave", "waves {obj} from side to side"),
    ("wave", "waves {obj} back and forth"),
    ("wave", "waves {obj} above {poss} head"),
    ("wave", "waves to someone with {obj}"),
    ("wave", "waves {obj} in the air"),
    ("wave", "waves using {obj}"),
    ("wave", "is waving {obj}"),
    ("wave", "gives a wave with {obj}"),
    ("greet", "greets someone by waving {obj}"),
    ("wave", "waves {obj} to say hello"),
    # Other describers' words for the same swing (2026-12-21): KIT-ML's own wave
    # descriptions ("makes a waving motion", "waves twice", "waves goodbye") and verbs of a
    # side-to-side hand movement, so a wave is not only the word "wave" (docs/MODEL_NOTES.md).
    ("make", "makes a waving motion with {obj}"),
    ("perform", "performs a waving motion with {obj}"),
    ("wave", "waves a few times with {obj}"),
    ("wave", "waves twice with {obj}"),
    ("wave", "waves goodbye with {obj}"),
    ("shake", "shakes {obj} from side to side"),
    ("swing", "swings {obj} back and forth overhead"),
    ("wiggle", "wiggles {obj}"),
    ("wiggle", "wiggles {obj} in the air"),
]


def _fill(table: list[tuple[str, str]], objects: list[str]) -> list[tuple[str, str]]:
    return [(v, p.replace("{obj}", o)) for v, p in table for o in objects]


def _first(plain: list[tuple[str, str]], rest: list[tuple[str, str]]) -> list[tuple[str, str]]:
    """The old plain wordings first (caption 0 stays as it was), then the rest without repeats."""
    return plain + [c for c in rest if c not in plain]


GESTURES: dict[str, list[tuple[str, str]]] = {
    "bow": [
        ("bow", "bows"), ("bow", "bows politely"), ("bow", "bows from the waist"), ("bow", "bows deeply"),
        ("bow down", "bows down"), ("bow", "bows forward"), ("bow", "bows {poss} head and upper body"),
        ("bow", "takes a deep bow"), ("bow", "takes a small bow"), ("bow", "makes a deep bow"),
        ("bow", "performs a bow"), ("bow", "gives a polite bow"), ("bow", "bows respectfully"),
        ("bow", "bows slightly"), ("bow", "bows in greeting"), ("bend", "bends forward at the waist"),
        ("bend", "bends {poss} upper body forward"), ("bend", "bends forward in a bow"),
        ("bow", "does a ninety degree bow"), ("bow", "is bowing"), ("lean", "leans forward from the hips in a bow"),
    ],
    "bye": [
        ("wave", "waves goodbye"), ("wave", "waves a hand to say goodbye"), ("wave", "waves goodbye with one hand"),
        ("wave", "waves bye with one hand"), ("wave", "waves goodbye to someone"),
        ("wave", "gives a goodbye wave"), ("wave", "is waving goodbye"), ("wave", "waves a hand in farewell"),
    ],
    "byebye": [
        ("wave", "waves bye-bye"),
        ("wave", "waves goodbye by moving a hand from side to side"),
        ("say", "says bye-bye with a wave of the hand"),
        ("wave", "waves bye-bye eagerly with a hand"), ("wave", "waves goodbye again and again"),
        ("wave", "waves a hand from side to side for bye-bye"), ("say", "says goodbye with a wave"),
    ],
    "guide": [
        ("guide", "guides someone with a sweep of the arm"),
        ("show", "shows the way with an open hand"),
        ("gesture", "gestures the way with one arm"),
        ("point", "points the way with an open hand"), ("guide", "guides someone along with one arm"),
        ("show", "shows someone the way with a sweep of the arm"),
    ],
    "respond": [("respond", "responds with a gesture"), ("reply", "replies with a hand gesture"),
                ("respond", "responds to someone"), ("reply", "replies to someone with a gesture")],
    "call": [("call out", "calls out to someone"), ("call", "calls to someone"), ("beckon", "beckons someone to come"),
             ("beckon", "beckons someone closer with a hand")],
    "punch": [("punch", "punches"), ("throw", "throws punches"), ("punch", "punches forward with the fists"),
              ("punch", "punches the air"), ("box", "boxes with the fists")],
    "kick": [("kick", "kicks"), ("kick", "kicks with one leg"), ("throw", "throws a kick"), ("kick", "kicks forward")],
    "slash": [
        ("slash", "slashes with an imaginary sword"),
        ("swing", "swings an imaginary sword"),
        ("slash", "makes slashing strikes with the arms"),
    ],
    "dance-short": [("dance", "dances"), ("dance", "does a short dance"), ("dance", "dances to a rhythm"),
                    ("dance", "dances briefly")],
    "dance-long": [("dance", "dances"), ("dance", "dances for a long time"), ("dance", "dances to a rhythm"),
                   ("dance", "dances for a while")],
    "raise-up-both-hands": _first(
        [("raise", "raises both hands"), ("raise", "raises both arms upward"), ("lift", "lifts both hands above the head"),
         ("put up", "puts both hands up")],
        _fill(_RAISE, _BOTH_HANDS)),
    "raise-up-left-hand": _first(
        [("raise", "raises the left hand"), ("raise", "raises {poss} left hand"), ("lift", "lifts the left arm"),
         ("put up", "puts the left hand up")],
        _fill(_RAISE, _hands("left"))),
    "raise-up-right-hand": _first(
        [("raise", "raises the right hand"), ("raise", "raises {poss} right hand"), ("lift", "lifts the right arm"),
         ("put up", "puts the right hand up")],
        _fill(_RAISE, _hands("right"))),
    "wave-both-hands": _first(
        [("wave", "waves both hands"), ("wave", "waves with both arms"), ("wave", "waves both hands in the air")],
        _fill(_WAVE, _BOTH_HANDS)),
    "wave-left-hand": _first(
        [("wave", "waves the left hand"), ("wave", "waves {poss} left hand"), ("wave", "waves with the left hand")],
        _fill(_WAVE, _hands("left"))),
    "wave-right-hand": _first(
        [("wave", "waves the right hand"), ("wave", "waves {poss} right hand"), ("wave", "waves with the right hand")],
        _fill(_WAVE, _hands("right"))),
}

_MASCULINE = ["in a masculine way", "in a manly way", "with masculine confidence", "in a macho way",
              "like a tough man"]

# style label -> manners; "" = no manner (normal clips are mostly captioned plainly)
STYLES: dict[str, list[str]] = {
    "normal": ["", "", "normally", "", "in a normal way"],
    "active": ["energetically", "in an energetic way", "actively", "vigorously", "with a lot of energy", "briskly"],
    "angry": ["angrily", "in an angry way", "furiously", "with anger", "in an annoyed way", "irritably"],
    "childish": ["in a childish way", "like a child", "playfully like a child", "childishly", "like a little kid"],
    "chimpira": ["like a thug", "in a swaggering, thuggish way", "with a cocky swagger", "like a street punk",
                 "in a tough, delinquent way"],
    "feminine": ["in a feminine way", "femininely", "gracefully in a feminine manner", "in a ladylike way",
                 "elegantly like a lady"],
    "giant": ["like a giant", "heavily like a giant", "in a big, lumbering way", "ponderously",
              "like a huge, heavy giant"],
    "happy": ["happily", "cheerfully", "in a happy way", "joyfully", "in a cheerful mood", "gleefully"],
    "masculinity": _MASCULINE,  # the two datasets' names for one style
    "masculine": _MASCULINE,
    "musical": ["theatrically, like in a musical", "in a musical, showy way", "with theatrical flair",
                "dramatically like a stage performer", "like an actor in a musical"],
    "not-confident": ["timidly", "without confidence", "hesitantly", "shyly", "nervously", "insecurely"],
    "old": ["like an old person", "in an elderly way", "slowly like an old man", "stiffly like an old person",
            "like a frail elderly person"],
    "elderly": ["like an elderly person", "in an elderly way", "like an old person", "stiffly like an old person",
                "like a frail old person"],
    "proud": ["proudly", "in a proud way", "with pride", "pridefully", "with a proud posture"],
    "sad": ["sadly", "in a sad way", "sorrowfully", "gloomily", "dejectedly", "in a depressed way"],
    "tired": ["in a tired way", "wearily", "tiredly", "sluggishly", "as if tired", "in a weary way"],
    "exhausted": ["as if exhausted", "in an exhausted way", "wearily", "with exhaustion", "as though worn out"],
    "youthful": ["youthfully", "in a youthful way", "with youthful energy", "like a young person",
                 "in a lively, young way"],
}
