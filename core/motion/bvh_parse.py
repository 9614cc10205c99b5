"""BVH text -> hierarchy, channels and frames; forward kinematics of the BVH skeleton.

Any channel order, position channels on any joint (a joint's position channels replace its
OFFSET, as Blender's importer and the Bandai-Namco data read them), any frame time, End Sites.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from .quaternion import axis_angle_matrix, matrix_to_quat, quat_to_matrix, slerp

_CHANNELS = {
    "xposition": ("pos", 0), "yposition": ("pos", 1), "zposition": ("pos", 2),
    "xrotation": ("rot", "X"), "yrotation": ("rot", "Y"), "zrotation": ("rot", "Z"),
}


class BVHError(ValueError):
    """A BVH file that cannot be read or mapped; the message names the file and the reason."""

    def __init__(self, name: str, reason: str):
        self.name = name
        self.reason = reason
        super().__init__(f"{name}: {reason}")


@dataclass
class BVHJoint:
    name: str
    parent: int  # index into BVHSkeleton.joints, -1 for the root
    offset: np.ndarray  # (3,) in file units
    channels: list[str]  # as written, e.g. ["Xposition", "Zrotation", ...]
    channel_start: int  # column of the first channel in a frame line
    end_site: np.ndarray | None = None  # (3,) offset of the End Site, if any


@dataclass
class BVHData:
    name: str
    joints: list[BVHJoint]
    frame_time: float
    frames: np.ndarray  # (F, n_channels) float64
    names: list[str] = field(init=False)

    def __post_init__(self):
        self.names = [j.name for j in self.joints]

    @property
    def fps(self) -> float:
        """Frames per second; frame times are written rounded (0.0333333), so a rate within
        0.01 % of a whole number is taken as that number."""
        fps = 1.0 / self.frame_time
        return float(round(fps)) if abs(fps - round(fps)) <= 1e-4 * fps else fps


class _Tokens:
    def __init__(self, name: str, text: str):
        self.name = name
        self.toks = text.split()
        self.i = 0

    def next(self, what: str) -> str:
        if self.i >= len(self.toks):
            raise BVHError(self.name, f"file ends early: expected {what} (truncated file?)")
        tok = self.toks[self.i]
        self.i += 1
        return tok

    def peek(self) -> str | None:
        return self.toks[self.i] if self.i < len(self.toks) else None

    def expect(self, word: str) -> None:
        tok = self.next(repr(word))
        if tok.upper() != word.upper():
            raise BVHError(self.name, f"expected {word!r} but found {tok!r} (token {self.i})")

    def number(self, what: str) -> float:
        tok = self.next(what)
        try:
            return float(tok)
        except ValueError:
            raise BVHError(self.name, f"expected a number for {what} but found {tok!r}") from None


def _parse_joint(tk: _Tokens, name: str, parent: int, joints: list[BVHJoint], ncols: list[int]):
    tk.expect("{")
    tk.expect("OFFSET")
    offset = np.array([tk.number(f"the OFFSET of {name}") for _ in range(3)])
    channels: list[str] = []
    if (tk.peek() or "").upper() == "CHANNELS":
        tk.next("CHANNELS")
        n = tk.number(f"the channel count of {name}")
        if n != int(n) or not 0 <= n <= 6:
            raise BVHError(tk.name, f"joint {name} declares {n} channels; a BVH joint has 0 to 6")
        for _ in range(int(n)):
            ch = tk.next(f"a channel name of {name}")
            if ch.lower() not in _CHANNELS:
                raise BVHError(tk.name, f"joint {name} has an unknown channel {ch!r}")
            channels.append(ch)
    me = len(joints)
    joints.append(BVHJoint(name, parent, offset, channels, ncols[0]))
    ncols[0] += len(channels)
    while True:
        tok = tk.next(f"JOINT, End Site or '}}' inside {name}")
        up = tok.upper()
        if up == "}":
            return
        if up == "JOINT":
            _parse_joint(tk, tk.next("a joint name"), me, joints, ncols)
        elif up == "END":
            tk.expect("Site")
            tk.expect("{")
            tk.expect("OFFSET")
            joints[me].end_site = np.array([tk.number(f"the End Site of {name}") for _ in range(3)])
            tk.expect("}")
        else:
            raise BVHError(tk.name, f"unexpected {tok!r} inside joint {name}")


def parse_bvh(text: str, name: str = "<bvh>") -> BVHData:
    """Parse BVH text. Raises BVHError (naming `name`) for malformed, truncated or empty files."""
    if not isinstance(text, str):
        raise BVHError(name, f"expected BVH text (str), got {type(text).__name__}; decode bytes first")
    split_at = re.search(r"^\s*MOTION\s*$", text, flags=re.MULTILINE | re.IGNORECASE)
    if split_at is None:
        raise BVHError(name, "no MOTION section (truncated file, or not a BVH)")
    head, motion = text[: split_at.start()], text[split_at.end():]
    tk = _Tokens(name, head)
    if (tk.peek() or "").upper() != "HIERARCHY":
        raise BVHError(name, "does not start with HIERARCHY; not a BVH file")
    tk.next("HIERARCHY")
    tk.expect("ROOT")
    joints: list[BVHJoint] = []
    ncols = [0]
    _parse_joint(tk, tk.next("the root name"), -1, joints, ncols)
    if tk.peek() is not None:
        raise BVHError(name, f"unexpected {tk.peek()!r} after the hierarchy (only one ROOT is supported)")

    lines = motion.strip().splitlines()
    if len(lines) < 2:
        raise BVHError(name, "MOTION section lacks 'Frames:' and 'Frame Time:' (truncated file?)")
    n_frames = _header_value(name, lines[0], "Frames:")
    frame_time = _header_value(name, lines[1], "Frame Time:")
    if n_frames != int(n_frames) or n_frames < 0:
        raise BVHError(name, f"'Frames:' must be a whole number, got {n_frames}")
    n_frames = int(n_frames)
    if n_frames == 0:
        raise BVHError(name, "has zero frames; there is no motion to read")
    if not frame_time > 0:
        raise BVHError(name, f"'Frame Time:' must be positive, got {frame_time}")
    rows = [ln for ln in lines[2:] if ln.strip()]
    if len(rows) < n_frames:
        raise BVHError(name, f"truncated: header says {n_frames} frames but only {len(rows)} are present")
    split = [r.split() for r in rows[:n_frames]]
    for i, values in enumerate(split):
        if i == len(rows) - 1 and len(values) < ncols[0]:
            raise BVHError(name, f"truncated: the last frame ({i}) has {len(values)} of {ncols[0]} values")
        if len(values) != ncols[0]:
            raise BVHError(
                name, f"frame {i} has {len(values)} values but the hierarchy declares {ncols[0]} channels"
            )
    try:
        frames = np.array(split, dtype=np.float64).reshape(n_frames, ncols[0])
    except ValueError as e:
        raise BVHError(name, f"a frame line holds something that is not a number ({e})") from None
    if not np.all(np.isfinite(frames)):
        raise BVHError(name, "frame data contain NaN or infinite values")
    return BVHData(name, joints, float(frame_time), frames)


def _header_value(name: str, line: str, key: str) -> float:
    if not line.strip().lower().startswith(key.lower()):
        raise BVHError(name, f"expected {key!r} in the MOTION section, found {line.strip()[:40]!r}")
    value = line.strip()[len(key):].strip()
    try:
        return float(value)
    except ValueError:
        raise BVHError(name, f"{key!r} is followed by {value!r}, not a number") from None


def local_transforms(bvh: BVHData) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame local rotations (F, J, 3, 3) and translations (F, J, 3), file units.

    Rotation channels compose in the order written: "Zrotation Xrotation Yrotation" = Rz @ Rx @ Ry.
    """
    f = len(bvh.frames)
    rots = np.broadcast_to(np.eye(3), (f, len(bvh.joints), 3, 3)).copy()
    trans = np.broadcast_to(np.stack([j.offset for j in bvh.joints]), (f, len(bvh.joints), 3)).copy()
    for ji, joint in enumerate(bvh.joints):
        for k, ch in enumerate(joint.channels):
            kind, axis = _CHANNELS[ch.lower()]
            col = bvh.frames[:, joint.channel_start + k]
            if kind == "pos":
                trans[:, ji, axis] = col
            else:
                rots[:, ji] = rots[:, ji] @ axis_angle_matrix(axis, col)
    return rots, trans


