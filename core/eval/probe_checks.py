"""Probe checks for the CMU action families: jump, squat, kick, sit down, ... (one geometric check each).

`core.eval.probes` holds the eleven Bandai families (walk, turn, raise, wave, bow) and the CLI; this
module adds the thirteen families of the CMU set (`CMU_FAMILIES`), each with a check that asks "does
the action happen somewhere in the take" (a HumanML3D segment may hold several actions), and the
real-clip calibration: a CMU item of a built folder (`python -m core.data build-cmu`) belongs to a
family when at least half of its descriptions name the action (`CMU_LABEL_RULES`, keyword rules).

Joints: (T, 22, 3), metres, Y up, SMPL-22 order, 20 fps. Heights are above the take's own floor:
the 10th percentile of the per-frame lowest joint (as the CMU build sets the floor; generated takes
may float or sink a little). Directions are in the body frame (X = the body's left, Z = forward).
The checks, with the thresholds below (chosen on the CMU clips, see `calibrate_cmu`):

- jump: both feet >= 10 cm off the floor for >= 2 frames, with the pelvis >= 10 cm above its
  median height during that flight (a run's flight keeps the pelvis level).
- squat: the pelvis >= 30 cm below its standing height with both feet on the floor and the head
  >= 35 cm above the pelvis (upright, not bending over or lying), then back up to within 15 cm of
  standing.
- kick: an ankle at or above the other knee's height while the other foot is on the floor, with the
  ankle >= 45 cm from the pelvis on the floor (the leg swung out, not tucked up).
- sit down: the pelvis <= 0.62 m above the floor with the head >= 40 cm above it (upright) for
  >= 1 s, after standing (pelvis >= 0.75 m) earlier in the take.
- walk backwards: >= 1 m travelled backwards in the body frame over some stretch, within 45 deg of
  straight back.
- side-step: >= 1 m travelled sideways in the body frame over some stretch, at least twice as far
  sideways as forwards or backwards.
- spin around: the facing turns >= 270 deg within 3 s (a walk around a circle turns slowly).
- pick up: a wrist <= 25 cm above the floor while the pelvis is >= 35 cm up and neither knee is down
  (not lying, crawling, kneeling or sitting on the floor).
- throw: a wrist above its shoulder (5 cm slack) moving forward at >= 2 m/s in the body frame.
- punch: a wrist at chest height (35 cm below to 15 cm above its shoulder) and >= 30 cm ahead of
  it, moving forward at >= 2 m/s.
- lie down: the pelvis <= 35 cm and the head <= 45 cm above the floor together for >= 0.5 s.
- get up (from the floor): the pelvis or a knee <= 15 cm above the floor (lying, sitting or kneeling
  on it), later the pelvis >= 0.75 m and the head >= 1.3 m (standing).
- hop on one leg: >= 2 flights (both feet >= 5 cm up) landing on the same foot, the other foot
  staying >= 6 cm up from the first flight to the last.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# the families and which descriptions name them live with the data (a VAE stage boosts them too)
from core.data.action_families import (CMU_FAMILIES, CMU_LABEL_RULES, MIN_LABEL_SHARE,  # noqa: F401
                                       cmu_families_of, descriptions, names_action)
from core.data.trajectory import facing_headings, rotate_y
from core.motion.masks import true_runs

PELVIS, L_KNEE, R_KNEE, L_ANKLE, R_ANKLE, L_FOOT, R_FOOT, HEAD = 0, 4, 5, 7, 8, 10, 11, 15
L_SHOULDER, R_SHOULDER, L_WRIST, R_WRIST = 16, 17, 20, 21
ARMS = ((L_WRIST, L_SHOULDER), (R_WRIST, R_SHOULDER))
LEGS = ((L_ANKLE, L_FOOT, R_KNEE), (R_ANKLE, R_FOOT, L_KNEE))   # (ankle, toe, the other leg's knee)
FPS = 20.0

# thresholds (metres, m/s, degrees, frames); see the module docstring
FLOOR_QUANTILE = 10           # percentile of the per-frame lowest joint that is the floor
ON_FLOOR = 0.05               # a foot this close to the floor stands on it
JUMP_FEET_UP = 0.10
JUMP_MIN_FRAMES = 2
JUMP_PELVIS_RISE = 0.10
SQUAT_DROP = 0.30
SQUAT_UPRIGHT = 0.35          # head above the pelvis
SQUAT_BACK_UP = 0.15
SQUAT_NO_FLIGHT = 40          # frames after the squat without a jump's flight
STANDING_PERCENTILE = 90      # the pelvis's standing height: a high percentile of the take's
KICK_REACH = 0.45
SIT_PELVIS = 0.62
SIT_UPRIGHT = 0.40
SIT_MIN_FRAMES = 20
STAND_PELVIS = 0.75
STAND_HEAD = 1.30
BACK_MIN = 0.8
BACK_MAX_OFF = 45.0
SIDE_MIN = 0.6
TRAVEL_MAX_TURN = 30.0        # the facing over a backwards or sideways stretch keeps within this
SIDE_RATIO = 2.0
SPIN_MIN = 270.0
SPIN_WINDOW = 60              # frames (3 s)
PICK_WRIST = 0.25
PICK_PELVIS = 0.35
THROW_SLACK = 0.05
THROW_SPEED = 2.0
PUNCH_BAND = (-0.35, 0.15)
PUNCH_REACH = 0.30
PUNCH_SPEED = 1.5
PUNCH_LEVEL = 2.0             # forward speed at least this times the vertical
LIE_PELVIS = 0.35
LIE_HEAD = 0.45
LIE_MIN_FRAMES = 10
FLOOR_CONTACT = 0.25          # pelvis or knee this close: down on the floor
HOP_FEET_UP = 0.05
HOP_OTHER_UP = 0.08
HOP_MIN_FLIGHTS = 2


@dataclass
class CMUMeasures:
    """What the CMU checks read off one take (each the best moment of the take for its family)."""

    frames: int
    jump_rise: float        # highest pelvis rise over its median during a flight of >= JUMP_MIN_FRAMES
    squat_drop: float       # deepest upright, feet-planted pelvis drop that comes back up (0 without)
    kick_reach: float       # farthest ankle from the pelvis while above the standing leg's knee
    sit_frames: int         # longest seated run after standing
    back: float             # metres backwards over the best stretch
    side: float             # metres sideways over the best stretch
    spin_deg: float         # largest facing change within SPIN_WINDOW
    pick_wrist: float       # lowest wrist height while the pelvis is up
    throw_speed: float      # fastest forward wrist speed above the shoulder
    punch_speed: float      # fastest forward wrist speed at chest height, arm out
    lie_frames: int         # longest run lying
    got_up: bool            # down on the floor, later standing
    hop_flights: int        # most one-legged flights in a row


@dataclass
class CMUCheckResult:
    passed: bool
    reason: str


def _runs_max(mask) -> int:
    return max((b - a for a, b in true_runs(np.asarray(mask, bool))), default=0)


def _smooth(x: np.ndarray, k: int) -> np.ndarray:
    """Moving average along the first axis (edges held); k odd."""
    if len(x) < k or k < 3:
        return x
    pad = k // 2
    xp = np.concatenate([np.repeat(x[:1], pad, 0), x, np.repeat(x[-1:], pad, 0)])
    c = np.cumsum(np.concatenate([np.zeros_like(x[:1]), xp]), axis=0)
    return (c[k:] - c[:-k]) / k


def body_travel(j: np.ndarray, heading: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cumulative forward and leftward root travel, each step measured in the facing of its frame
    (so a walk around a curve stays forward and a spin in place goes nowhere)."""
    step = np.diff(j[:, PELVIS, [0, 2]], axis=0)
    h = 0.5 * (heading[1:] + heading[:-1])
    c, s = np.cos(h), np.sin(h)
    fwd = s * step[:, 0] + c * step[:, 1]
    left = c * step[:, 0] - s * step[:, 1]
    zero = np.zeros(1)
    return np.concatenate([zero, np.cumsum(fwd)]), np.concatenate([zero, np.cumsum(left)])


