"""The prompt-probe wordings: how users describe each motion family, in words the captions never use.

The training captions come from the phrase tables of `core.data.captions` ("raises the right
hand", "walks forward"); a model that only reacts to those words has learnt the tables, not the
motions. No wording here contains an action phrase of those tables (tests/test_probes.py reads
them off the module and checks), and each parses into exactly one action whose verb is in the
family's verb class, with its side (left / right / both) among the action's specifics.
"""
from __future__ import annotations

# family -> wordings (>= 3 each; the probe runs every wording with every seed)
WORDINGS: dict[str, list[str]] = {
    "walk": [
        "a man strolls ahead",
        "a woman marches ahead",
        "someone ambles along at an easy pace",
        "a man saunters down the street",
    ],
    "run": [
        "a man sprints ahead",
        "someone races down the track",
        "a person jogs ahead quickly",
        "a woman runs ahead at full speed",
    ],
    "turn left": [
        "a person pivots on one foot to the left",
        "a man veers to his left",
        "someone wheels around to the left",
        "a man rotates his body to the left",
    ],
    "turn right": [
        "a person pivots on one foot to the right",
        "a man veers to his right",
        "someone wheels around to the right",
        "a man rotates his body to the right",
    ],
    "raise left": [
        "someone shoots her left arm up",
        "someone reaches for the ceiling with the left hand",
        "a man hoists his left arm overhead",
        "a person sticks the left arm up in the air",
    ],
    "raise right": [
        "someone shoots his right arm up",
        "someone reaches for the ceiling with the right hand",
        "a man hoists his right arm overhead",
        "a person sticks the right arm up in the air",
    ],
    "raise both": [
        "someone throws both arms up in the air",
        "someone reaches for the ceiling with both hands",
        "a woman stretches both arms toward the sky",
        "a man hoists both arms overhead",
    ],
    "wave left": [
        "someone waggles her left hand",
        "a woman flaps her left hand from side to side",
        "a man gives a friendly wave of his left hand",
        "a boy waves excitedly with his left hand",
    ],
    "wave right": [
        "someone waggles his right hand",
        "a woman flaps her right hand from side to side",
        "a man gives a friendly wave of his right hand",
        "a boy waves excitedly with his right hand",
    ],
    "wave both": [
        "someone waggles both hands over the head",
        "a woman flaps both hands from side to side",
        "a girl waves wildly with both arms",
    ],
    "bow": [
        "a person bends at the waist",
        "someone bows low to the audience",
        "a man takes a bow",
        "someone bends forward from the hips",
    ],
}

# family -> verb lemmas the parser may give the wording's one action (first word of a phrasal
# verb counts: "shoot up" -> "shoot")
VERB_CLASSES: dict[str, frozenset[str]] = {
    "walk": frozenset("walk stroll saunter amble march stride wander pace hike".split()),
    "run": frozenset("run jog sprint race dash hurry".split()),
    "turn": frozenset("turn pivot rotate veer wheel swivel spin".split()),
    "raise": frozenset("raise lift hoist shoot reach stick stretch throw hold put".split()),
    "wave": frozenset("wave waggle flap".split()),
    "bow": frozenset("bow bend lean dip".split()),
}


def verb_class(family: str) -> str:
    """'raise left' -> 'raise', 'walk' -> 'walk'."""
    return family.split()[0]


def side_of(family: str) -> str | None:
    """'left', 'right', 'both' or None (walk, run, bow)."""
    parts = family.split()
    return parts[1] if len(parts) > 1 else None
