"""The one rig table: which joint or bone of a skeleton is each of the 22 SMPL joints.

Both sides read it: BVH reading (`map_rig`, positions, joints a rig lacks are synthesised) and
Blender retargeting (blender_ops, bones; bpy-free so it lives here). A joint maps to the bone whose
*head* sits at that joint.

Names are compared after normalisation (lower case, namespace such as ``mixamorig:`` dropped,
``_ - . space`` removed); a source name also matches when it ends with the candidate
(``CC_Base_L_Thigh`` in ``Armature_CC_Base_L_Thigh``). A rig no preset knows is matched by
name parts and hierarchy (`match_by_hierarchy`): side markers anywhere in the name, body-part
synonyms, and the bone tree deciding what names alone cannot (is "Shoulder" the collar or the
upper arm; which bones between the pelvis and the neck are spine1..3). For BVH reading, missing
spine/neck joints are spaced along the pelvis-to-head chain (Bandai-Namco has no spine3: it lands
midway between Chest and Neck), missing collars halfway between spine3 and the shoulder.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from .skeleton import JOINT_NAMES

_SIDES = ("collar", "shoulder", "elbow", "wrist", "hip", "knee", "ankle", "foot")


def _sided(spec: dict[str, str | list[str]], left: str, right: str) -> dict[str, list[str]]:
    """{"side_hip": "{S}UpLeg"} -> {"left_hip": ["LeftUpLeg"], "right_hip": ["RightUpLeg"]}."""
    out: dict[str, list[str]] = {}
    for joint, names in spec.items():
        names = [names] if isinstance(names, str) else list(names)
        if joint.startswith("side_"):
            for side, s in (("left", left), ("right", right)):
                out[f"{side}_{joint[5:]}"] = [n.format(S=s) for n in names]
        else:
            out[joint] = names
    return out


@dataclass(frozen=True)
class Rig:
    """One known skeleton: a label for people, candidate names per SMPL joint in the rig's own spelling."""

    label: str
    names: dict[str, list[str]]
    signature: tuple[str, ...] = ()  # names only this rig uses: they settle ties
    units: float | None = None  # metres per file unit, where the rig's convention fixes it


_SPINE_CHAIN = {"pelvis": "Hips", "spine1": "Spine", "spine2": "Spine1", "spine3": "Spine2", "neck": "Neck",
                "head": "Head"}
_LIMBS_UE = {"side_collar": "clavicle_{S}", "side_shoulder": "upperarm_{S}", "side_elbow": "lowerarm_{S}",
             "side_wrist": "hand_{S}", "side_hip": "thigh_{S}", "side_knee": "calf_{S}", "side_ankle": "foot_{S}",
             "side_foot": "ball_{S}"}
_RIGIFY = {"pelvis": "spine", "spine1": "spine.001", "spine2": "spine.002", "spine3": "spine.003",
           "neck": "spine.004", "head": "spine.006", "side_collar": "shoulder.{S}", "side_shoulder": "upper_arm.{S}",
           "side_elbow": "forearm.{S}", "side_wrist": "hand.{S}", "side_hip": "thigh.{S}", "side_knee": "shin.{S}",
           "side_ankle": "foot.{S}", "side_foot": "toe.{S}"}

