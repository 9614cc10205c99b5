"""Foot locking: a planted foot stays where it landed, and the body keeps its path.

A decoded take's root motion and its legs disagree a little: a stance foot glides over the floor
with the body (foot skating). `lock_feet` holds each stance foot at one spot, the mean of where it
glided, and bends that leg to reach it (two-bone IK, hip fixed, the knee kept in the leg's own
bending plane). The root path, the upper body and the turning are untouched, so a walk travels as
far as before; only knees, ankles and toes move. Each hold eases in and out over `BLEND_FRAMES`,
and a target out of the leg's reach is brought back along the hip-to-foot line (the foot then
slides that much, rather than the leg stretching).

A foot is in stance at frame t when its contact flag is on, it is near the floor and its ankle
moves less than `STANCE_STEP_M` per frame: the decoder flags contact on most frames, and a swing
foot that brushes the floor must not be held. The toe has holds of its own, on top of the ankle's:
when the heel lifts (the ankle moves on) while the toe is flagged, low and slow, the toe stays and
the foot turns about it, the ankle kept at its own distance from the toe. Between two holds close
together a foot is moved at most `MAX_GAP_SPEED_M` a frame faster than decoded (the holds give up
their facing frames for that): a decoder's long glide cut into holds must not turn into a jump. The
contact flags of the result are recomputed from the held joints by the dataset's own rule
(core.motion.features.FOOT_CONTACT_THRESHOLD).
"""
from __future__ import annotations

import numpy as np

from .features import CONTACT, N_FEATURES, RIC, VEL, _yaw_rotate, facing_angles, features_to_joints, foot_contacts
from .masks import drop_short_runs, true_runs
from .skeleton import FEET, FEET_LEFT, FEET_RIGHT

# SMPL-22 joints of each foot, in the order of the 4 contact channels (left ankle, left toe, right ...)
FOOT_JOINTS = (FEET_LEFT, FEET_RIGHT)
LEGS = ((1, 4, 7, 10), (2, 5, 8, 11))   # hip, knee, ankle, toe: left, right
LOCK_HEIGHT_M = 0.07    # a flagged joint higher than this is lifting off: it is not held
STANCE_STEP_M = 0.05    # ankle step per frame (20 fps: 1 m/s) above which a foot is swinging
MIN_STANCE_FRAMES = 3
MIN_TOE_FRAMES = 2
BLEND_FRAMES = 4
MAX_SHIFT_M = 0.25     # how far a held foot may be kept from where the decoder put it
MAX_TOE_SHIFT_M = 0.35  # a held toe, the ankle's shift and its own together (the heel-off stretches the leg less)
MAX_GAP_SPEED_M = 0.05  # per frame: how much faster than decoded a foot may move from one hold to the next


def planted(joints: np.ndarray, contacts: np.ndarray, height: float = LOCK_HEIGHT_M) -> np.ndarray:
    """Bool (T, 2, 2): joint j of foot f (left, right) is flagged and near the floor at frame t."""
    heights = joints[:, list(FEET), 1].reshape(-1, 2, 2)
    return (np.asarray(contacts).reshape(-1, 2, 2) > 0.5) & (heights < height)


def stance(joints: np.ndarray, contacts: np.ndarray, height: float = LOCK_HEIGHT_M,
           step: float = STANCE_STEP_M) -> np.ndarray:
    """Bool (T, 2): foot f (left, right) is in stance at frame t (runs shorter than
    MIN_STANCE_FRAMES dropped)."""
    low = planted(joints, contacts, height).any(-1)                       # (T, 2)
    ankles = joints[:, [FOOT_JOINTS[0][0], FOOT_JOINTS[1][0]]][..., [0, 2]]
    d = np.linalg.norm(np.diff(ankles, axis=0), axis=-1)                  # (T-1, 2)
    speed = np.maximum(np.vstack([d[:1], d]), np.vstack([d, d[-1:]]))    # the faster of both sides
    out = low & (speed < step)
    return np.stack([drop_short_runs(out[:, f], MIN_STANCE_FRAMES) for f in range(2)], axis=-1)


def toe_stance(toe: np.ndarray, flags: np.ndarray, height: float = LOCK_HEIGHT_M,
               step: float = STANCE_STEP_M) -> np.ndarray:
    """Bool (T,): the toe at `toe` (T, 3) is flagged, near the floor and steps less than `step`
    to the next frame (runs shorter than MIN_TOE_FRAMES dropped). Its own next step, not the
    faster of both sides as for the ankle: a toe that stops is held from the frame it stops."""
    d = np.linalg.norm(np.diff(toe[:, [0, 2]], axis=0), axis=-1)
    out = (np.asarray(flags) > 0.5) & (toe[:, 1] < height) & (np.concatenate([d, d[-1:]]) < step)
    return drop_short_runs(out, MIN_TOE_FRAMES)


