"""Which words of a parsed caption are actions: movement verbs, with the tagger's mistakes mended.

spaCy's small model often tags movement verbs in lowercase, unpunctuated captions as nouns
("a person walk forward", "someone waves while walking"); the lexicon and the word's position
bring them back. Aspectual verbs frame the real action ("starts to walk" -> walk).
"""
from __future__ import annotations

from typing import Any

from . import lexicon as lx

_GREETINGS = frozenset("bye-bye bye goodbye hello hi farewell".split())
_LOOK_DIRECTIONS = frozenset(
    "at to around up down left right over back behind towards toward away sideways".split())


def action_lemma(tok: Any) -> str:
    # The lexicon's lemma first: spaCy's lemmatizer slips on some movement verbs ("swinging" -> "swinge").
    if lx.movement_lemma(tok.text):
        return lx.movement_lemma(tok.text)
    if tok.pos_ in ("VERB", "AUX"):
        return tok.lemma_.lower()
    if _looks_like_3sg_after_subject(tok):
        return lx.verb_lemma_of_3sg(tok.text)
    return tok.lemma_.lower()


def _looks_like_3sg_after_subject(tok: Any) -> bool:
    """'a human guides someone': after a subject word, an -s word the tagger called a noun is the verb."""
    w = tok.lower_
    if not (tok.is_alpha and w.endswith("s") and not w.endswith("ss") and len(w) > 3):
        return False
    if w in lx.BODY_PARTS or tok.dep_ in ("pobj", "dobj", "poss") or tok.pos_ in ("VERB", "AUX"):
        return False
    prev = previous_word(tok)
    return prev is not None and prev.lower_ in lx.SUBJECT_WORDS and prev.i == tok.i - 1


def particles(tok: Any, lemma: str) -> list[Any]:
    out = []
    for c in tok.children:
        if c.i <= tok.i:
            continue
        w = c.lower_
        if c.dep_ == "prt" and w in lx.PARTICLES and (w not in ("on", "in") or (lemma, w) in lx.PHRASAL):
            out.append(c)
        elif c.dep_ in ("advmod", "prep", "acomp") and (lemma, w) in lx.PHRASAL and not any(
            g.dep_ == "pobj" for g in c.children
        ) and c.i - tok.i <= 4:
            out.append(c)
    return out


_PERSON_OBJECTS = frozenset("someone somebody him her them people person everyone anyone others".split())


def is_light_verb_gerund(tok: Any) -> bool:
    """'makes slashing strikes': the gerund names the light verb's movement, it is no action of its own."""
    return (tok.tag_ == "VBG" and tok.dep_ == "xcomp" and tok.head.lemma_.lower() in lx.LIGHT_VERBS
            and tok.i + 1 < len(tok.doc) and tok.nbor(1).pos_ == "NOUN" and tok.nbor(1).head.i == tok.i)


def is_object_control(tok: Any) -> bool:
    """'beckons someone to come': the infinitive is what the other person should do."""
    if (tok.dep_ in ("relcl", "acl") and tok.head.lower_ in _PERSON_OBJECTS
            and tok.head.dep_ in ("dobj", "appos", "pobj") and any(c.lower_ == "to" for c in tok.children)):
        return True   # the parser hung "to come" on "someone" itself
    return tok.dep_ in ("xcomp", "ccomp") and any(
        c.dep_ == "dobj" and c.lower_ in _PERSON_OBJECTS and c.i < tok.i for c in tok.head.children)


def is_posture(tok: Any) -> bool:
    """'(with) both arms stretched out': a participle describing a body part's state."""
    if tok.tag_ not in ("VBN", "VBD") or any(c.dep_ in ("aux", "auxpass") for c in tok.children):
        return False
    if tok.tag_ == "VBN" and tok.head.lower_ in lx.BODY_PARTS:
        return True
    has_part = any(c.dep_ == "nsubj" and c.lower_ in lx.BODY_PARTS for c in tok.children)
    return has_part and any(t.lower_ == "with" for t in tok.doc[max(0, tok.left_edge.i - 2): tok.i])


def is_manner_clause(tok: Any) -> bool:
    """'by making circles', 'like swimming', 'starting with the left foot' describe another verb."""
    head = tok.head
    if tok.dep_ == "pcomp" and head.lower_ in ("by", "like", "as", "without"):
        return True   # "by stepping forward", "without moving their arms"
    if tok.lemma_.lower() in lx.ASPECTUAL_VERBS and tok.dep_ in ("advcl", "acl", "xcomp", "npadvmod"):
        return not any(c.pos_ == "VERB" and c.dep_ in ("xcomp", "ccomp") for c in tok.children)
    return False


