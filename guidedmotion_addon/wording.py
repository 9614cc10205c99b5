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


# ---------------------------------------------------------------- fitting text to the sidebar

# Width of an average character of Blender's UI font at UI scale 1 (11 pt), in pixels, and what a
# label loses to the panel's margins and its icon.
CHAR_PX = 6.5
MARGIN_PX = 44


def line_width(context, indent_px: float = 0.0, fallback: int = 40) -> int:
    """How many characters fit on one label line of the region being drawn (the sidebar), from
    its width and the UI scale; `fallback` where there is no region (scripts, background mode)."""
    region = getattr(context, "region", None)
    width = getattr(region, "width", 0) or 0
    if width <= 0:
        return fallback
    prefs = getattr(context, "preferences", None)
    scale = getattr(getattr(prefs, "system", None), "ui_scale", 1.0) or 1.0
    return max(12, int((width - (MARGIN_PX + indent_px) * scale) / (CHAR_PX * scale)))


def wrap(text: str, width: int) -> list[str]:
    """`text` as lines of at most `width` characters, broken between words (a word longer than a
    line, e.g. a path, is broken inside); the sidebar does not wrap labels itself."""
    lines, line = [], ""
    for word in text.split():
        while len(word) > width:
            if line:
                lines.append(line)
                line = ""
            lines.append(word[:width])
            word = word[width:]
        if line and len(line) + 1 + len(word) > width:
            lines.append(line)
            line = word
        else:
            line = f"{line} {word}".strip()
    return lines + [line] if line else lines


def fit(text: str, width: int, max_lines: int) -> list[str]:
    """wrap(), at most `max_lines` lines: the last one ends in '…' when the text goes on."""
    lines = wrap(text, width)
    if len(lines) <= max_lines:
        return lines
    kept = lines[:max_lines]
    last = kept[-1]
    while last and len(last) + 2 > width:
        last = last.rsplit(" ", 1)[0] if " " in last else last[:-1]
    kept[-1] = last + " …"
    return kept


# ---------------------------------------------------------------- takes and prompts

def take_label(seed: int, verbs, lambdas) -> str:
    """'seed 3 · walk 0.75 wave 1.00': what tells one take of a prompt from another."""
    parts = [f"{verb} {float(lam):.2f}" for verb, lam in zip(verbs, lambdas)]
    return " · ".join([f"seed {seed}"] + ([" ".join(parts)] if parts else []))


def cut_note(words_read: str, max_words: int) -> str:
    """The warning for a prompt the parser cut: where it stopped reading."""
    tail = " ".join(words_read.split()[-4:])
    return (f"The prompt is longer than the {max_words} words the model reads: it stops at '…{tail}'; "
            "shorten the prompt or split it into takes")


def short_actions_note(n_actions: int, n_frames: int, fps: int = 20, ranges=None, verbs=()) -> str:
    """The warning for actions that get under 1 s of the take ("" when every one gets 1 s or more).
    `ranges`: each action's frames [start, end) once a take has them, else the take is shared evenly."""
    if n_actions <= 0 or n_frames <= 0:
        return ""
    if ranges:
        short = [(i, e - s) for i, (s, e) in enumerate(ranges) if e - s < fps]
        if not short:
            return ""
        names = [(verbs[i] if i < len(verbs) else f"action {i + 1}") for i, _ in short]
        shown = ", ".join(f"{n} {f / fps:.1f} s" for n, (_, f) in zip(names[:4], short[:4]))
        more = f" and {len(short) - 4} more" if len(short) > 4 else ""
        return f"{len(short)} action(s) got under 1 s: {shown}{more}; give fewer actions or a longer take"
    each = n_frames / n_actions
    if each >= fps:
        return ""
    return (f"{n_actions} actions in {n_frames / fps:.1f} s: about {each / fps:.1f} s each, under 1 s; "
            "give fewer actions or a longer take")
