"""Takes longer than one window, and joins between takes: layout, continuation, loops, splices.

The model makes at most `max_frames` (196) frames at a time. A longer take is laid out action by
action over its whole length (each action's share ∝ its own length, `layout`), generated window
by window (one action per window; an action longer than a window is split over several), and
each window continues the one before (`continue_from`): it is turned and moved so that its first
frame stands where the previous window's last frame stands, and the difference of pose and
velocity at that frame fades out over `BLEND_FRAMES`. The same join continues a user's motion
(`start_motion`), closes a loop (`close_loop`) and puts a re-drawn stretch back into a take
(`splice`). Everything here is numpy on joints (T, 22, 3), metres, Y up.

Corrections: a joint's offset c(τ) = (D + V τ) h(τ / B) with h(u) = 1 - 3u² + 2u³ (h(0) = 1,
h'(0) = 0, h(1) = 0, h'(1) = 0) makes frame 0 equal the target (D) and its velocity the target's
(V), and leaves the take as it was from frame B on. The body's travel on the floor (pelvis x, z)
is blended as a velocity instead, so a walk that runs into a standing take slows down rather
than stepping forward and back.
"""
from __future__ import annotations

import math

import numpy as np

from .alignment import floor_shares, min_action_frames

BLEND_FRAMES = 20   # frames over which a join's pose and velocity difference fades (1 s at 20 fps)
L_HIP, R_HIP, L_SHOULDER, R_SHOULDER = 1, 2, 16, 17
XZ = np.array([1.0, 0.0, 1.0])


def fall(u) -> np.ndarray:
    """h(u) = 1 - 3u² + 2u³ on [0, 1], 0 past 1: from 1 to 0 with zero slope at both ends."""
    u = np.clip(np.asarray(u, dtype=np.float64), 0.0, 1.0)
    return 1.0 - 3.0 * u ** 2 + 2.0 * u ** 3


def facing_yaw(joints: np.ndarray) -> np.ndarray:
    """(T,) heading about +Y of each frame (0: facing +Z), from the hips and shoulders as
    HumanML3D's feature code reads it."""
    j = np.asarray(joints, dtype=np.float64)
    across = (j[..., R_HIP, :] - j[..., L_HIP, :]) + (j[..., R_SHOULDER, :] - j[..., L_SHOULDER, :])
    # forward = up x across = (across_z, 0, -across_x)
    return np.arctan2(across[..., 2], -across[..., 0])


def rotate_y(points: np.ndarray, angle) -> np.ndarray:
    """Rotate (..., 3) about +Y by `angle` (scalar, or one per leading row), +Z toward +X."""
    p = np.asarray(points, dtype=np.float64)
    a = np.asarray(angle, dtype=np.float64)
    a = a.reshape(a.shape + (1,) * (p.ndim - 1 - a.ndim))
    c, s = np.cos(a), np.sin(a)
    return np.stack([c * p[..., 0] + s * p[..., 2], p[..., 1], -s * p[..., 0] + c * p[..., 2]], axis=-1)


def wrap(angle):
    return (np.asarray(angle) + math.pi) % (2 * math.pi) - math.pi


def align(joints: np.ndarray, frame: int, target: np.ndarray) -> np.ndarray:
    """`joints` turned about +Y and moved on the floor so that `joints[frame]` has the pelvis
    position (x, z) and facing of `target` (22, 3)."""
    j = np.asarray(joints, dtype=np.float64)
    turn = float(wrap(facing_yaw(target) - facing_yaw(j[frame])))
    pivot = j[frame, 0] * XZ
    out = rotate_y(j - pivot, turn)
    return out + target[0] * XZ


def _decay(n: int, blend: int) -> np.ndarray:
    """(n,) h(τ / blend) for τ = 0..n-1."""
    return fall(np.arange(n) / max(1, blend))


def continue_from(prev: np.ndarray, new: np.ndarray, blend: int = BLEND_FRAMES) -> np.ndarray:
    """`new` (L, 22, 3) placed after `prev` (P >= 2 frames): its frame 0 becomes prev[-1] (pose
    and position) and its velocity there prev's last velocity; from frame `blend` on it is `new`
    turned and moved (plus the travel the matched velocity carried it). Returns (L, 22, 3)."""
    prev = np.asarray(prev, dtype=np.float64)
    out = align(new, 0, prev[-1])
    n = len(out)
    if n < 2:
        return prev[-1:].copy()
    h = _decay(n, blend)[:, None, None]
    v_prev, v_new = prev[-1] - prev[-2], out[1] - out[0]
    # travel on the floor: the pelvis velocity difference, faded, integrated (no step back)
    dv = (v_prev[0] - v_new[0]) * XZ
    travel = np.concatenate([[0.0], np.cumsum(h[:-1, 0, 0])])[:, None, None] * dv
    out = out + travel
    # the rest: pose and velocity difference of each joint, about the pelvis path
    d0 = prev[-1] - out[0]
    v0 = (prev[-1] - prev[-2]) - (out[1] - out[0])
    v0 = v0 - v0[0] * XZ  # the pelvis' floor velocity is matched by `travel` already
    tau = np.arange(n)[:, None, None]
    return out + (d0 + v0 * tau) * h


