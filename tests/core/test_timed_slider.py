"""The slider on a sequence, on the trained default model: in "a person walks forward, then raises
both arms, and bows" the model alone walks and bows but never raises the arms. With the `timed`
placement (the model's specific_rho > 0) dragging the raise's λ to 1 puts the raise in its own
stretch and keeps the walk before it and the bow after it (docs/GUIDANCE.md)."""
import numpy as np

from core.motion.skeleton import JOINT_NAMES

PROMPT = "a person walks forward, then raises both arms, and bows"
SEEDS = (0, 1, 2)
HEAD, L_WRIST, R_WRIST = (JOINT_NAMES.index(n) for n in ("head", "left_wrist", "right_wrist"))


def arms_up_frames(joints: np.ndarray) -> int:
    return int(((joints[:, L_WRIST, 1] > joints[:, HEAD, 1]) & (joints[:, R_WRIST, 1] > joints[:, HEAD, 1])).sum())


def travel(joints: np.ndarray) -> float:
    return float(np.linalg.norm(joints[-1, 0, [0, 2]] - joints[0, 0, [0, 2]]))


def head_drop(joints: np.ndarray) -> float:
    return float(joints[:10, HEAD, 1].mean() - joints[:, HEAD, 1].min())


def test_raise_slider_adds_the_raise_between_walk_and_bow(default_pipe):
    assert default_pipe.cfg.guidance.specific_rho > 0, "the shipped config should set guidance.specific_rho"
    for seed in SEEDS:
        off = default_pipe.generate(PROMPT, seed=seed, lambdas={"raise": 0.0}, placement="timed")
        on = default_pipe.generate(PROMPT, seed=seed, lambdas={"raise": 1.0}, placement="timed")
        walk, up, bow = on.action_ranges
        print(f"seed {seed}: arms up {arms_up_frames(off.joints)} -> {arms_up_frames(on.joints)} frames, "
              f"travel {travel(on.joints):.1f} m, head drop {head_drop(on.joints):.2f} m, ranges {on.action_ranges}")
        assert arms_up_frames(off.joints) == 0
        assert arms_up_frames(on.joints) >= 10
        assert arms_up_frames(on.joints[:walk[1]]) <= 5  # the raise is not in the walk's stretch
        assert travel(on.joints) >= 1.0 and head_drop(on.joints) >= 0.10


def test_demo_settings_walk_raise_bow(default_pipe):
    """scripts/demo.sh's settings: the walk's and the raise's sliders at 1, the bow at its GAT weight.
    Over seeds 0-7. The walk is checked by its speed over its own range (>= 0.8 m/s): since
    2026-12-24 it lasts what a walk lasts inside the training sequences (~45 of 196
    frames, 2-3 m) rather than its length alone; a slider at 1 gives its action
    1.43 times that (stretch_from 0.75). Measured: all three in 7 of 8 (seed 7 keeps the arms below
    the head; 6 of 8 before)."""
    passed = 0
    for seed in range(8):
        r = default_pipe.generate(PROMPT, seed=seed, lambdas={"walk": 1.0, "raise": 1.0}, placement="timed")
        walk, up, bow = r.action_ranges
        speed = travel(r.joints[:walk[1]]) / max(1, walk[1]) * default_pipe.cfg.fps
        checks = (speed >= 0.8, arms_up_frames(r.joints[up[0]:up[1]]) >= 10, head_drop(r.joints) >= 0.10)
        print(f"seed {seed}: walk / arms up / bow {checks}, ranges {r.action_ranges}")
        passed += all(checks)
    assert passed >= 6, passed