def measure_cmu(joints) -> CMUMeasures:
    j = np.asarray(joints, dtype=np.float64)
    if j.ndim != 3 or j.shape[1:] != (22, 3) or len(j) < 2:
        raise ValueError(f"probe checks need joints of shape (T >= 2, 22, 3), got {j.shape}")
    if not np.all(np.isfinite(j)):
        raise ValueError("joints contain NaN or infinite values")
    t_len = len(j)
    y = j[:, :, 1] - np.percentile(j[:, :, 1].min(axis=1), FLOOR_QUANTILE)
    feet = np.stack([np.minimum(y[:, a], y[:, t]) for a, t, _ in LEGS], axis=1)   # (T, 2) L, R
    pelvis, head = y[:, PELVIS], y[:, HEAD]
    pelvis_stand = np.percentile(pelvis, STANDING_PERCENTILE)
    heading = facing_headings(j)
    smooth_heading = _smooth(heading, 9)
    body = rotate_y(j - j[:, :1] * np.array([1.0, 0.0, 1.0]), -heading)

    # jump: a flight with the pelvis up
    jump_rise = 0.0
    for a, b in true_runs(feet.min(axis=1) >= JUMP_FEET_UP):
        if b - a >= JUMP_MIN_FRAMES:
            jump_rise = max(jump_rise, float(pelvis[a:b].max() - np.median(pelvis)))

    # squat: low, upright, feet planted, then back up
    squat_drop = 0.0
    low = (pelvis <= pelvis_stand - SQUAT_DROP) & (head - pelvis >= SQUAT_UPRIGHT) & (feet.max(axis=1) <= ON_FLOOR)
    flight = np.zeros(t_len, bool)
    for a, b in true_runs(feet.min(axis=1) >= JUMP_FEET_UP):
        flight[a:b] = b - a >= JUMP_MIN_FRAMES
    for a, b in true_runs(low):
        # back up, and not the crouch before a jump
        if (pelvis[b:] >= pelvis_stand - SQUAT_BACK_UP).any() and not flight[a:b + SQUAT_NO_FLIGHT].any():
            squat_drop = max(squat_drop, float(pelvis_stand - pelvis[a:b].min()))

    # kick: an ankle above the standing leg's knee, swung out
    kick_reach = 0.0
    for i, (ankle, _, other_knee) in enumerate(LEGS):
        up = (y[:, ankle] >= y[:, other_knee]) & (feet[:, 1 - i] <= ON_FLOOR)
        if up.any():
            reach = np.linalg.norm(body[:, ankle, [0, 2]] - body[:, PELVIS, [0, 2]], axis=1)
            kick_reach = max(kick_reach, float(reach[up].max()))

    # sit down: seated upright for a while, after standing
    seated = (pelvis <= SIT_PELVIS) & (head - pelvis >= SIT_UPRIGHT)
    standing = (pelvis >= STAND_PELVIS) & (head >= STAND_HEAD)
    sit_frames = 0
    for a, b in true_runs(seated):
        if standing[:a].any():
            sit_frames = max(sit_frames, b - a)

    # walk backwards / side-step: the best stretch of the body-frame travel
    fwd, left = body_travel(j, smooth_heading)
    df, dl = fwd[None, :] - fwd[:, None], left[None, :] - left[:, None]   # [a, b]: from a to b
    dh = np.abs(smooth_heading[None, :] - smooth_heading[:, None])
    later = np.triu(np.ones((t_len, t_len), bool), 1) & (dh <= np.radians(TRAVEL_MAX_TURN))
    off = np.tan(np.radians(BACK_MAX_OFF))
    back = float(np.where(later & (np.abs(dl) <= off * -df), -df, 0.0).max())
    side = float(np.where(later & (np.abs(dl) >= SIDE_RATIO * np.abs(df)), np.abs(dl), 0.0).max())

    # spin: facing change within a window
    w = min(SPIN_WINDOW, t_len)
    win = np.lib.stride_tricks.sliding_window_view(smooth_heading, w)
    spin = float(np.degrees(np.abs(win - win[:, :1]).max()))

    # pick up: a wrist near the floor, the body up
    wrists = y[:, [L_WRIST, R_WRIST]].min(axis=1)
    up = (pelvis >= PICK_PELVIS) & (y[:, [L_KNEE, R_KNEE]].min(axis=1) > FLOOR_CONTACT)
    pick = float(wrists[up].min()) if up.any() else float("inf")

    # throw / punch: forward wrist speed in the body frame
    vel = np.diff(body, axis=0) * FPS
    throw_speed = punch_speed = 0.0
    planted = feet[1:].min(axis=1) <= ON_FLOOR
    for w_, s_ in ARMS:
        fv = vel[:, w_, 2]
        rel = y[1:, w_] - y[1:, s_]
        above = rel >= -THROW_SLACK
        throw_speed = max(throw_speed, float(fv[above].max(initial=0.0)))
        ahead = body[1:, w_, 2] - body[1:, s_, 2]
        level = fv >= PUNCH_LEVEL * np.abs(vel[:, w_, 1])     # straight out, not an arm swinging up
        chest = (rel >= PUNCH_BAND[0]) & (rel <= PUNCH_BAND[1]) & (ahead >= PUNCH_REACH) & level & planted
        punch_speed = max(punch_speed, float(fv[chest].max(initial=0.0)))

    # lie down / get up
    lying = (pelvis <= LIE_PELVIS) & (head <= LIE_HEAD)
    lie_frames = _runs_max(lying)
    down = np.minimum(pelvis, y[:, [L_KNEE, R_KNEE]].min(axis=1)) <= FLOOR_CONTACT
    got_up = bool(down.any() and standing[int(np.argmax(down)):].any())

    # hop on one leg: flights landing on one foot while the other stays up
    hop = 0
    flights = [(a, b) for a, b in true_runs(feet.min(axis=1) >= HOP_FEET_UP)]
    for raised in (0, 1):
        held = feet[:, raised] >= HOP_OTHER_UP
        for a, b in true_runs(held):
            hop = max(hop, sum(1 for fa, fb in flights if a <= fa and fb <= b))
    return CMUMeasures(t_len, jump_rise, squat_drop, kick_reach, sit_frames, back, side, spin, pick,
                       throw_speed, punch_speed, lie_frames, got_up, hop)


