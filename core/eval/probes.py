"""Prompt probes: does the generated motion do what the prompt says? One geometric check per family.

`python -m core.eval probes --model DIR` generates every wording of `probe_prompts.WORDINGS` with
several seeds and runs its family's check on the joints; `--recon VAE` runs the same checks on
encode -> decode of the real test clips. Every check is calibrated on the real test clips of its
class (their pass rate is printed beside, ~0.9 or more) and on the clips of the other ten
families (the false-positive rate, which should stay low; `--json` also holds each check's pass
count on every content label, the families' and the others': dance, bye, guide, ...).

Joints: (T, 22, 3), metres, Y up, SMPL-22 order, 20 fps. Sides are the body's own: positive
heading change = a left turn (HumanML3D's convention, checked on walk-turn-left clips), and the
body frame has X = the body's left. The checks, with the thresholds below:

- walk: travels >= 2 m (start to end) at 0.4-1.7 m/s, heading change < 30 deg, within 45 deg of
  the facing (not sideways or backwards).
- run: >= 1.7 m/s (faster than any walk's limit) and >= 2 m travelled.
- turn left / right: heading change >= 45 deg to that side.
- raise <side>: that wrist at or above shoulder height (5 cm slack) for >= 5 frames, without
  waving; the other wrist not raised. Real raises of some styles stop at shoulder height (the
  wrist above the head fails a quarter of the real clips), hence the shoulder.
- wave <side>: that wrist above the chest (shoulder - 15 cm) swinging side to side in the body
  frame: >= 4 reversals of its lateral motion, each after >= 2 cm of travel; the other hand
  neither waves nor is raised.
- bow: the head >= 10 cm below its standing height and >= 25 cm ahead of the pelvis (leaning
  forward: raising both arms or squatting can drop the head 10 cm too), with <= 0.5 m travel.

Calibration (Bandai test split, 600 clips of the families): real pass 0.97 (run) to 1.00 (the
rest), false positives <= 0.008; on the val split (not used to set them) 0.85-1.00 and <= 0.015.
Mirrored clips are labelled by their own side (`clip_label`); recordings the dataset build found
turning against their label (meta.json) are left out.

`--families cmu` (or `all`) runs the thirteen CMU families of `core.eval.probe_checks` (jump, squat,
kick, sit down, walk backwards, side-step, spin around, pick up, throw, punch, lie down, get up,
hop on one leg), calibrated on the CMU folder of `--cmu-data` (its test, val and train splits by
default: the test split alone holds no squat, sit-down or one-leg-hop clip), with targets of their
own: >= 0.6 of their takes pass, and >= 0.4 in at least 10 of the 13.
"""
from __future__ import annotations

import json
import re
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from core.data.captions import mirror_label
from core.data.trajectory import facing_headings, rotate_y, summarize_path
from core.eval.probe_checks import CMU_FAMILIES, CMUClip, check_cmu, load_cmu, measure_cmu
from core.eval.probe_prompts import ALL_WORDINGS, VERB_CLASSES, WORDINGS, side_of, verb_class
from core.motion.masks import true_runs

FAMILIES = list(WORDINGS)          # the eleven Bandai families
FAMILY_SETS = {"bandai": FAMILIES, "cmu": list(CMU_FAMILIES), "all": FAMILIES + list(CMU_FAMILIES)}
# family -> Bandai content labels of its real clips (after undoing the mirror's name)
FAMILY_LABELS: dict[str, tuple[str, ...]] = {
    "walk": ("walk",), "run": ("run",), "turn left": ("walk-turn-left",), "turn right": ("walk-turn-right",),
    "raise left": ("raise-up-left-hand",), "raise right": ("raise-up-right-hand",),
    "raise both": ("raise-up-both-hands",), "wave left": ("wave-left-hand",),
    "wave right": ("wave-right-hand",), "wave both": ("wave-both-hands",), "bow": ("bow",),
}
LABEL_FAMILY = {lab: fam for fam, labs in FAMILY_LABELS.items() for lab in labs}

HEAD, L_SHOULDER, R_SHOULDER, L_WRIST, R_WRIST = 15, 16, 17, 20, 21
WRISTS = {"left": (L_WRIST, L_SHOULDER), "right": (R_WRIST, R_SHOULDER)}
FPS = 20.0

# thresholds (metres, m/s, degrees, frames); see the module docstring
WALK_MIN_TRAVEL = 2.0
WALK_SPEED = (0.4, 1.7)
WALK_MAX_TURN = 30.0
WALK_MAX_OFF_FACING = 45.0
RUN_MIN_SPEED = 1.7
RUN_MIN_TRAVEL = 2.0
TURN_MIN = 45.0
RAISE_SLACK = 0.05          # wrist >= shoulder - this counts as raised
RAISE_MIN_FRAMES = 5
WAVE_SLACK = 0.15           # wrist >= shoulder - this counts as up for waving
WAVE_AMPLITUDE = 0.02       # lateral travel before a reversal counts
WAVE_MIN_REVERSALS = 4
BOW_MIN_DROP = 0.10
BOW_MAX_TRAVEL = 0.5
BOW_MIN_LEAN = 0.25         # head ahead of the pelvis in the body frame (a squat or a look down is not a bow)
STANDING_PERCENTILE = 95    # the head's standing height: a high percentile, robust to a stray frame


