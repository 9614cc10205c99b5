"""`stats`: what a HumanML3D-layout folder holds (clips, frames, hours, captions, actions, compositions)."""
from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np

from .dataset import parse_text_file
from .splits import SPLITS


def folder_stats(root) -> dict:
    """Counts over the names listed in the split files (a folder's unlisted files are ignored)."""
    root = Path(root)
    meta = json.loads((root / "meta.json").read_text()) if (root / "meta.json").is_file() else {}
    fps = float(meta.get("fps", 20.0))
    per_split, frames, comp_lengths = {}, 0, []
    clips = captions = 0
    actions_hist: Counter = Counter()
    for s in SPLITS:
        f = root / f"{s}.txt"
        names = [n.strip() for n in f.read_text().splitlines() if n.strip()] if f.is_file() else []
        per_split[s] = len(names)
        for n in names:
            vec = root / "new_joint_vecs" / f"{n}.npy"
            if not vec.is_file():
                continue
            t = np.load(vec, mmap_mode="r", allow_pickle=False).shape[0]
            frames += t
            txt = root / "texts" / f"{n}.txt"
            n_caps = len(parse_text_file(txt)) if txt.is_file() else 0
            captions += n_caps
            act = root / "actions" / f"{n}.json"
            k = len(json.loads(act.read_text())["actions"]) if act.is_file() else 0
            actions_hist[k] += n_caps
            if n.startswith("comp_"):
                comp_lengths.append(t)
            else:
                clips += 1
    return {
        "root": str(root),
        "splits": per_split,
        "clips": clips,
        "compositions": len(comp_lengths),
        "frames": frames,
        "hours": frames / fps / 3600.0,
        "captions": captions,
        "actions_per_caption": dict(sorted(actions_hist.items())),
        "composition_frames": comp_lengths,
    }


def format_stats(st: dict) -> str:
    lines = [
        f"dataset      {st['root']}",
        f"splits       " + ", ".join(f"{k} {v}" for k, v in st["splits"].items()),
        f"clips        {st['clips']} (windows and mirrors counted)",
        f"compositions {st['compositions']}",
        f"frames       {st['frames']}",
        f"hours        {st['hours']:.2f}",
        f"captions     {st['captions']}",
        "actions per caption (0 = no actions/ record):",
    ]
    total = max(sum(st["actions_per_caption"].values()), 1)
    for k, v in st["actions_per_caption"].items():
        lines.append(f"  {k}: {v:6d} ({100 * v / total:4.1f} %)")
    c = np.asarray(st["composition_frames"])
    if len(c):
        q = np.percentile(c, [0, 25, 50, 75, 100]).astype(int)
        lines.append(f"composition frames: min {q[0]}, q25 {q[1]}, median {q[2]}, q75 {q[3]}, max {q[4]}")
        hist, edges = np.histogram(c, bins=[0, 50, 100, 150, 197])
        lines.append("  " + ", ".join(f"{int(a)}-{int(b) - 1}: {h}" for a, b, h in zip(edges[:-1], edges[1:], hist)))
    return "\n".join(lines)
