"""Compositions: 2-4 clips joined into one sequence with smooth transitions.

Each next clip is turned and moved so that it starts where, and facing the way, the sequence is
at the start of the transition; over the transition frames the root-relative poses, the heading
and the root position are cross-faded. The result keeps a record of the frames each local action
occupies (the boundary sits in the middle of the transition).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .captions import LOCOMOTION, Action, clip_actions
from .trajectory import PELVIS, facing_headings, rotate_y, summarize_path

MIRROR_PAIRS = [(1, 2), (4, 5), (7, 8), (10, 11), (13, 14), (16, 17), (18, 19), (20, 21)]


def mirror_joints(joints: np.ndarray) -> np.ndarray:
    """Left/right mirror of SMPL-22 joints (x -> -x, left and right joints swapped), as HumanML3D."""
    out = np.array(joints, dtype=np.float32, copy=True)
    out[..., 0] *= -1
    for a, b in MIRROR_PAIRS:
        out[:, [a, b]] = out[:, [b, a]]
    return out


def _decompose(joints: np.ndarray):
    """Root floor position (T, 2), heading (T,), and root-relative pose in the facing frame (T, 22, 3)."""
    root = joints[:, PELVIS, [0, 2]].astype(np.float64)
    heading = facing_headings(joints)
    centred = joints.astype(np.float64).copy()
    centred[..., 0] -= root[:, None, 0]
    centred[..., 2] -= root[:, None, 1]
    local = np.stack([rotate_y(centred[t], -heading[t]) for t in range(len(joints))])
    return root, heading, local


def _recompose(root: np.ndarray, heading: np.ndarray, local: np.ndarray) -> np.ndarray:
    out = np.stack([rotate_y(local[t], heading[t]) for t in range(len(local))])
    out[..., 0] += root[:, None, 0]
    out[..., 2] += root[:, None, 1]
    return out


def align_to(joints: np.ndarray, root_xz: np.ndarray, heading: float) -> np.ndarray:
    """Turn and move a clip about Y so its first frame stands at `root_xz` facing `heading`."""
    h0 = facing_headings(joints[:1])[0]
    out = rotate_y(joints, heading - h0)
    out[..., 0] += root_xz[0] - out[0, PELVIS, 0]
    out[..., 2] += root_xz[1] - out[0, PELVIS, 2]
    return out


def join(a: np.ndarray, b: np.ndarray, overlap: int = 10) -> tuple[np.ndarray, int]:
    """Join clip `b` after `a` with a cross-fade of `overlap` frames.

    Returns the joined joints (len(a) + len(b) - overlap frames) and the frame where the
    transition starts in the result (= where b's first frame was placed).
    """
    # short clips (a 1-s hand raise) keep most of their frames out of the fade
    overlap = int(max(1, min(overlap, len(a) // 3, len(b) // 3)))
    s = len(a) - overlap
    ra, ha, la = _decompose(a[s:])
    b = align_to(b, ra[0], ha[0])
    rb, hb, lb = _decompose(b[:overlap])
    # smoothstep weights that never reach 0 or 1 inside the transition
    x = np.arange(1, overlap + 1) / (overlap + 1)
    w = x * x * (3 - 2 * x)
    hb = ha + np.angle(np.exp(1j * (hb - ha)))  # shortest way round
    blend = _recompose(
        (1 - w)[:, None] * ra + w[:, None] * rb,
        (1 - w) * ha + w * hb,
        (1 - w)[:, None, None] * la + w[:, None, None] * lb,
    )
    out = np.concatenate([a[:s], blend, b[overlap:]]).astype(np.float32)
    return out, s


@dataclass
class Piece:
    """A clip ready to be composed: joints plus the labels that caption it."""

    name: str
    joints: np.ndarray  # (T, 22, 3)
    content: str
    style: str


def crop_piece(piece: Piece, budget: int, rng: np.random.Generator, min_len: int = 30) -> Piece:
    """Crop a locomotion piece to at most `budget` frames (gestures are kept whole)."""
    t = len(piece.joints)
    if t <= budget or piece.content not in LOCOMOTION:
        return piece
    n = max(min_len, budget)
    start = int(rng.integers(0, t - n + 1))
    return Piece(piece.name, piece.joints[start : start + n], piece.content, piece.style)


def compose(pieces: list[Piece], overlap: int = 10) -> tuple[np.ndarray, list[Action]]:
    """Join the pieces in order; actions are worded per piece (locomotion from its own path)."""
    if len(pieces) < 2:
        raise ValueError("a composition needs at least 2 pieces")
    joints = pieces[0].joints.astype(np.float32)
    actions = _piece_actions(pieces[0])
    for p in pieces[1:]:
        nxt = _piece_actions(p)
        before = len(joints)
        joints, s = join(joints, p.joints, overlap)
        used = before + len(p.joints) - len(joints)  # the overlap join() could afford
        cut = s + used // 2
        actions[-1].end = cut
        actions = [a for a in actions if a.end > a.start]
        for a in nxt:
            a.start, a.end = a.start + s, a.end + s
        nxt[0].start = cut
        actions += [a for a in nxt if a.end > a.start]
    actions[-1].end = len(joints)
    return joints, actions


def _piece_actions(p: Piece) -> list[Action]:
    path = summarize_path(p.joints) if p.content in LOCOMOTION else None
    return clip_actions(p.content, p.style, len(p.joints), path)
