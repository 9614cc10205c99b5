"""`build-bandai`: the Bandai-Namco mocap -> a HumanML3D-layout training set with compositions.

Steps: stream the BVH clips from the archive (one pass) into 2 worker processes that convert,
window, mirror, caption and write each clip; split by recording; compose multi-action sequences
inside each split; write texts (with HumanML3D tokens), actions, splits, Mean/Std, licence,
README and meta.json. A finished build with the same settings and source is left as it is.
"""
from __future__ import annotations

import json
import logging
import multiprocessing as mp
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from . import bandai
from .card import write_card
from .compose_set import build_compositions
from .convert import Item, convert_clip, write_sequence
from .normalization import RunningMoments
from .splits import DEFAULT_RATIOS, SPLITS, split_recordings
from .tokens import tokenize_many

BUILD_VERSION = 5  # 4: human-worded captions (core.data.paraphrases); 5: more wave wordings; bump when the output of the same settings changes
OUTPUT_DIRS = ("new_joints", "new_joint_vecs", "texts", "actions")


@dataclass
class BuildSettings:
    src: str
    out: str
    limit: int | None = None  # first N clips, evenly spread over the index (for quick builds)
    clips: tuple[str, ...] | None = None  # only these clip names (file stems), e.g. a test fixture
    compositions: int = 3000
    # the train split's own count (None: its share of `compositions`, like val and test); more
    # training compositions leave val/test, and so every evaluation set, as they are
    train_compositions: int | None = None
    workers: int = 2
    seed: int = 0
    min_frames: int = 10  # HumanML3D drops < 40; that would lose most raise-hand clips
    max_frames: int = 196  # longer clips are cut into equal windows of at most this many frames
    mirror: bool = True  # add left/right mirrored copies (HumanML3D's "M" files), captions swapped
    captions_per_clip: int = 8
    comp_min_actions: int = 2
    comp_max_actions: int = 4
    comp_min_frames: int = 120  # each composition aims at a length drawn in [comp_min_frames, max_frames]
    overlap: int = 10  # transition frames between composed clips
    # compositions draw a content label first, then a clip (compose_set): drawn uniformly over clips,
    # bow (1 % of them) was in 16 of 2,537 training compositions (205 by content)
    comp_by_content: bool = True
    ratios: tuple[float, float, float] = field(default=DEFAULT_RATIOS)

    def validate(self) -> None:
        if self.comp_min_actions < 2 or self.comp_max_actions < self.comp_min_actions:
            raise ValueError("compositions need 2 <= --comp-min-actions <= --comp-max-actions")
        if not 20 <= self.comp_min_frames <= self.max_frames:
            raise ValueError("need 20 <= --comp-min-frames <= --max-frames")
        if self.min_frames < 2 or self.max_frames <= self.min_frames:
            raise ValueError("need 2 <= --min-frames < --max-frames")
        if self.compositions < 0 or self.captions_per_clip < 1 or self.workers < 1:
            raise ValueError("--compositions must be >= 0, --captions-per-clip and --workers >= 1")
        if self.train_compositions is not None and self.train_compositions < 0:
            raise ValueError("--train-compositions must be >= 0")

    def cache_key(self) -> dict:
        """Everything that changes the output (not where it goes, nor how many workers make it)."""
        d = asdict(self)
        d.pop("out"), d.pop("workers")
        d["src"] = str(Path(self.src).resolve())
        d["ratios"] = list(self.ratios)
        if not self.comp_by_content:
            d.pop("comp_by_content")  # off (--no-comp-by-content) keeps the key of builds made before it existed
        if self.train_compositions is None:
            d.pop("train_compositions")  # unset keeps the key of builds made before it existed
        if self.clips is None:
            d.pop("clips")  # optional filters enter the key only when set
        else:
            d["clips"] = sorted(self.clips)
        d["source"] = bandai.source_signature(Path(self.src))
        d["version"] = BUILD_VERSION
        return d


def select_clips(clips: list[bandai.ClipInfo], limit: int | None, names=None) -> list[bandai.ClipInfo]:
    """All clips, the named ones, or `limit` of them spread evenly over the index (a small build mixes contents)."""
    if names is not None:
        known = {c.name for c in clips}
        unknown = sorted(set(names) - known)
        if unknown:
            raise ValueError(f"--clips names not in index.csv: {', '.join(unknown[:5])} (use file stems such as {clips[0].name})")
        clips = [c for c in clips if c.name in set(names)]
    return spread(clips, limit)


