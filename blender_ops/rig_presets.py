"""The Blender view of the one rig table (core.motion.rigs): {joint: bone} for an armature.

A joint maps to the bone whose *head* sits at that joint. Joints a rig lacks (e.g. a third spine
bone) are simply absent: the solver aims past them. Presets, labels and the name-and-hierarchy
matcher all live in core.motion.rigs, which BVH reading uses too.
"""
from __future__ import annotations

import json
import re
from pathlib import Path

from core.motion import rigs as _rigs

from .skeleton import JOINT_NAMES

PRESETS = _rigs.PRESETS  # rig key -> {joint: [normalised candidate names]}
LABELS = _rigs.LABELS
RIG_TABLE = _rigs.RIG_TABLE
name_key = _rigs.name_key


def strip_namespace(bone: str) -> str:
    """'mixamorig:Hips', 'mixamorig1:Hips', 'Armature|Hips' -> 'Hips'."""
    return re.split(r"[:|]", bone)[-1]


def resolve_mapping(bones: list[str], mapping="auto", parents: list[int] | None = None) -> tuple[dict[str, str], str]:
    """{joint name: bone name} for an armature's bone names (and parent indices, for the
    hierarchy matcher), and which rig of the table gave it.

    mapping: "auto" (best preset, else name-and-hierarchy matching), a key of PRESETS, "names",
    or an explicit {joint name: bone name} dict (bones missing from the armature are dropped).
    """
    if isinstance(mapping, dict):
        unknown = sorted(set(mapping) - set(JOINT_NAMES))
        if unknown:
            raise ValueError(f"unknown joint name(s) in the mapping: {unknown}; joints are {JOINT_NAMES}")
        have = set(bones)
        return {j: b for j, b in mapping.items() if b in have}, "custom"
    if mapping not in ("auto", "names") and mapping not in PRESETS:
        raise ValueError(f"unknown mapping preset {mapping!r}; use 'auto', 'names' or one of {sorted(PRESETS)}")
    rig, found = _rigs.resolve(list(bones), mapping, parents)
    return {j: bones[i] for j, i in found.items() if i is not None}, rig


def load_mapping_file(path) -> dict[str, str]:
    """A {smpl joint: bone name} JSON file (the batch's --mapping), checked; ValueError says what is wrong."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ValueError(f"cannot read the mapping file {path}: {exc.strerror or exc}") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"the mapping file {path} is not JSON ({exc.msg}, line {exc.lineno})") from None
    if not isinstance(data, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in data.items()):
        raise ValueError(f"the mapping file {path} must hold one object {{\"pelvis\": \"Hips\", ...}} of "
                         "SMPL joint names to bone names")
    unknown = sorted(set(data) - set(JOINT_NAMES))
    if unknown:
        raise ValueError(f"the mapping file {path} names unknown joint(s) {unknown}; joints are {JOINT_NAMES}")
    return data


def mapping_summary(bones, joint_to_bone: dict[str, str], preset: str, held=()) -> str:
    """The mapping in one line, as the add-on's panel and the batch print it:
    'Rigify metarig: 22 of 22 joints, 136 bones left alone' (`held`: bones no joint maps to that
    a take keys with their reference pose; they are not left alone)."""
    label = LABELS.get(preset) or {"custom": "Your mapping", "names": "Matched by name",
                                   "auto": "Matched by name and hierarchy"}.get(preset, preset or "Matched by name")
    mapped = set(joint_to_bone.values())
    held = [b for b in held if b not in mapped]
    alone = len([b for b in bones if b not in mapped]) - len(held)
    line = f"{label}: {len(joint_to_bone)} of {len(JOINT_NAMES)} joints, {alone} bone{'s' * (alone != 1)} left alone"
    if held:
        line += f", {len(held)} held in their pose"
    return line
