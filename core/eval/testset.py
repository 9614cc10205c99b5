"""The clips an evaluation runs on, read straight from a HumanML3D-layout folder (un-normalised).

Reading the files (not the training Dataset) keeps evaluation independent of training-time
cropping and normalisation, and works unchanged on real HumanML3D / KIT-ML folders.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

MAX_FRAMES = 196
COMPLEX_MIN_ACTIONS = 3   # paper Tab. 3: >= 3 local actions ...
COMPLEX_MIN_FRAMES = 150  # ... and >= 150 frames


@dataclass
class EvalClip:
    name: str
    features: np.ndarray          # (T, 263) un-normalised, T <= max_frames
    joints: np.ndarray            # (T + 1, 22, 3) the joints the features were computed from
    captions: list[str]           # whole-clip captions
    actions: list[dict] = field(default_factory=list)  # {"text", "verb", "start", "end"}

    @property
    def length(self) -> int:
        return len(self.features)

    @property
    def is_complex(self) -> bool:
        return len(self.actions) >= COMPLEX_MIN_ACTIONS and self.length >= COMPLEX_MIN_FRAMES


def read_captions(path: Path) -> list[str]:
    """Whole-clip captions of a `texts/<name>.txt` (`caption#tokens#start#end`, 0/0 = whole clip);
    when a clip has only segment captions, all of them."""
    whole, seg = [], []
    for line in path.read_text(encoding="utf-8").splitlines():
        parts = line.strip().split("#")
        if not parts or not parts[0].strip():
            continue
        try:
            start, end = (float(parts[2]), float(parts[3])) if len(parts) >= 4 else (0.0, 0.0)
        except ValueError:
            start, end = 0.0, 0.0
        (whole if start == 0.0 and end == 0.0 else seg).append(parts[0].strip())
    return whole or seg


def load_split(root, split: str = "test", *, max_frames: int = MAX_FRAMES, min_frames: int = 2,
               limit: int | None = None) -> list[EvalClip]:
    """Clips listed in `<split>.txt` that have features, joints and a caption, in file order,
    cut to their first `max_frames` feature frames. `limit` keeps the first N."""
    root = Path(root)
    listing = root / f"{split}.txt"
    if not listing.is_file():
        raise FileNotFoundError(f"{listing} not found: --data must be a HumanML3D-layout folder "
                                f"(build one with `python -m core.data build-bandai --out DIR`)")
    names = [n.strip() for n in listing.read_text().splitlines() if n.strip()]
    clips: list[EvalClip] = []
    for name in names:
        fp, jp, tp = root / "new_joint_vecs" / f"{name}.npy", root / "new_joints" / f"{name}.npy", root / "texts" / f"{name}.txt"
        if not (fp.is_file() and jp.is_file() and tp.is_file()):
            continue
        caps = read_captions(tp)
        if not caps:
            continue
        f = np.load(fp, allow_pickle=False).astype(np.float32)[:max_frames]
        if len(f) < min_frames:
            continue
        j = np.load(jp, allow_pickle=False).astype(np.float32)[: len(f) + 1]
        actions = []
        ap = root / "actions" / f"{name}.json"
        if ap.is_file():
            actions = json.loads(ap.read_text()).get("actions", [])
        clips.append(EvalClip(name, f, j, caps, actions))
        if limit is not None and len(clips) >= limit:
            break
    if not clips:
        raise ValueError(f"no usable clips in {listing} (each needs new_joint_vecs, new_joints and texts files)")
    return clips


def pick_captions(clips: list[EvalClip], rng: np.random.Generator) -> list[str]:
    """One caption per clip, drawn with `rng` (T2M draws one per repetition)."""
    return [c.captions[int(rng.integers(len(c.captions)))] for c in clips]