def forward_kinematics(parents: list[int], rots: np.ndarray, trans: np.ndarray) -> np.ndarray:
    """World positions (F, J, 3) from local rotations (F, J, 3, 3) and translations (F, J, 3)."""
    glob_r = np.empty_like(rots)
    pos = np.empty_like(trans)
    for ji, p in enumerate(parents):  # parents always come before children
        if p < 0:
            glob_r[:, ji] = rots[:, ji]
            pos[:, ji] = trans[:, ji]
        else:
            glob_r[:, ji] = glob_r[:, p] @ rots[:, ji]
            pos[:, ji] = pos[:, p] + np.einsum("fij,fj->fi", glob_r[:, p], trans[:, ji])
    return pos


def resample_times(n_frames: int, src_fps: float, dst_fps: float) -> np.ndarray:
    """Fractional source-frame positions of the frames at dst_fps covering the same time span."""
    duration = (n_frames - 1) / src_fps
    n = int(np.floor(duration * dst_fps + 1e-6)) + 1
    return np.minimum(np.arange(n) * (src_fps / dst_fps), n_frames - 1)


def world_positions(bvh: BVHData, fps: float | None = None) -> np.ndarray:
    """World positions (F, J, 3) of every joint in file units, optionally resampled to `fps`.

    Resampling interpolates the local transforms (slerp rotations, lerp translations) and then
    poses the skeleton, so bones keep their lengths (interpolating positions would shorten them).
    """
    rots, trans = local_transforms(bvh)
    parents = [j.parent for j in bvh.joints]
    if fps is None or abs(fps - bvh.fps) <= 1e-6 * fps or len(bvh.frames) == 1:
        return forward_kinematics(parents, rots, trans)
    at = resample_times(len(bvh.frames), bvh.fps, fps)
    i0 = np.minimum(np.floor(at).astype(int), len(bvh.frames) - 2)
    w = at - i0
    quats = matrix_to_quat(rots)
    q = slerp(quats[i0], quats[i0 + 1], np.broadcast_to(w[:, None], quats[i0].shape[:-1]))
    t = (1 - w)[:, None, None] * trans[i0] + w[:, None, None] * trans[i0 + 1]
    return forward_kinematics(parents, quat_to_matrix(q), t)
