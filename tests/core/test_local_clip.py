"""Bring your own local action, on the trained default model: a held-out real Bandai BVH of both
hands going up (test split, the Bandai rig, loaded by path with rig="auto") as the local action of
"a person walks forward". With its lambda raised the take must move toward the clip: the share of
frames with both wrists above the head rises from lambda 0 to 2 (issue 11, item 4)."""
import tarfile
from pathlib import Path

import numpy as np
import pytest

from core.motion.bvh import load_bvh
from core.motion.skeleton import JOINT_NAMES

ROOT = Path(__file__).resolve().parents[2]
CLIP = "dataset-2_raise-up-both-hands_exhausted_037"  # in the built dataset's test.txt: never trained on
PROMPT = "a person walks forward"
SEEDS = range(4)
HEAD, L_WRIST, R_WRIST = (JOINT_NAMES.index(n) for n in ("head", "left_wrist", "right_wrist"))


def hands_up_share(joints: np.ndarray) -> float:
    return float(np.mean((joints[:, L_WRIST, 1] > joints[:, HEAD, 1]) & (joints[:, R_WRIST, 1] > joints[:, HEAD, 1])))


@pytest.fixture(scope="module")
def clip_path(bandai_src, tmp_path_factory) -> Path:
    test_split = ROOT / ".cache" / "datasets" / "bandai" / "test.txt"
    if test_split.is_file():
        assert CLIP in test_split.read_text().split(), f"{CLIP} is no longer held out: pick a test-split clip"
    with tarfile.open(bandai_src / "bandai-namco.tar.xz", mode="r:xz") as tar:
        for member in tar:  # streamed: stops at the clip (a few seconds in)
            if member.name.endswith(f"/{CLIP}.bvh"):
                path = tmp_path_factory.mktemp("clip") / f"{CLIP}.bvh"
                path.write_bytes(tar.extractfile(member).read())
                return path
    pytest.fail(f"{CLIP}.bvh not in {bandai_src / 'bandai-namco.tar.xz'}")


def test_user_clip_pulls_the_take_toward_it(default_pipe, clip_path):
    clip = load_bvh(clip_path, rig="auto")
    assert clip.fps == 20 and hands_up_share(clip.joints) > 0.5  # it is a hands-up clip
    shares = {}
    for lam in (0.0, 2.0):
        runs = [default_pipe.generate(PROMPT, seed=s, lambdas=[lam], local_actions={0: str(clip_path)}) for s in SEEDS]
        shares[lam] = float(np.mean([hands_up_share(r.joints) for r in runs]))
        assert all(np.isfinite(r.joints).all() and r.action_ranges == [(0, len(r.joints))] for r in runs)
    print(f"share of frames with both wrists above the head: lambda 0 -> {shares[0.0]:.3f}, 2 -> {shares[2.0]:.3f}")
    assert shares[2.0] >= shares[0.0] + 0.05, shares