@dataclass
class Measures:
    """What the checks read off one take."""

    frames: int
    travel: float           # metres, root start to end on the floor
    speed: float            # m/s, travel over the take's duration (path length would count jitter)
    turn_deg: float         # heading change, + = left
    move_deg: float         # travel direction relative to the facing, 0 = forward
    head_drop: float        # metres below the head's standing height
    head_lean: float        # metres the head gets ahead of the pelvis (body frame, max over the take)
    raised: dict            # side -> longest run of frames with the wrist raised
    reversals: dict         # side -> lateral reversals of the wrist while up


@dataclass
class CheckResult:
    passed: bool
    reason: str             # what failed (or what passed), in words


def reversals(x: np.ndarray, amplitude: float) -> int:
    """How often `x` changes direction, counting a reversal only after it has moved `amplitude`
    back from its last extreme (hysteresis: sub-amplitude jitter never counts)."""
    n, direction = 0, 0
    hi = lo = float(x[0]) if len(x) else 0.0
    for v in map(float, x):
        if direction == 0:
            hi, lo = max(hi, v), min(lo, v)
            if hi - v >= amplitude:
                direction, lo = -1, v
            elif v - lo >= amplitude:
                direction, hi = 1, v
        elif direction == 1:
            if v > hi:
                hi = v
            elif hi - v >= amplitude:
                direction, lo, n = -1, v, n + 1
        else:
            if v < lo:
                lo = v
            elif v - lo >= amplitude:
                direction, hi, n = 1, v, n + 1
    return n


def measure(joints) -> Measures:
    j = np.asarray(joints, dtype=np.float64)
    if j.ndim != 3 or j.shape[1:] != (22, 3) or len(j) < 2:
        raise ValueError(f"probe checks need joints of shape (T >= 2, 22, 3), got {j.shape}")
    if not np.all(np.isfinite(j)):
        raise ValueError("joints contain NaN or infinite values")
    path = summarize_path(j, FPS)
    travel = float(np.linalg.norm(j[-1, 0, [0, 2]] - j[0, 0, [0, 2]]))
    head = j[:, HEAD, 1]
    head_drop = float(np.percentile(head, STANDING_PERCENTILE) - head.min())
    # body frame: root at the floor origin, facing +Z, X = the body's left
    body = rotate_y(j - j[:, :1] * np.array([1.0, 0.0, 1.0]), -facing_headings(j))
    head_lean = float((body[:, HEAD, 2] - body[:, 0, 2]).max())
    raised, revs = {}, {}
    for side, (w, s) in WRISTS.items():
        height = j[:, w, 1] - j[:, s, 1]
        raised[side] = max((b - a for a, b in true_runs(height >= -RAISE_SLACK)), default=0)
        lateral = body[:, w, 0]
        revs[side] = sum(reversals(lateral[a:b], WAVE_AMPLITUDE) for a, b in true_runs(height >= -WAVE_SLACK))
    speed = travel / ((len(j) - 1) / FPS)
    return Measures(len(j), travel, speed, path.turn_deg, path.move_deg, head_drop, head_lean, raised, revs)


def _other(side: str) -> str:
    return "right" if side == "left" else "left"


def _arm_check(m: Measures, kind: str, side: str) -> CheckResult:
    def is_raised(s):
        return m.raised[s] >= RAISE_MIN_FRAMES

    def is_waving(s):
        return m.reversals[s] >= WAVE_MIN_REVERSALS

    sides = ("left", "right") if side == "both" else (side,)
    rest = () if side == "both" else (_other(side),)
    desc = ", ".join(f"{s} wrist raised {m.raised[s]} frames / {m.reversals[s]} reversals" for s in ("left", "right"))
    if kind == "raise":
        ok = all(is_raised(s) and not is_waving(s) for s in sides) and not any(is_raised(s) for s in rest)
    else:
        ok = all(is_waving(s) for s in sides) and not any(is_waving(s) or is_raised(s) for s in rest)
    return CheckResult(ok, desc)


