"""Action nodes: the verb's words, its specific nodes (roles) and its local description."""
from __future__ import annotations

from typing import Any

from . import lexicon as lx
from .detect import (action_lemma, is_light_verb_gerund, is_manner_clause, is_object_control, is_posture,
                     particles, previous_word)
from .local import local_description
from .roles import INTENSIFIERS, adverb_role, noun_phrase_role, prep_role
from .types import ActionNode, SpecificNode

_SUBJECT_DEPS = ("nsubj", "nsubjpass", "csubj", "csubjpass")
_CLAUSE_DEPS = ("conj", "xcomp", "advcl", "pcomp", "prep", "ccomp", "acl", "relcl", "parataxis", "dep")
_SKIP_DEPS = frozenset("punct cc aux auxpass mark prt det case neg expl intj dep meta".split())
_AUX_LEMMA = {w: "be" for w in "be being been is are was were am".split()}
_AUX_LEMMA.update({w: "get" for w in "get gets got getting gotten".split()})


def _span_tokens(child: Any, blocked: set[int], doc: Any, limit: int) -> list[Any]:
    """The child's subtree, cut where another action's clause begins, trimmed of punctuation."""
    ids = [t.i for t in child.subtree if t.i not in blocked and t.idx < limit]
    ids_set = set(ids)
    lo = hi = child.i
    while lo - 1 in ids_set:
        lo -= 1
    while hi + 1 in ids_set:
        hi += 1
    toks = [doc[i] for i in range(lo, hi + 1)]
    while toks and (toks[0].is_punct or toks[0].dep_ == "cc"):
        toks = toks[1:]
    while toks and (toks[-1].is_punct or toks[-1].dep_ in ("cc", "mark")):
        toks = toks[:-1]
    return toks


def _blocked_ids(actions: list[Any], frames: dict[int, Any], me: Any) -> set[int]:
    """Tokens of other actions' clauses below `me` (an ancestor action blocks only its own word)."""
    blocked: set[int] = set()
    for a in actions:
        if a.i == me.i:
            continue
        if me.is_ancestor(a) or not a.is_ancestor(me):
            blocked |= {t.i for t in a.subtree}
        else:
            blocked.add(a.i)
    blocked |= set(frames)
    return blocked


def _subject_of(tok: Any, frames_of: dict[int, list[Any]], action_ids: set[int]) -> Any | None:
    """Subject token of an action, inherited through conjunctions, clauses and frames."""
    cur = tok
    for _ in range(12):
        owners = [cur] + frames_of.get(cur.i, [])
        for o in owners:
            for c in o.children:
                if c.dep_ in _SUBJECT_DEPS:
                    if c.tag_ in ("WDT", "WP") and o.dep_ == "relcl":
                        return o.head   # "someone who picks up ..."
                    if c.i in action_ids:   # a mis-tagged verb parsed as the subject: "someone waves"
                        sub = [g for g in c.children if g.dep_ in ("compound", "amod", "nmod")
                               and g.lower_ in lx.SUBJECT_WORDS]
                        if sub:
                            return sub[0]
                        continue
                    return c
            for c in o.children:   # mis-tagged: "someone waves" / "The human walks" as a noun phrase
                if c.i < o.i and c.dep_ in ("amod", "compound", "nmod") and c.lower_ in lx.SUBJECT_WORDS:
                    return c
        if cur.dep_ in ("acl",) and cur.head.pos_ in ("NOUN", "PRON", "PROPN"):
            return cur.head   # "a person walking backwards"
        if cur.dep_ not in _CLAUSE_DEPS or cur.head.i == cur.i:
            break
        cur = cur.head
    prev = previous_word(tok)
    if tok.pos_ != "VERB" and prev is not None and prev.lower_ in lx.SUBJECT_WORDS:
        return prev   # mis-tagged verb right after its subject
    # A clause higher up has no subject (the parser hung it elsewhere): use the sentence's first.
    for t in tok.doc:
        if t.dep_ in ("nsubj", "nsubjpass") and t.i not in action_ids:
            return t
    for t in tok.doc:   # no subject relation at all ("A figure first sprints ..." as a noun phrase)
        if t.i < tok.i and t.lower_ in lx.SUBJECT_WORDS and t.pos_ in ("NOUN", "PRON", "PROPN"):
            return t
    return None


