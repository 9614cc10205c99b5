"""Mapping a BVH rig's joints onto the 22 SMPL joints: named presets, name matching, synthesis.

Names are compared after normalisation (lower case, namespace such as ``mixamorig:`` dropped,
``_ - . space`` removed), and a source name also matches when it ends with the candidate
(``CC_Base_L_Thigh`` or ``Armature_LeftUpLeg`` still match). Joints a rig lacks are synthesised:
missing spine/neck joints are spaced along the pelvis-to-head chain (Bandai-Namco has no spine3:
it lands midway between Chest and Neck), missing collars halfway between spine3 and the shoulder.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from .skeleton import JOINT_NAMES

# SMPL joint -> candidate names (already normalised), tried in order.
_BANDAI = {
    "pelvis": ["hips"], "left_hip": ["upperlegl"], "right_hip": ["upperlegr"], "spine1": ["spine"],
    "left_knee": ["lowerlegl"], "right_knee": ["lowerlegr"], "spine2": ["chest"],
    "left_ankle": ["footl"], "right_ankle": ["footr"], "spine3": [], "left_foot": ["toesl"],
    "right_foot": ["toesr"], "neck": ["neck"], "left_collar": ["shoulderl"],
    "right_collar": ["shoulderr"], "head": ["head"], "left_shoulder": ["upperarml"],
    "right_shoulder": ["upperarmr"], "left_elbow": ["lowerarml"], "right_elbow": ["lowerarmr"],
    "left_wrist": ["handl"], "right_wrist": ["handr"],
}
_MIXAMO = {
    "pelvis": ["hips"], "left_hip": ["leftupleg"], "right_hip": ["rightupleg"], "spine1": ["spine"],
    "left_knee": ["leftleg"], "right_knee": ["rightleg"], "spine2": ["spine1"],
    "left_ankle": ["leftfoot"], "right_ankle": ["rightfoot"], "spine3": ["spine2"],
    "left_foot": ["lefttoebase"], "right_foot": ["righttoebase"], "neck": ["neck"],
    "left_collar": ["leftshoulder"], "right_collar": ["rightshoulder"], "head": ["head"],
    "left_shoulder": ["leftarm"], "right_shoulder": ["rightarm"], "left_elbow": ["leftforearm"],
    "right_elbow": ["rightforearm"], "left_wrist": ["lefthand"], "right_wrist": ["righthand"],
}
# CMU mocap as converted to BVH (Hips, LHipJoint, LeftUpLeg, LowerBack, Spine, Spine1, Neck, Neck1, Head).
_CMU = {
    "pelvis": ["hips"], "left_hip": ["leftupleg"], "right_hip": ["rightupleg"], "spine1": ["spine"],
    "left_knee": ["leftleg"], "right_knee": ["rightleg"], "spine2": [],
    "left_ankle": ["leftfoot"], "right_ankle": ["rightfoot"], "spine3": ["spine1"],
    "left_foot": ["lefttoebase"], "right_foot": ["righttoebase"], "neck": ["neck1", "neck"],
    "left_collar": ["leftshoulder"], "right_collar": ["rightshoulder"], "head": ["head"],
    "left_shoulder": ["leftarm"], "right_shoulder": ["rightarm"], "left_elbow": ["leftforearm"],
    "right_elbow": ["rightforearm"], "left_wrist": ["lefthand"], "right_wrist": ["righthand"],
}
# Reallusion Character Creator / iClone (CC_Base_*).
_CC = {
    "pelvis": ["ccbasepelvis", "ccbasehip"], "left_hip": ["ccbaselthigh"],
    "right_hip": ["ccbaserthigh"], "spine1": ["ccbasewaist"], "left_knee": ["ccbaselcalf"],
    "right_knee": ["ccbasercalf"], "spine2": ["ccbasespine01"], "left_ankle": ["ccbaselfoot"],
    "right_ankle": ["ccbaserfoot"], "spine3": ["ccbasespine02"], "left_foot": ["ccbaseltoebase"],
    "right_foot": ["ccbasertoebase"], "neck": ["ccbasenecktwist01"], "left_collar": ["ccbaselclavicle"],
    "right_collar": ["ccbaserclavicle"], "head": ["ccbasehead"], "left_shoulder": ["ccbaselupperarm"],
    "right_shoulder": ["ccbaserupperarm"], "left_elbow": ["ccbaselforearm"],
    "right_elbow": ["ccbaserforearm"], "left_wrist": ["ccbaselhand"], "right_wrist": ["ccbaserhand"],
}
# Our own export (save_bvh) and the usual SMPL spellings (L_Hip, Pelvis, ...).
_SMPL = {name: [name.replace("_", "")] for name in JOINT_NAMES}
for _n in JOINT_NAMES:
    if _n.startswith(("left_", "right_")):
        side, part = _n.split("_", 1)
        _SMPL[_n].append(side[0] + part)
del _n

PRESETS: dict[str, dict[str, list[str]]] = {
    "smpl": _SMPL, "bandai": _BANDAI, "mixamo": _MIXAMO, "cc": _CC, "cmu": _CMU,
}
# names only one rig uses: they settle ties between presets that map equally many joints
SIGNATURES = {"cmu": {"lhipjoint", "rhipjoint", "lowerback", "neck1", "lthumb"}, "bandai": {"jointroot"}}
# metres per file unit where a rig's convention is known (CMU: 1/0.45 inch)
PRESET_UNITS = {"cmu": 0.0254 / 0.45}

REQUIRED = [
    "pelvis", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle",
    "left_foot", "right_foot", "head", "left_shoulder", "right_shoulder", "left_elbow",
    "right_elbow", "left_wrist", "right_wrist",
]
_SPINE = ["pelvis", "spine1", "spine2", "spine3", "neck", "head"]


def normalize_name(name: str) -> str:
    """Lower case, namespace (``mixamorig:``, ``Armature|``) dropped, separators removed."""
    name = re.split(r"[:|]", name)[-1]
    return re.sub(r"[\s_\-.]", "", name).lower()


@dataclass
class RigMapping:
    """Where each SMPL joint comes from: a source joint index, or None (synthesised)."""

    rig: str
    sources: dict[str, int | None]
    source_names: list[str]

    @property
    def synthesised(self) -> list[str]:
        return [j for j in JOINT_NAMES if self.sources[j] is None]

    def apply(self, positions: np.ndarray) -> np.ndarray:
        """(F, J_src, 3) source joint positions -> (F, 22, 3) SMPL joint positions."""
        out = np.full(positions.shape[:1] + (len(JOINT_NAMES), 3), np.nan)
        idx = {n: i for i, n in enumerate(JOINT_NAMES)}
        for j, src in self.sources.items():
            if src is not None:
                out[:, idx[j]] = positions[:, src]
        have = [n for n in _SPINE if self.sources[n] is not None]
        # space missing spine joints evenly between the nearest mapped ones
        for k, n in enumerate(_SPINE):
            if self.sources[n] is not None:
                continue
            lo = max(i for i in range(k) if _SPINE[i] in have)
            hi = min(i for i in range(k + 1, len(_SPINE)) if _SPINE[i] in have)
            w = (k - lo) / (hi - lo)
            out[:, idx[n]] = (1 - w) * out[:, idx[_SPINE[lo]]] + w * out[:, idx[_SPINE[hi]]]
        for side in ("left", "right"):
            if self.sources[f"{side}_collar"] is None:
                out[:, idx[f"{side}_collar"]] = 0.5 * (
                    out[:, idx["spine3"]] + out[:, idx[f"{side}_shoulder"]]
                )
        return out


def _resolve(table: dict[str, list[str]], norm: list[str]) -> dict[str, int | None]:
    exact = {n: i for i, n in reversed(list(enumerate(norm)))}
    found: dict[str, int | None] = {}
    used: set[int] = set()
    for joint in JOINT_NAMES:
        found[joint] = None
        for cand in table.get(joint, []):
            if cand in exact and exact[cand] not in used:
                found[joint] = exact[cand]
                break
            # prefixed names: the shortest source name ending with the candidate
            ends = [i for i, n in enumerate(norm) if n.endswith(cand) and i not in used]
            if ends:
                found[joint] = min(ends, key=lambda i: len(norm[i]))
                break
        if found[joint] is not None:
            used.add(found[joint])
    return found


def _missing(found: dict[str, int | None]) -> list[str]:
    return [j for j in REQUIRED if found[j] is None] + (
        ["neck or spine3"] if found["neck"] is None and found["spine3"] is None else []
    )


def map_rig(source_names: list[str], rig: str | dict = "auto") -> RigMapping:
    """Map source joint names onto SMPL-22. `rig`: a preset name, "auto", or {smpl_joint: source_name}.

    Raises ValueError naming the joints that could not be found.
    """
    norm = [normalize_name(n) for n in source_names]
    if isinstance(rig, dict):
        unknown = set(rig) - set(JOINT_NAMES)
        if unknown:
            raise ValueError(f"custom rig names unknown SMPL joints {sorted(unknown)}; use {JOINT_NAMES}")
        table = {j: [normalize_name(rig[j])] if j in rig else [] for j in JOINT_NAMES}
        name, found = "custom", _resolve(table, norm)
    elif rig == "auto":
        # the preset that maps every required joint and resolves the most names; ties go to the
        # rig whose signature names are present, then to PRESETS order
        def score(item):
            preset, found = item
            marks = len(SIGNATURES.get(preset, set()) & set(norm))
            return (not _missing(found), sum(v is not None for v in found.values()), marks)

        name, found = max(((n, _resolve(t, norm)) for n, t in PRESETS.items()), key=score)
    elif rig in PRESETS:
        name, found = rig, _resolve(PRESETS[rig], norm)
    else:
        raise ValueError(f"unknown rig {rig!r}; use one of {['auto', *PRESETS]} or a dict of names")
    missing = _missing(found)
    if missing:
        raise ValueError(
            f"rig {name!r} has no usable joint names for {', '.join(missing)} "
            f"(joints in the file: {', '.join(source_names[:12])}{'...' if len(source_names) > 12 else ''}); "
            "pass rig=<preset> or rig={smpl_joint: file_joint}"
        )
    return RigMapping(name, found, list(source_names))