def spread(items: list, limit: int | None) -> list:
    """All `items`, or `limit` of them spread evenly over the list (a small build mixes contents)."""
    if limit is None or limit >= len(items):
        return items
    if limit < 1:
        raise ValueError(f"--limit must be at least 1, got {limit}")
    idx = np.linspace(0, len(items) - 1, limit).round().astype(int)
    return [items[i] for i in sorted(set(idx.tolist()))]


def fresh_output(out: Path, dirs=OUTPUT_DIRS) -> None:
    """Empty item folders in `out` and no meta.json, so an interrupted build is never taken as finished."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "meta.json").unlink(missing_ok=True)
    for d in dirs:
        shutil.rmtree(out / d, ignore_errors=True)
        (out / d).mkdir()


def data_identity(meta: dict) -> dict:
    """meta.json's fields that say which data a build holds: all but the build's seconds, the
    source folder's path and the source files' mtimes (`bandai.source_signature`'s [size, mtime]
    keeps the size), so the same data built again, or elsewhere, give the same dict. The build
    cache (`is_up_to_date`) keeps comparing the whole `cache_key`, mtimes included."""
    out = dict(meta)
    if isinstance(meta.get("summary"), dict):
        out["summary"] = {k: v for k, v in meta["summary"].items() if k != "seconds"}
    if isinstance(meta.get("settings"), dict):
        settings = {k: v for k, v in meta["settings"].items() if k != "src"}
        if isinstance(settings.get("source"), dict):
            settings["source"] = {k: v[0] if isinstance(v, list) and v else v for k, v in settings["source"].items()}
        out["settings"] = settings
    return out


def is_up_to_date(out: Path, settings: BuildSettings) -> bool:
    meta = out / "meta.json"
    if not meta.is_file():
        return False
    try:
        m = json.loads(meta.read_text())
    except json.JSONDecodeError:
        return False
    return bool(m.get("complete")) and m.get("settings") == settings.cache_key()


def _jobs(src: Path, clips, settings: dict, labels: dict):
    for clip, text in bandai.iter_clips(src, clips, labels):
        fields = asdict(clip)
        fields["recording"] = clip.recording
        yield fields, text, settings


def convert_all(src: Path, clips, settings: BuildSettings, imap, log):
    """Convert every clip through `imap` (a process pool's).

    Returns items, errors, the JSON labels {name: (content, style)}, and {name: note} for turn
    clips whose root path disagrees with their label.
    """
    job_settings = {
        "out": settings.out,
        "mirror": settings.mirror,
        "max_frames": settings.max_frames,
        "min_frames": settings.min_frames,
        "seed": settings.seed,
        "captions_per_clip": settings.captions_per_clip,
    }
    labels: dict = {}
    items: list[Item] = []
    errors: list[str] = []
    notes: dict[str, str] = {}
    done = 0

    def collect(res):
        nonlocal done
        done += 1
        items.extend(res["items"])
        if res["error"]:
            errors.append(res["error"])
        if res.get("note"):
            notes[res["name"]] = res["note"]
        if done % 500 == 0:
            log(f"  converted {done}/{len(clips)} clips")

    for res in imap(convert_clip, _jobs(src, clips, job_settings, labels)):
        collect(res)
    items.sort(key=lambda it: it.name)
    return items, errors, labels, dict(sorted(notes.items()))


def _write_composition(job) -> int:
    out, name, joints = job
    return write_sequence(Path(out), name, joints)


logger = logging.getLogger(__name__)


def build(settings: BuildSettings, log=logger.info) -> dict:
    """Build (or find up to date) the dataset folder; returns the summary stored in meta.json.
    `log`: where progress lines go (the module's logger by default)."""
    settings.validate()
    bandai.source_kind(Path(settings.src))  # a clear error before any worker starts
    if is_up_to_date(Path(settings.out), settings):
        summary = json.loads((Path(settings.out) / "meta.json").read_text())["summary"]
        log(f"{settings.out} is up to date (same settings and source); nothing to do")
        return summary
    if settings.workers <= 1:
        return _build(settings, lambda f, jobs: map(f, jobs), log)
    ctx = mp.get_context("spawn")  # no fork: torch and spaCy may already hold threads
    with ctx.Pool(settings.workers) as pool:
        return _build(settings, lambda f, jobs: pool.imap_unordered(f, jobs, chunksize=4), log)


def _build(settings: BuildSettings, imap, log) -> dict:
    src, out = Path(settings.src), Path(settings.out)
    t0 = time.time()
    all_clips = bandai.read_index(src)
    clips = select_clips(all_clips, settings.limit, settings.clips)
    fresh_output(out)
    log(f"converting {len(clips)} clips from {src} with {settings.workers} workers")
    items, errors, labels, path_notes = convert_all(src, clips, settings, imap, log)
    t_convert = time.time() - t0
    found = {it.recording for it in items}
    mislabelled = [c.name for c in clips if c.name in labels and labels[c.name] != (c.content, c.style)]

    split_of = split_recordings([it.recording for it in items], settings.seed, settings.ratios)
    by_split: dict[str, list[Item]] = {s: [] for s in SPLITS}
    for it in items:
        by_split[split_of[it.recording]].append(it)

    comps: dict[str, list[Item]] = {s: [] for s in SPLITS}
    if settings.compositions > 0:
        n_items = sum(len(v) for v in by_split.values())
        for s in SPLITS:
            n = round(settings.compositions * len(by_split[s]) / max(n_items, 1))
            if s == "train" and settings.train_compositions is not None:
                n = settings.train_compositions  # names are drawn per item: the first ones stay the same
            made = build_compositions(by_split[s], n, settings, split_name=s)
            # features in the pool; the result order does not matter, the names are fixed
            list(imap(_write_composition, [(str(out), it.name, j) for it, j in made]))
            comps[s] = [it for it, _ in made]
    log(f"composed {sum(len(v) for v in comps.values())} sequences")
    for it in items:
        it.joints = None  # free the raw joints before the text pass

    everything = [it for s in SPLITS for it in by_split[s] + comps[s]]
    tokens = tokenize_many([c for it in everything for c in it.captions])
    for it in everything:
        lines = [f"{c}#{tokens[c]}#0.0#0.0" for c in it.captions]
        (out / "texts" / f"{it.name}.txt").write_text("\n".join(lines) + "\n")
        record = {"actions": it.actions}
        if it.kind == "composition":
            record["sources"] = it.recording.split("+")  # the clips it was made of, in order
        (out / "actions" / f"{it.name}.json").write_text(json.dumps(record))
    for s in SPLITS:
        names = sorted(it.name for it in by_split[s] + comps[s])
        (out / f"{s}.txt").write_text("".join(f"{n}\n" for n in names))

    moments = RunningMoments(263)
    for it in by_split["train"] + comps["train"]:
        moments.add(np.load(out / "new_joint_vecs" / f"{it.name}.npy", allow_pickle=False))
    mean, std = moments.mean_std(grouped=True)
    np.save(out / "Mean.npy", mean)
    np.save(out / "Std.npy", std)

    summary = {
        "source_clips": len(clips),
        "converted_clips": len({it.recording for it in items}),
        "failed_clips": errors,
        "missing_clips": len(clips) - len(found) - len(errors),
        "label_mismatches": mislabelled,  # JSON label vs index.csv
        "turns_against_label": path_notes,  # captioned from the root path instead
        "items": {s: len(by_split[s]) for s in SPLITS},
        "compositions": {s: len(comps[s]) for s in SPLITS},
        "train_frames_for_mean_std": moments.n,
        "seconds": {"convert": round(t_convert, 1), "total": round(time.time() - t0, 1)},
    }
    write_card(out, src, settings, summary)
    meta = {
        "format": "humanml3d",
        "fps": 20,
        "min_frames": settings.min_frames,
        "max_frames": settings.max_frames,
        "settings": settings.cache_key(),
        "summary": summary,
        "complete": True,
    }
    (out / "meta.json").write_text(json.dumps(meta, indent=1))
    log(f"built {out} in {summary['seconds']['total']} s")
    return summary
