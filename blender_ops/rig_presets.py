"""Bone-name presets mapping the 22 SMPL joints onto common rigs, and name matching for the rest.

A joint maps to the bone whose *head* sits at that joint. Joints a rig lacks (e.g. a second
spine bone) are simply absent: the solver aims past them.
"""
from __future__ import annotations

import re

from .skeleton import JOINT_NAMES


def _sided(table: dict[str, str], left: str, right: str) -> dict[str, list[str]]:
    """Expand {"left_hip": "{S}UpLeg"}-style templates for both sides."""
    out: dict[str, list[str]] = {}
    for joint, pattern in table.items():
        names = [pattern] if isinstance(pattern, str) else list(pattern)
        if joint.startswith("side_"):
            base = joint[len("side_"):]
            out["left_" + base] = [n.format(S=left) for n in names]
            out["right_" + base] = [n.format(S=right) for n in names]
        else:
            out[joint] = names
    return out


_MIXAMO = _sided(
    {
        "pelvis": "Hips", "spine1": "Spine", "spine2": "Spine1", "spine3": "Spine2", "neck": "Neck",
        "head": "Head", "side_collar": "{S}Shoulder", "side_shoulder": "{S}Arm",
        "side_elbow": "{S}ForeArm", "side_wrist": "{S}Hand", "side_hip": "{S}UpLeg",
        "side_knee": "{S}Leg", "side_ankle": "{S}Foot", "side_foot": "{S}ToeBase",
    },
    "Left", "Right",
)

_RIGIFY = _sided(
    {
        "pelvis": "spine", "spine1": "spine.001", "spine2": "spine.002", "spine3": "spine.003",
        "neck": "spine.004", "head": "spine.006", "side_collar": "shoulder.{S}",
        "side_shoulder": "upper_arm.{S}", "side_elbow": "forearm.{S}", "side_wrist": "hand.{S}",
        "side_hip": "thigh.{S}", "side_knee": "shin.{S}", "side_ankle": "foot.{S}", "side_foot": "toe.{S}",
    },
    "L", "R",
)

# SMPL's own FBX/Unity rigs; the SMPL-X Blender add-on uses JOINT_NAMES verbatim.
_SMPL_FBX = _sided(
    {
        "pelvis": "Pelvis", "spine1": "Spine1", "spine2": "Spine2", "spine3": "Spine3", "neck": "Neck",
        "head": "Head", "side_collar": "{S}_Collar", "side_shoulder": "{S}_Shoulder",
        "side_elbow": "{S}_Elbow", "side_wrist": "{S}_Wrist", "side_hip": "{S}_Hip",
        "side_knee": "{S}_Knee", "side_ankle": "{S}_Ankle", "side_foot": "{S}_Foot",
    },
    "L", "R",
)

# Bandai-Namco Research Motion Dataset 1/2 (Kobayashi et al. 2023): Spine -> Chest, no third spine.
_BANDAI = _sided(
    {
        "pelvis": "Hips", "spine1": "Spine", "spine3": "Chest", "neck": "Neck", "head": "Head",
        "side_collar": "Shoulder_{S}", "side_shoulder": "UpperArm_{S}", "side_elbow": "LowerArm_{S}",
        "side_wrist": "Hand_{S}", "side_hip": "UpperLeg_{S}", "side_knee": "LowerLeg_{S}",
        "side_ankle": "Foot_{S}", "side_foot": "Toes_{S}",
    },
    "L", "R",
)

# CMU mocap BVH (cgspeed conversion): LowerBack's head coincides with Hips, so spine1 = Spine.
_CMU = _sided(
    {
        "pelvis": "Hips", "spine1": "Spine", "spine3": "Spine1", "neck": "Neck", "head": "Head",
        "side_collar": "{S}Shoulder", "side_shoulder": "{S}Arm", "side_elbow": "{S}ForeArm",
        "side_wrist": "{S}Hand", "side_hip": "{S}UpLeg", "side_knee": "{S}Leg", "side_ankle": "{S}Foot",
        "side_foot": "{S}ToeBase",
    },
    "Left", "Right",
)

