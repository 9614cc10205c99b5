"""Timeline markers where each action of a take falls, on the take's own scene frames.

The model's action ranges are 20 fps frames of the take, end exclusive; apply_motion keys model
frame k at scene frame `frame_start + k * scene_fps / fps` (it resamples to the scene's rate), so
the markers use the same mapping. Only markers whose name starts with MARKER_PREFIX are ours: a
replace removes those and never a user's marker.
"""
from __future__ import annotations

import math

from .skeleton import FPS

MARKER_PREFIX = "GM: "
END_SUFFIX = " end"


def scene_fps(scene) -> float:
    return scene.render.fps / scene.render.fps_base


def to_scene_frame(model_frame: float, frame_start: int, fps: float, dst_fps: float) -> int:
    """The scene frame apply_motion keys model frame `model_frame` on (nearest whole frame, halves up)."""
    return int(frame_start + math.floor(float(model_frame) * dst_fps / fps + 0.5))


def marker_plan(ranges, labels, *, frame_start: int, fps: float = FPS, dst_fps: float = FPS,
                n_frames: int | None = None) -> list[tuple[str, int]]:
    """(name, scene frame) of the markers for `ranges` [(start, end)] (model frames, end exclusive).

    A marker at each action's first frame, named by its verb ("GM: walk"; a repeated verb gets
    " 2", " 3"), and an end marker ("GM: walk end", on the frame after its last) only where the
    end is not another action's start or the end of the take."""
    ranges = [(int(s), int(e)) for s, e in ranges]
    labels = list(labels)
    if len(labels) != len(ranges):
        raise ValueError(f"{len(ranges)} action range(s) but {len(labels)} label(s): give one label per range")
    for i, (s, e) in enumerate(ranges):
        if not 0 <= s < e or (n_frames is not None and e > n_frames):
            raise ValueError(f"action {i} ('{labels[i]}') has frame range [{s}, {e}): need 0 <= start < end"
                             + (f" <= {n_frames} (the take's length)" if n_frames is not None else ""))
    seen: dict[str, int] = {}
    names = []
    for label in labels:
        label = " ".join(str(label or "action").split())
        seen[label] = seen.get(label, 0) + 1
        names.append(label if seen[label] == 1 else f"{label} {seen[label]}")
    starts = {s for s, _ in ranges}
    take_end = n_frames if n_frames is not None else max((e for _, e in ranges), default=0)
    plan = []
    for name, (s, e) in zip(names, ranges):
        plan.append((MARKER_PREFIX + name, to_scene_frame(s, frame_start, fps, dst_fps)))
        if e not in starts and e < take_end:
            plan.append((MARKER_PREFIX + name + END_SUFFIX, to_scene_frame(e, frame_start, fps, dst_fps)))
    return sorted(plan, key=lambda nf: (nf[1], nf[0]))


def our_markers(scene) -> list:
    return [m for m in scene.timeline_markers if m.name.startswith(MARKER_PREFIX)]


def clear_action_markers(scene) -> int:
    """Remove the markers this module made (name prefix); the user's stay. Returns how many went."""
    mine = our_markers(scene)
    for marker in mine:
        scene.timeline_markers.remove(marker)
    return len(mine)


def place_markers(scene, plan) -> list:
    """Replace our markers with `plan` [(name, frame)] (from marker_plan); the user's stay."""
    plan = [(str(name), int(frame)) for name, frame in plan]
    bad = [name for name, _ in plan if not name.startswith(MARKER_PREFIX)]
    if bad:
        raise ValueError(f"marker names must start with {MARKER_PREFIX!r} (ours are told apart by it): {bad}")
    clear_action_markers(scene)
    return [scene.timeline_markers.new(name, frame=frame) for name, frame in plan]


def mark_actions(scene, ranges, labels, *, frame_start: int | None = None, fps: float = FPS,
                 n_frames: int | None = None) -> list:
    """Replace our markers with those of a take keyed from `frame_start` (default
    scene.frame_start) at the scene's frame rate; the user's markers are left alone. Everything
    is checked before the first marker changes, so a bad range leaves the timeline as it was."""
    start = scene.frame_start if frame_start is None else int(frame_start)
    plan = marker_plan(ranges, labels, frame_start=start, fps=fps, dst_fps=scene_fps(scene), n_frames=n_frames)
    return place_markers(scene, plan)
