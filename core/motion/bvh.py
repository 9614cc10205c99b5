"""BVH in and out: any BVH -> SMPL-22 joints in metres at 20 fps (`load_bvh`), and back (`save_bvh`).

    >>> m = load_bvh("walk.bvh")              # rig found from the joint names
    >>> m.joints.shape                        # (T, 22, 3), metres, Y up, 20 fps
    >>> save_bvh("out.bvh", m.joints)         # an SMPL-22 skeleton Blender's importer opens
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .bvh_parse import BVHError, parse_bvh, world_positions
from .bvh_write import bvh_text, save_bvh
from .rigs import PRESET_UNITS, PRESETS, map_rig
from .skeleton import FPS

__all__ = ["Motion", "BVHError", "load_bvh", "load_bvh_text", "save_bvh", "bvh_text", "UNITS", "RIGS"]

RIGS = ["auto", *PRESETS]
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254}
# leg (hip-knee-ankle) plus pelvis-to-head chain of an adult, metres: what "auto" units aim for
_NOMINAL_BODY = 1.4


@dataclass
class Motion:
    joints: np.ndarray  # (T, 22, 3) float32, metres, Y up
    fps: float = FPS
    name: str = ""
    source_fps: float = FPS
    rig: str = "smpl"
    scale: float = 1.0  # metres per file unit that was applied
    synthesised: list[str] = field(default_factory=list)  # SMPL joints the rig lacked

    @property
    def n_frames(self) -> int:
        return len(self.joints)


def body_size(joints: np.ndarray) -> float:
    """Pose-independent size of one SMPL-22 pose (22, 3): left leg plus the pelvis-to-head chain."""
    path = [(1, 4), (4, 7), (0, 3), (3, 6), (6, 9), (9, 12), (12, 15)]
    return float(sum(np.linalg.norm(joints[a] - joints[b]) for a, b in path))


def guess_scale(joints: np.ndarray, rig: str) -> float:
    """Metres per file unit: the rig's known unit, else m / cm / mm / inch, whichever gives a human size."""
    if rig in PRESET_UNITS:
        return PRESET_UNITS[rig]
    size = body_size(joints[0])
    if not size > 0:
        raise ValueError("the skeleton has zero size in frame 0")
    return min(UNITS.values(), key=lambda s: abs(math.log(size * s / _NOMINAL_BODY)))


def _scale_from(units, joints: np.ndarray, rig: str) -> float:
    if units == "auto":
        return guess_scale(joints, rig)
    if isinstance(units, str):
        if units not in UNITS:
            raise ValueError(f"unknown units {units!r}; use 'auto', one of {list(UNITS)}, or metres per unit")
        return UNITS[units]
    scale = float(units)
    if not scale > 0:
        raise ValueError(f"units as a number means metres per file unit and must be > 0, got {units}")
    return scale


def load_bvh_text(
    text: str, name: str = "<bvh>", rig: str | dict = "auto", *, units="auto", fps: float = FPS,
    up: str = "y",
) -> Motion:
    """Read BVH text (e.g. streamed from a tar) into SMPL-22 joints (T, 22, 3) in metres at `fps`.

    rig: "auto" (match names), a preset ("bandai", "mixamo", "cmu", "cc", "smpl") or
    {smpl_joint: file_joint}. units: "auto" (from the skeleton's size), "m", "cm", "mm", "inch",
    or metres per unit. up: the file's up axis, "y" or "z" (Z-up files are turned to Y up).
    Raises BVHError (a ValueError) naming `name` for malformed, truncated, empty or unmappable files.
    """
    bvh = parse_bvh(text, name)
    try:
        mapping = map_rig(bvh.names, rig)
        joints = mapping.apply(world_positions(bvh, fps))
        if up.lower() == "z":
            joints = np.stack([joints[..., 0], joints[..., 2], -joints[..., 1]], axis=-1)
        elif up.lower() != "y":
            raise ValueError(f"up must be 'y' or 'z', got {up!r}")
        scale = _scale_from(units, joints, mapping.rig)
    except ValueError as e:
        raise BVHError(name, str(e)) from None
    joints = joints * scale
    return Motion(
        joints=joints.astype(np.float32), fps=fps, name=name, source_fps=bvh.fps,
        rig=mapping.rig, scale=scale, synthesised=mapping.synthesised,
    )


def load_bvh(path, rig: str | dict = "auto", **kwargs) -> Motion:
    """Read a BVH file; see `load_bvh_text` for the options. The Motion's name is the file stem."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        text = path.read_text(encoding="latin-1")
    motion = load_bvh_text(text, str(path), rig, **kwargs)
    motion.name = path.stem
    return motion

