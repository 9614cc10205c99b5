"""`build-cmu`: the CMU mocap trials (20-joint positions) -> a HumanML3D-layout training set.

What a trial goes through:
1. its 20 joints become the 22 SMPL joints (`smpl22_from_cmu20`: three spine joints on the
   pelvis-thorax-neck line, two collars between neck, spine3 and shoulders);
2. it is resampled from its own frame rate (`frame_rates.json`: 12 fps, or 6 for the trials captured
   at 60 fps) to 20 fps (Catmull-Rom, so velocities have no kinks at the source frames);
3. HumanML3D's descriptions cut it into their segments (start/end seconds, <= 10 s); the KIT-ML and
   CMU-index whole-trial labels caption consecutive windows of <= 196 frames (KIT-ML's sentences
   only on trials of <= `kit_max_seconds`: a sentence about a 40-s trial does not hold for each window);
4. every item gets HumanML3D's features (floor, first-frame facing +Z, root at the origin, 263-d;
   core.motion.features; the floor from `FLOOR_QUANTILE`) and a left/right mirrored copy whose descriptions swap left and right words.
Splits are by trial (a take of two performers is one recording), seeded as the Bandai build's.
The descriptions keep their sources' terms: HumanML3D's and KIT-ML's are for non-commercial use.
"""
from __future__ import annotations

import json
import logging
import multiprocessing as mp
import re
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .build import fresh_output, is_up_to_date, spread
from .compose import mirror_joints
from .convert import write_sequence
from .normalization import RunningMoments
from .splits import DEFAULT_RATIOS, SPLITS, split_recordings
from .tokens import tokenize_many

BUILD_VERSION = 2  # bump when the output of the same settings changes (2: descriptions with no letter left out)
# The floor is the 10th percentile of the per-frame lowest joint, not HumanML3D's lowest of all
# frames: in 743 of the 2,385 trials some frames sink > 5 cm below where the feet stand most of the
# time (228 by > 10 cm; 122_47's landing by 23 cm), which would leave the rest of the take afloat.
FLOOR_QUANTILE = 0.1
FPS = 20
SOURCES = ("humanml3d", "kitml", "cmu-index")

# The 20 joints of the CMU positions (the data README): index by name.
CMU20 = ["root", "thorax", "neck", "head",
         "l_shoulder", "l_elbow", "l_wrist", "l_hand", "r_shoulder", "r_elbow", "r_wrist", "r_hand",
         "l_hip", "l_knee", "l_ankle", "l_toe", "r_hip", "r_knee", "r_ankle", "r_toe"]
_C = {n: i for i, n in enumerate(CMU20)}
# SMPL-22 joints that the CMU set has, as (smpl index, cmu index); toes are SMPL's "foot" joints
DIRECT = [(0, _C["root"]), (1, _C["l_hip"]), (2, _C["r_hip"]), (4, _C["l_knee"]), (5, _C["r_knee"]),
          (7, _C["l_ankle"]), (8, _C["r_ankle"]), (10, _C["l_toe"]), (11, _C["r_toe"]), (12, _C["neck"]),
          (15, _C["head"]), (16, _C["l_shoulder"]), (17, _C["r_shoulder"]), (18, _C["l_elbow"]),
          (19, _C["r_elbow"]), (20, _C["l_wrist"]), (21, _C["r_wrist"])]
# SMPL's rest spine, pelvis -> spine1 -> spine2 -> spine3 -> neck (core.motion.skeleton's bone
# lengths 0.1316, 0.1432, 0.0574, 0.2194 m): the three spine joints sit at these fractions of the
# way up from the pelvis to the neck.
SPINE_FRACTIONS = (0.2385, 0.4981, 0.6021)
# A collar as an affine mix of its neighbours, least-squares fitted on the real HumanML3D sample
# 012314 (both sides, all frames): mean error 1.8 / 2.7 cm (left / right), at most 5.4 cm, which
# tests/core/test_data_cmu.py checks. SMPL's collars sit below the neck-shoulder line, hence spine3's share.
COLLAR_WEIGHTS = {"shoulder": 0.36, "neck": 0.34, "spine3": 0.30}

_SIDE_WORDS = {"left": "right", "right": "left", "clockwise": "counterclockwise",
               "counterclockwise": "clockwise", "anticlockwise": "clockwise",
               "counter-clockwise": "clockwise"}
