"""Rule-based semantic graph parser on spaCy dependencies, tuned on KIT-ML / HumanML3D captions.

Stands in for the SRL-BERT parser GraphMotion used (not reachable offline): each movement verb is
an action, its dependents become specific nodes with PropBank-style roles (see `roles.py`), and
"then" / "after" / "before" / "while" / commas / "and" give the actions' temporal order.
"""
from __future__ import annotations

from typing import Any, Iterable

from . import lexicon as lx
from .clean import clean_text
from .local import local_description
from .nlp import get_nlp
from .roles import INTENSIFIERS, adverb_role, noun_phrase_role, prep_role
from .types import ORDER_THEN, ORDER_WHILE, ActionNode, SemanticGraph, SpecificNode

_SUBJECT_DEPS = ("nsubj", "nsubjpass", "csubj", "csubjpass")
_CLAUSE_DEPS = ("conj", "xcomp", "advcl", "pcomp", "prep", "ccomp", "acl", "relcl", "parataxis", "dep")
_SKIP_DEPS = frozenset("punct cc aux auxpass mark prt det case neg expl intj dep meta".split())
_WHILE_MARKS = frozenset({"while", "as", "whilst"})
_SIMULTANEOUS_ADVERBS = frozenset({"simultaneously", "meanwhile", "concurrently"})
_LOOK_DIRECTIONS = frozenset(
    "at to around up down left right over back behind towards toward away sideways".split())
_AUX_LEMMA = {w: "be" for w in "be being been is are was were am".split()}
_AUX_LEMMA.update({w: "get" for w in "get gets got getting gotten".split()})


def parse(text: str) -> SemanticGraph:
    """Parse one description into a SemanticGraph (ValueError on empty / unusable input)."""
    cleaned, truncated = clean_text(text)
    doc = get_nlp()(_for_parser(cleaned))
    return _build(doc, cleaned, truncated)


def parse_many(texts: Iterable[str], batch_size: int = 256) -> list[SemanticGraph]:
    """Parse many descriptions through `nlp.pipe` (one ValueError naming the first bad entry)."""
    cleaned: list[tuple[str, bool]] = []
    for i, t in enumerate(texts):
        try:
            cleaned.append(clean_text(t))
        except ValueError as exc:
            raise ValueError(f"description {i}: {exc}") from None
    docs = get_nlp().pipe((_for_parser(c) for c, _ in cleaned), batch_size=batch_size)
    return [_build(doc, c, tr) for doc, (c, tr) in zip(docs, cleaned)]


def _for_parser(text: str) -> str:
    # Captions are often lowercase without a full stop; the parser tags verbs better on a proper
    # sentence. Only the first letter's case changes and a stop is appended, so character
    # offsets into `text` stay valid.
    s = text[0].upper() + text[1:]
    return s if s[-1] in ".!?" else s + "."


# ---------------------------------------------------------------------------------------------
# Action detection


def _lemma(tok: Any) -> str:
    if tok.pos_ in ("VERB", "AUX"):
        return tok.lemma_.lower()
    return lx.movement_lemma(tok.text) or tok.lemma_.lower()


def _particles(tok: Any, lemma: str) -> list[Any]:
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


def _is_manner_clause(tok: Any) -> bool:
    """'by making circles', 'like swimming', 'starting with the left foot' describe another verb."""
    head = tok.head
    if tok.dep_ == "pcomp" and head.lower_ in ("by", "like", "as"):
        return True
    if tok.lemma_.lower() in lx.ASPECTUAL_VERBS and tok.dep_ in ("advcl", "acl", "xcomp", "npadvmod"):
        return not any(c.pos_ == "VERB" and c.dep_ in ("xcomp", "ccomp") for c in tok.children)
    return False


def _verb_like_position(tok: Any) -> bool:
    """A movement word the tagger called a noun, in a place where only a verb fits."""
    subj = [c for c in tok.children if c.i < tok.i and c.lower_ in lx.SUBJECT_WORDS]
    if subj:
        return True   # "A human walks": the tagger made "walks" the noun and "human" its modifier
    prev = _previous_word(tok)
    if prev is not None and prev.lower_ in lx.SUBJECT_WORDS and tok.dep_ not in ("pobj", "dobj"):
        return True   # "a person shrugs shoulders" tagged as one noun compound
    if any(c.dep_ in ("det", "poss", "nummod", "amod") for c in tok.children):
        return False
    if tok.dep_ in ("pobj", "compound") and tok.head.pos_ in ("ADP", "NOUN"):
        return False
    if prev is None:
        return tok.dep_ == "ROOT"
    return prev.lower_ in ("and", "then", ",", "to") and tok.dep_ not in ("dobj", "pobj")