def check_cmu(family: str, joints=None, *, measures: CMUMeasures | None = None) -> CMUCheckResult:
    """Run the CMU `family`'s check on joints (T, 22, 3) (or on their `measure_cmu`)."""
    if family not in CMU_FAMILIES:
        raise ValueError(f"unknown CMU probe family {family!r}; choose one of {CMU_FAMILIES}")
    m = measures if measures is not None else measure_cmu(joints)
    cm = lambda v: f"{100 * v:.0f} cm"  # noqa: E731
    if family == "jump":
        return CMUCheckResult(m.jump_rise >= JUMP_PELVIS_RISE, f"pelvis up {cm(m.jump_rise)} in a flight")
    if family == "squat":
        return CMUCheckResult(m.squat_drop >= SQUAT_DROP, f"squat drop {cm(m.squat_drop)}")
    if family == "kick":
        return CMUCheckResult(m.kick_reach >= KICK_REACH, f"ankle above the other knee at {cm(m.kick_reach)} out")
    if family == "sit down":
        return CMUCheckResult(m.sit_frames >= SIT_MIN_FRAMES, f"seated {m.sit_frames} frames after standing")
    if family == "walk backwards":
        return CMUCheckResult(m.back >= BACK_MIN, f"{m.back:.2f} m backwards")
    if family == "side-step":
        return CMUCheckResult(m.side >= SIDE_MIN, f"{m.side:.2f} m sideways")
    if family == "spin around":
        return CMUCheckResult(m.spin_deg >= SPIN_MIN, f"turns {m.spin_deg:.0f} deg within {SPIN_WINDOW / FPS:.0f} s")
    if family == "pick up":
        return CMUCheckResult(m.pick_wrist <= PICK_WRIST, f"wrist down to {cm(m.pick_wrist)} with the body up")
    if family == "throw":
        return CMUCheckResult(m.throw_speed >= THROW_SPEED, f"wrist forward {m.throw_speed:.1f} m/s above the shoulder")
    if family == "punch":
        return CMUCheckResult(m.punch_speed >= PUNCH_SPEED, f"wrist forward {m.punch_speed:.1f} m/s at chest height")
    if family == "lie down":
        return CMUCheckResult(m.lie_frames >= LIE_MIN_FRAMES, f"lying {m.lie_frames} frames")
    if family == "get up":
        return CMUCheckResult(m.got_up, "down on the floor, then standing" if m.got_up else "never up from the floor")
    return CMUCheckResult(m.hop_flights >= HOP_MIN_FLIGHTS, f"{m.hop_flights} one-legged flights")