def _role(child: Any, passive: bool) -> str | None:
    dep = child.dep_
    if dep in ("nsubj", "csubj"):
        return "ARG0"
    if dep == "nsubjpass":
        return "ARG1"
    if dep == "agent":
        return "ARG0"
    if dep in ("dobj", "attr", "oprd", "appos"):
        return noun_phrase_role(child)
    if dep == "dative":
        return "ARG2"
    if dep in ("npadvmod", "nummod", "quantmod"):
        return noun_phrase_role(child)
    if dep in ("advmod", "acomp"):
        return adverb_role(child)
    if dep == "amod" and child.head.pos_ != "VERB" and child.i < child.head.i:
        # nominal or mis-tagged action: "a big jump", "fast walking", "first sprints"
        return "ARGM-TMP" if child.lower_ in lx.TIME_WORDS else "ARGM-MNR"
    if dep == "prep":
        return prep_role(child, passive)
    if dep in ("xcomp", "ccomp") and child.tag_ == "VBG" and child.head.lemma_.lower() in (
            "stop", "finish", "quit", "cease"):
        return "ARG1"   # "stops walking"
    if any(c.lower_ == "where" for c in child.children) and child.pos_ == "VERB":
        return "ARGM-LOC"   # "to where they started"
    if is_light_verb_gerund(child):
        return "ARG1"   # "makes slashing strikes"
    if is_object_control(child):
        return "ARG1"   # "beckons someone to come": the infinitive belongs to the object
    if dep in ("advcl", "acl", "xcomp", "ccomp", "pcomp", "conj", "relcl", "parataxis"):
        if is_manner_clause(child) or any(
                c.dep_ in ("mark", "advmod") and c.lower_ in ("as", "if", "like") for c in child.children):
            return "ARGM-MNR"   # "as if having a kite", "starting with the left foot"
        return None
    return None


