"""How an action is named to the user, shared by the panels and the take's notes (generation).

Its own module so that generation does not import the panels, which import the library, which
imports generation (the add-on's modules form no import loop; tests/test_import_layers.py checks it).
"""
from __future__ import annotations


def action_label(item) -> str:
    """'walks forward' from the local description 'a person walks forward' (else the action's words)."""
    text = item.local_description or item.text or item.verb
    for lead in ("a person ", "a man ", "a woman ", "someone "):
        if text.lower().startswith(lead):
            return text[len(lead):]
    return text


def unseen_text(item) -> str:
    """'jumps — not in the training data: give it a reference clip'."""
    return f"{action_label(item)} — not in the training data: give it a reference clip"