RIG_TABLE: dict[str, Rig] = {
    # ours (save_bvh, create_smpl_armature), the SMPL-X Blender add-on (joint names verbatim) and
    # SMPL's FBX/Unity rigs (Pelvis, L_Hip, m_avg_L_Hip)
    "smpl": Rig("SMPL / SMPL-X (add-on, FBX)", {
        j: [j] + ([f"{j[0].upper()}_{j.split('_', 1)[1].title()}"] if j.startswith(("left_", "right_")) else
                  [j.title()])
        for j in JOINT_NAMES}, ("mavgpelvis", "favgpelvis")),
    "mixamo": Rig("Mixamo", _sided({**_SPINE_CHAIN, "side_collar": "{S}Shoulder", "side_shoulder": "{S}Arm",
                                    "side_elbow": "{S}ForeArm", "side_wrist": "{S}Hand", "side_hip": "{S}UpLeg",
                                    "side_knee": "{S}Leg", "side_ankle": "{S}Foot", "side_foot": "{S}ToeBase"},
                                   "Left", "Right"), ("headtopend",)),
    # Rigify: the metarig, and a generated rig's deform (DEF-) or original (ORG-) bones
    "rigify": Rig("Rigify metarig", _sided(_RIGIFY, "L", "R"), ("spine006", "heel02l")),
    "rigify_def": Rig("Rigify deform bones (DEF-)", {j: ["DEF-" + n for n in v]
                                                     for j, v in _sided(_RIGIFY, "L", "R").items()}),
    "rigify_org": Rig("Rigify ORG- bones", {j: ["ORG-" + n for n in v] for j, v in _sided(_RIGIFY, "L", "R").items()}),
    # Reallusion Character Creator / iClone: CC_Base_Hip holds both CC_Base_Pelvis (legs) and the spine
    "cc": Rig("Character Creator / iClone (CC_Base_*)", _sided({
        "pelvis": ["CC_Base_Hip", "CC_Base_Pelvis"], "spine1": "CC_Base_Waist", "spine2": "CC_Base_Spine01",
        "spine3": "CC_Base_Spine02", "neck": ["CC_Base_NeckTwist01", "CC_Base_Neck"], "head": "CC_Base_Head",
        "side_collar": "CC_Base_{S}_Clavicle", "side_shoulder": "CC_Base_{S}_Upperarm",
        "side_elbow": "CC_Base_{S}_Forearm", "side_wrist": "CC_Base_{S}_Hand", "side_hip": "CC_Base_{S}_Thigh",
        "side_knee": "CC_Base_{S}_Calf", "side_ankle": "CC_Base_{S}_Foot", "side_foot": "CC_Base_{S}_ToeBase"},
        "L", "R"), ("ccbaseboneroot", "rlboneroot")),
    # Unreal Engine mannequins: UE4 (spine_01..03) and UE5 Manny/Quinn (spine_01..05, neck_01/02)
    "unreal": Rig("Unreal Engine mannequin (UE4/UE5)", _sided({
        "pelvis": "pelvis", "spine1": "spine_01", "spine2": "spine_02", "spine3": ["spine_05", "spine_03"],
        "neck": "neck_01", "head": "head", **_LIMBS_UE}, "l", "r"), ("ikfootroot", "ikhandroot")),
    # VRoid Studio exports (J_Bip_*) and the VRM humanoid bone names
    "vroid": Rig("VRoid / VRM (J_Bip_*)", _sided({
        "pelvis": "J_Bip_C_Hips", "spine1": "J_Bip_C_Spine", "spine2": "J_Bip_C_Chest",
        "spine3": "J_Bip_C_UpperChest", "neck": "J_Bip_C_Neck", "head": "J_Bip_C_Head",
        "side_collar": "J_Bip_{S}_Shoulder", "side_shoulder": "J_Bip_{S}_UpperArm", "side_elbow": "J_Bip_{S}_LowerArm",
        "side_wrist": "J_Bip_{S}_Hand", "side_hip": "J_Bip_{S}_UpperLeg", "side_knee": "J_Bip_{S}_LowerLeg",
        "side_ankle": "J_Bip_{S}_Foot", "side_foot": "J_Bip_{S}_ToeBase"}, "L", "R")),
    "vrm": Rig("VRM humanoid names", _sided({
        "pelvis": "hips", "spine1": "spine", "spine2": "chest", "spine3": "upperChest", "neck": "neck",
        "head": "head", "side_collar": "{S}Shoulder", "side_shoulder": "{S}UpperArm", "side_elbow": "{S}LowerArm",
        "side_wrist": "{S}Hand", "side_hip": "{S}UpperLeg", "side_knee": "{S}LowerLeg", "side_ankle": "{S}Foot",
        "side_foot": "{S}Toes"}, "left", "right"), ("upperchest",)),
    # DAZ Genesis 3/8 (bend/twist pairs; the bend bone carries the joint) and Genesis 2 names
    "daz": Rig("DAZ Genesis 2/3/8", _sided({
        "pelvis": "hip", "spine1": ["abdomenLower", "abdomen"], "spine2": ["abdomenUpper", "abdomen2"],
        "spine3": ["chestUpper", "chestLower", "chest"], "neck": ["neckLower", "neck"], "head": "head",
        "side_collar": "{S}Collar", "side_shoulder": ["{S}ShldrBend", "{S}Shldr"],
        "side_elbow": ["{S}ForearmBend", "{S}ForeArm"], "side_wrist": "{S}Hand",
        "side_hip": ["{S}ThighBend", "{S}Thigh"], "side_knee": "{S}Shin", "side_ankle": "{S}Foot",
        "side_foot": "{S}Toe"}, "l", "r"), ("lshldrbend", "abdomenlower", "lshldr")),
    # Auto-Rig Pro: deform bones as exported (".x" centre, ".l"/".r" sides)
    "autorigpro": Rig("Auto-Rig Pro", _sided({
        "pelvis": "root.x", "spine1": "spine_01.x", "spine2": "spine_02.x", "spine3": "spine_03.x",
        "neck": "neck.x", "head": "head.x", "side_collar": "shoulder.{S}",
        "side_shoulder": ["arm_stretch.{S}", "arm.{S}"], "side_elbow": ["forearm_stretch.{S}", "forearm.{S}"],
        "side_wrist": "hand.{S}", "side_hip": ["thigh_stretch.{S}", "thigh.{S}"],
        "side_knee": ["leg_stretch.{S}", "leg.{S}"], "side_ankle": "foot.{S}",
        "side_foot": ["toes_01.{S}", "toes.{S}"]},
        "l", "r"), ("rootx", "armstretchl")),
    # Bandai-Namco Research Motion Dataset 1/2 (Kobayashi et al. 2023): Spine -> Chest, no third
    # spine joint; the dataset build reads Chest as spine2 (spine3 is synthesised), keep it so
    "bandai": Rig("Bandai-Namco motion dataset BVH", _sided({
        "pelvis": "Hips", "spine1": "Spine", "spine2": "Chest", "spine3": [], "neck": "Neck", "head": "Head",
        "side_collar": "Shoulder_{S}", "side_shoulder": "UpperArm_{S}", "side_elbow": "LowerArm_{S}",
        "side_wrist": "Hand_{S}", "side_hip": "UpperLeg_{S}", "side_knee": "LowerLeg_{S}", "side_ankle": "Foot_{S}",
        "side_foot": "Toes_{S}"}, "L", "R"), ("jointroot",)),
    # CMU mocap as converted to BVH (Hips, LHipJoint, LeftUpLeg, LowerBack, Spine, Spine1, Neck,
    # Neck1, Head): LowerBack's head sits at the hips, so spine1 = Spine and spine2 is synthesised
    "cmu": Rig("CMU mocap BVH", _sided({
        "pelvis": "Hips", "spine1": "Spine", "spine2": [], "spine3": "Spine1", "neck": ["Neck1", "Neck"],
        "head": "Head", "side_collar": "{S}Shoulder", "side_shoulder": "{S}Arm", "side_elbow": "{S}ForeArm",
        "side_wrist": "{S}Hand", "side_hip": "{S}UpLeg", "side_knee": "{S}Leg", "side_ankle": "{S}Foot",
        "side_foot": "{S}ToeBase"}, "Left", "Right"), ("lhipjoint", "rhipjoint", "lowerback", "neck1", "lthumb"),
        units=0.0254 / 0.45),  # 1/0.45 inch
}


