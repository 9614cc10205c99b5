"""Local descriptions: one short, regular sentence per action ("a person walks forward")."""
from __future__ import annotations

from .lexicon import third_person

SUBJECT = "a person"


def local_description(pieces: list[tuple[int, str, bool]]) -> str:
    """Join (start char, text, is_main_verb) pieces in sentence order behind the subject.

    The main verb is given as its lemma and put in the third person singular, so every caption
    has the same form whatever tense the input used ("is walking", "walked", "walk" -> "walks").
    """
    words = []
    for _, text, is_verb in sorted(pieces, key=lambda p: p[0]):
        words.append(third_person(text) if is_verb else text)
    body = " ".join(w.strip() for w in words if w.strip())
    return f"{SUBJECT} {body}".lower().strip()