def check(family: str, joints=None, *, measures: Measures | None = None) -> CheckResult:
    """Run `family`'s check on joints (T, 22, 3) (or on their `measure`; a CMU family's check
    reads the joints)."""
    if family in CMU_FAMILIES:
        r = check_cmu(family, joints)
        return CheckResult(r.passed, r.reason)
    if family not in FAMILY_LABELS:
        raise ValueError(f"unknown probe family {family!r}; choose one of {FAMILY_SETS['all']}")
    m = measures if measures is not None else measure(joints)
    kind, side = verb_class(family), side_of(family)
    if kind == "walk":
        lo, hi = WALK_SPEED
        ok = (m.travel >= WALK_MIN_TRAVEL and lo <= m.speed <= hi and abs(m.turn_deg) < WALK_MAX_TURN
              and abs(m.move_deg) <= WALK_MAX_OFF_FACING)
        return CheckResult(ok, f"travel {m.travel:.2f} m, speed {m.speed:.2f} m/s, turn {m.turn_deg:+.0f} deg, "
                               f"direction {m.move_deg:+.0f} deg")
    if kind == "run":
        ok = m.speed >= RUN_MIN_SPEED and m.travel >= RUN_MIN_TRAVEL
        return CheckResult(ok, f"speed {m.speed:.2f} m/s, travel {m.travel:.2f} m")
    if kind == "turn":
        sign = 1.0 if side == "left" else -1.0
        return CheckResult(sign * m.turn_deg >= TURN_MIN, f"turn {m.turn_deg:+.0f} deg (+ = left)")
    if kind in ("raise", "wave"):
        return _arm_check(m, kind, side)
    ok = m.head_drop >= BOW_MIN_DROP and m.head_lean >= BOW_MIN_LEAN and m.travel <= BOW_MAX_TRAVEL
    return CheckResult(ok, f"head drop {100 * m.head_drop:.0f} cm, lean {100 * m.head_lean:.0f} cm, "
                           f"travel {m.travel:.2f} m")


# --------------------------------------------------------------------------- real clips

def clip_label(name: str) -> str:
    """Content label of a Bandai clip name; mirrored copies (`M` prefix) keep the source's name,
    so their label is the mirror of the one in the name (`Mdataset-2_raise-up-left-hand_...` raises
    the right hand)."""
    mirrored = name.startswith("Mdataset-")
    parts = (name[1:] if mirrored else name).split("_")
    if len(parts) < 3 or not parts[0].startswith("dataset-"):
        raise ValueError(f"{name!r} is not a Bandai clip name (dataset-N_content_style_take)")
    return mirror_label(parts[1]) if mirrored else parts[1]


@dataclass
class RealClip:
    name: str
    label: str
    joints: np.ndarray
    features: np.ndarray | None = None


def _mislabelled(root: Path) -> set[str]:
    """Recordings whose turn goes against their label (found by the dataset build, in meta.json)."""
    meta = root / "meta.json"
    if not meta.is_file():
        return set()
    bad = json.loads(meta.read_text()).get("summary", {}).get("turns_against_label", {})
    return set(bad)


def load_real(root, split: str = "test", *, features: bool = False) -> list[RealClip]:
    """The split's single-content clips (compositions left out) with a content label. Recordings the
    build found turning against their label are left out (with their mirrors and windows)."""
    root = Path(root)
    listing = root / f"{split}.txt"
    if not listing.is_file():
        raise FileNotFoundError(f"{listing} not found: --data must be a built dataset folder "
                                "(python -m core.data build-bandai --out .cache/datasets/bandai)")
    bad = _mislabelled(root)
    out = []
    for name in (n.strip() for n in listing.read_text().splitlines()):
        if not name.startswith(("dataset-", "Mdataset-")):
            continue
        base = re.sub(r"_w\d+$", "", name[1:] if name.startswith("M") else name)   # windows share the take
        if base in bad:
            continue
        jp = root / "new_joints" / f"{name}.npy"
        if not jp.is_file():
            continue
        f = None
        if features:
            fp = root / "new_joint_vecs" / f"{name}.npy"
            if not fp.is_file():
                continue
            f = np.load(fp, allow_pickle=False).astype(np.float32)
        out.append(RealClip(name, clip_label(name), np.load(jp, allow_pickle=False).astype(np.float32), f))
    if not out:
        raise ValueError(f"no labelled Bandai clips in {listing}")
    return out


@dataclass
class Calibration:
    family: str
    real_n: int
    real_pass: float
    fp_n: int                  # clips of the other families
    false_positive: float
    frames: int                # median length of the family's real clips (the generated length)


def pass_matrix(clips: list[RealClip]) -> dict:
    """{family: {label: (passed, n)}} of every check over every labelled clip."""
    out = {f: {} for f in FAMILIES}
    for c in clips:
        m = measure(c.joints)
        for f in FAMILIES:
            p, n = out[f].get(c.label, (0, 0))
            out[f][c.label] = (p + int(check(f, measures=m).passed), n + 1)
    return out