def close_loop(joints: np.ndarray, blend: int = BLEND_FRAMES) -> np.ndarray:
    """The last frame's root-relative pose made the first's, and its velocity (root-relative
    joints, and the pelvis' travel in the facing frame) the first frame's, over the last `blend`
    frames; the facing and the first frames stay."""
    j = np.asarray(joints, dtype=np.float64)
    T = len(j)
    if T < 4:
        raise ValueError(f"a loop needs at least 4 frames, got {T}")
    b = min(blend, T // 2)
    yaw = facing_yaw(j)
    root = j[:, 0] * XZ
    rr = rotate_y(j - root[:, None], -yaw)                       # (T, 22, 3) in each frame's facing frame
    sigma = (T - 1 - np.arange(T))[:, None, None]
    h = fall(sigma / b)
    d1 = rr[0] - rr[-1]
    v1 = (rr[1] - rr[0]) - (rr[-1] - rr[-2])
    rr = rr + (d1 - v1 * sigma) * h
    # the pelvis' floor velocity in the facing frame, blended into the first frame's
    u = rotate_y(root[1:] - root[:-1], -yaw[:-1])                # (T-1, 3)
    w = fall((T - 2 - np.arange(T - 1)) / b)[:, None]
    u = u + (u[0] - u[-1]) * w
    steps = rotate_y(u, yaw[:-1])
    root = root[0] + np.concatenate([np.zeros((1, 3)), np.cumsum(steps, axis=0)])
    return rotate_y(rr, yaw) + root[:, None]


def splice(old: np.ndarray, seg: np.ndarray, a: int, b: int, blend: int = BLEND_FRAMES) -> np.ndarray:
    """`old` (T, 22, 3) with frames [a, b) replaced by `seg` (b - a frames): `seg` turned and
    moved to start where old[a] stands (or, from frame 0, to end where old[b-1] stands), its
    remaining drift in position and facing spread over its frames, and pose and velocity matched
    to `old` at both joins. Frames outside [a, b) are old's exactly."""
    old = np.asarray(old, dtype=np.float64)
    T, L = len(old), b - a
    if not (0 <= a < b <= T) or len(seg) != L:
        raise ValueError(f"splice: frames [{a}, {b}) of a {T}-frame take need {L} frames, got {len(seg)}")
    out = old.copy()
    if L < 4:
        return out
    s = np.asarray(seg, dtype=np.float64)
    if a > 0:
        s = align(s, 0, old[a])
    elif b < T:
        s = align(s, L - 1, old[b - 1])
    else:
        s = align(s, 0, old[0])
    if a > 0 and b < T:
        # spread what is left at the end (facing, floor position) over the stretch
        ramp = 1.0 - fall(np.arange(L) / (L - 1))
        turn = float(wrap(facing_yaw(old[b - 1]) - facing_yaw(s[-1])))
        pelvis = s[:, :1] * XZ
        s = rotate_y(s - pelvis, ramp * turn) + pelvis
        s = s + ramp[:, None, None] * ((old[b - 1, 0] - s[-1, 0]) * XZ)
    bl = max(1, min(blend, L // 2))
    if a > 0:
        tau = np.arange(L)[:, None, None]
        d0 = old[a] - s[0]
        v0 = (old[a] - old[a - 1]) - (s[1] - s[0])
        s = s + (d0 + v0 * tau) * fall(tau / bl)
    if b < T:
        sigma = (L - 1 - np.arange(L))[:, None, None]
        d1 = old[b - 1] - s[-1]
        v1 = (old[b] - old[b - 1]) - (s[-1] - s[-2])
        s = s + (d1 - v1 * sigma) * fall(sigma / bl)
    out[a:b] = s
    return out


def layout(lengths, n_frames: int, max_window: int) -> tuple[list[tuple[int, int]], list[tuple[int, int, int]]]:
    """Lay K actions (their own lengths, in order) over `n_frames`: each gets a share ∝ its
    length, at least 1 s (`core.alignment.min_action_frames`: an equal share where the take has
    fewer seconds than actions, and never under 2 frames; the others shrunk in proportion,
    `floor_shares`), and is cut into windows the model can make. Returns the actions' ranges
    [(start, end)] and the windows [(action, start, end)] in take frames, end exclusive, abutting;
    a window after the first is generated one frame longer (its frame 0 is the frame before its
    start, the one it continues from), so each window is at most `max_window - 1` frames of the take."""
    k = len(lengths)
    if k == 0:
        raise ValueError("layout: no actions")
    if n_frames < 2 * k:
        raise ValueError(f"a {n_frames}-frame take cannot hold {k} actions; ask for at least {2 * k} frames")
    least = max(2, min_action_frames(n_frames, k))
    w = np.array(floor_shares([max(1.0, float(x)) for x in lengths], least / n_frames))
    share = w / w.sum() * n_frames
    # the floor's shares are `least` up to rounding: 1e-9 keeps floor() from taking a frame off them
    frames = np.floor(share + 1e-9).astype(int)
    rest = n_frames - int(frames.sum())
    if rest >= 0:
        frames[np.argsort(-(share - frames), kind="stable")[:rest]] += 1  # largest remainders
    else:  # the 1e-9 rounded one frame too many up: the longest actions give it back
        frames[np.argsort(-frames, kind="stable")[:-rest]] -= 1
    ranges, windows, start = [], [], 0
    for i, n in enumerate(frames.tolist()):
        pieces = math.ceil(n / (max_window - 1))
        cuts = [start + round(n * p / pieces) for p in range(pieces + 1)]
        windows += [(i, lo, hi) for lo, hi in zip(cuts[:-1], cuts[1:])]
        ranges.append((start, start + n))
        start += n
    return ranges, windows
