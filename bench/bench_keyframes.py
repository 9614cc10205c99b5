"""Keyframe-writing time for one take (196 frames x 22 bones, quaternions + root location):
blender_ops.keyframes (keyframe_points.add + foreach_set) against one keyframe_insert per key.

    .venv/bin/python bench/bench_keyframes.py [--frames 196] [--repeat 5]
    blender -b --factory-startup --python bench/bench_keyframes.py -- --frames 196
Prints the numbers; asserts nothing (target: <= 50 ms for the fast path).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import bpy  # noqa: E402
import numpy as np  # noqa: E402

from blender_ops import keyframes  # noqa: E402
from blender_ops.armature import create_smpl_armature  # noqa: E402
from blender_ops.skeleton import JOINT_NAMES  # noqa: E402


def channels(n_frames: int, rng) -> list[keyframes.Channel]:
    q = rng.normal(size=(n_frames, 22, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    out = [keyframes.Channel(f'pose.bones["{b}"].rotation_quaternion', i, b, q[:, j, i])
           for j, b in enumerate(JOINT_NAMES) for i in range(4)]
    out += [keyframes.Channel('pose.bones["pelvis"].location', i, "pelvis", rng.normal(size=n_frames)) for i in range(3)]
    return out


def fast(obj, chans, n_frames):
    t0 = time.perf_counter()
    action, slot = keyframes.new_action(obj, "fast")
    keyframes.write_channels(action, slot, np.arange(1, n_frames + 1), chans)
    keyframes.assign(obj, action, slot)
    return time.perf_counter() - t0


def insert(obj, chans, n_frames):
    obj.animation_data_clear()
    t0 = time.perf_counter()
    pbs = obj.pose.bones
    q = {b: np.stack([c.values for c in chans if c.group == b and "rotation" in c.data_path], -1) for b in JOINT_NAMES}
    loc = np.stack([c.values for c in chans if c.data_path.endswith(".location")], -1)
    for f in range(n_frames):
        for b in JOINT_NAMES:
            pbs[b].rotation_quaternion = q[b][f]
            pbs[b].keyframe_insert("rotation_quaternion", frame=f + 1, group=b)
        pbs["pelvis"].location = loc[f]
        pbs["pelvis"].keyframe_insert("location", frame=f + 1, group="pelvis")
    return time.perf_counter() - t0


def main(argv):
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=196)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    obj = create_smpl_armature()
    chans = channels(args.frames, np.random.default_rng(0))
    fast_t = sorted(fast(obj, chans, args.frames) for _ in range(args.repeat))
    slow_t = insert(obj, chans, args.frames)
    n_keys = args.frames * len(chans)
    print(f"Blender {bpy.app.version_string}, {'layered' if keyframes.LAYERED else 'legacy'} Actions, "
          f"{args.frames} frames x 22 bones = {len(chans)} F-curves, {n_keys} keys")
    print(f"foreach_set:     best {fast_t[0] * 1e3:7.1f} ms, median {fast_t[len(fast_t) // 2] * 1e3:7.1f} ms (target <= 50 ms)")
    print(f"keyframe_insert: {slow_t * 1e3:7.1f} ms ({slow_t / fast_t[0]:.0f}x slower)")


if __name__ == "__main__":
    main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:])