def calibrate(clips: list[RealClip], matrix: dict | None = None) -> dict[str, Calibration]:
    matrix = matrix if matrix is not None else pass_matrix(clips)
    out = {}
    for f in FAMILIES:
        own = FAMILY_LABELS[f]
        p = sum(matrix[f].get(lab, (0, 0))[0] for lab in own)
        n = sum(matrix[f].get(lab, (0, 0))[1] for lab in own)
        others = [lab for lab in matrix[f] if lab in LABEL_FAMILY and lab not in own]
        fp = sum(matrix[f][lab][0] for lab in others)
        fn = sum(matrix[f][lab][1] for lab in others)
        lengths = [len(c.joints) for c in clips if c.label in own]
        out[f] = Calibration(f, n, p / n if n else float("nan"), fn, fp / fn if fn else float("nan"),
                             int(np.median(lengths)) if lengths else 0)
    return out


def cmu_pass_matrix(clips: list[CMUClip]) -> dict:
    """{family: {"own": (passed, n), "other": (passed, n), "by_family": {other family: (passed, n)}}}
    of every CMU check over the CMU clips. "Other" clips are those of other families that no
    description of theirs says do this family's action too."""
    measures = [measure_cmu(c.joints) for c in clips]
    out = {}
    for f in CMU_FAMILIES:
        own, other, by = [0, 0], [0, 0], {}
        for c, m in zip(clips, measures):
            if f in c.families:
                own[0] += check_cmu(f, measures=m).passed
                own[1] += 1
            elif c.families and f not in c.mentioned:
                ok = check_cmu(f, measures=m).passed
                other[0] += ok
                other[1] += 1
                for g in c.families:
                    p, n = by.get(g, (0, 0))
                    by[g] = (p + ok, n + 1)
        out[f] = {"own": tuple(own), "other": tuple(other), "by_family": by}
    return out


def calibrate_cmu(clips: list[CMUClip], matrix: dict | None = None) -> dict[str, Calibration]:
    matrix = matrix if matrix is not None else cmu_pass_matrix(clips)
    out = {}
    for f in CMU_FAMILIES:
        (p, n), (fp, fn) = matrix[f]["own"], matrix[f]["other"]
        lengths = [len(c.joints) for c in clips if f in c.families]
        out[f] = Calibration(f, n, p / n if n else float("nan"), fn, fp / fn if fn else float("nan"),
                             int(np.median(lengths)) if lengths else 0)
    return out


# --------------------------------------------------------------------------- wordings

def parse_wording(text: str, family: str) -> tuple[bool, str]:
    """(ok, note): the wording must parse into exactly one action whose verb is in the family's
    verb class, with the family's side (left / right / both) among that action's specifics."""
    from core.graph import parse

    acts = parse(text).actions
    if len(acts) != 1:
        return False, f"{len(acts)} actions {[a.verb for a in acts]}, want 1"
    a = acts[0]
    cls = verb_class(family)
    if a.verb.split()[0] not in VERB_CLASSES[cls]:
        return False, f"verb {a.verb!r} is not a {cls} verb ({sorted(VERB_CLASSES[cls])})"
    side = side_of(family)
    if side is not None:
        words = " ".join(s.text for s in a.specifics).lower().split()
        found = ("both" in words or "two" in words or any(w in ("arms", "hands") for w in words)) \
            if side == "both" else side in words
        if not found:
            return False, f"verb {a.verb!r} but {side!r} is in none of its specifics {[s.text for s in a.specifics]}"
    return True, a.verb


# --------------------------------------------------------------------------- generated takes

@dataclass
class WordingResult:
    text: str
    parse_ok: bool
    parse_note: str                 # the parsed verb, or what is wrong with the parse
    passed: list = field(default_factory=list)   # per seed
    reasons: list = field(default_factory=list)  # per seed: the check's measurements

    @property
    def rate(self) -> float:
        return sum(self.passed) / len(self.passed) if self.passed else float("nan")


@dataclass
class FamilyResult:
    family: str
    calibration: Calibration
    wordings: list = field(default_factory=list)   # WordingResult
    recon_pass: float | None = None                # reconstruction mode: pass rate on encode -> decode

    @property
    def takes(self) -> int:
        return sum(len(w.passed) for w in self.wordings)

    @property
    def generated_pass(self) -> float:
        n = self.takes
        return sum(sum(w.passed) for w in self.wordings) / n if n else float("nan")


@dataclass
class ProbeReport:
    families: list                  # FamilyResult
    mode: str                       # "generated" | "recon" | "real"
    info: dict = field(default_factory=dict)

    @property
    def overall(self) -> float:
        n = sum(f.takes for f in self.families)
        return sum(sum(sum(w.passed) for w in f.wordings) for f in self.families) / n if n else float("nan")


TARGET_OVERALL = 0.75
TARGET_FAMILY = 0.5
TARGET_RECON_RATIO = 0.9
TARGET_CMU_OVERALL = 0.6
TARGET_CMU_FAMILY = 0.4
TARGET_CMU_FAMILIES = 10      # of the 13 at >= TARGET_CMU_FAMILY
CMU_DEFAULT_FRAMES = 120      # generated length where the CMU folder holds no clip of the family


def _overall(fams) -> float:
    n = sum(f.takes for f in fams)
    return sum(sum(sum(w.passed) for w in f.wordings) for f in fams) / n if n else float("nan")


