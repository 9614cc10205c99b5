"""`combine`: several built HumanML3D-layout folders (the Bandai build, the CMU build) as one.

The training stages read one folder; this makes it without copying: the per-item files are symbolic
links into the parts, the split lists are the parts' interleaved in proportion (each part keeps its own
splits, so every part's test split stays a test split; a stage that reads the first N items of a
split, e.g. a VAE stage's val_clips, reads both parts), Mean/Std are recomputed over the joined train split
and meta.json names each part by the hash of its data identity (core.data.build.data_identity), so
the same parts combined again hash the same.
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
from pathlib import Path

import numpy as np

from .build import OUTPUT_DIRS, data_identity, fresh_output
from .normalization import RunningMoments
from .splits import SPLITS

def interleave(lists: list[list[str]]) -> list[str]:
    """The lists merged so that every prefix holds each list in proportion to its length (each
    list's order kept): item i of a list of n sits at (i + 0.5) / n of the way through."""
    keyed = [((i + 0.5) / len(lst), k, i) for k, lst in enumerate(lists) for i in range(len(lst))]
    return [lists[k][i] for _, k, i in sorted(keyed)]


def part_identity(folder: Path) -> dict:
    meta_path = folder / "meta.json"
    if not meta_path.is_file():
        raise ValueError(f"{folder} has no meta.json: build it first (python -m core.data build-bandai / build-cmu)")
    meta = json.loads(meta_path.read_text())
    if not meta.get("complete"):
        raise ValueError(f"{folder}'s build did not finish: build it again")
    ident = hashlib.sha256(json.dumps(data_identity(meta), sort_keys=True).encode()).hexdigest()
    return {"identity": f"sha256:{ident}", "fps": meta.get("fps"), "min_frames": meta.get("min_frames"),
            "max_frames": meta.get("max_frames"), "kind": meta.get("settings", {}).get("kind", "bandai")}


def combine(parts: list[str | os.PathLike], out: str | os.PathLike, log=logging.getLogger(__name__).info) -> dict:
    """Write the combined folder `out` from `parts`; returns its summary. Item names must not clash."""
    parts = [Path(p).resolve() for p in parts]
    if len(parts) < 2:
        raise ValueError("combine needs at least two built folders")
    idents = [part_identity(p) for p in parts]
    if len({i["fps"] for i in idents}) != 1:
        raise ValueError(f"the parts have different frame rates {[i['fps'] for i in idents]}")
    out = Path(out)
    if out.resolve() in parts:
        raise ValueError("--out must be a new folder, not one of the parts")
    fresh_output(out)
    names: dict[str, list[str]] = {s: [] for s in SPLITS}
    per_part: dict[Path, dict[str, list[str]]] = {p: {} for p in parts}
    owner: dict[str, Path] = {}
    for p in parts:
        for s in SPLITS:
            per_part[p][s] = (p / f"{s}.txt").read_text().split()
            for n in per_part[p][s]:
                if n in owner:
                    raise ValueError(f"item {n} is in both {owner[n]} and {p}")
                owner[n] = p
                names[s].append(n)
        for d in OUTPUT_DIRS:
            for f in (p / d).iterdir():
                (out / d / f.name).symlink_to(f)
    for s in SPLITS:
        (out / f"{s}.txt").write_text("".join(f"{n}\n" for n in interleave([per_part[p][s] for p in parts])))
    moments = RunningMoments(263)
    for n in names["train"]:
        moments.add(np.load(out / "new_joint_vecs" / f"{n}.npy", allow_pickle=False))
    mean, std = moments.mean_std(grouped=True)
    np.save(out / "Mean.npy", mean)
    np.save(out / "Std.npy", std)
    licences = [f"== {p.name} ==\n{(p / 'LICENSE').read_text()}" for p in parts if (p / "LICENSE").is_file()]
    (out / "LICENSE").write_text("This folder joins the folders below; each keeps its own terms.\n\n" + "\n".join(licences))
    summary = {"items": {s: len(v) for s, v in names.items()}, "train_frames_for_mean_std": moments.n,
               "parts": {p.name: {s: sum(owner[n] == p for n in names[s]) for s in SPLITS} for p in parts}}
    meta = {"format": "humanml3d", "fps": idents[0]["fps"],
            "min_frames": min(i["min_frames"] for i in idents), "max_frames": max(i["max_frames"] for i in idents),
            "settings": {"kind": "combined", "parts": [{"name": p.name, **i} for p, i in zip(parts, idents)]},
            "summary": summary, "complete": True}
    (out / "meta.json").write_text(json.dumps(meta, indent=1))
    log(f"combined {', '.join(p.name for p in parts)} into {out}: items {summary['items']}")
    return summary
