"""Maps a dependent of an action verb to one of GraphMotion's semantic roles (edge types)."""
from __future__ import annotations

from typing import Any

from . import lexicon as lx

_MANNER_ADVERBS = frozenset("""
fast slow slowly quickly quick hard softly gently carefully well badly loudly quietly still
lightly heavily steadily smoothly briskly rapidly casually happily sadly angrily normally
""".split())


def _object_of(prep: Any) -> Any | None:
    for c in prep.children:
        if c.dep_ in ("pobj", "pcomp"):
            return c
    return None


def _noun_lemma(tok: Any | None) -> str:
    return "" if tok is None else tok.lemma_.lower()


INTENSIFIERS = frozenset("very so too really quite more less rather pretty extremely slightly bit".split())
# Verbs whose "for" phrase is a goal ("reaches for the shelf"), not a duration ("waves for a while").
_GOAL_FOR_VERBS = frozenset("reach grab grasp stretch lunge aim dive".split())
# Nouns after "in the": time, not place.
_TIME_POBJ = frozenset("end beginning start meantime meanwhile middle process".split())


def adverb_role(tok: Any) -> str:
    w = tok.lower_
    if w in lx.DIRECTION_WORDS:
        return "ARGM-DIR"
    if w in lx.TIME_WORDS:
        return "ARGM-TMP"
    if w in _MANNER_ADVERBS or (w.endswith("ly") and len(w) > 4):
        return "ARGM-MNR"
    return "ARGM-ADV"


def noun_phrase_role(tok: Any) -> str:
    """Role of a bare noun phrase after the verb: 'three times', 'four steps', 'both arms'."""
    lemma = tok.lemma_.lower()
    if tok.head.lemma_.lower() in lx.LIGHT_VERBS and tok.dep_ == "dobj":
        return "ARG1"   # "takes two steps", "performs a kick": the movement itself
    if lemma in ("way", "direction", "side"):
        return "ARGM-DIR"   # "walks the other way"
    if tok.lower_ in lx.TIME_NOUNS or lemma in lx.TIME_NOUNS:
        return "ARGM-TMP"
    if tok.lower_ in lx.EXTENT_NOUNS or lemma in lx.EXTENT_NOUNS:
        return "OTHERS"  # SRL's ARGM-EXT, which GraphMotion's 12 types fold into OTHERS
    if tok.lower_ in lx.DIRECTION_WORDS:
        return "ARGM-DIR"
    return "ARG1"


def prep_role(prep: Any, passive: bool, obj: Any | None = None) -> str:
    """Role of a prepositional phrase attached to the verb, from the preposition and its object."""
    p = prep.lower_
    obj = _object_of(prep) if obj is None else obj
    head = _noun_lemma(obj)
    head_word = "" if obj is None else obj.lower_
    if obj is not None and obj.dep_ == "pcomp" and obj.pos_ == "VERB" and p in ("by", "like", "as", "without"):
        return "ARGM-MNR"   # "by making circles", "like swimming"
    if p in ("like", "as") or head in lx.MANNER_NOUNS or head_word in lx.MANNER_NOUNS:
        return "ARGM-MNR"   # "in a tired way", "at a slow speed", "in a hurry", "like a robot"
    if p == "for" and prep.head.lemma_.lower() in _GOAL_FOR_VERBS and head not in lx.TIME_NOUNS:
        return "ARG4"       # "reaches for the ceiling": where the hand goes, not how long
    if p in ("for", "during", "after", "before", "until", "till", "since"):
        return "ARGM-TMP"
    if head in lx.EXTENT_NOUNS or head_word in lx.EXTENT_NOUNS:
        return "OTHERS"     # extent: "by 180 degrees", "at 100 degrees" (SRL's ARGM-EXT)
    if head_word in _TIME_POBJ and p in ("in", "at"):
        return "ARGM-TMP"   # "in the end"
    if p == "with":
        return "ARG2"       # body part / instrument: "with his left hand"
    if p == "by":
        return "ARG0" if passive else "ARGM-MNR"
    if p in ("for", "during", "after", "before", "until", "till", "since"):
        return "ARGM-TMP"
    if p in ("to", "towards", "toward"):
        if head in lx.DIRECTION_WORDS or head_word in lx.DIRECTION_WORDS:
            return "ARGM-DIR"   # "to the left", "towards the front"
        return "ARG4"           # end point: "to the chair"
    if p in ("into", "onto"):
        return "ARG4"
    if p == "from":
        if head in lx.DIRECTION_WORDS or head_word in lx.DIRECTION_WORDS:
            return "ARGM-DIR"   # "pushed from behind"
        return "ARG3"           # start point: "from the floor"
    if p in ("in", "on", "at") and (head in lx.DIRECTION_WORDS or head_word in lx.DIRECTION_WORDS):
        return "ARGM-DIR"       # "in front", "on the left"
    if p in ("along", "through", "across", "past", "via", "around", "up", "down", "out"):
        return "ARG3"           # path
    if p in lx.LOCATION_PREPS:
        return "ARGM-LOC"       # "in a circle", "on the spot", "above the head"
    return "OTHERS"