def _verb_like_position(tok: Any) -> bool:
    """A movement word the tagger called a noun, in a place where only a verb fits."""
    if tok.i >= 2 and tok.nbor(-1).lower_ in ("that", "this") and tok.nbor(-2).lower_ == "after":
        return True   # "..., after that jogs in place"
    subj = [c for c in tok.children if c.i < tok.i and c.lower_ in lx.SUBJECT_WORDS]
    if subj:
        return True   # "A human walks": the tagger made "walks" the noun and "human" its modifier
    prev = previous_word(tok)
    if prev is not None and prev.lower_ in lx.SUBJECT_WORDS and tok.dep_ not in ("pobj", "dobj"):
        return True   # "a person shrugs shoulders" tagged as one noun compound
    opener = _clause_opener(tok)
    if opener == "then" and tok.lower_.endswith("s"):
        return True   # "... and then (actively) saunters in a line": "then" + a third-person form is a verb
    if tok.dep_ == "compound" and tok.head.lower_ in _GREETINGS:
        return True   # "and waves goodbye": the tagger made "waves goodbye" a noun compound
    if opener == "," and tok.lower_.endswith("s") \
            and not any(c.dep_ in ("det", "poss", "nummod") or (c.dep_ == "amod" and not c.lower_.endswith("ly"))
                        for c in tok.children) \
            and tok.i + 1 < len(tok.doc) and tok.nbor(1).pos_ in ("ADV", "ADP", "PUNCT"):
        return True   # "raises both hands, kicks theatrically, ...": a verb after a finished clause
    if any(c.dep_ in ("det", "poss", "nummod", "amod") for c in tok.children):
        return False
    if tok.dep_ in ("pobj", "compound") and tok.head.pos_ in ("ADP", "NOUN"):
        return False
    if prev is None:
        return tok.dep_ == "ROOT"
    return prev.lower_ in ("and", "then", ",", "to") and tok.dep_ not in ("dobj", "pobj")


def _clause_opener(tok: Any) -> str | None:
    """The word before `tok` once manner adverbs are skipped ("then childishly wanders": "then"),
    when it is "then" or a comma; the tagger often calls such an "-ly" word an adjective."""
    j = tok.i - 1
    while j >= 0 and tok.doc[j].lower_ != "then" and (
            tok.doc[j].pos_ == "ADV" or (tok.doc[j].lower_.endswith("ly") and len(tok.doc[j]) > 4)):
        j -= 1
    if j < 0 or tok.doc[j].lower_ not in ("then", ","):
        return None
    if tok.doc[j].lower_ == "," and any(not t.lower_.endswith("ly") for t in tok.doc[j + 1: tok.i]):
        return None   # after a comma only "-ly" words: ", straight ahead" is no clause start
    return tok.doc[j].lower_


def _next_clause_verb(tok: Any) -> bool:
    """'..., then shuffles to the left': a third-person verb opening the next clause, which the
    parser hung on the previous verb as its object."""
    prev = tok.nbor(-1) if tok.i > 0 else None
    return tok.tag_ == "VBZ" and prev is not None and prev.lower_ in ("then", ",", "and")


def _after_that(det: Any) -> bool:
    """'after that lifts ...': "that" belongs to the connector, not to a noun."""
    return det.lower_ in ("that", "this") and det.i > 0 and det.nbor(-1).lower_ == "after"


def _after_as_if(tok: Any) -> bool:
    return tok.i >= 2 and tok.nbor(-1).lower_ in ("if", "though") and tok.nbor(-2).lower_ == "as" \
        and tok.tag_ in ("VBN", "VBD", "JJ")


def previous_word(tok: Any) -> Any | None:
    """The word before `tok`, skipping adverbs ("a person slowly walks")."""
    prev = tok.nbor(-1) if tok.i > 0 else None
    while prev is not None and prev.i > 0 and (
            (prev.pos_ == "ADV" and prev.lower_ != "then") or prev.lower_ in ("first", "firstly", "also")):
        prev = prev.nbor(-1)
    return prev


