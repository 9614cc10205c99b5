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
    local = rotate_y(centred, -heading)
    return root, heading, local


def _recompose(root: np.ndarray, heading: np.ndarray, local: np.ndarray) -> np.ndarray:
    out = rotate_y(local, heading)
    out[..., 0] += root[:, None, 0]
    out[..., 2] += root[:, None, 1]
    return out


def align_to(joints: np.ndarray, root_xz: np.ndarray, heading: float, frame: int = 0) -> np.ndarray:
    """Turn and move a clip about Y so that `frame` stands at `root_xz` facing `heading`."""
    h0 = facing_headings(joints[frame : frame + 1])[0]
    out = rotate_y(joints, heading - h0)
    out[..., 0] += root_xz[0] - out[frame, PELVIS, 0]
    out[..., 2] += root_xz[1] - out[frame, PELVIS, 2]
    return out


def join(a: np.ndarray, b: np.ndarray, overlap: int = 10) -> tuple[np.ndarray, int]:
    """Join clip `b` after `a` with a cross-fade of `overlap` frames.

    Poses (root-relative, in the facing frame) are cross-faded; the root's velocity and turning
    rate are cross-faded and integrated, so a run that fades into a standing clip slows down
    instead of being pulled back to where the standing clip was placed.
    Returns the joined joints (len(a) + len(b) - overlap frames) and the frame where the
    transition starts in the result (= where b's first frame was placed).
    """
    # short clips (a 1-s hand raise) keep most of their frames out of the fade
    overlap = int(max(1, min(overlap, len(a) // 3, len(b) // 3)))
    s = len(a) - overlap
    ra, ha, la = _decompose(a[s - 1 :])  # one frame before the fade: its first velocity
    b = align_to(b, ra[1], ha[1])
    rb, hb, lb = _decompose(b[:overlap])
    # smoothstep weights that never reach 0 or 1 inside the transition
    x = np.arange(1, overlap + 1) / (overlap + 1)
    w = x * x * (3 - 2 * x)
    root, head = np.empty((overlap, 2)), np.empty(overlap)
    root[0], head[0] = ra[1], ha[1]
    for i in range(1, overlap):
        root[i] = root[i - 1] + (1 - w[i]) * (ra[i + 1] - ra[i]) + w[i] * (rb[i] - rb[i - 1])
        head[i] = head[i - 1] + (1 - w[i]) * (ha[i + 1] - ha[i]) + w[i] * (hb[i] - hb[i - 1])
    blend = _recompose(root, head, (1 - w)[:, None, None] * la[1:] + w[:, None, None] * lb)
    # the rest of b carries on from where, and facing how, the fade ended
    tail = align_to(b, root[-1], head[-1], frame=overlap - 1)[overlap:]
    out = np.concatenate([a[:s], blend, tail]).astype(np.float32)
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
    for prev, p in zip(pieces, pieces[1:]):
        # "walks forward proudly, then bows" rather than repeating "proudly" for every action
        nxt = _piece_actions(p, manner=p.style != prev.style)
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


def _piece_actions(p: Piece, manner: bool = True) -> list[Action]:
    path = summarize_path(p.joints) if p.content in LOCOMOTION else None
    return clip_actions(p.content, p.style, len(p.joints), path, manner=manner)