def hold_offsets(xz: np.ndarray, hold: np.ndarray, max_shift: float = MAX_SHIFT_M,
                 blend: int = BLEND_FRAMES, max_speed: float = MAX_GAP_SPEED_M,
                 anchor: np.ndarray | None = None) -> np.ndarray:
    """(T, 2) floor-plane shift that holds `xz` (T, 2) at its mean over each True run of `hold`.
    The shift is capped at `max_shift` (further and the leg would have to stretch: the foot then
    slides, less than before). Outside the runs it eases to zero over `blend` frames, and across a
    gap too short for that it goes straight from one hold's shift to the next (no jump), at most
    `max_speed` a frame: where the two shifts differ more, the holds end earlier / start later.
    `anchor` (T,) bool: a run holds at the mean over its anchor frames, where it has any."""
    T = len(xz)
    off = np.zeros((T, 2))
    runs = true_runs(hold)
    for a, b in runs:
        sel = anchor[a:b] if anchor is not None and anchor[a:b].any() else slice(None)
        d = xz[a:b][sel].mean(0) - xz[a:b]
        n = np.hypot(d[:, 0], d[:, 1])[:, None]
        off[a:b] = d * np.minimum(1.0, max_shift / np.maximum(n, 1e-9))
    ramp = lambda k: 1.0 - k / (blend + 1)  # noqa: E731  weight k frames away from a hold
    for i, (a, b) in enumerate(runs):
        nxt = runs[i + 1][0] if i + 1 < len(runs) else None
        if nxt is not None and nxt - b <= 2 * blend:
            g = nxt - b
            for k in range(1, g + 1):
                off[b - 1 + k] = off[b - 1] + (off[nxt] - off[b - 1]) * k / (g + 1)
            continue
        for k in range(1, blend + 1):
            if b - 1 + k < T:
                off[b - 1 + k] = ramp(k) * off[b - 1]
    for i, (a, b) in enumerate(runs):
        prev = runs[i - 1][1] if i > 0 else None
        if prev is not None and a - prev <= 2 * blend:
            continue                                   # filled above
        for k in range(1, blend + 1):
            if a - k >= 0:
                off[a - k] = ramp(k) * off[a]   # the previous hold's ease-out ended before here
    for (a0, b0), (a1, b1) in zip(runs, runs[1:]):
        if a1 - b0 > 2 * blend:
            continue
        e, s = b0 - 1, a1                              # the last held frame before the gap, the first after
        while np.hypot(*(off[s] - off[e])) > max_speed * (s - e):
            can_e, can_s = e > a0, s < b1 - 1
            if not (can_e or can_s):
                break
            if can_e and (not can_s or (s - e) % 2 == 1):
                e -= 1
            else:
                s += 1
        for k in range(e + 1, s):
            off[k] = off[e] + (off[s] - off[e]) * (k - e) / (s - e)
    return off


def two_bone_ik(hip, knee, ankle, target):
    """Knee and ankle (..., 3) that put the ankle at `target` with the thigh and shin lengths
    kept, the hip fixed and the knee bending in the plane it bent in. An unreachable target is
    brought back along the hip-to-target line."""
    l1 = np.linalg.norm(knee - hip, axis=-1, keepdims=True)
    l2 = np.linalg.norm(ankle - knee, axis=-1, keepdims=True)
    d_vec = target - hip
    d = np.linalg.norm(d_vec, axis=-1, keepdims=True)
    u = d_vec / np.maximum(d, 1e-9)
    dc = np.clip(d, np.abs(l1 - l2) + 1e-4, (l1 + l2) * (1 - 1e-4))
    a = (l1 ** 2 - l2 ** 2 + dc ** 2) / (2 * dc)
    h = np.sqrt(np.maximum(l1 ** 2 - a ** 2, 0.0))
    # the bend direction: the old knee off the old hip-ankle line, made square to the new line
    u0 = (ankle - hip) / np.maximum(np.linalg.norm(ankle - hip, axis=-1, keepdims=True), 1e-9)
    v = (knee - hip) - np.sum((knee - hip) * u0, axis=-1, keepdims=True) * u0
    v = v - np.sum(v * u, axis=-1, keepdims=True) * u
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    # a straight leg has no bending plane: bend the knee toward the old knee's direction anyway
    v = np.where(n > 1e-6, v / np.maximum(n, 1e-9), 0.0)
    return hip + a * u + h * v, hip + dc * u


