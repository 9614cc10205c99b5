"""`MotionTextDataset`: motion + caption pairs from a HumanML3D-layout folder (ours, HumanML3D, KIT-ML).

Reads the folder unchanged, following HumanML3D's own loader: one item per motion with all its
whole-sequence captions, plus one item per caption that names a sub-range (start/end seconds),
cut out of its motion. Motions shorter than `min_frames` are left out; a motion longer than
`max_frames` is cropped to a random window each time it is read (HumanML3D drops >= 200 instead).
Our builds add `actions/<name>.json`; without it an item's action list is empty.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from .splits import SPLITS

HUMANML3D_MIN_FRAMES = 40


class DatasetError(ValueError):
    """The folder is not a usable HumanML3D-layout dataset; the message says what is missing."""


def _read_meta(root: Path) -> dict:
    p = root / "meta.json"
    return json.loads(p.read_text()) if p.is_file() else {}


def parse_text_file(path: Path) -> list[tuple[str, str, float, float]]:
    """(caption, tokens, start s, end s) per line of a HumanML3D text file; NaN times count as 0."""
    out = []
    for line in path.read_text(encoding="utf-8").splitlines():
        if not line.strip():
            continue
        parts = line.strip().split("#")
        caption = parts[0].strip()
        tokens = parts[1] if len(parts) > 1 else ""
        try:
            start = float(parts[2]) if len(parts) > 2 else 0.0
            end = float(parts[3]) if len(parts) > 3 else 0.0
        except ValueError:
            start = end = 0.0
        start, end = (0.0 if np.isnan(start) else start), (0.0 if np.isnan(end) else end)
        out.append((caption, tokens, start, end))
    return out


def _shift_actions(actions: list[dict], start: int, end: int) -> list[dict]:
    """Actions that overlap frames [start, end), re-based on `start` and clipped to it."""
    out = []
    for a in actions:
        s, e = max(a["start"], start) - start, min(a["end"], end) - start
        if e > s:
            out.append({**a, "start": int(s), "end": int(e)})
    return out


class MotionTextDataset(torch.utils.data.Dataset):
    """Items: dict(name, features (T, D) float32 tensor, length, text, captions, tokens, actions)."""

    def __init__(
        self,
        root,
        split: str,
        max_frames: int = 196,
        min_frames: int | None = None,
        normalize: bool = True,
        fps: float | None = None,
        seed: int = 0,
        caption_index: int | None = None,
        norm=None,
    ):
        """`norm` (mean, std): normalise with this pair instead of the folder's Mean.npy / Std.npy
        (the pair a trained VAE assumes, when the folder was rebuilt since)."""
        self.root = Path(root)
        if split not in SPLITS and not (self.root / f"{split}.txt").is_file():
            raise DatasetError(f"unknown split {split!r}: expected one of {SPLITS} (a {split}.txt in {self.root})")
        split_file = self.root / f"{split}.txt"
        for need in (split_file, self.root / "new_joint_vecs", self.root / "texts"):
            if not need.exists():
                raise DatasetError(
                    f"{need} not found: {self.root} is not a HumanML3D-layout folder "
                    "(new_joint_vecs/, texts/, train.txt/val.txt/test.txt); build one with "
                    "`python -m core.data build-bandai --out DIR`"
                )
        meta = _read_meta(self.root)
        self.min_frames = int(min_frames if min_frames is not None else meta.get("min_frames", HUMANML3D_MIN_FRAMES))
        self.max_frames = int(max_frames)
        self.normalize = normalize
        self.seed, self.epoch = int(seed), 0
        self.caption_index = caption_index
        self.mean = self.std = None
        if normalize and norm is not None:
            self.mean, self.std = (np.asarray(a, dtype=np.float32) for a in norm)
        elif normalize:
            try:
                self.mean = np.load(self.root / "Mean.npy", allow_pickle=False).astype(np.float32)
                self.std = np.load(self.root / "Std.npy", allow_pickle=False).astype(np.float32)
            except FileNotFoundError as e:
                raise DatasetError(f"{e.filename} not found: normalize=True needs the folder's Mean.npy and Std.npy") from e
        self.dim = None if self.mean is None else len(self.mean)

        names = [n.strip() for n in split_file.read_text().splitlines() if n.strip()]
        self.items: list[dict] = []
        self.skipped: dict[str, int] = {"missing": 0, "short": 0, "no_text": 0}
        for name in names:
            self._add_motion(name)
        if self.dim is not None and self.items and self.items[0]["dim"] != self.dim:
            raise DatasetError(f"features have {self.items[0]['dim']} channels but Mean.npy has {self.dim}")
        # KIT-ML: 251 features at 12.5 fps; HumanML3D and ours: 263 at 20 fps
        dim = self.dim or (self.items[0]["dim"] if self.items else 263)
        self.fps = float(fps or meta.get("fps") or (12.5 if dim == 251 else 20.0))
        self._expand_crops()

    def _add_motion(self, name: str) -> None:
        fpath, tpath = self.root / "new_joint_vecs" / f"{name}.npy", self.root / "texts" / f"{name}.txt"
        if not fpath.is_file() or not tpath.is_file():
            self.skipped["missing"] += 1
            return
        shape = np.load(fpath, mmap_mode="r", allow_pickle=False).shape  # header only
        apath = self.root / "actions" / f"{name}.json"
        actions = json.loads(apath.read_text())["actions"] if apath.is_file() else []
        self.items.append(
            {"name": name, "file": fpath, "start": 0, "end": shape[0], "dim": shape[1], "lines": parse_text_file(tpath), "actions": actions}
        )

    def _expand_crops(self) -> None:
        """Whole-motion items keep their whole-motion captions; each timed caption becomes its own item."""
        out = []
        for it in self.items:
            whole = [ln for ln in it["lines"] if ln[2] == 0.0 and ln[3] == 0.0]
            for cap, tok, s, e in it["lines"]:
                if s == 0.0 and e == 0.0:
                    continue
                f0, f1 = int(s * self.fps), min(int(e * self.fps), it["end"])
                if f1 - f0 < self.min_frames:
                    self.skipped["short"] += 1
                    continue
                out.append({**it, "name": f"{it['name']}@{f0}-{f1}", "start": f0, "end": f1,
                            "captions": [(cap, tok)], "actions": _shift_actions(it["actions"], f0, f1)})
            if not whole:
                self.skipped["no_text"] += 1
                continue
            if it["end"] < self.min_frames:
                self.skipped["short"] += 1
                continue
            out.append({**it, "captions": [(c, t) for c, t, _, _ in whole]})
        for it in out:
            del it["lines"]
        self.items = out

    def set_epoch(self, epoch: int) -> None:
        """Change the caption and crop draws (deterministic per seed, epoch and index)."""
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, index: int) -> dict:
        it = self.items[index]
        rng = np.random.default_rng([self.seed, self.epoch, index])
        feats = np.load(it["file"], allow_pickle=False)[it["start"] : it["end"]].astype(np.float32)
        actions = it["actions"]
        if len(feats) > self.max_frames:
            off = int(rng.integers(0, len(feats) - self.max_frames + 1))
            feats = feats[off : off + self.max_frames]
            actions = _shift_actions(actions, off, off + self.max_frames)
        if self.normalize:
            feats = (feats - self.mean) / self.std
        k = self.caption_index % len(it["captions"]) if self.caption_index is not None else int(rng.integers(len(it["captions"])))
        caption, tokens = it["captions"][k]
        return {
            "name": it["name"],
            "features": torch.from_numpy(np.ascontiguousarray(feats)),
            "length": len(feats),
            "text": caption,
            "tokens": tokens,
            "captions": [c for c, _ in it["captions"]],
            "actions": [dict(a) for a in actions],
        }

    def denormalize(self, features):
        """Undo the folder's normalisation (numpy or torch, (..., D))."""
        if self.mean is None:
            return features
        if isinstance(features, torch.Tensor):
            return features * torch.from_numpy(self.std) + torch.from_numpy(self.mean)
        return features * self.std + self.mean


def collate(batch: list[dict]) -> dict:
    """Pad to the longest item: features (B, Tmax, D), mask (B, Tmax) True on real frames, lengths (B,)."""
    if not batch:
        raise ValueError("collate needs at least one item")
    lengths = torch.tensor([b["length"] for b in batch], dtype=torch.long)
    tmax, dim = int(lengths.max()), batch[0]["features"].shape[-1]
    feats = torch.zeros(len(batch), tmax, dim, dtype=torch.float32)
    for i, b in enumerate(batch):
        feats[i, : b["length"]] = b["features"]
    mask = torch.arange(tmax)[None, :] < lengths[:, None]
    return {
        "features": feats,
        "mask": mask,
        "lengths": lengths,
        "texts": [b["text"] for b in batch],
        "tokens": [b.get("tokens", "") for b in batch],
        "names": [b["name"] for b in batch],
        "actions": [b["actions"] for b in batch],
    }