def _previous_word(tok: Any) -> Any | None:
    """The word before `tok`, skipping adverbs ("a person slowly walks")."""
    prev = tok.nbor(-1) if tok.i > 0 else None
    while prev is not None and prev.pos_ == "ADV" and prev.lower_ != "then" and prev.i > 0:
        prev = prev.nbor(-1)
    return prev


def _is_action(tok: Any, limit: int) -> bool:
    if tok.idx >= limit or not tok.is_alpha:
        return False
    lemma = _lemma(tok)
    if tok.lower_ in ("left", "right", "back"):
        return False   # in motion captions these are directions, whatever the tagger says
    if tok.pos_ == "VERB":
        if tok.dep_ in ("amod", "aux", "auxpass", "compound", "nmod"):
            return False
        if tok.dep_ in ("dobj", "pobj", "attr", "appos", "nsubj") and any(
                c.dep_ in ("det", "nummod", "poss", "amod") for c in tok.children):
            return False   # a noun the tagger called a verb: "performs one punch"
        if lemma == "look":
            # "looks to the left" turns the head; "looks like dancing" describes nothing
            return any(c.lower_ in _LOOK_DIRECTIONS for c in tok.children if c.i > tok.i)
        if lemma in lx.NON_MOVEMENT_VERBS and not _particles(tok, lemma):
            return False
        return not _is_manner_clause(tok)
    if tok.pos_ in ("NOUN", "PROPN", "ADJ", "X", "INTJ") and lx.movement_lemma(tok.text):
        return _verb_like_position(tok)
    return False


def _find_actions(doc: Any, limit: int) -> tuple[list[Any], dict[int, Any]]:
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
        inner = [c for c in t.children if c.i in cand_ids and c.dep_ in ("xcomp", "ccomp")]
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


# ---------------------------------------------------------------------------------------------
# Specific nodes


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


def _subject_of(tok: Any, frames_of: dict[int, list[Any]], action_ids: set[int]) -> tuple[Any | None, bool]:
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
    prev = _previous_word(tok)
    if tok.pos_ != "VERB" and prev is not None and prev.lower_ in lx.SUBJECT_WORDS:
        return prev   # mis-tagged verb right after its subject
    # A clause higher up has no subject (the parser hung it elsewhere): use the sentence's first.
    for t in tok.doc:
        if t.dep_ in ("nsubj", "nsubjpass") and t.i not in action_ids:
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
        return "ARGM-MNR"   # nominal action: "a big jump", "fast walking"
    if dep == "prep":
        return prep_role(child, passive)
    if dep in ("xcomp", "ccomp") and child.tag_ == "VBG" and child.head.lemma_.lower() in (
            "stop", "finish", "quit", "cease"):
        return "ARG1"   # "stops walking"
    if dep in ("advcl", "acl", "xcomp", "ccomp", "pcomp", "conj", "relcl", "parataxis"):
        if _is_manner_clause(child) or any(
                c.dep_ in ("mark", "advmod") and c.lower_ in ("as", "if", "like") for c in child.children):
            return "ARGM-MNR"   # "as if having a kite", "starting with the left foot"
        return None
    return None


def _build(doc: Any, text: str, truncated: bool) -> SemanticGraph:
    limit = len(text)
    actions, frames = _find_actions(doc, limit)
    frames_of: dict[int, list[Any]] = {}
    for fi, inner in frames.items():
        frames_of.setdefault(inner.i, []).append(doc[fi])
    action_ids = {a.i for a in actions}

    nodes: dict[int, list[ActionNode]] = {}
    for v in actions:
        nodes[v.i] = _action_node(v, doc, text, actions, frames, frames_of, action_ids)

    ordered, order = _temporal_order(actions, frames_of, doc)
    flat: list[ActionNode] = []
    first: dict[int, int] = {}
    last: dict[int, int] = {}
    relations: list[tuple[int, int, str]] = []
    for t in ordered:
        first[t.i] = len(flat)
        for k, node in enumerate(nodes[t.i]):
            if k:
                relations.append((len(flat) - 1, len(flat), ORDER_THEN))   # elliptical repeat
            flat.append(node)
        last[t.i] = len(flat) - 1
    relations += [(last[a.i], first[b.i], rel) for a, b, rel in order]
    relations.sort()
    return SemanticGraph(text=text, actions=flat, order=relations, truncated=truncated)