def normalize_name(name: str) -> str:
    """Lower case, namespace (``mixamorig:``, ``Armature|``) dropped, separators removed."""
    name = re.split(r"[:|]", name)[-1]
    return re.sub(r"[\s_\-.]", "", name).lower()


# SMPL joint -> candidate names (normalised), tried in order; the views both sides read
PRESETS: dict[str, dict[str, list[str]]] = {
    key: {j: [normalize_name(n) for n in rig.names.get(j, [])] for j in JOINT_NAMES} for key, rig in RIG_TABLE.items()
}
SIGNATURES = {key: set(rig.signature) for key, rig in RIG_TABLE.items() if rig.signature}
PRESET_UNITS = {key: rig.units for key, rig in RIG_TABLE.items() if rig.units}
LABELS = {key: rig.label for key, rig in RIG_TABLE.items()}

REQUIRED = [
    "pelvis", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle",
    "left_foot", "right_foot", "head", "left_shoulder", "right_shoulder", "left_elbow",
    "right_elbow", "left_wrist", "right_wrist",
]
_SPINE = ["pelvis", "spine1", "spine2", "spine3", "neck", "head"]


@dataclass
class RigMapping:
    """Where each SMPL joint comes from: a source joint index, or None (synthesised)."""

    rig: str
    sources: dict[str, int | None]
    source_names: list[str]

    @property
    def synthesised(self) -> list[str]:
        return [j for j in JOINT_NAMES if self.sources[j] is None]

    def names(self) -> dict[str, str]:
        """{smpl joint: source name} for the joints that have a source."""
        return {j: self.source_names[i] for j, i in self.sources.items() if i is not None}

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


