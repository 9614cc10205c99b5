"""Long takes: seam figures of 600-frame six-action takes against plain run takes, and in place against
travelling (docs/experiments/2026-12-24-long-takes.md). `python bench/measure_long_takes.py [MODEL]`."""
import sys, time
from pathlib import Path
import numpy as np
import torch
torch.set_num_threads(2)
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from core.pipeline import GuidedMotionPipeline
from core import long_takes as lt
from core.eval.footskate import foot_skating_ratio

FPS = 20
pipe = GuidedMotionPipeline.from_pretrained(sys.argv[1] if len(sys.argv) > 1 else None, device="cpu")
def rr(j):
    j = np.asarray(j, np.float64); return lt.rotate_y(j - j[:, :1] * lt.XZ, -lt.facing_yaw(j))
def speeds(j): return np.linalg.norm(np.diff(j, axis=0), axis=-1) * FPS
run_ref = max(speeds(pipe.generate("a person runs forward", seed=s).joints).max() for s in range(4))
print(f"plain run takes (seeds 0-3): fastest joint {run_ref:.2f} m/s")
for six in ("a person walks forward, then waves with his right hand, then jumps, then bows, then raises both arms, then turns left",
            "a person walks forward, then turns around, then runs, then waves with the right hand, then bows, and then raises both arms"):
    for seed in (0, 1):
        t = time.time()
        r = pipe.generate(six, n_frames=600, seed=seed)
        j = r.joints
        step = np.linalg.norm(np.diff(j, axis=0), axis=-1)
        body = np.linalg.norm(np.diff(j.mean(1), axis=0), axis=-1)
        joins = [w[1] for w in r.windows[1:]]
        near = np.concatenate([np.arange(max(0, s - 3), min(len(j) - 1, s + lt.BLEND_FRAMES)) for s in joins])
        print(f"{six[:40]!r} seed {seed} ({time.time()-t:.1f}s): max joint step {step.max():.3f} m, body (joint mean) step {body.max():.3f} m; "
              f"fastest joint {step.max()*FPS:.2f} m/s = {step.max()*FPS/run_ref:.2f}x run; at the joins {step[near].max()*FPS/run_ref:.2f}x run, "
              f"body step {body[near].max():.3f} m", flush=True)
# Locomotion in place is a treadmill's (the feet slide back with the belt); the other actions should
# skate no more in place than travelling.
for text in ("a person walks forward", "a person runs forward", "a person waves with the right hand",
             "a person bows", "a person raises both arms", "a person turns left"):
    ip = pipe.generate(text, seed=0, in_place=True)
    tr = pipe.generate(text, seed=0)
    pel = np.linalg.norm(ip.joints[:, 0, [0, 2]] - ip.joints[0, 0, [0, 2]], axis=-1).max()
    print(f"in place {text!r}: pelvis drift {pel*100:.2f} cm; pose about the pelvis vs travelling {np.abs(rr(ip.joints)-rr(tr.joints)).max()*100:.3f} cm; "
          f"foot skate ratio on the floor {foot_skating_ratio(ip.joints):.3f}, travelling {foot_skating_ratio(tr.joints):.3f}; "
          f"travelling pelvis went {np.linalg.norm(tr.joints[-1,0,[0,2]]-tr.joints[0,0,[0,2]]):.2f} m", flush=True)