_SIDE_RE = re.compile(r"\b(counter-clockwise|counterclockwise|anticlockwise|clockwise|left|right)\b", re.IGNORECASE)


class CMUSourceError(ValueError):
    """The CMU source folder lacks what the build needs; the message says what."""


def polyline_points(a: np.ndarray, b: np.ndarray, c: np.ndarray, fractions) -> list[np.ndarray]:
    """Points at the given fractions of arc length along the polyline a -> b -> c (each (..., 3))."""
    ab, bc = np.linalg.norm(b - a, axis=-1), np.linalg.norm(c - b, axis=-1)
    total = np.maximum(ab + bc, 1e-9)
    out = []
    for f in fractions:
        s = f * total
        on_first = s <= ab
        u1 = (s / np.maximum(ab, 1e-9))[..., None]
        u2 = ((s - ab) / np.maximum(bc, 1e-9))[..., None]
        out.append(np.where(on_first[..., None], a + u1 * (b - a), b + u2 * (c - b)))
    return out


def collar(neck: np.ndarray, spine3: np.ndarray, shoulder: np.ndarray) -> np.ndarray:
    w = COLLAR_WEIGHTS
    return w["shoulder"] * shoulder + w["neck"] * neck + w["spine3"] * spine3


def smpl22_from_cmu20(j20) -> np.ndarray:
    """SMPL-22 joint positions (T, 22, 3) from the CMU set's 20 (T, 20, 3): the 17 shared joints as
    they are, spine1-3 along pelvis -> thorax -> neck at SMPL's rest fractions, the collars by
    `collar`. The CMU hands are dropped (SMPL-22 ends at the wrists)."""
    j20 = np.asarray(j20, dtype=np.float64)
    if j20.ndim != 3 or j20.shape[1:] != (20, 3):
        raise ValueError(f"CMU joints must have shape (T, 20, 3), got {j20.shape}")
    out = np.zeros((len(j20), 22, 3))
    for s, c in DIRECT:
        out[:, s] = j20[:, c]
    s1, s2, s3 = polyline_points(j20[:, _C["root"]], j20[:, _C["thorax"]], j20[:, _C["neck"]], SPINE_FRACTIONS)
    out[:, 3], out[:, 6], out[:, 9] = s1, s2, s3
    out[:, 13] = collar(out[:, 12], s3, out[:, 16])
    out[:, 14] = collar(out[:, 12], s3, out[:, 17])
    return out


def resample(joints: np.ndarray, fps_in: float, fps_out: float = FPS) -> np.ndarray:
    """Joints (T, J, 3) at `fps_in` -> at `fps_out`, over the same duration ((T-1)/fps_in s), by
    Catmull-Rom interpolation through the source frames (ends held)."""
    joints = np.asarray(joints, dtype=np.float64)
    if fps_in <= 0 or fps_out <= 0:
        raise ValueError(f"frame rates must be positive, got {fps_in} -> {fps_out}")
    t_len = len(joints)
    if t_len < 2:
        return joints.copy()
    n_out = int(np.floor((t_len - 1) * fps_out / fps_in + 1e-9)) + 1
    t = np.arange(n_out) * (fps_in / fps_out)
    i = np.minimum(np.floor(t).astype(int), t_len - 2)
    u = (t - i)[:, None, None]
    p = np.concatenate([joints[:1], joints, joints[-1:]])  # p[k + 1] = joints[k]
    p0, p1, p2, p3 = p[i], p[i + 1], p[i + 2], p[i + 3]
    return 0.5 * ((2 * p1) + (-p0 + p2) * u + (2 * p0 - 5 * p1 + 4 * p2 - p3) * u ** 2
                  + (-p0 + 3 * p1 - 3 * p2 + p3) * u ** 3)


def swap_sides(text: str) -> str:
    """The description of the mirrored motion: left <-> right (and clockwise <-> counterclockwise),
    keeping each word's capitalisation."""
    def repl(m):
        w = m.group(0)
        r = _SIDE_WORDS[w.lower()]
        return r.capitalize() if w[0].isupper() else r
    return _SIDE_RE.sub(repl, text)


def clean_text(text: str) -> str:
    """A description as written, with its whitespace tidied (and '#', the text files' separator, out);
    "" for one with no letter (CMU index labels such as "180.0"), which the parser refuses."""
    text = " ".join(text.replace("#", " ").split())
    return text if any(ch.isalpha() for ch in text) else ""