# ----------------------------------------------------------------------------- names + hierarchy
_SIDE_WORDS = {"l": "l", "left": "l", "r": "r", "right": "r", "lf": "l", "rt": "r"}
# words that say "not the joint itself": helpers, controls, twist and end bones
_HELPER_WORDS = {"twist", "roll", "end", "nub", "tip", "ik", "pole", "target", "ctrl", "control", "mch", "tweak",
                 "helper", "corrective", "jiggle", "ref", "socket", "prop", "weapon", "share", "bend2", "parent"}
# words that carry no meaning for matching (rig namespaces, ARP's stretch bones, SMPL's m_avg_)
_NOISE_WORDS = {"bip", "bip01", "bip001", "cc", "base", "j", "c", "def", "org", "mixamorig", "armature", "rig",
                "rl", "b", "bone", "jnt", "joint", "deform", "sk", "x", "stretch", "m", "f", "avg"}
_PART_WORDS = {
    "pelvis": {"pelvis", "hips", "cog"},
    "spine": {"spine", "chest", "upperchest", "abdomen", "abdomenlower", "abdomenupper", "waist", "torso",
              "back", "lowerback", "upperback", "chestlower", "chestupper", "stomach", "belly", "ribs", "ribcage"},
    "neck": {"neck", "necklower", "neckupper"},
    "head": {"head", "skull"},
    "collar": {"clavicle", "collar", "collarbone", "clav"},
    "shoulder": {"upperarm", "arm", "shldr", "shldrbend", "uparm", "armupper", "humerus", "bicep"},
    "elbow": {"forearm", "lowerarm", "elbow", "forearmbend", "loarm", "armlower", "radius", "ulna"},
    "wrist": {"hand", "wrist", "palm"},
    "hip": {"thigh", "upleg", "upperleg", "thighbend", "legupper", "femur"},
    "knee": {"calf", "shin", "leg", "lowerleg", "knee", "loleg", "leglower", "tibia", "crus"},
    "ankle": {"foot", "ankle"},
    "foot": {"toe", "toes", "toebase", "ball", "toe0", "toe1", "toes01", "forefoot"},
}


def _words(name: str) -> list[str]:
    """Lower-case words of a bone name: namespace dropped, camel case and separators split."""
    name = re.split(r"[:|]", name)[-1]
    name = re.sub(r"(?<=[a-z0-9])(?=[A-Z])", " ", name)
    return [w for w in re.split(r"[^A-Za-z0-9]+", name.lower()) if w]


def name_parts(name: str) -> tuple[str, str, bool]:
    """(side 'l'/'r'/'', stem, helper?) of a bone name: 'CC_Base_L_Thigh' -> ('l', 'thigh', False),
    'mixamorig:LeftUpLeg' -> ('l', 'upleg', False), 'Hip.R' -> ('r', 'hip', False),
    'upperarm_twist_01_l' -> ('l', 'upperarm01', True)."""
    words = _words(name)
    side = ""
    keep = []
    for k, w in enumerate(words):
        if w in _SIDE_WORDS and (k == 0 or k == len(words) - 1 or len(words) > 2):
            side = side or _SIDE_WORDS[w]
        elif w in _NOISE_WORDS:
            continue
        else:
            keep.append(w)
    if not side and keep:  # glued markers: 'lThigh' (DAZ), 'LHand', 'thighL' were split already
        m = re.match(r"^(l|r)(?=[a-z]{3,})", keep[0])
        if m and keep[0][1:] in set().union(*_PART_WORDS.values()) | {"hip"}:
            side, keep[0] = m.group(1), keep[0][1:]
    is_helper = [re.sub(r"\d+$", "", w) in _HELPER_WORDS for w in keep]
    stem = "".join(w for w, h in zip(keep, is_helper) if not h)
    return side, stem, any(is_helper)


def name_key(bone: str) -> tuple[str, str]:
    """A side-and-stem key for fuzzy matching: 'Hip.L', 'L_Hip', 'LeftHip', 'left hip' -> ('l', 'hip')."""
    side, stem, _ = name_parts(bone)
    return side, stem