def probe_generated(pipe, calibration: dict[str, Calibration], *, families=None, seeds=(0, 1, 2, 3),
                    steps=(50, 50, 50), model_length: bool = False, log=None) -> list[FamilyResult]:
    """Generate every wording of every family with every seed and run the family's check.
    The take's length is the median length of the family's real clips (so a length predictor
    that is off does not fail a motion that is right), or the model's own with `model_length`."""
    out = []
    t0 = time.perf_counter()
    for fam in families or FAMILIES:
        res = FamilyResult(fam, calibration[fam])
        n = None if model_length else max(2, min(calibration[fam].frames, pipe.cfg.max_frames))
        for text in ALL_WORDINGS[fam]:
            ok, note = parse_wording(text, fam)
            w = WordingResult(text, ok, note)
            for seed in seeds:
                r = pipe.generate(text, seed=int(seed), n_frames=n, steps=steps)
                c = check(fam, r.joints)
                w.passed.append(bool(c.passed))
                w.reasons.append(c.reason)
            res.wordings.append(w)
        out.append(res)
        if log:
            log(f"[probes] {fam}: {res.generated_pass:.2f} of {res.takes} takes pass "
                f"({time.perf_counter() - t0:.0f} s)")
    return out


# --------------------------------------------------------------------------- reconstruction

def load_vae(path, level: str, data=None, device: str = "cpu"):
    """(MotionVAE, mean, std) from a VAE `final/` folder, a training run holding
    `vae_<level>/final/`, or a model folder whose VAE at `level` is stored in full."""
    import torch

    p = Path(path)
    final = p if (p / "config.json").is_file() and (p / "model.safetensors").is_file() else p / f"vae_{level}" / "final"
    if (final / "model.safetensors").is_file():
        from core.models.io import load_trained_vae
        from safetensors.torch import load_file

        vae = load_trained_vae(final, device=device)
        norm = final / "normalization.safetensors"
        if norm.is_file():
            stats = load_file(str(norm))
            return vae, stats["mean"].float().to(device), stats["std"].float().to(device)
        if data is None:
            raise FileNotFoundError(f"{norm} missing: pass --data (its Mean.npy / Std.npy normalise the clips)")
        from core.models.io import load_normalization

        mean, std = load_normalization(data)
        return vae, torch.from_numpy(mean).to(device), torch.from_numpy(std).to(device)
    if (p / "manifest.json").is_file():
        from core.models.io import load_model

        loaded = load_model(p, device=device)
        if loaded.model.parts.get(f"vae_{level}", "full") != "full":
            raise ValueError(f"model folder {p} holds no encoder for VAE_{level} (exported for generation); "
                             f"pass the training run instead (--recon runs/default)")
        return loaded.model.vaes[level], loaded.mean, loaded.std
    raise FileNotFoundError(f"no VAE at {p}: give a VAE final/ folder, a training run with vae_{level}/final/ "
                            f"(e.g. runs/default), or a model folder")


def probe_recon(vae, mean, std, clips: list[RealClip], *, families=None, calibration=None,
                log=None) -> list[FamilyResult]:
    """Each family's pass rate on encode -> decode of its real clips, beside the rate of the same
    clips decoded from their real features (the like-for-like reference)."""
    from core.eval.benchmark import reconstruct
    from core.motion.features import features_to_joints

    fams = families or FAMILIES
    own = [c for c in clips if c.label in LABEL_FAMILY and LABEL_FAMILY[c.label] in fams]
    if not own:
        raise ValueError("no real clips of the probe families in this split")
    t = time.perf_counter()
    rec = reconstruct(vae, mean, std, own)
    if log:
        log(f"[probes] reconstructed {len(own)} clips in {time.perf_counter() - t:.0f} s")
    real_j = [features_to_joints(c.features[: len(r)]) for c, r in zip(own, rec)]
    rec_j = [features_to_joints(r) for r in rec]
    cal = calibration if calibration is not None else calibrate(clips)
    return _recon_results(fams, lambda fam: [i for i, c in enumerate(own) if LABEL_FAMILY[c.label] == fam],
                          real_j, rec_j, cal)


def _recon_results(families, members, real_j, rec_j, calibration) -> list[FamilyResult]:
    """Each family's pass rates on its clips' real and reconstructed joints (`members(family)`: the
    indices of its clips), with the calibration's false-positive rate and frames."""
    out = []
    for fam in families:
        idx = members(fam)
        real = [check(fam, real_j[i]).passed for i in idx]
        recon = [check(fam, rec_j[i]).passed for i in idx]
        c = calibration[fam]
        res = FamilyResult(fam, Calibration(fam, len(idx), float(np.mean(real)) if idx else float("nan"),
                                            c.fp_n, c.false_positive, c.frames))
        res.recon_pass = float(np.mean(recon)) if idx else float("nan")
        out.append(res)
    return out


