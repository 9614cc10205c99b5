"""The prompt-probe wordings: how users describe each motion family, in words the captions never use.

The training captions come from the phrase tables of `core.data.captions` ("raises the right
hand", "walks forward"); a model that only reacts to those words has learnt the tables, not the
motions. No wording here contains an action phrase of those tables (tests/core/test_probes.py reads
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

# The CMU families (core.eval.probe_checks): how users would ask for them, not in the words of the
# CMU descriptions of their clips (tests/core/test_probes_cmu.py checks no four words in a row are theirs).
CMU_WORDINGS: dict[str, list[str]] = {
    "jump": ["a man springs up off the ground", "someone leaps straight up toward the ceiling",
             "a woman jumps as high as she can"],
    "squat": ["someone crouches down low", "a person hunkers down on his heels", "a woman squats down deeply"],
    "kick": ["a man boots an imaginary ball", "someone kicks high into the air", "a fighter kicks out with one leg"],
    "sit down": ["a woman sits down in an armchair", "someone lowers himself onto a seat",
                 "a man plops down into a chair"],
    "walk backwards": ["someone backs up across the room", "a person retreats step by step facing forward",
                       "a woman backpedals slowly"],
    "side-step": ["a man sidesteps to his left", "someone slides sideways along a wall",
                  "a person shuffles sideways across the floor"],
    "spin around": ["a dancer twirls around", "a man whirls around once on his heels", "someone spins on the spot"],
    "pick up": ["a person scoops a coin off the bare floor", "someone lifts a box off the floor",
                "a woman grabs a dropped key from the floor"],
    "throw": ["a man hurls a ball", "someone tosses a stone far away", "a pitcher flings a ball forward"],
    "punch": ["a boxer jabs forward", "a man punches at an invisible opponent", "a fighter strikes forward with his fist"],
    "lie down": ["someone lies flat on the carpet", "a person reclines on the floor",
                 "a man stretches out on the floor on his back"],
    "get up": ["someone scrambles up from the mat", "a person rises from the ground to his feet",
               "someone picks himself up from the carpet"],
    "hop on one leg": ["a girl hops on one foot", "someone bounces along on a single leg",
                       "a boy hops across the room on his left leg"],
}
ALL_WORDINGS: dict[str, list[str]] = {**WORDINGS, **CMU_WORDINGS}

# family -> verb lemmas the parser may give the wording's one action (first word of a phrasal
# verb counts: "shoot up" -> "shoot")
VERB_CLASSES: dict[str, frozenset[str]] = {
    "walk": frozenset("walk stroll saunter amble march stride wander pace hike".split()),
    "run": frozenset("run jog sprint race dash hurry".split()),
    "turn": frozenset("turn pivot rotate veer wheel swivel spin".split()),
    "raise": frozenset("raise lift hoist shoot reach stick stretch throw hold put".split()),
    "wave": frozenset("wave waggle flap".split()),
    "bow": frozenset("bow bend lean dip".split()),
    # the CMU families, by their full names
    "jump": frozenset("jump leap spring bound".split()),
    "squat": frozenset("squat crouch hunker".split()),
    "kick": frozenset("kick boot punt".split()),
    "sit down": frozenset("sit lower plop settle".split()),
    "walk backwards": frozenset("walk back retreat backpedal step move".split()),
    "side-step": frozenset("sidestep step slide shuffle strafe move".split()),
    "spin around": frozenset("spin twirl whirl pirouette turn rotate".split()),
    "pick up": frozenset("pick scoop lift grab".split()),
    "throw": frozenset("throw toss hurl fling pitch lob".split()),
    "punch": frozenset("punch jab strike hit box".split()),
    "lie down": frozenset("lie lay recline stretch".split()),
    "get up": frozenset("get stand rise pick push climb scramble".split()),
    "hop on one leg": frozenset("hop bounce".split()),
}


def verb_class(family: str) -> str:
    """'raise left' -> 'raise', 'walk' -> 'walk'; a CMU family is its own class ('sit down')."""
    return family if family in CMU_WORDINGS else family.split()[0]


def side_of(family: str) -> str | None:
    """'left', 'right', 'both' or None (walk, run, bow and the CMU families)."""
    if family in CMU_WORDINGS:
        return None
    parts = family.split()
    return parts[1] if len(parts) > 1 else None