PRESETS: dict[str, dict[str, list[str]]] = {
    "smpl": {name: [name] for name in JOINT_NAMES},  # ours and the SMPL-X add-on
    "smpl_fbx": {j: [f"{p}{n}" for n in names for p in ("", "m_avg_", "f_avg_")] for j, names in _SMPL_FBX.items()},
    "mixamo": _MIXAMO,
    "rigify_metarig": _RIGIFY,
    "rigify_def": {j: ["DEF-" + n for n in names] for j, names in _RIGIFY.items()},
    "bandai": _BANDAI,
    "cmu": _CMU,
}
# Bones whose presence tells two presets with shared names apart (CMU vs Mixamo).
_SIGNATURE = {"cmu": {"LHipJoint", "RHipJoint", "LowerBack"}, "bandai": {"joint_Root"}}


def strip_namespace(bone: str) -> str:
    """'mixamorig:Hips', 'mixamorig1:Hips', 'Armature|Hips' -> 'Hips'."""
    return re.split(r"[:|]", bone)[-1]


def _match_preset(bones: list[str], table: dict[str, list[str]]) -> dict[str, str]:
    by_plain = {}
    for b in bones:
        by_plain.setdefault(strip_namespace(b), b)
    out = {}
    for joint, candidates in table.items():
        for c in candidates:
            if c in by_plain:
                out[joint] = by_plain[c]
                break
    return out


_SIDE = re.compile(r"^(?:(left|right|l|r)[._\- ]?)(?=[a-z])|(?<=[a-z0-9])[._\- ]?(left|right|l|r)$")


def name_key(bone: str) -> tuple[str, str]:
    """A side-and-stem key for fuzzy matching: 'Hip.L', 'L_Hip', 'LeftHip', 'left hip' -> ('l', 'hip')."""
    s = strip_namespace(bone)
    s = re.sub(r"(?<=[a-z])(?=[A-Z])", "_", s).lower()  # camel case -> words
    side = ""
    m = _SIDE.search(s)
    if m:
        side = (m.group(1) or m.group(2))[0]
        s = s[: m.start()] + s[m.end():]
    return side, re.sub(r"[^a-z0-9]", "", s)


def _match_names(bones: list[str]) -> dict[str, str]:
    keys = {}
    for b in bones:
        keys.setdefault(name_key(b), b)
    out = {}
    for joint in JOINT_NAMES:
        hit = keys.get(name_key(joint))
        if hit is not None:
            out[joint] = hit
    return out


def resolve_mapping(bones: list[str], mapping="auto") -> tuple[dict[str, str], str]:
    """{joint name: bone name} for an armature's bone names, and which preset gave it.

    mapping: "auto" (best preset, else name matching), a preset name from PRESETS, "names", or
    an explicit {joint name: bone name} dict (bones missing from the armature are dropped).
    """
    if isinstance(mapping, dict):
        unknown = sorted(set(mapping) - set(JOINT_NAMES))
        if unknown:
            raise ValueError(f"unknown joint name(s) in the mapping: {unknown}; joints are {JOINT_NAMES}")
        have = set(bones)
        return {j: b for j, b in mapping.items() if b in have}, "custom"
    if mapping == "names":
        return _match_names(bones), "names"
    if mapping != "auto":
        if mapping not in PRESETS:
            raise ValueError(f"unknown mapping preset {mapping!r}; use 'auto', 'names' or one of {sorted(PRESETS)}")
        return _match_preset(bones, PRESETS[mapping]), mapping
    plain = {strip_namespace(b) for b in bones}
    best, best_name, best_score = {}, "names", -1
    for name, table in PRESETS.items():
        found = _match_preset(bones, table)
        score = len(found) + len(_SIGNATURE.get(name, set()) & plain)
        if score > best_score:
            best, best_name, best_score = found, name, score
    by_name = _match_names(bones)
    if len(by_name) > len(best):
        return by_name, "names"
    return best, best_name
