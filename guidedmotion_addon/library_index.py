"""The local action library's index: the BVH clips of a folder and the words they are found by.

bpy-free. Words come from the file name (Bandai-Namco: dataset-1_walk_happy_001 -> walk, happy),
a JSON sidecar's text values, and captions in a sidecar .txt (HumanML3D style, 'caption#tokens#...').
"""
from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass

MAX_CLIPS = 20000  # a folder bigger than this is probably not a clip library


@dataclass
class Clip:
    name: str
    path: str
    labels: str  # space-separated words, lower case
    captions: tuple[str, ...] = ()

    @property
    def sentence(self) -> str:
        """What the text encoder embeds for this clip."""
        return self.captions[0] if self.captions else "a person " + self.labels


def _words(text: str) -> list[str]:
    return [w for w in re.split(r"[^a-z]+", text.lower()) if w and w not in {"dataset", "bvh"}]


def _sidecar_words(path: str) -> tuple[list[str], list[str]]:
    stem = os.path.splitext(path)[0]
    words, captions = [], []
    if os.path.isfile(stem + ".json"):
        try:
            with open(stem + ".json", encoding="utf-8") as f:
                data = json.load(f)
        except (OSError, ValueError):
            data = {}
        if isinstance(data, dict):
            for value in data.values():
                if isinstance(value, str):
                    words += _words(value)
    if os.path.isfile(stem + ".txt"):
        with open(stem + ".txt", encoding="utf-8", errors="replace") as f:
            for line in f:
                caption = line.split("#", 1)[0].strip()
                if caption:
                    captions.append(caption)
                    words += _words(caption)
    return words, captions


def scan(folder: str) -> list[Clip]:
    """Every .bvh under `folder` (recursively), sorted by name."""
    if not folder or not os.path.isdir(folder):
        raise FileNotFoundError(f"Library folder not found: {folder or '(none)'}; pick a folder that holds .bvh files")
    clips = []
    for root, _dirs, files in os.walk(folder):
        for file in files:
            if not file.lower().endswith(".bvh"):
                continue
            path = os.path.join(root, file)
            name = os.path.splitext(file)[0]
            extra, captions = _sidecar_words(path)
            words = list(dict.fromkeys(_words(name) + extra))
            clips.append(Clip(name=name, path=path, labels=" ".join(words), captions=tuple(captions)))
            if len(clips) > MAX_CLIPS:
                raise ValueError(f"More than {MAX_CLIPS} BVH files under {folder}: pick the folder of one data set")
    clips.sort(key=lambda c: c.name)
    return clips


def _stem(word: str) -> str:
    # Enough to match 'walks'/'walking'/'walked' with 'walk' without a dictionary.
    if word.endswith("ily") and len(word) > 5:
        return word[:-3] + "y"
    for suffix in ("ing", "ly", "ed", "es", "s"):
        if word.endswith(suffix) and len(word) - len(suffix) >= 3:
            return word[: -len(suffix)]
    return word


def name_scores(query: str, clips: list[Clip]) -> list[float]:
    """Share of the query's words found among each clip's words (prefix match on stems)."""
    wanted = [_stem(w) for w in _words(query) if w not in {"a", "the", "person", "and", "then", "while"}]
    if not wanted:
        return [0.0] * len(clips)
    scores = []
    for clip in clips:
        stems = [_stem(w) for w in clip.labels.split()]
        hits = sum(any(s.startswith(w) or w.startswith(s) for s in stems) for w in wanted)
        scores.append(hits / len(wanted))
    return scores


def rank(query: str, clips: list[Clip], similarity: list[float] | None = None) -> list[tuple[Clip, float]]:
    """Clips best first: text-encoder similarity when given (name matches break ties), else name matches."""
    names = name_scores(query, clips)
    if similarity is None:
        scored = [(c, s) for c, s in zip(clips, names) if s > 0]
    else:
        scored = [(c, float(sim) + 0.1 * s) for c, sim, s in zip(clips, similarity, names)]
    scored.sort(key=lambda cs: (-cs[1], cs[0].name))
    return scored
