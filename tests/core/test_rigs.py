"""The one rig table (core.motion.rigs) that BVH reading and Blender retargeting share: every rig is
found from its own names, the name-and-hierarchy matcher maps rigs no preset knows, and the two
sides cannot disagree because the Blender view reads the same table."""
from __future__ import annotations

import pytest

from core.motion.rigs import (LABELS, PRESETS, RIG_TABLE, map_rig, match_by_hierarchy, name_parts, normalize_name,
                              resolve)
from core.motion.skeleton import JOINT_NAMES, PARENTS

ARTIST_RIGS = {"smpl", "mixamo", "rigify", "rigify_def", "rigify_org", "cc", "unreal", "vroid", "vrm", "daz",
               "autorigpro", "bandai", "cmu"}


def own_names(rig: str) -> list[str]:
    """A rig's bones as its tool spells them: each joint's first candidate name, SMPL order."""
    return [RIG_TABLE[rig].names[j][0] for j in JOINT_NAMES if RIG_TABLE[rig].names.get(j)]


def test_the_table_covers_the_rigs_artists_bring():
    assert ARTIST_RIGS <= set(RIG_TABLE) and set(LABELS) == set(PRESETS) == set(RIG_TABLE)
    for key, rig in RIG_TABLE.items():
        assert set(rig.names) <= set(JOINT_NAMES), key
        assert all(c == normalize_name(c) for cands in PRESETS[key].values() for c in cands)


@pytest.mark.parametrize("rig", sorted(RIG_TABLE))
def test_every_rig_is_found_from_its_own_names(rig):
    names = own_names(rig)
    key, found = resolve(names)
    assert key == rig
    have = {j for j in JOINT_NAMES if RIG_TABLE[rig].names.get(j)}
    assert {j for j, i in found.items() if i is not None} == have
    assert all(names[i] == RIG_TABLE[rig].names[j][0] for j, i in found.items() if i is not None)


def test_prefixed_and_namespaced_names_still_match():
    names = ["Armature|" + n for n in own_names("cc")]
    key, found = resolve(names)
    assert key == "cc" and found["left_hip"] == names.index("Armature|CC_Base_L_Thigh")
    key, found = resolve(["mixamorig1:" + n for n in own_names("mixamo")])
    assert key == "mixamo" and None not in found.values()


def test_bvh_reading_takes_the_same_table():
    mapping = map_rig(own_names("cc"), "auto")
    assert mapping.rig == "cc" and mapping.names()["pelvis"] == "CC_Base_Hip" and mapping.synthesised == []
    bandai = map_rig(own_names("bandai"))
    assert bandai.rig == "bandai" and bandai.synthesised == ["spine3"]  # as the dataset build reads it
    with pytest.raises(ValueError, match="no usable joint names for left_hip"):
        map_rig(["Hips", "Spine", "Head"], "mixamo")


def test_name_parts_find_sides_anywhere():
    assert name_parts("CC_Base_L_Thigh") == ("l", "thigh", False)
    assert name_parts("mixamorig:LeftUpLeg") == ("l", "upleg", False)
    assert name_parts("thigh.R") == ("r", "thigh", False)
    assert name_parts("lShldrBend") == ("l", "shldrbend", False)
    assert name_parts("Bip01 R Forearm") == ("r", "forearm", False)
    assert name_parts("upperarm_twist_01_l")[2] and name_parts("HeadTop_End")[2]


def _chain_rig(names: dict[str, str], extra: list[tuple[str, str]]) -> tuple[list[str], list[int]]:
    """Bone names + parent indices of the SMPL tree spelled with `names`, plus (bone, parent) extras."""
    bones = [names[j] for j in JOINT_NAMES]
    parents = list(PARENTS)
    for bone, parent in extra:
        bones.append(bone)
        parents.append(bones.index(parent))
    return bones, parents


def test_hierarchy_matches_a_rig_no_preset_knows():
    # 3ds Max Biped-style names; "Shoulder" here is the collar, "Arm" the upper arm, with twist and
    # finger bones around: the tree decides what the names alone cannot
    spell = {"pelvis": "Bip01 Pelvis", "spine1": "Bip01 Spine", "spine2": "Bip01 Spine1", "spine3": "Bip01 Spine2",
             "neck": "Bip01 Neck", "head": "Bip01 Head"}
    for side, s in (("left", "L"), ("right", "R")):
        spell |= {f"{side}_hip": f"Bip01 {s} Thigh", f"{side}_knee": f"Bip01 {s} Calf",
                  f"{side}_ankle": f"Bip01 {s} Foot", f"{side}_foot": f"Bip01 {s} Toe0",
                  f"{side}_collar": f"Bip01 {s} Shoulder", f"{side}_shoulder": f"Bip01 {s} Arm",
                  f"{side}_elbow": f"Bip01 {s} Forearm", f"{side}_wrist": f"Bip01 {s} Hand"}
    bones, parents = _chain_rig(spell, [("Bip01 L ForeTwist", "Bip01 L Forearm"), ("Bip01 L Finger0", "Bip01 L Hand"),
                                        ("Bip01 HeadNub", "Bip01 Head")])
    key, found = resolve(bones, "auto", parents)
    assert key == "names"
    assert {j: bones[i] for j, i in found.items()} == spell


def test_hierarchy_places_spine_bones_by_the_tree():
    # five spine bones between pelvis and neck: spine1 the first, spine3 the one holding the arms
    bones = ["hips", "back_a", "back_b", "back_c", "back_d", "back_e", "neck", "head"]
    parents = [-1, 0, 1, 2, 3, 4, 5, 6]
    for s in ("l", "r"):
        k = len(bones)
        bones += [f"clavicle_{s}", f"upperarm_{s}", f"forearm_{s}", f"hand_{s}", f"thigh_{s}", f"calf_{s}",
                  f"foot_{s}", f"toes_{s}"]
        parents += [4, k, k + 1, k + 2, 0, k + 4, k + 5, k + 6]
    found = match_by_hierarchy(bones, parents)
    assert [bones[found[j]] for j in ("pelvis", "spine1", "spine2", "spine3", "neck")] == \
        ["hips", "back_a", "back_c", "back_d", "neck"]
    assert bones[found["left_collar"]] == "clavicle_l" and bones[found["right_foot"]] == "toes_r"


def test_signature_names_settle_ties():
    cmu = ["Hips", "LHipJoint", "LeftUpLeg", "LeftLeg", "LeftFoot", "LowerBack", "Spine", "Spine1", "Neck", "Head"]
    key, found = resolve(cmu)
    assert key == "cmu" and found["spine2"] is None and cmu[found["spine1"]] == "Spine"
    key, _ = resolve(["DEF-spine", "DEF-spine.001", "DEF-thigh.L", "DEF-shin.L"])
    assert key == "rigify_def"
    with pytest.raises(ValueError, match="unknown rig"):
        resolve(cmu, "maya")