def lock_feet(features, *, height: float = LOCK_HEIGHT_M, step: float = STANCE_STEP_M,
              max_shift: float = MAX_SHIFT_M, max_toe_shift: float = MAX_TOE_SHIFT_M) -> np.ndarray:
    """Features (T, 263), un-normalised, with each stance foot held in place by bending its leg.

    Returns a float32 copy; `features_to_joints` of it gives the locked take. Only the held legs'
    knee, ankle and toe positions and velocities and the contact flags change (the 6-D rotations
    stay as decoded: the take is keyed from the joints)."""
    f = np.array(features, dtype=np.float64)
    if f.ndim != 2 or f.shape[1] != N_FEATURES:
        raise ValueError(f"features must be (T, 263), got {f.shape}")
    if len(f) < 2:
        return f.astype(np.float32)
    joints = features_to_joints(f).astype(np.float64)
    hold = stance(joints, f[:, CONTACT], height, step)
    new = joints.copy()
    changed = []
    floor = lambda off: np.stack([off[:, 0], np.zeros(len(off)), off[:, 1]], axis=-1)  # noqa: E731
    for side, (hip, knee, ankle, toe) in enumerate(LEGS):
        target = joints[:, ankle].copy()
        if hold[:, side].any():
            target += floor(hold_offsets(joints[:, ankle, [0, 2]], hold[:, side], max_shift))
        toe_target = joints[:, toe] + (target - joints[:, ankle])      # the foot moved as a whole
        toe_hold = toe_stance(toe_target, f[:, CONTACT][:, 2 * side + 1], height, step)
        if toe_hold.any():
            # a toe hold that overlaps the ankle's keeps the toe where the flat foot put it
            off = hold_offsets(toe_target[:, [0, 2]], toe_hold, max_shift, anchor=hold[:, side])
            total = toe_target[:, [0, 2]] + off - joints[:, toe, [0, 2]]   # the cap holds for the whole shift
            n = np.hypot(total[:, 0], total[:, 1])[:, None]
            off -= total * (1.0 - np.minimum(1.0, max_toe_shift / np.maximum(n, 1e-9)))
            toe_target += floor(off)
            # the foot turns about the held toe, heel up: the ankle at its own distance from the toe,
            # at its decoded height, behind the toe along the decoded foot's own heading (the foot
            # never swings round toward wherever the body has moved on to)
            vec = joints[:, toe] - joints[:, ankle]
            foot = np.linalg.norm(vec, axis=-1)
            heading = vec[:, [0, 2]] / np.maximum(np.hypot(vec[:, 0], vec[:, 2]), 1e-9)[:, None]
            rise = np.clip(target[:, 1] - toe_target[:, 1], -foot, foot)
            back = np.sqrt(np.maximum(foot ** 2 - rise ** 2, 0.0))[:, None] * heading
            pivot = np.stack([toe_target[:, 0] - back[:, 0], toe_target[:, 1] + rise, toe_target[:, 2] - back[:, 1]], axis=-1)
            target = np.where((np.hypot(off[:, 0], off[:, 1]) > 0)[:, None], pivot, target)
        elif not hold[:, side].any():
            continue
        new[:, knee], new[:, ankle] = two_bone_ik(joints[:, hip], joints[:, knee], joints[:, ankle], target)
        new[:, toe] = toe_target + (new[:, ankle] - target)             # an ankle out of reach takes the toe along
        changed += [knee, ankle, toe]
    if not changed:
        return f.astype(np.float32)
    ang = facing_angles(f)
    root = joints[:, 0]
    ric = f[:, RIC].reshape(len(f), -1, 3)
    vel = f[:, VEL].reshape(len(f), -1, 3)
    for j in changed:
        # world -> the root's facing frame: the inverse of features_to_joints
        x, z = _yaw_rotate(-ang, new[:, j, 0] - root[:, 0], new[:, j, 2] - root[:, 2], np.cos, np.sin)
        ric[:, j - 1] = np.stack([x, new[:, j, 1], z], axis=-1)
        d = new[1:, j] - new[:-1, j]
        vx, vz = _yaw_rotate(-ang[:-1], d[:, 0], d[:, 2], np.cos, np.sin)
        vel[:-1, j] = np.stack([vx, d[:, 1], vz], axis=-1)
    f[:, RIC] = ric.reshape(len(f), -1)
    f[:, VEL] = vel.reshape(len(f), -1)
    contact = foot_contacts(new)                                          # (T-1, 4)
    f[:, CONTACT] = np.vstack([contact, contact[-1:]])
    return f.astype(np.float32)