def probe_recon_cmu(vae, mean, std, root, clips: list[CMUClip], *, families, calibration,
                    log=None) -> list[FamilyResult]:
    """The CMU families' pass rates on encode -> decode of the CMU clips that name them (their
    first max_frames), beside the same clips decoded from their real features. A VAE that loses
    the action caps what any diffusion on its latents can draw."""
    from types import SimpleNamespace

    from core.eval.benchmark import reconstruct
    from core.motion.features import features_to_joints

    own = [c for c in clips if any(f in families for f in c.families)]
    if not own:
        raise ValueError("no CMU clips of these families in the --cmu-splits")
    t = time.perf_counter()
    feats = [SimpleNamespace(features=np.load(Path(root) / "new_joint_vecs" / f"{c.name}.npy",
                                              allow_pickle=False)[: vae.cfg.max_frames]) for c in own]
    rec = reconstruct(vae, mean, std, feats)
    if log:
        log(f"[probes] reconstructed {len(own)} CMU clips in {time.perf_counter() - t:.0f} s")
    real_j = [features_to_joints(f.features) for f in feats]
    rec_j = [features_to_joints(r) for r in rec]
    return _recon_results(families, lambda fam: [i for i, c in enumerate(own) if fam in c.families],
                          real_j, rec_j, calibration)


# --------------------------------------------------------------------------- output

def _f(x, d: int = 2) -> str:
    return "–" if x is None or (isinstance(x, float) and np.isnan(x)) else f"{x:.{d}f}"


def markdown(report: ProbeReport) -> str:
    """The report as markdown tables (for the terminal and docs/RESULTS.md)."""
    fams = report.families
    if report.mode == "recon":
        lines = ["| Family | real clips | real pass | reconstruction pass | ratio (target ≥ 0.9) |",
                 "|---|---|---|---|---|"]
        for f in fams:
            c = f.calibration
            ratio = f.recon_pass / c.real_pass if c.real_pass else float("nan")
            lines.append(f"| {f.family} | {c.real_n} | {_f(c.real_pass)} | {_f(f.recon_pass)} | {_f(ratio)} |")
        seen = [f for f in fams if f.calibration.real_n]  # a family with no clips here is not counted
        ok = sum(1 for f in seen if f.calibration.real_pass and
                 f.recon_pass >= TARGET_RECON_RATIO * f.calibration.real_pass)
        lines += ["", f"VAE `{report.info.get('vae')}` level {report.info.get('level')}: {ok} of {len(seen)} "
                      f"families at ≥ {TARGET_RECON_RATIO} × the real rate"
                      + (f" ({len(fams) - len(seen)} with no clips here)." if len(seen) < len(fams) else ".")]
        return "\n".join(lines)
    head = "| Family | real clips | real pass | false pos. | frames |"
    sep = "|---|---|---|---|---|"
    if report.mode == "generated":
        head += " generated pass | per wording |"
        sep += "---|---|"
    lines = [head, sep]
    for f in fams:
        c = f.calibration
        row = f"| {f.family} | {c.real_n} | {_f(c.real_pass)} | {_f(c.false_positive, 3)} | {c.frames} |"
        if report.mode == "generated":
            row += f" {_f(f.generated_pass)} | {' · '.join(_f(w.rate) for w in f.wordings)} |"
        lines.append(row)
    if report.mode != "generated":
        return "\n".join(lines)
    bandai = [f for f in fams if f.family not in CMU_FAMILIES]
    cmu = [f for f in fams if f.family in CMU_FAMILIES]
    tail = (f"Seeds {report.info.get('seeds')}, steps {report.info.get('steps')}, length: {report.info.get('length')}"
            + (f", guidance {report.info['guidance']}" if report.info.get("guidance") else "") + ".")
    lines.append("")
    if bandai:
        fam_ok = sum(1 for f in bandai if f.generated_pass >= TARGET_FAMILY)
        n = sum(f.takes for f in bandai)
        lines.append(f"Overall: {_f(_overall(bandai))} of {n} generated takes pass (target ≥ {TARGET_OVERALL}); "
                     f"{fam_ok} of {len(bandai)} families ≥ {TARGET_FAMILY}. " + tail)
    if cmu:
        fam_ok = sum(1 for f in cmu if f.generated_pass >= TARGET_CMU_FAMILY)
        n = sum(f.takes for f in cmu)
        lines.append(f"CMU families: {_f(_overall(cmu))} of {n} generated takes pass (target ≥ {TARGET_CMU_OVERALL}); "
                     f"{fam_ok} of {len(cmu)} families ≥ {TARGET_CMU_FAMILY} (target ≥ {TARGET_CMU_FAMILIES} of 13)."
                     + ("" if bandai else " " + tail))
    lines += ["", "| Family | wording | parsed verb | pass |", "|---|---|---|---|"]
    for f in fams:
        for w in f.wordings:
            verb = w.parse_note if w.parse_ok else f"**parse: {w.parse_note}**"
            lines.append(f"| {f.family} | {w.text} | {verb} | {sum(w.passed)}/{len(w.passed)} |")
    return "\n".join(lines)