def _is_action(tok: Any, limit: int) -> bool:
    if tok.idx >= limit or not tok.is_alpha:
        return False
    lemma = action_lemma(tok)
    if tok.lower_ in ("left", "right", "back", "side", "front", "forward", "forwards"):
        return False   # in motion captions these are directions, whatever the tagger says
    if tok.pos_ == "VERB":
        if tok.dep_ == "compound" and tok.head.lower_ in _GREETINGS:
            return True   # "waves goodbye" parsed as a noun compound
        if tok.dep_ in ("amod", "aux", "auxpass", "compound", "nmod"):
            return False
        if tok.lower_.endswith("ly") and len(tok.text) > 4 and not lx.movement_lemma(tok.text):
            return False   # "stiffly like an old person": an adverb the tagger called a verb
        if _after_as_if(tok):
            return False   # "as if exhausted", "as though worn out": a manner, not an action
        if any(c.dep_ == "nsubj" and c.i == tok.i - 1 and c.pos_ == "NOUN" and lx.movement_lemma(c.text)
               and any(g.lower_ in lx.SUBJECT_WORDS for g in c.children) for c in tok.children):
            return False   # "a human throws punches": "throws" is the verb, "punches" its object
        if tok.dep_ == "nsubj" and lx.movement_lemma(tok.text) and any(
                c.i < tok.i and c.lower_ in lx.SUBJECT_WORDS for c in tok.children):
            return True   # "the subject runs in a line, then turns": the parser made "runs" a subject
        if is_light_verb_gerund(tok) or is_object_control(tok):
            return False
        if is_posture(tok):
            return False   # "with both arms stretched out": a posture, not an action
        if tok.dep_ in ("pobj", "dobj") and tok.tag_ != "VBG" and not _next_clause_verb(tok):
            return False   # "from side to side", "throws punches": a noun the tagger called a verb
        if tok.dep_ in ("dobj", "pobj", "attr", "appos", "nsubj") and any(
                c.dep_ in ("det", "nummod", "poss", "amod") and c.lower_ not in lx.TIME_WORDS
                and not _after_that(c) for c in tok.children):
            return False   # a noun the tagger called a verb: "performs one punch"
        if lemma == "do" and any(c.lower_ == "so" for c in tok.children):
            return False   # "while doing so" refers back to another action
        if any(c.lower_ == "where" and c.i < tok.i for c in tok.children):
            return False   # "back to where they started": a place, not an action
        if tok.lower_ == "greeting" and tok.dep_ in ("pobj", "pcomp") and tok.head.lower_ == "in":
            return False   # "waves in greeting": the wave's purpose, a noun the tagger called a verb
        if lemma == "say":
            if any(c.dep_ == "aux" and c.lower_ == "to" for c in tok.children) and any(
                    lx.movement_lemma(a.text) for a in tok.ancestors):
                return False   # "waves a hand to say goodbye": the wave's purpose, not a second action
            # "says bye-bye" / "says hello" is a gesture; "says something" is not a movement
            return any(t.lower_ in _GREETINGS for t in tok.doc[tok.i + 1: tok.i + 3])
        if lemma == "look":
            # "looks to the left" turns the head; "looks like dancing" describes nothing
            return any(c.lower_ in _LOOK_DIRECTIONS for c in tok.children if c.i > tok.i)
        if lemma in lx.NON_MOVEMENT_VERBS and not particles(tok, lemma):
            return False
        return not is_manner_clause(tok)
    if tok.pos_ in ("NOUN", "PROPN", "ADJ", "X", "INTJ") and lx.movement_lemma(tok.text):
        return _verb_like_position(tok)
    if tok.pos_ in ("NOUN", "PROPN", "ADJ", "X", "INTJ") and _looks_like_3sg_after_subject(tok):
        return lemma not in lx.NON_MOVEMENT_VERBS
    return False


def find_actions(doc: Any, limit: int) -> tuple[list[Any], dict[int, Any]]:
    """Action tokens, and frames: aspectual verb -> the action it frames ('starts to walk')."""
    cands = [t for t in doc if _is_action(t, limit)]
    if not cands:
        # A verbless caption naming a movement ("big jump to the front", "fast walking motion"):
        # the movement word is the one action.
        for t in doc:
            if t.idx < limit and t.lower_ not in ("left", "right", "back") and lx.movement_lemma(t.text) \
                    and lx.movement_lemma(t.text) not in lx.PROMOTABLE_LIGHT_VERBS:
                cands = [t]
                break
    cand_ids = {t.i for t in cands}
    frames: dict[int, Any] = {}
    for t in cands:
        if t.lemma_.lower() not in lx.ASPECTUAL_VERBS:
            continue
        inner = [c for c in t.children if c.i in cand_ids and (
            c.dep_ in ("xcomp", "ccomp") or (c.dep_ in ("dobj", "acl") and c.lower_.endswith("ing")))]
        if not inner:
            # "keeps on walking": the verb hangs under a particle or preposition
            for c in t.children:
                if c.dep_ in ("prt", "prep") and c.lower_ == "on":
                    inner += [g for g in c.children if g.i in cand_ids]
        if inner:
            frames[t.i] = inner[0]
    # "stops walking": one action, stop, whose object is the gerund
    objects_of_stop = {c.i for t in cands if t.lemma_.lower() in ("stop", "finish", "quit", "cease")
                       for c in t.children if c.i in cand_ids and c.dep_ in ("xcomp", "ccomp", "dobj")
                       and c.tag_ == "VBG"}
    actions = [t for t in cands if t.i not in frames and t.i not in objects_of_stop]
    return actions, frames