# --------------------------------------------------------------------------- real CMU clips

@dataclass
class CMUClip:
    name: str
    families: list          # what at least half its descriptions name
    mentioned: list         # what any of them names (never counted as a false positive)
    joints: np.ndarray


def _whole_trial_windows(names: set[str]) -> set[str]:
    """Windows of trials cut into several: their descriptions are about the whole trial, so a
    window need not hold the action (a single-window trial is the trial itself)."""
    out = set()
    for n in names:
        m = re.fullmatch(r"(M?cmu_.+)_w(\d+)", n)
        if m and (int(m.group(2)) > 0 or f"{m.group(1)}_w1" in names):
            out.add(n)
    return out


def load_cmu(root, splits=("test",)) -> list[CMUClip]:
    """The items of the splits that name at least one CMU family (HumanML3D segments, and windows
    of trials short enough for one window)."""
    root = Path(root)
    out = []
    for split in splits:
        listing = root / f"{split}.txt"
        if not listing.is_file():
            raise FileNotFoundError(f"{listing} not found: --cmu-data must be a built CMU folder "
                                    "(python -m core.data build-cmu --out .cache/datasets/cmu)")
        names = [n.strip() for n in listing.read_text().splitlines() if n.strip()]
        skip = _whole_trial_windows(set(names))
        for n in names:
            if n in skip:
                continue
            fams, any_fams = cmu_families_of(descriptions(root, n))
            if not any_fams:
                continue
            out.append(CMUClip(n, fams, any_fams, np.load(root / "new_joints" / f"{n}.npy", allow_pickle=False)))
    return out