def to_json(report: ProbeReport) -> dict:
    fams = []
    for f in report.families:
        d = {"family": f.family, **{k: v for k, v in asdict(f.calibration).items() if k != "family"}}
        if report.mode == "generated":
            d["generated_pass"] = f.generated_pass
            d["takes"] = f.takes
            d["wordings"] = [{"text": w.text, "parse_ok": w.parse_ok, "parse_note": w.parse_note,
                              "passed": w.passed, "rate": w.rate, "reasons": w.reasons} for w in f.wordings]
        if report.mode == "recon":
            d["recon_pass"] = f.recon_pass
        fams.append(d)
    out = {"mode": report.mode, "families": fams, "info": report.info}
    bandai = [f for f in report.families if f.family not in CMU_FAMILIES]
    cmu = [f for f in report.families if f.family in CMU_FAMILIES]
    if report.mode == "generated" and bandai:
        out.update(overall=_overall(bandai), targets={"overall": TARGET_OVERALL, "family": TARGET_FAMILY},
                   met=bool(_overall(bandai) >= TARGET_OVERALL and
                            all(f.generated_pass >= TARGET_FAMILY for f in bandai)))
    if report.mode == "generated" and cmu:
        at = sum(1 for f in cmu if f.generated_pass >= TARGET_CMU_FAMILY)
        out["cmu"] = {"overall": _overall(cmu), "families_at_target": at,
                      "targets": {"overall": TARGET_CMU_OVERALL, "family": TARGET_CMU_FAMILY,
                                  "families": TARGET_CMU_FAMILIES},
                      "met": bool(_overall(cmu) >= TARGET_CMU_OVERALL and at >= TARGET_CMU_FAMILIES)}
    return out


BEGIN = "<!-- core.eval probes: begin -->"
END = "<!-- core.eval probes: end -->"


def write_results(path, body: str, command: str) -> Path:
    """Put the table between this module's markers in `path` (appended when they are missing)."""
    from datetime import datetime, timezone

    from core.eval.table import replace_block

    date = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    return replace_block(path, BEGIN, END, [f"Command: `{command}`  ", f"Date: {date}", "", body])


# --------------------------------------------------------------------------- CLI

def _steps(text: str) -> tuple[int, int, int]:
    from core.eval.cli_args import steps_arg

    return steps_arg(text)


def _families(text: str) -> list[str]:
    """`bandai` (the eleven), `cmu` (the thirteen), `all`, or a comma-separated list of families."""
    import argparse

    if text.strip() in FAMILY_SETS:
        return list(FAMILY_SETS[text.strip()])
    fams = [f.strip() for f in text.split(",") if f.strip()]
    bad = [f for f in fams if f not in FAMILY_SETS["all"]]
    if bad or not fams:
        raise argparse.ArgumentTypeError(f"unknown famil(ies) {bad}; choose bandai, cmu, all or from "
                                         f"{', '.join(FAMILY_SETS['all'])}")
    return fams