def action_nodes(v: Any, doc: Any, text: str, actions: list[Any], frames: dict[int, Any],
                 frames_of: dict[int, list[Any]], action_ids: set[int]) -> list[ActionNode]:
    """The ActionNode(s) of action token `v`: one, or several when "then" repeats the verb with
    new attributes ("jumps to the left, then to the right")."""
    limit = len(text)
    lemma = action_lemma(v)
    parts = particles(v, lemma)
    aux_pass = [c for c in v.children if c.dep_ == "auxpass"]
    verb_toks = sorted([v] + parts + aux_pass, key=lambda t: t.i)
    blocked = _blocked_ids(actions, frames, v) | {t.i for t in verb_toks}

    passive = bool(aux_pass)
    subject = _subject_of(v, frames_of, action_ids)
    specifics: list[tuple[SpecificNode, bool]] = []   # (node, is the sentence's subject)
    seen: set[int] = set()
    if subject is not None:
        inside = {t.i for a in actions if subject.is_ancestor(a) for t in a.subtree}
        toks = _span_tokens(subject, inside | {v.i}, doc, limit) or [subject]
        if subject.dep_ in ("amod", "compound", "nmod") and subject.i < subject.head.i:
            # mis-tagged verb ("A human walks" as a noun phrase): its determiner is the subject's
            dets = [c for c in subject.head.children if c.dep_ == "det" and c.i < toks[0].i]
            if dets:
                toks = [doc[i] for i in range(dets[0].i, toks[-1].i + 1)]
        role = "ARG1" if passive else "ARG0"
        node = _specific(role, toks, text)
        node.is_subject = True
        specifics.append((node, True))
        seen |= {t.i for t in toks}

    owners = [v] + frames_of.get(v.i, []) + parts
    misparsed_head = (v.pos_ != "VERB" and v.dep_ in ("compound", "amod", "nmod", "nsubj") and v.head.i > v.i
                      and v.head.pos_ in ("NOUN", "PROPN", "INTJ") and v.head.i not in action_ids)
    if misparsed_head:
        owners.append(v.head)   # "waves hello with his left hand": the rest hangs on "hello"
    for o in owners:
        for c in o.children:
            if c.dep_ == "prep" and any(g.i in action_ids and g.dep_ in ("pcomp", "pobj") for g in c.children):
                continue   # "after walking": a clause of its own, used for the order
            if c.dep_ == "prep" and c.lower_ == "with" and not any(g.dep_ == "pobj" for g in c.children):
                posture = [p for p in o.children if p.i > c.i and is_posture(p)]
                if posture:   # "stands with both arms stretched out"
                    toks = [t for t in doc[c.i: max(t.i for t in posture[0].subtree) + 1] if t.idx < limit]
                    while toks and toks[-1].is_punct:
                        toks = toks[:-1]
                    seen |= {t.i for t in toks}
                    specifics.append((_specific("ARGM-MNR", toks, text), False))
                    continue
            if c.i in action_ids or c.i in frames or c.i in seen or c.i in blocked or c.i == v.i:
                continue
            if c.dep_ in _SUBJECT_DEPS or c.dep_ in _SKIP_DEPS:
                continue
            if o is not v and c.dep_ in ("xcomp", "ccomp"):
                continue
            role = _role(c, passive)
            if role is None:
                continue
            # "raises both arms above the head": the parser hangs the place on the object;
            # SRL gives it a role of its own.
            split = []
            if c.dep_ in ("dobj", "npadvmod"):
                split = [(g, prep_role(g, passive)) for g in c.children
                         if g.dep_ == "prep" and g.lower_ != "of" and g.i > c.i]
            elif c.dep_ == "advmod":
                # "slowly backward", "two steps forward": manner / extent and direction are two nodes
                split = [(g, adverb_role(g) if g.dep_ == "advmod" else noun_phrase_role(g))
                         for g in c.children if g.dep_ in ("advmod", "npadvmod")
                         and g.lower_ not in INTENSIFIERS]
                split = [(g, r) for g, r in split if r != role]
            elif c.dep_ == "prep":
                # "in a 90 degree turn towards the right": the inner phrase has its own role
                pobj = [g for g in c.children if g.dep_ == "pobj"]
                if pobj:
                    split = [(g, prep_role(g, passive)) for g in pobj[0].children
                             if g.dep_ == "prep" and g.lower_ != "of" and g.i > pobj[0].i]
                # "lifts both hands above the head" parsed with the object under "above"
                split += [(g, noun_phrase_role(g)) for g in c.children
                          if g.dep_ == "npadvmod" and g.i < c.i and g.pos_ in ("NOUN", "PROPN", "PRON")]
                # "waves wildly with both arms" parsed with the adverb under "with": the manner is
                # its own node, the phrase keeps only the hands
                split += [(g, "ARGM-MNR") for g in c.children
                          if g.dep_ == "advmod" and g.i < c.i and adverb_role(g) == "ARGM-MNR"]
            if split:
                blocked_c = blocked | {t.i for g, _ in split for t in g.subtree}
                for g, g_role in split:
                    gt = _span_tokens(g, blocked, doc, limit)
                    if gt:
                        seen |= {t.i for t in gt}
                        specifics.append((_specific(g_role, gt, text), False))
            else:
                blocked_c = blocked
            toks = _span_tokens(c, blocked_c, doc, limit)
            if not toks:
                continue
            if c.dep_ == "prep":
                toks += _repeated_noun_tail(toks, doc, limit, action_ids | blocked)
            seen |= {t.i for t in toks}
            for part_role, part in _split_trailing_direction(c, role, toks, passive):
                specifics.append((_specific(part_role, part, text), False))

    if misparsed_head:
        # "shrugs shoulders" parsed as one noun: the head noun is the verb's object
        toks = [doc[i] for i in range(v.i + 1, v.head.i + 1) if i not in blocked]
        if toks and toks[0].i not in seen:
            seen |= {t.i for t in toks}
            specifics.append((_specific(noun_phrase_role(v.head), toks, text), False))

    specifics.sort(key=lambda p: p[0].span[0])
    verb_pieces: list[tuple[int, str, bool]] = []
    for t in verb_toks:
        if t.i == v.i and not aux_pass:
            verb_pieces.append((t.idx, lemma, True))
        elif t.dep_ == "auxpass":
            verb_pieces.append((t.idx, _AUX_LEMMA.get(t.lower_, t.lemma_.lower()), True))
        else:
            verb_pieces.append((t.idx, t.lower_, False))

    verb = " ".join([lemma] + [p.lower_ for p in parts])
    pooled = list(verb_toks)
    if lemma in lx.LIGHT_VERBS and not parts:
        # "performs a punch", "takes two steps": the slider is named after the movement noun, and
        # the action node pools the light verb with that noun
        nouns = [c for c in v.children if c.dep_ in ("dobj", "attr") and c.i not in action_ids]
        gerunds = [c for c in v.children if is_light_verb_gerund(c)]
        noun = lx.movement_noun_lemma(nouns[0].text) if nouns else None
        if gerunds:
            verb = gerunds[0].lemma_.lower()
            pooled.append(gerunds[0])
        elif noun:
            verb = noun
            pooled.append(nouns[0])
    span = (verb_toks[0].idx, verb_toks[-1].idx + len(verb_toks[-1].text))
    verb_text = " ".join(text[t.idx:t.idx + len(t.text)] for t in verb_toks)
    verb_spans = [(t.idx, t.idx + len(t.text)) for t in sorted(pooled, key=lambda t: t.i)]

    out = []
    for k, group in enumerate(_split_elliptical(specifics, text)):
        # a repeated verb ("walks forward, then backward") has no words of its own: its caption
        # puts the verb first, then the attributes that follow "then"
        pieces = list(verb_pieces) if k == 0 else [(-1, p[1], p[2]) for p in verb_pieces]
        for node, is_subject in group:
            if is_subject or (node.role == "ARGM-TMP" and node.text.lower() in lx.CONNECTOR_WORDS):
                continue
            if v.pos_ != "VERB" and node.span[1] <= v.idx:
                continue   # a nominal action's adjectives ("big jump") do not fit before the verb
            pieces.append((node.span[0], node.text, False))
        out.append(ActionNode(
            verb=verb, text=verb_text, span=span,
            specifics=[n for n, _ in group],
            local_description=local_description(pieces),
            verb_spans=list(verb_spans),
        ))
    return out


