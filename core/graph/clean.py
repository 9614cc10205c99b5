"""Input checks and clean-up before parsing: markup, symbols, whitespace, length."""
from __future__ import annotations

import html
import re
import unicodedata

# GraphMotion drops words past index 75; a caption longer than that is cut to its first 75 words.
MAX_WORDS = 75
# A "word" of thousands of characters (no spaces) is cut too, so that parsing stays fast.
MAX_CHARS = 1000

EMPTY_MESSAGE = (
    "the description is empty; type a description of a movement, "
    "e.g. 'a person walks forward and waves'"
)

_TAG = re.compile(r"<[^<>]{0,200}>")
_MARKDOWN = re.compile(r"[*_`#~|\[\]{}\\]+")
_SPACE = re.compile(r"\s+")


def clean_text(text: object) -> tuple[str, bool]:
    """Return (cleaned text, truncated?). Raises ValueError when nothing describable is left."""
    if not isinstance(text, str):
        raise ValueError(f"expected the description as a string, got {type(text).__name__}; "
                         "type a description of a movement")
    s = html.unescape(text)
    s = _TAG.sub(" ", s)
    s = _MARKDOWN.sub(" ", s)
    # Emoji, pictographs and control characters carry nothing the parser or encoder can use.
    s = "".join(" " if _is_noise(ch) else ch for ch in s)
    s = _SPACE.sub(" ", s).strip()
    s = s.replace(" & ", " and ")   # the parser reads "and" as a conjunction, "&" it does not
    if not any(ch.isalpha() for ch in s):
        raise ValueError(EMPTY_MESSAGE)
    truncated = False
    words = s.split(" ")
    if len(words) > MAX_WORDS:
        s = " ".join(words[:MAX_WORDS])
        truncated = True
    if len(s) > MAX_CHARS:
        cut = s.rfind(" ", 0, MAX_CHARS)
        s = s[: cut if cut > MAX_CHARS // 2 else MAX_CHARS]
        truncated = True
    return s, truncated


def _is_noise(ch: str) -> bool:
    cat = unicodedata.category(ch)
    return cat in ("So", "Sk", "Cs", "Co", "Cn", "Cf") or (cat == "Cc" and ch not in "\t\n\r")