def recording_of(trial: str) -> str:
    """The split key of a trial: subjects 18/19, 20/21 and 22/23 were captured together, so the two
    performers' files of one take share a split."""
    subject, take = trial.split("_", 1)
    pairs = {"18": "18", "19": "18", "20": "20", "21": "20", "22": "22", "23": "22"}
    return f"pair{pairs[subject]}_{take}" if subject in pairs else trial


# --------------------------------------------------------------------------- the source

def read_source(src: Path) -> tuple[dict, dict[str, list[dict]]]:
    """(frame_rates.json, {trial: [description lines]}) of the CMU folder; clear errors when a part is missing."""
    src = Path(src)
    need = [src / "frame_rates.json", src / "texts.jsonl", src / "joints"]
    missing = [p.name for p in need if not p.exists()]
    if missing:
        raise CMUSourceError(f"{src} lacks {', '.join(missing)}: give the CMU folder that holds joints/, "
                             "frame_rates.json and texts.jsonl (../shared/data/cmu-mocap)")
    rates = json.loads((src / "frame_rates.json").read_text())
    texts: dict[str, list[dict]] = {}
    for n, line in enumerate((src / "texts.jsonl").read_text(encoding="utf-8").splitlines(), 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError as e:
            raise CMUSourceError(f"{src / 'texts.jsonl'} line {n} is not JSON: {e}") from e
        texts.setdefault(rec["trial"], []).append(rec)
    return rates, texts


def source_signature(src: Path) -> dict:
    """[size, mtime] of the description and rate files and of the joints folder (summed sizes, newest mtime)."""
    src = Path(src)
    out = {}
    for name in ("frame_rates.json", "texts.jsonl"):
        st = (src / name).stat()
        out[name] = [st.st_size, int(st.st_mtime)]
    files = sorted((src / "joints").glob("*.npy"))
    out["joints"] = [sum(p.stat().st_size for p in files), max((int(p.stat().st_mtime) for p in files), default=0)]
    return out


# --------------------------------------------------------------------------- items of a trial

@dataclass
class CMUSettings:
    src: str
    out: str
    limit: int | None = None  # N trials spread over the sorted list (quick builds and tests)
    trials: tuple[str, ...] | None = None  # only these trials
    workers: int = 2
    seed: int = 0
    min_frames: int = 20  # 1 s at 20 fps
    max_frames: int = 196
    mirror: bool = True
    kit_max_seconds: float = 15.0
    two_performers_texts: bool = False  # HumanML3D lines of a two-performer take may describe the other one
    ratios: tuple[float, float, float] = field(default=DEFAULT_RATIOS)

    def validate(self) -> None:
        if self.min_frames < 2 or self.max_frames <= self.min_frames:
            raise ValueError("need 2 <= --min-frames < --max-frames")
        if self.workers < 1:
            raise ValueError("--workers must be >= 1")
        if self.limit is not None and self.limit < 1:
            raise ValueError(f"--limit must be at least 1, got {self.limit}")

    def cache_key(self) -> dict:
        d = asdict(self)
        d.pop("out"), d.pop("workers")
        d["src"] = str(Path(self.src).resolve())
        d["ratios"] = list(self.ratios)
        d["trials"] = sorted(self.trials) if self.trials is not None else None
        d["source"] = source_signature(Path(self.src))
        d["version"] = BUILD_VERSION
        d["kind"] = "cmu"
        return d


def trial_pieces(trial: str, n_frames: int, lines: list[dict], settings: dict) -> list[dict]:
    """The items of one trial (n_frames at 20 fps): [{tag, start, end, captions, sources}], frames of the
    resampled joints (end exclusive, at most max_frames + 1 long, since features drop a frame)."""
    cap = settings["max_frames"] + 1
    pieces, segments = [], {}
    whole: list[tuple[str, str]] = []
    duration = (n_frames - 1) / FPS
    for ln in lines:
        text = clean_text(ln["text"])
        if not text:
            continue
        if ln["source"] == "humanml3d":
            if ln.get("two_performers_folder") and not settings["two_performers_texts"]:
                continue
            key = (float(ln["start_s"]), float(ln["end_s"] if ln["end_s"] is not None else duration))
            segments.setdefault(key, []).append(text)
        elif ln["source"] == "kitml":
            if duration <= settings["kit_max_seconds"]:
                whole.append((text, "kitml"))
        else:
            whole.append((text, ln["source"]))
    for k, ((s, e), texts) in enumerate(sorted(segments.items())):
        a = max(0, int(round(s * FPS)))
        b = min(n_frames, int(round(e * FPS)) + 1, a + cap)
        if b - a >= settings["min_frames"] + 1:
            pieces.append({"tag": f"h{k}", "start": a, "end": b, "captions": list(dict.fromkeys(texts)),
                           "sources": ["humanml3d"]})
    if whole:
        k = -(-n_frames // cap)
        edges = np.linspace(0, n_frames, k + 1).round().astype(int)
        caps = list(dict.fromkeys(t for t, _ in whole))
        srcs = sorted({s for _, s in whole})
        for w, (a, b) in enumerate(zip(edges[:-1], edges[1:])):
            if b - a >= settings["min_frames"] + 1:
                pieces.append({"tag": f"w{w}", "start": int(a), "end": int(b), "captions": caps, "sources": srcs})
    return pieces


def item_name(trial: str, tag: str, mirrored: bool) -> str:
    return ("M" if mirrored else "") + f"cmu_{trial}_{tag}"


def convert_trial(job: tuple) -> dict:
    """Worker entry: (trial, fps, lines, settings) -> {"items": [...], "error": str | None}."""
    trial, fps, lines, settings = job
    out = Path(settings["out"])
    try:
        j20 = np.load(Path(settings["src"]) / "joints" / f"{trial}.npy", allow_pickle=False)
        joints = resample(smpl22_from_cmu20(j20), fps).astype(np.float32)
        items = []
        for p in trial_pieces(trial, len(joints), lines, settings):
            seg = joints[p["start"]:p["end"]]
            variants = [(False, seg, p["captions"])]
            if settings["mirror"]:
                variants.append((True, mirror_joints(seg), [swap_sides(c) for c in p["captions"]]))
            for mirrored, j, caps in variants:
                name = item_name(trial, p["tag"], mirrored)
                frames = write_sequence(out, name, j, floor_quantile=FLOOR_QUANTILE)
                items.append({"name": name, "recording": recording_of(trial), "trial": trial, "frames": frames,
                              "captions": caps, "sources": p["sources"],
                              "span_s": [round(p["start"] / FPS, 3), round(p["end"] / FPS, 3)]})
        return {"trial": trial, "items": items, "error": None}
    except (ValueError, OSError) as e:
        return {"trial": trial, "items": [], "error": f"{trial}: {e}"}


# --------------------------------------------------------------------------- the build

def select_trials(all_trials: list[str], limit: int | None, names) -> list[str]:
    if names is not None:
        unknown = sorted(set(names) - set(all_trials))
        if unknown:
            raise ValueError(f"--trials names not in frame_rates.json: {', '.join(unknown[:5])} (e.g. {all_trials[0]})")
        return [t for t in all_trials if t in set(names)]
    return spread(all_trials, limit)


def build_cmu(settings: CMUSettings, log=logging.getLogger(__name__).info) -> dict:
    """Build (or find up to date) the CMU dataset folder; returns the summary stored in meta.json."""
    settings.validate()
    rates, texts = read_source(Path(settings.src))
    out = Path(settings.out)
    if is_up_to_date(out, settings):
        log(f"{out} is up to date (same settings and source); nothing to do")
        return json.loads((out / "meta.json").read_text())["summary"]
    t0 = time.time()
    trials = select_trials(sorted(rates), settings.limit, settings.trials)
    fresh_output(out)
    job_settings = {"src": str(Path(settings.src).resolve()), "out": str(out), "mirror": settings.mirror,
                    "max_frames": settings.max_frames, "min_frames": settings.min_frames,
                    "kit_max_seconds": settings.kit_max_seconds,
                    "two_performers_texts": settings.two_performers_texts}
    jobs = [(t, float(rates[t]["fps"]), texts.get(t, []), job_settings) for t in trials]
    log(f"converting {len(jobs)} CMU trials from {settings.src} with {settings.workers} workers")
    results = []
    if settings.workers <= 1:
        results = [convert_trial(j) for j in jobs]
    else:
        with mp.get_context("spawn").Pool(settings.workers) as pool:
            results = list(pool.imap_unordered(convert_trial, jobs, chunksize=8))
    items = sorted((it for r in results for it in r["items"]), key=lambda it: it["name"])
    errors = sorted(r["error"] for r in results if r["error"])
    no_items = sorted(r["trial"] for r in results if not r["items"] and not r["error"])

    split_of = split_recordings([it["recording"] for it in items], settings.seed, settings.ratios)
    tokens = tokenize_many([c for it in items for c in it["captions"]])
    for it in items:
        (out / "texts" / f"{it['name']}.txt").write_text("".join(f"{c}#{tokens[c]}#0.0#0.0\n" for c in it["captions"]))
        record = {"actions": [], "trial": it["trial"], "span_s": it["span_s"], "sources": it["sources"]}
        (out / "actions" / f"{it['name']}.json").write_text(json.dumps(record))
    for s in SPLITS:
        (out / f"{s}.txt").write_text("".join(f"{it['name']}\n" for it in items if split_of[it["recording"]] == s))
    split_trials = {s: sorted({it["trial"] for it in items if split_of[it["recording"]] == s}) for s in SPLITS}
    (out / "split_trials.json").write_text(json.dumps(split_trials, indent=0))

    moments = RunningMoments(263)
    for it in items:
        if split_of[it["recording"]] == "train":
            moments.add(np.load(out / "new_joint_vecs" / f"{it['name']}.npy", allow_pickle=False))
    mean, std = moments.mean_std(grouped=True)
    np.save(out / "Mean.npy", mean)
    np.save(out / "Std.npy", std)

    summary = {
        "source_trials": len(trials),
        "converted_trials": len({it["trial"] for it in items}),
        "failed_trials": errors,
        "trials_without_items": no_items,
        "items": {s: sum(split_of[it["recording"]] == s for it in items) for s in SPLITS},
        "trials": {s: len(v) for s, v in split_trials.items()},
        "captions": len({c for it in items for c in it["captions"]}),
        "frames": int(sum(it["frames"] for it in items)),
        "train_frames_for_mean_std": moments.n,
        "seconds": {"total": round(time.time() - t0, 1)},
    }
    write_card(out, Path(settings.src), summary)
    meta = {"format": "humanml3d", "fps": FPS, "min_frames": settings.min_frames, "max_frames": settings.max_frames,
            "settings": settings.cache_key(), "summary": summary, "complete": True}
    (out / "meta.json").write_text(json.dumps(meta, indent=1))
    log(f"built {out} in {summary['seconds']['total']} s")
    return summary


CREDIT = ("The data used in this project was obtained from mocap.cs.cmu.edu. "
          "The database was created with funding from NSF EIA-0196217.")


def licence_text() -> str:
    return f"""Motion: CMU Graphics Lab Motion Capture Database. {CREDIT}
CMU's terms: free to use, including in products; the data itself may not be resold.
Positions: extracted from the CMU conversion shipped with the Action2Motion code (Guo et al., ACM MM 2020).
Descriptions: HumanML3D (Guo et al., CVPR 2022), KIT Motion-Language Dataset (Plappert, Mandery, Asfour
2016), CMU index (B. Hahne). The HumanML3D copy came with a non-commercial licence: this folder, and
models trained on its descriptions, are for non-commercial use only.
"""


def write_card(out: Path, src: Path, summary: dict) -> None:
    (out / "LICENSE").write_text(licence_text(), encoding="utf-8")
    items = summary["items"]
    (out / "README.md").write_text(f"""# CMU motions with human descriptions, in the HumanML3D format

Built by `python -m core.data build-cmu` (GuidedMotion) from `{src}`. **Non-commercial** (see `LICENSE`).

- {summary['converted_trials']} of {summary['source_trials']} trials; items train/val/test
  {items['train']}/{items['val']}/{items['test']} (mirrored copies included, `M` prefix), trials
  {summary['trials']['train']}/{summary['trials']['val']}/{summary['trials']['test']} (`split_trials.json`).
- 22 SMPL joints from the 20 (core/data/cmu.py: spine on the pelvis-thorax-neck line, collars between
  neck, spine3 and shoulder), each trial resampled from its own frame rate to 20 fps.
- `texts/`: the descriptions as people wrote them (HumanML3D's per segment, KIT-ML's and the CMU
  index's per window of the trial); `actions/<name>.json` says which trial, span and sources.
- Mean/Std over the train split, std averaged within each HumanML3D feature group.
""", encoding="utf-8")