def _repeated_noun_tail(toks: list[Any], doc: Any, limit: int, taken: set[int]) -> list[Any]:
    """'from side to side', 'from foot to foot': spaCy reads 'to side' as an infinitive clause of
    the verb, which cut the phrase to 'from side'. The repeated noun after 'to' ends the phrase."""
    j = toks[-1].i + 1
    if (toks[0].lower_ != "from" or j + 1 >= len(doc) or doc[j].lower_ != "to"
            or doc[j + 1].lower_ != toks[-1].lower_ or doc[j + 1].idx >= limit or {j, j + 1} & taken):
        return []
    return [doc[j], doc[j + 1]]


_REPEATABLE_ROLES = frozenset({"ARGM-DIR", "ARGM-LOC", "ARG4", "ARG3", "OTHERS"})


def _split_elliptical(specifics: list[tuple[SpecificNode, bool]], text: str):
    """'jumps to the left, then to the right' -> two jumps: split the attributes at a 'then'
    that stands between two directions / places of the same verb."""
    nodes: list[tuple[SpecificNode, bool]] = []
    for node, is_subject in specifics:
        low = node.text.lower()
        if not is_subject and node.role in _REPEATABLE_ROLES and low.startswith("then ") and len(low) > 5:
            s0 = node.span[0]
            nodes.append((SpecificNode("ARGM-TMP", text[s0:s0 + 4], (s0, s0 + 4)), False))
            rest = s0 + 5
            nodes.append((SpecificNode(node.role, text[rest:node.span[1]], (rest, node.span[1])), False))
        else:
            nodes.append((node, is_subject))
    subjects = [p for p in nodes if p[1]]
    groups: list[list[tuple[SpecificNode, bool]]] = [[]]
    seen_place = False
    for i, (node, is_subject) in enumerate(nodes):
        is_then = node.role == "ARGM-TMP" and node.text.lower() == "then"
        later_place = any(n.role in _REPEATABLE_ROLES and not sub for n, sub in nodes[i + 1:])
        if is_then and seen_place and later_place:
            groups.append(list(subjects))
            seen_place = False
        groups[-1].append((node, is_subject))
        if not is_subject and node.role in _REPEATABLE_ROLES:
            seen_place = True
    return groups


_CLOCK_WORDS = frozenset("clockwise counterclockwise anticlockwise counter-clockwise anti-clockwise".split())
_TRAILING_DIRECTIONS = _CLOCK_WORDS | {"forward", "forwards", "backward", "backwards"}


def _split_trailing_direction(c: Any, role: str, toks: list[Any], passive: bool):
    """'in a small circle counterclockwise' -> LOC 'in a small circle' + DIR 'counterclockwise'."""
    last = toks[-1]
    if c.dep_ == "prep" and len(toks) > 2 and last.lower_ in _TRAILING_DIRECTIONS:
        rest = toks[:-1]
        nouns = [t for t in rest if t.pos_ in ("NOUN", "PROPN")]
        if nouns:
            return [(prep_role(c, passive, nouns[-1]), rest), ("ARGM-DIR", [last])]
    return [(role, toks)]


def _specific(role: str, toks: list[Any], text: str) -> SpecificNode:
    start, end = toks[0].idx, min(len(text), toks[-1].idx + len(toks[-1].text))
    return SpecificNode(role=role, text=text[start:end], span=(start, end))