def _part_of(side: str, stem: str) -> str | None:
    base = re.sub(r"\d+$", "", stem)
    for part, words in _PART_WORDS.items():
        if stem in words or base in words:
            return part
    if base == "hip":  # 'Hips', 'hip' is the pelvis; 'L_Hip' the thigh
        return "hip" if side else "pelvis"
    if base == "shoulder":  # the collar or the upper arm: the hierarchy decides
        return "shoulder?" if side else None
    return None


def match_by_hierarchy(names: list[str], parents: list[int] | None = None) -> dict[str, int | None]:
    """Map any humanoid skeleton by name parts and, where given, its bone tree (parent indices,
    -1 for roots). Returns {smpl joint: index or None}."""
    n = len(names)
    parts = [name_parts(nm) for nm in names]
    kind = [None if helper else _part_of(side, stem) for side, stem, helper in parts]
    side = [p[0] for p in parts]
    found: dict[str, int | None] = {j: None for j in JOINT_NAMES}
    if parents is None or len(parents) != n:
        return _match_flat(names, kind, side)

    def depth(i):
        d = 0
        while parents[i] >= 0:
            i, d = parents[i], d + 1
        return d

    def ancestors(i):
        while parents[i] >= 0:
            i = parents[i]
            yield i

    def first(k, s=""):
        hits = [i for i in range(n) if kind[i] == k and side[i] == s]
        return min(hits, key=depth) if hits else None

    def up(i, wanted: set, stop: set):
        """Nearest ancestor of i whose kind is in `wanted` (the top one of a split bone such as
        thigh.L -> thigh.L.001); else its nearest non-helper parent."""
        plain = None
        for a in ancestors(i):
            if a in stop:
                break
            if kind[a] in wanted:
                while parents[a] >= 0 and kind[parents[a]] == kind[a] and side[parents[a]] == side[a]:
                    a = parents[a]
                return a
            if plain is None and not parts[a][2]:
                plain = a
        return plain

    used: set[int] = set()
    for s, label in (("l", "left"), ("r", "right")):
        wrist = first("wrist", s)
        if wrist is not None:
            elbow = up(wrist, {"elbow"}, used)
            shoulder = up(elbow, {"shoulder", "shoulder?"}, used) if elbow is not None else None
            collar = up(shoulder, {"collar", "shoulder?"}, used) if shoulder is not None else None
            if collar is not None and not side[collar]:
                collar = None  # an unsided parent is the spine, not a collar
            for j, b in (("wrist", wrist), ("elbow", elbow), ("shoulder", shoulder), ("collar", collar)):
                if b is not None:
                    found[f"{label}_{j}"] = b
                    used.add(b)
        ankle = first("ankle", s)
        if ankle is not None:
            knee = up(ankle, {"knee"}, used)
            hip = up(knee, {"hip"}, used) if knee is not None else None
            toes = [c for c in range(n) if parents[c] == ankle and not parts[c][2]]
            toes.sort(key=lambda c: (kind[c] != "foot", c))
            for j, b in (("ankle", ankle), ("knee", knee), ("hip", hip), ("foot", toes[0] if toes else None)):
                if b is not None:
                    found[f"{label}_{j}"] = b
                    used.add(b)
    pelvis = first("pelvis")
    hips = [found["left_hip"], found["right_hip"]]
    if pelvis is None and None not in hips:  # the lowest common ancestor of the legs
        left = [hips[0], *ancestors(hips[0])]
        pelvis = next((a for a in ancestors(hips[1]) if a in left), None)
    head = first("head")
    neck = None
    if head is not None:
        # a neck named as a twist bone (CC_Base_NeckTwist01) still beats the head's bare parent
        loose = [a for a in ancestors(head) if _part_of(*parts[a][:2]) == "neck"]
        neck = next((a for a in ancestors(head) if kind[a] == "neck"), None) or (loose[-1] if loose else None) \
            or up(head, set(), set())
    found["pelvis"], found["head"], found["neck"] = pelvis, head, neck
    if pelvis is not None and neck is not None and pelvis in set(ancestors(neck)):
        path = []
        for a in ancestors(neck):
            if a == pelvis:
                break
            if not parts[a][2]:
                path.append(a)
        path.reverse()  # pelvis -> neck, exclusive
        arms = [found[f"{s}_collar"] or found[f"{s}_shoulder"] for s in ("left", "right")]
        holder = None
        for a in reversed(path):
            if all(x is not None and a in set(ancestors(x)) for x in arms):
                holder = a
                break
        if path:
            found["spine1"] = path[0]
            if holder is not None and holder != path[0]:
                found["spine3"] = holder
                middle = path[1:path.index(holder)]
                if middle:
                    found["spine2"] = middle[len(middle) // 2]
    return found


def _match_flat(names, kind, side) -> dict[str, int | None]:
    """Name parts only (no tree): the first bone of each part and side, spine bones in name order."""
    found: dict[str, int | None] = {j: None for j in JOINT_NAMES}
    by = {}
    for i, (k, s) in enumerate(zip(kind, side)):
        by.setdefault((k, s), []).append(i)
    for j in JOINT_NAMES:
        if j.startswith(("left_", "right_")):
            s, part = j[0], j.split("_", 1)[1]
            hits = by.get((part, s), []) or (by.get(("shoulder?", s), []) if part in ("shoulder", "collar") else [])
            if part == "collar" and by.get(("collar", s)):
                hits = by[("collar", s)]
            if hits:
                found[j] = hits[0]
        elif j in ("pelvis", "neck", "head"):
            hits = by.get((j, ""), [])
            found[j] = hits[0] if hits else None
    spine = by.get(("spine", ""), [])
    for j, i in zip(("spine1", "spine2", "spine3"), spine):
        found[j] = i
    return found


def _missing(found: dict[str, int | None]) -> list[str]:
    return [j for j in REQUIRED if found[j] is None] + (
        ["neck or spine3"] if found["neck"] is None and found["spine3"] is None else []
    )


def resolve(source_names: list[str], rig: str | dict = "auto", parents: list[int] | None = None
            ) -> tuple[str, dict[str, int | None]]:
    """(rig key, {smpl joint: source index or None}) without judging completeness.

    rig: a key of RIG_TABLE, "auto" (the preset that maps every required joint and resolves the
    most names; ties go to the rig whose signature names are present, then to whole-name matches,
    then to table order; the
    name-and-hierarchy match where it maps clearly more), "names" (name parts + hierarchy only), or a
    {smpl joint: source name} dict.
    """
    norm = [normalize_name(n) for n in source_names]
    if isinstance(rig, dict):
        unknown = set(rig) - set(JOINT_NAMES)
        if unknown:
            raise ValueError(f"custom rig names unknown SMPL joints {sorted(unknown)}; use {JOINT_NAMES}")
        table = {j: [normalize_name(rig[j])] if j in rig else [] for j in JOINT_NAMES}
        return "custom", _resolve(table, norm)
    if rig == "names":
        return "names", match_by_hierarchy(source_names, parents)
    if rig == "auto":
        def score(item):
            preset, found = item
            marks = len(SIGNATURES.get(preset, set()) & set(norm))
            # names matched whole beat names matched by their ending (DEF-spine: rigify_def, not rigify)
            exact = sum(i is not None and norm[i] in PRESETS[preset][j] for j, i in found.items())
            return (not _missing(found), sum(v is not None for v in found.values()), marks, exact)

        name, found = max(((n, _resolve(t, norm)) for n, t in PRESETS.items()), key=score)
        # the name-and-hierarchy match takes over where it clearly finds more (a signature name
        # counts for the preset: CMU's LHipJoint would pass for a hip by its name alone)
        by_tree = match_by_hierarchy(source_names, parents)
        _, count, marks, _ = score((name, found))
        if sum(v is not None for v in by_tree.values()) > count + marks:
            return "names", by_tree
        return name, found
    if rig in PRESETS:
        return rig, _resolve(PRESETS[rig], norm)
    raise ValueError(f"unknown rig {rig!r}; use one of {['auto', 'names', *PRESETS]} or a dict of names")


def map_rig(source_names: list[str], rig: str | dict = "auto", parents: list[int] | None = None) -> RigMapping:
    """Map source joint names onto SMPL-22 for reading positions. `rig`: see `resolve`.

    Raises ValueError naming the joints that could not be found.
    """
    name, found = resolve(source_names, rig, parents)
    missing = _missing(found)
    if missing:
        raise ValueError(
            f"rig {name!r} has no usable joint names for {', '.join(missing)} "
            f"(joints in the file: {', '.join(source_names[:12])}{'...' if len(source_names) > 12 else ''}); "
            "pass rig=<preset> or rig={smpl_joint: file_joint}"
        )
    return RigMapping(name, found, list(source_names))