def _action_node(v, doc, text, actions, frames, frames_of, action_ids) -> list[ActionNode]:
    limit = len(text)
    lemma = _lemma(v)
    parts = _particles(v, lemma)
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
        specifics.append((_specific(role, toks, text), True))
        seen |= {t.i for t in toks}

    owners = [v] + frames_of.get(v.i, []) + parts
    misparsed_head = (v.pos_ != "VERB" and v.dep_ in ("compound", "amod", "nmod", "nsubj") and v.head.i > v.i
                      and v.head.pos_ in ("NOUN", "PROPN", "INTJ") and v.head.i not in action_ids)
    if misparsed_head:
        owners.append(v.head)   # "waves hello with his left hand": the rest hangs on "hello"
    for o in owners:
        for c in o.children:
            if c.dep_ == "prep" and any(g.i in action_ids for g in c.children):
                continue   # "after walking": a clause of its own, used for the order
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
        noun = lx.movement_noun_lemma(nouns[0].text) if nouns else None
        if noun:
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


# ---------------------------------------------------------------------------------------------
# Temporal order


def _clause_marker(v: Any, frames_of: dict[int, list[Any]]) -> tuple[str | None, Any | None]:
    """('after' | 'before' | 'while' | ..., the token the clause attaches to)."""
    for o in [v] + frames_of.get(v.i, []):
        for c in o.children:
            if c.dep_ == "mark":
                return c.lower_, o.head
        if o.dep_ == "pcomp" and o.head.dep_ == "prep":
            return o.head.lower_, o.head.head
    return None, None


def _owning_action(tok: Any | None, action_ids: set[int], frames: dict[int, Any]) -> Any | None:
    cur = tok
    for _ in range(12):
        if cur is None:
            return None
        if cur.i in action_ids:
            return cur
        if cur.i in frames:
            return frames[cur.i]
        if cur.head.i == cur.i:
            return None
        cur = cur.head
    return None


def _temporal_order(actions: list[Any], frames_of: dict[int, list[Any]], doc: Any):
    action_ids = {a.i for a in actions}
    frames = {f.i: inner for inner_i, fl in frames_of.items() for f in fl for inner in [doc[inner_i]]}
    key = {a.i: float(a.i) for a in actions}
    simultaneous: set[frozenset[int]] = set()
    for a in actions:
        marker, attach = _clause_marker(a, frames_of)
        other = _owning_action(attach, action_ids, frames) if attach is not None else None
        if other is not None and other.i == a.i and marker in _WHILE_MARKS:
            # "someone waves while walking": the parser made the while-clause the root
            near = [b for b in actions if b.i != a.i]
            other = min(near, key=lambda b: abs(b.i - a.i)) if near else None
        if other is not None and other.i != a.i:
            if marker == "after" and a.i > other.i:
                key[a.i] = key[other.i] - 0.5
            elif marker in ("before", "until", "till") and a.i < other.i:
                key[a.i] = key[other.i] + 0.5
            elif marker in _WHILE_MARKS:
                simultaneous.add(frozenset((a.i, other.i)))
        if marker is None and a.dep_ == "advcl" and a.tag_ == "VBG" and a.head.i in action_ids:
            simultaneous.add(frozenset((a.i, a.head.i)))   # "walks forward, slowly turning left"
        if any(c.lower_ in _SIMULTANEOUS_ADVERBS for c in a.children):
            earlier = [b for b in actions if b.i < a.i]
            if earlier:
                simultaneous.add(frozenset((earlier[-1].i, a.i)))
    ordered = sorted(actions, key=lambda t: (key[t.i], t.i))
    order = []
    for a, b in zip(ordered, ordered[1:]):
        rel = ORDER_WHILE if frozenset((a.i, b.i)) in simultaneous else ORDER_THEN
        order.append((a, b, rel))
    return ordered, order
