"""One Bandai clip -> dataset items: joints, windows, mirror, features, actions, captions.

Runs in the builder's worker processes; writes `new_joints/` and `new_joint_vecs/` itself and
returns what the main process needs (captions, actions, the raw joints for compositions).
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..motion.bvh import load_bvh_text
from ..motion.features import features_to_joints, joints_to_features
from .captions import LOCOMOTION, Action, clip_actions, make_captions, mirror_label
from .compose import mirror_joints
from .trajectory import summarize_path


@dataclass
class Item:
    """One sequence of the built dataset, as the main process sees it."""

    name: str
    recording: str
    content: str
    style: str
    frames: int  # frames of new_joints (= features)
    captions: list[str]
    actions: list[dict]
    joints: np.ndarray | None = field(default=None, repr=False)  # raw (T, 22, 3), for compositions
    kind: str = "clip"  # "clip" | "composition"


def item_rng(seed: int, name: str) -> np.random.Generator:
    """A generator that depends only on the build seed and the item's name (order-free, per process)."""
    h = int.from_bytes(hashlib.sha256(f"{seed}:{name}".encode()).digest()[:8], "big")
    return np.random.default_rng([seed, h])


def windows(n_frames: int, max_frames: int) -> list[tuple[int, int]]:
    """Consecutive equal windows of at most `max_frames` covering a long clip (one window if short)."""
    k = -(-n_frames // max_frames)
    edges = np.linspace(0, n_frames, k + 1).round().astype(int)
    return list(zip(edges[:-1], edges[1:]))


def write_sequence(out: Path, name: str, joints: np.ndarray, floor_quantile: float = 0.0) -> int:
    """Features and their joints, as HumanML3D stores them (both T-1 frames). Returns the frame count."""
    feats = joints_to_features(joints, floor_quantile=floor_quantile).astype(np.float32)
    if not np.isfinite(feats).all():
        raise ValueError(f"{name}: non-finite features")
    np.save(out / "new_joint_vecs" / f"{name}.npy", feats)
    np.save(out / "new_joints" / f"{name}.npy", features_to_joints(feats).astype(np.float32))
    return len(feats)


def finish_actions(actions: list[Action], frames: int) -> list[dict]:
    """Clip action frame ranges to the stored frame count (features drop one frame)."""
    out = []
    for a in actions:
        a.start, a.end = min(a.start, frames), min(a.end, frames)
        if a.end > a.start:
            out.append(a.to_json())
    out[-1]["end"] = frames
    return out


def convert_clip(job: tuple) -> dict:
    """Worker entry: (clip fields, bvh text, settings) -> {"items": [...], "error": str | None}."""
    clip, text, settings = job
    out = Path(settings["out"])
    try:
        motion = load_bvh_text(text, clip["name"], rig="bandai")
    except ValueError as e:  # BVHError is a ValueError
        return {"name": clip["name"], "items": [], "error": str(e), "note": None}
    joints = np.asarray(motion.joints, dtype=np.float32)
    note = _label_check(clip["content"], joints)
    items = []
    variants = [("", joints, clip["content"])]
    if settings["mirror"]:
        variants.append(("M", mirror_joints(joints), mirror_label(clip["content"])))
    for prefix, j, content in variants:
        spans = windows(len(j), settings["max_frames"] + 1)
        for w, (a, b) in enumerate(spans):
            seg = j[a:b]
            if len(seg) < settings["min_frames"] + 1:
                continue
            name = prefix + clip["name"] + (f"_w{w}" if len(spans) > 1 else "")
            path = summarize_path(seg) if content in LOCOMOTION else None
            acts = clip_actions(content, clip["style"], len(seg), path)
            frames = write_sequence(out, name, seg)
            caps = make_captions(acts, item_rng(settings["seed"], name), settings["captions_per_clip"])
            items.append(
                Item(
                    name=name,
                    recording=clip["recording"],
                    content=content,
                    style=clip["style"],
                    frames=frames,
                    captions=caps,
                    actions=finish_actions(acts, frames),
                    joints=seg,
                )
            )
    return {"name": clip["name"], "items": items, "error": None, "note": note}


def _label_check(content: str, joints: np.ndarray) -> str | None:
    """A note when a turn label disagrees with what the root does (captions follow the root)."""
    if not content.startswith("walk-turn-") or len(joints) < 2:
        return None
    turn = summarize_path(joints).turn_deg
    side = "left" if turn > 0 else "right"
    if abs(turn) < 35 or not content.endswith(side):
        return f"labelled {content} but turns {abs(turn):.0f} degrees to the {side}"
    return None
