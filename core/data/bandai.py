"""The Bandai-Namco Research Motion Datasets 1 and 2: index, labels, and one-pass streaming.

The source is either the `.tar.xz` archive (streamed: an xz tar has no random access, so every
needed member is read in a single ordered pass) or an unpacked folder with the same layout.
Data licence: CC BY-NC 4.0, Kobayashi et al. 2023 (arXiv 2306.08861).
"""
from __future__ import annotations

import csv
import json
import tarfile
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

ARCHIVE_NAME = "bandai-namco.tar.xz"
INDEX_NAME = "index.csv"
SOURCE_FPS = 30.0


class SourceError(ValueError):
    """The Bandai-Namco source folder or archive is missing or not in the expected layout."""


@dataclass(frozen=True)
class ClipInfo:
    """One BVH clip as listed in `index.csv`."""

    name: str  # file stem, e.g. "dataset-2_walk_active_001"
    member: str  # path inside the archive / folder
    dataset: str  # "dataset-1" | "dataset-2"
    content: str  # e.g. "walk-turn-left"
    style: str  # e.g. "exhausted"
    take: str  # e.g. "001"
    frames_30fps: int

    @property
    def recording(self) -> str:
        """Key of the physical take: every variant derived from it (windows, mirror) shares it."""
        return f"{self.dataset}_{self.content}_{self.style}_{self.take}"


def read_index(src: Path) -> list[ClipInfo]:
    """Read `index.csv` beside the archive (or inside an unpacked folder)."""
    src = Path(src)
    path = src / INDEX_NAME
    if not path.is_file():
        raise SourceError(
            f"{path} not found: --src must be the bandai-namco folder holding {INDEX_NAME} "
            f"and {ARCHIVE_NAME} (or the unpacked dataset folders)"
        )
    clips = []
    with open(path, newline="", encoding="utf-8") as f:
        for row in csv.DictReader(f):
            member = row["file"]
            clips.append(
                ClipInfo(
                    name=Path(member).stem,
                    member=member,
                    dataset=row["dataset"],
                    content=row["content"],
                    style=row["style"],
                    take=row["take"],
                    frames_30fps=int(row["frames_30fps"]),
                )
            )
    if not clips:
        raise SourceError(f"{path} lists no clips")
    return clips


def source_kind(src: Path) -> str:
    """'tar' when the archive is there, 'folder' when the dataset folders are unpacked."""
    src = Path(src)
    if (src / ARCHIVE_NAME).is_file():
        return "tar"
    if any(src.glob("Bandai-Namco-Research-Motiondataset-*/data")):
        return "folder"
    raise SourceError(
        f"{src} holds neither {ARCHIVE_NAME} nor unpacked Bandai-Namco-Research-Motiondataset-*/data folders"
    )


def source_signature(src: Path) -> dict:
    """Size and mtime of the source files, so a build cache notices a changed source."""
    src = Path(src)
    files = [src / INDEX_NAME]
    files += [src / ARCHIVE_NAME] if source_kind(src) == "tar" else []
    return {p.name: [p.stat().st_size, int(p.stat().st_mtime)] for p in files if p.is_file()}


def decode_label(label: dict, content_labels: list[str], style_labels: list[str]) -> tuple[str, str]:
    """Map the per-clip JSON ({"content": i, "style": j}) onto the cfg label names (prefix stripped)."""
    content = content_labels[int(label["content"])].split("_", 1)[1]
    style = style_labels[int(label["style"])].split("_", 1)[1]
    return content, style


def _dataset_dir(member: str) -> str:
    return member.split("/", 1)[0]


def iter_clips(
    src: Path, clips: list[ClipInfo], labels_out: dict | None = None
) -> Iterator[tuple[ClipInfo, str]]:
    """Yield (clip, bvh_text) for the wanted clips, in archive order (one pass through the xz stream).

    Texts are yielded as they stream by, so memory stays at one clip. The per-clip JSON labels are
    decoded into `labels_out[clip.name] = (content, style)` once the pass is over (a label file
    may come before or after its BVH in the archive).
    """
    src = Path(src)
    wanted = {c.member: c for c in clips}
    label_of = {c.member[: -len(".bvh")] + ".json": c for c in clips}
    raw_labels: dict[str, dict] = {}
    cfg: dict[str, list[str]] = {}
    found = 0

    def side_file(name: str, data: bytes) -> None:
        if name in label_of:
            raw_labels[name] = json.loads(data)
        elif name.endswith(("cfg/content_label.txt", "cfg/style_label.txt")):
            cfg[name] = [ln.strip() for ln in data.decode("utf-8").splitlines() if ln.strip()]

    if source_kind(src) == "tar":
        with tarfile.open(src / ARCHIVE_NAME, "r:xz") as tf:
            for m in tf:
                if not m.isfile():
                    continue
                if m.name in wanted:
                    found += 1
                    yield wanted[m.name], tf.extractfile(m).read().decode("utf-8", errors="replace")
                elif m.name in label_of or "/cfg/" in m.name:
                    side_file(m.name, tf.extractfile(m).read())
                if found == len(wanted) and len(raw_labels) == len(label_of):
                    break  # all there: spare the rest of the xz stream (small builds)
    else:
        for p in sorted(src.glob("Bandai-Namco-Research-Motiondataset-*/cfg/*_label.txt")):
            side_file(p.relative_to(src).as_posix(), p.read_bytes())
        for member, clip in wanted.items():
            label = src / (member[: -len(".bvh")] + ".json")
            if label.is_file():
                side_file(label.relative_to(src).as_posix(), label.read_bytes())
            if (src / member).is_file():
                found += 1
                yield clip, (src / member).read_text(encoding="utf-8", errors="replace")

    if found == 0:
        raise SourceError(f"none of the {len(wanted)} requested clips from {INDEX_NAME} were found in {src}")
    if labels_out is not None:
        for name, raw in raw_labels.items():
            d = _dataset_dir(name)
            cl, sl = cfg.get(f"{d}/cfg/content_label.txt"), cfg.get(f"{d}/cfg/style_label.txt")
            if cl and sl:
                labels_out[label_of[name].name] = decode_label(raw, cl, sl)