def main(argv=None) -> int:
    import argparse
    import shlex

    from .cli_args import add_cfg_args, apply_cfg_args, guidance_override

    root = Path(__file__).resolve().parents[2]
    ap = argparse.ArgumentParser(prog="python -m core.eval probes",
                                 description="Prompt probes: a geometric check per motion family, calibrated on real clips.")
    what = ap.add_mutually_exclusive_group()
    what.add_argument("--model", default=None, help="model folder to generate with (default: models/default)")
    what.add_argument("--recon", default=None, metavar="VAE_DIR_OR_RUN",
                      help="check encode -> decode of the real clips instead: a VAE final/ folder, a training run "
                           "with vae_<level>/final/ (runs/default) or a model folder with that VAE in full")
    what.add_argument("--real-only", action="store_true", help="only the calibration: real pass and false-positive rates")
    ap.add_argument("--level", default="specific", choices=["motion", "action", "specific"], help="VAE level for --recon")
    ap.add_argument("--data", default=str(root / ".cache" / "datasets" / "bandai"), help="built dataset folder")
    ap.add_argument("--split", default="test")
    ap.add_argument("--seeds", type=int, default=4, help="seeds per wording (0..N-1)")
    ap.add_argument("--steps", type=_steps, default=(50, 50, 50), help="DDIM steps per level m,a,s")
    ap.add_argument("--families", type=_families, default=None,
                    help="bandai (the eleven, the default), cmu (the thirteen CMU families), all, "
                         "or a comma-separated list of families")
    ap.add_argument("--cmu-data", default=str(root / ".cache" / "datasets" / "cmu"),
                    help="built CMU folder whose clips calibrate the CMU families")
    ap.add_argument("--cmu-splits", default=None,
                    help="CMU splits to calibrate on (default test,val,train: the test split alone lacks some "
                         "families; with --recon, the clips to reconstruct: default test,val)")
    ap.add_argument("--model-length", action="store_true",
                    help="let the model choose each take's length (default: the median length of the family's real clips)")
    ap.add_argument("--device", default="auto")
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    ap.add_argument("--guidance", default=None, metavar="KEY=VALUE,...",
                    help="override the model's guidance settings, e.g. specific_rho=0")
    add_cfg_args(ap)
    ap.add_argument("--json", default=None, help="also write the report as JSON here")
    ap.add_argument("--results", default=None, help="also write the markdown table into this file (docs/RESULTS.md)")
    args = ap.parse_args(argv)
    if args.seeds < 1:
        ap.error("--seeds must be >= 1")
    if args.guidance:
        from core.models.config import GuidanceConfig

        try:  # a wrong key fails here, before minutes of loading
            guidance_override(GuidanceConfig(), args.guidance)
        except ValueError as e:
            ap.error(str(e))
    import logging

    from core.log import setup_console

    setup_console("stderr")  # progress on stderr, the table on stdout
    log = logging.getLogger("core.eval.probes").info

    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(args.threads)
    try:
        try:
            fams = args.families or FAMILIES
            cmu_fams = [f for f in fams if f in CMU_FAMILIES]
            bandai_fams = [f for f in fams if f not in CMU_FAMILIES]
            splits = args.cmu_splits or ("test,val" if args.recon is not None else "test,val,train")
            if bandai_fams:
                clips = load_real(args.data, args.split, features=args.recon is not None)
                matrix = pass_matrix(clips)
                cal = calibrate(clips, matrix)
            else:
                matrix, cal = {}, {}
            cmu_matrix = {}
            if cmu_fams:
                cmu_clips = load_cmu(args.cmu_data, [s.strip() for s in splits.split(",") if s.strip()])
                cmu_matrix = cmu_pass_matrix(cmu_clips)
                for f, c in calibrate_cmu(cmu_clips, cmu_matrix).items():
                    cal[f] = c if c.frames else Calibration(f, c.real_n, c.real_pass, c.fp_n, c.false_positive,
                                                            CMU_DEFAULT_FRAMES)
            t = time.perf_counter()
            if args.recon is not None:
                dev = "cuda" if args.device == "auto" and torch.cuda.is_available() else \
                    ("cpu" if args.device == "auto" else args.device)
                vae, mean, std = load_vae(args.recon, args.level, data=args.data, device=dev)
                results = probe_recon(vae, mean, std, clips, families=bandai_fams, calibration=cal, log=log) \
                    if bandai_fams else []
                if cmu_fams:
                    results += probe_recon_cmu(vae, mean, std, args.cmu_data, cmu_clips, families=cmu_fams,
                                               calibration=cal, log=log)
                report = ProbeReport(results, "recon", {"vae": args.recon, "level": args.level})
            elif args.real_only:
                report = ProbeReport([FamilyResult(f, cal[f]) for f in fams], "real")
            else:
                from core.pipeline import GuidedMotionPipeline

                model = args.model or str(root / "models" / "default")
                pipe = GuidedMotionPipeline.from_pretrained(model, device=args.device, num_threads=args.threads)
                if args.guidance:
                    pipe.cfg.guidance = guidance_override(pipe.cfg.guidance, args.guidance)
                cfg_over = apply_cfg_args(pipe, args)
                results = probe_generated(pipe, cal, families=fams, seeds=range(args.seeds), steps=args.steps,
                                          model_length=args.model_length, log=log)
                report = ProbeReport(results, "generated", {
                    "model": model, "seeds": args.seeds, "steps": list(args.steps), "guidance": args.guidance, **cfg_over,
                    "length": "the model's" if args.model_length else "median of the family's real clips"})
        except (ValueError, FileNotFoundError) as e:
            print(f"core.eval probes: {e}", file=sys.stderr)
            return 2
        report.info.update(data=args.data, split=args.split, seconds=round(time.perf_counter() - t, 1),
                           real_pass_matrix={f: {lab: list(pn) for lab, pn in sorted(matrix[f].items())}
                                             for f in fams if f in matrix})
        if cmu_matrix:
            report.info.update(cmu_data=args.cmu_data, cmu_splits=splits, cmu_real_pass_matrix={
                f: {"own": list(cmu_matrix[f]["own"]), "other": list(cmu_matrix[f]["other"]),
                    "by_family": {g: list(pn) for g, pn in sorted(cmu_matrix[f]["by_family"].items())}}
                for f in fams if f in cmu_matrix})
        body = markdown(report)
        print(body)
        if args.json:
            Path(args.json).write_text(json.dumps(to_json(report), indent=2, default=float) + "\n")
        if args.results:
            cmd = "python -m core.eval probes " + " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
            write_results(args.results, body, cmd)
            log(f"[probes] wrote {args.results}")
        return 0
    finally:
        torch.set_num_threads(before)
