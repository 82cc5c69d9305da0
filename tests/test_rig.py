"""Rig roles from names and topology: every family, renamed, mirrored, rotated, non-humanoid, real BVH."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from foot_contact_physics.core.motion import Skeleton
from foot_contact_physics.core.presets import PresetError
from foot_contact_physics.core.rig import (
    ROLE_KEYS,
    SIDED_ROLES,
    RigError,
    detect_rig,
    find_rig_preset,
    load_rig_map,
    rig_preset_names,
)

MOCAP = Path(__file__).resolve().parents[2] / "shared" / "mocap"

# A standing humanoid in Blender's convention: Z up, facing -Y, its left side at +X [m].
# Keys ending in "*" are the left side's points; the right side mirrors them in x.
CENTRE = {
    "origin": (0, 0, 0),
    "root_tip": (0, 0.1, 0),
    "hip": (0, 0, 1.0),
    "pelvis_low": (0, 0, 0.95),
    "waist": (0, 0, 1.1),
    "belly": (0, 0, 1.22),
    "chest": (0, 0, 1.34),
    "neck": (0, 0, 1.5),
    "neck2": (0, 0, 1.57),
    "head": (0, 0, 1.64),
    "crown": (0, 0, 1.84),
    "crown_end": (0, 0, 1.9),
    "face": (0, -0.1, 1.7),
    "jaw": (0, -0.05, 1.62),
    "chin": (0, -0.11, 1.6),
    "tail_tip": (0, 0.6, 0.7),
    "ue_spine_1": (0, 0, 1.18),
    "ue_spine_2": (0, 0, 1.26),
    "ue_spine_3": (0, 0, 1.34),
    "ue_spine_4": (0, 0, 1.42),
}
LEFT = {
    "hip": (0.09, 0, 0.95),
    "pelvis_side": (0.12, -0.05, 1.05),
    "thigh_mid": (0.09, -0.005, 0.735),
    "knee": (0.09, -0.01, 0.52),
    "knee_front": (0.09, -0.06, 0.52),
    "shin_mid": (0.09, 0.005, 0.305),
    "ankle": (0.09, 0.02, 0.09),
    "ball": (0.09, -0.11, 0.02),
    "ball_up": (0.09, -0.11, 0.05),
    "toe_tip": (0.09, -0.17, 0.02),
    "toe_end": (0.09, -0.2, 0.02),
    "big_toe": (0.07, -0.16, 0.02),
    "big_toe_tip": (0.07, -0.19, 0.02),
    "pinky_toe": (0.12, -0.15, 0.02),
    "pinky_toe_tip": (0.12, -0.17, 0.02),
    "clav": (0.03, -0.02, 1.45),
    "shoulder": (0.17, 0, 1.46),
    "arm_mid": (0.25, 0.015, 1.34),
    "elbow": (0.33, 0.03, 1.22),
    "elbow_back": (0.33, 0.07, 1.22),
    "fore_mid": (0.41, 0.015, 1.11),
    "wrist": (0.49, 0, 1.0),
    "knuckle": (0.54, -0.01, 0.93),
    "finger_mid": (0.555, -0.01, 0.905),
    "finger_tip": (0.57, -0.01, 0.88),
    "thumb": (0.51, -0.04, 0.97),
    "thumb_tip": (0.53, -0.07, 0.94),
    "eye": (0.03, -0.09, 1.72),
    "eye_end": (0.03, -0.1, 1.72),
    "breast": (0.1, -0.1, 1.35),
    "breast_tip": (0.1, -0.13, 1.35),
    "ik_ankle_tip": (0.09, 0.07, 0.09),
}
SIDE_WORDS = {"left": {"Side": "Left", "S": "L", "s": "l"}, "right": {"Side": "Right", "S": "R", "s": "r"}}


def point(key: str, side: str) -> np.ndarray:
    if key.endswith("*"):
        x, y, z = LEFT[key[:-1]]
        return np.array([x if side == "left" else -x, y, z], dtype=float)
    return np.array(CENTRE[key], dtype=float)


def skeleton_of(bones: list[tuple[str, int, np.ndarray, np.ndarray]]) -> Skeleton:
    """A Skeleton from (name, parent index, head, tail); the rest y axis points head to tail."""
    rest = np.tile(np.eye(4), (len(bones), 1, 1))
    for b, (_, _, head, tail) in enumerate(bones):
        y = (tail - head) / np.linalg.norm(tail - head)
        ref = np.array([0.0, 0.0, 1.0]) if abs(y[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        x = np.cross(y, ref) / np.linalg.norm(np.cross(y, ref))
        rest[b, :3, :3] = np.column_stack([x, y, np.cross(x, y)])
        rest[b, :3, 3] = head
    lengths = [np.linalg.norm(t - h) for _, _, h, t in bones]
    return Skeleton([n for n, *_ in bones], [p for _, p, *_ in bones], rest, lengths)


def build(spec: list[tuple[str, str | None, str, str]], prefix: str = "") -> Skeleton:
    """Expand a left-side spec ("{Side}", "{S}", "{s}" in names, "*" points) into both sides."""
    bones: list[tuple[str, int, np.ndarray, np.ndarray]] = []
    index: dict[str, int] = {}
    for name, parent, head, tail in spec:
        for side in SIDE_WORDS if "{" in name else ("left",):
            words = SIDE_WORDS[side]
            full = prefix + name.format(**words)
            parent_index = -1 if parent is None else index[prefix + parent.format(**words)]
            index[full] = len(bones)
            bones.append((full, parent_index, point(head, side), point(tail, side)))
    return skeleton_of(bones)


LEGS = ("thigh", "shin", "foot", "toe")
ARMS = ("clavicle", "upper_arm", "forearm", "hand")

MIXAMO = [
    ("Hips", None, "hip", "waist"),
    ("Spine", "Hips", "waist", "belly"),
    ("Spine1", "Spine", "belly", "chest"),
    ("Spine2", "Spine1", "chest", "neck"),
    ("Neck", "Spine2", "neck", "head"),
    ("Head", "Neck", "head", "crown"),
    ("HeadTop_End", "Head", "crown", "crown_end"),
    ("{Side}Shoulder", "Spine2", "clav*", "shoulder*"),
    ("{Side}Arm", "{Side}Shoulder", "shoulder*", "elbow*"),
    ("{Side}ForeArm", "{Side}Arm", "elbow*", "wrist*"),
    ("{Side}Hand", "{Side}ForeArm", "wrist*", "knuckle*"),
    ("{Side}HandIndex1", "{Side}Hand", "knuckle*", "finger_tip*"),
    ("{Side}HandThumb1", "{Side}Hand", "thumb*", "thumb_tip*"),
    ("{Side}UpLeg", "Hips", "hip*", "knee*"),
    ("{Side}Leg", "{Side}UpLeg", "knee*", "ankle*"),
    ("{Side}Foot", "{Side}Leg", "ankle*", "ball*"),
    ("{Side}ToeBase", "{Side}Foot", "ball*", "toe_tip*"),
    ("{Side}Toe_End", "{Side}ToeBase", "toe_tip*", "toe_end*"),
]
CC = [
    ("RL_BoneRoot", None, "origin", "hip"),
    ("CC_Base_Hip", "RL_BoneRoot", "hip", "waist"),
    ("CC_Base_Pelvis", "CC_Base_Hip", "hip", "pelvis_low"),
    ("CC_Base_{S}_Thigh", "CC_Base_Pelvis", "hip*", "knee*"),
    ("CC_Base_{S}_ThighTwist01", "CC_Base_{S}_Thigh", "hip*", "thigh_mid*"),
    ("CC_Base_{S}_ThighTwist02", "CC_Base_{S}_ThighTwist01", "thigh_mid*", "knee*"),
    ("CC_Base_{S}_Calf", "CC_Base_{S}_Thigh", "knee*", "ankle*"),
    ("CC_Base_{S}_CalfTwist01", "CC_Base_{S}_Calf", "knee*", "shin_mid*"),
    ("CC_Base_{S}_CalfTwist02", "CC_Base_{S}_CalfTwist01", "shin_mid*", "ankle*"),
    ("CC_Base_{S}_KneeShareBone", "CC_Base_{S}_Calf", "knee*", "knee_front*"),
    ("CC_Base_{S}_Foot", "CC_Base_{S}_Calf", "ankle*", "ball*"),
    ("CC_Base_{S}_ToeBaseShareBone", "CC_Base_{S}_Foot", "ball*", "ball_up*"),
    ("CC_Base_{S}_ToeBase", "CC_Base_{S}_Foot", "ball*", "toe_tip*"),
    ("CC_Base_{S}_BigToe1", "CC_Base_{S}_ToeBase", "big_toe*", "big_toe_tip*"),
    ("CC_Base_{S}_PinkyToe1", "CC_Base_{S}_ToeBase", "pinky_toe*", "pinky_toe_tip*"),
    ("CC_Base_Waist", "CC_Base_Hip", "waist", "belly"),
    ("CC_Base_Spine01", "CC_Base_Waist", "belly", "chest"),
    ("CC_Base_Spine02", "CC_Base_Spine01", "chest", "neck"),
    ("CC_Base_NeckTwist01", "CC_Base_Spine02", "neck", "neck2"),
    ("CC_Base_NeckTwist02", "CC_Base_NeckTwist01", "neck2", "head"),
    ("CC_Base_Head", "CC_Base_NeckTwist02", "head", "crown"),
    ("CC_Base_FacialBone", "CC_Base_Head", "head", "face"),
    ("CC_Base_JawRoot", "CC_Base_FacialBone", "jaw", "chin"),
    ("CC_Base_{S}_Eye", "CC_Base_FacialBone", "eye*", "eye_end*"),
    ("CC_Base_{S}_Clavicle", "CC_Base_Spine02", "clav*", "shoulder*"),
    ("CC_Base_{S}_Upperarm", "CC_Base_{S}_Clavicle", "shoulder*", "elbow*"),
    ("CC_Base_{S}_UpperarmTwist01", "CC_Base_{S}_Upperarm", "shoulder*", "arm_mid*"),
    ("CC_Base_{S}_Forearm", "CC_Base_{S}_Upperarm", "elbow*", "wrist*"),
    ("CC_Base_{S}_ForearmTwist01", "CC_Base_{S}_Forearm", "elbow*", "fore_mid*"),
    ("CC_Base_{S}_ElbowShareBone", "CC_Base_{S}_Forearm", "elbow*", "elbow_back*"),
    ("CC_Base_{S}_Hand", "CC_Base_{S}_Forearm", "wrist*", "knuckle*"),
    ("CC_Base_{S}_Mid1", "CC_Base_{S}_Hand", "knuckle*", "finger_tip*"),
    ("CC_Base_{S}_Thumb1", "CC_Base_{S}_Hand", "thumb*", "thumb_tip*"),
    ("CC_Base_{S}_RibsTwist", "CC_Base_Spine02", "breast*", "breast_tip*"),
]
RIGIFY = [
    ("DEF-spine", None, "hip", "waist"),
    ("DEF-spine.001", "DEF-spine", "waist", "belly"),
    ("DEF-spine.002", "DEF-spine.001", "belly", "chest"),
    ("DEF-spine.003", "DEF-spine.002", "chest", "neck"),
    ("DEF-spine.004", "DEF-spine.003", "neck", "neck2"),
    ("DEF-spine.005", "DEF-spine.004", "neck2", "head"),
    ("DEF-spine.006", "DEF-spine.005", "head", "crown"),
    ("DEF-pelvis.{S}", "DEF-spine", "hip", "pelvis_side*"),
    ("DEF-thigh.{S}", "DEF-spine", "hip*", "thigh_mid*"),
    ("DEF-thigh.{S}.001", "DEF-thigh.{S}", "thigh_mid*", "knee*"),
    ("DEF-shin.{S}", "DEF-thigh.{S}.001", "knee*", "shin_mid*"),
    ("DEF-shin.{S}.001", "DEF-shin.{S}", "shin_mid*", "ankle*"),
    ("DEF-foot.{S}", "DEF-shin.{S}.001", "ankle*", "ball*"),
    ("DEF-toe.{S}", "DEF-foot.{S}", "ball*", "toe_tip*"),
    ("DEF-shoulder.{S}", "DEF-spine.003", "clav*", "shoulder*"),
    ("DEF-upper_arm.{S}", "DEF-shoulder.{S}", "shoulder*", "arm_mid*"),
    ("DEF-upper_arm.{S}.001", "DEF-upper_arm.{S}", "arm_mid*", "elbow*"),
    ("DEF-forearm.{S}", "DEF-upper_arm.{S}.001", "elbow*", "fore_mid*"),
    ("DEF-forearm.{S}.001", "DEF-forearm.{S}", "fore_mid*", "wrist*"),
    ("DEF-hand.{S}", "DEF-forearm.{S}.001", "wrist*", "knuckle*"),
    ("DEF-f_index.01.{S}", "DEF-hand.{S}", "knuckle*", "finger_tip*"),
    ("DEF-thumb.01.{S}", "DEF-hand.{S}", "thumb*", "thumb_tip*"),
    ("DEF-breast.{S}", "DEF-spine.003", "breast*", "breast_tip*"),
]
RIGIFY_ORG = [
    ("ORG-spine", None, "hip", "waist"),
    ("ORG-spine.001", "ORG-spine", "waist", "belly"),
    ("ORG-spine.002", "ORG-spine.001", "belly", "chest"),
    ("ORG-spine.003", "ORG-spine.002", "chest", "neck"),
    ("ORG-spine.004", "ORG-spine.003", "neck", "neck2"),
    ("ORG-spine.005", "ORG-spine.004", "neck2", "head"),
    ("ORG-spine.006", "ORG-spine.005", "head", "crown"),
    ("ORG-thigh.{S}", "ORG-spine", "hip*", "knee*"),
    ("ORG-shin.{S}", "ORG-thigh.{S}", "knee*", "ankle*"),
    ("ORG-foot.{S}", "ORG-shin.{S}", "ankle*", "ball*"),
    ("ORG-toe.{S}", "ORG-foot.{S}", "ball*", "toe_tip*"),
    ("ORG-shoulder.{S}", "ORG-spine.003", "clav*", "shoulder*"),
    ("ORG-upper_arm.{S}", "ORG-shoulder.{S}", "shoulder*", "elbow*"),
    ("ORG-forearm.{S}", "ORG-upper_arm.{S}", "elbow*", "wrist*"),
    ("ORG-hand.{S}", "ORG-forearm.{S}", "wrist*", "knuckle*"),
]


def ue_mannequin(spines: int, necks: int) -> list[tuple[str, str | None, str, str]]:
    """UE4 (3 spine bones, 1 neck) or UE5 Manny (5 spine bones, 2 necks) with twist and ik bones."""
    levels = [
        "waist",
        *[f"ue_spine_{i}" for i in range(1, spines)],
        "neck",
        *(["neck2"] if necks == 2 else []),
        "head",
    ]
    names = [f"spine_0{i + 1}" for i in range(spines)] + [f"neck_0{i + 1}" for i in range(necks)] + ["head"]
    chain = [("root", None, "origin", "root_tip"), ("pelvis", "root", "hip", "waist")]
    for i, name in enumerate(names):
        chain.append(
            (
                name,
                "pelvis" if i == 0 else names[i - 1],
                levels[i],
                levels[i + 1] if i + 1 < len(levels) else "crown",
            )
        )
    chest = names[spines - 1]
    return [
        *chain,
        ("clavicle_{s}", chest, "clav*", "shoulder*"),
        ("upperarm_{s}", "clavicle_{s}", "shoulder*", "elbow*"),
        ("upperarm_twist_01_{s}", "upperarm_{s}", "shoulder*", "arm_mid*"),
        ("lowerarm_{s}", "upperarm_{s}", "elbow*", "wrist*"),
        ("lowerarm_twist_01_{s}", "lowerarm_{s}", "fore_mid*", "wrist*"),
        ("hand_{s}", "lowerarm_{s}", "wrist*", "knuckle*"),
        ("index_01_{s}", "hand_{s}", "knuckle*", "finger_tip*"),
        ("thumb_01_{s}", "hand_{s}", "thumb*", "thumb_tip*"),
        ("thigh_{s}", "pelvis", "hip*", "knee*"),
        ("thigh_twist_01_{s}", "thigh_{s}", "hip*", "thigh_mid*"),
        ("calf_{s}", "thigh_{s}", "knee*", "ankle*"),
        ("calf_twist_01_{s}", "calf_{s}", "shin_mid*", "ankle*"),
        ("foot_{s}", "calf_{s}", "ankle*", "ball*"),
        ("ball_{s}", "foot_{s}", "ball*", "toe_tip*"),
        ("ik_foot_root", "root", "origin", "root_tip"),
        ("ik_foot_{s}", "ik_foot_root", "ankle*", "ik_ankle_tip*"),
        ("ik_hand_root", "root", "origin", "root_tip"),
        ("ik_hand_{s}", "ik_hand_root", "wrist*", "knuckle*"),
    ]


CMU_BVH = [
    ("Hips", None, "hip", "waist"),
    ("{S}HipJoint", "Hips", "hip", "hip*"),
    ("{Side}UpLeg", "{S}HipJoint", "hip*", "knee*"),
    ("{Side}Leg", "{Side}UpLeg", "knee*", "ankle*"),
    ("{Side}Foot", "{Side}Leg", "ankle*", "ball*"),
    ("{Side}ToeBase", "{Side}Foot", "ball*", "toe_tip*"),
    ("LowerBack", "Hips", "hip", "belly"),
    ("Spine", "LowerBack", "belly", "chest"),
    ("Spine1", "Spine", "chest", "neck"),
    ("Neck", "Spine1", "neck", "neck2"),
    ("Neck1", "Neck", "neck2", "head"),
    ("Head", "Neck1", "head", "crown"),
    ("{Side}Shoulder", "Spine1", "clav*", "shoulder*"),
    ("{Side}Arm", "{Side}Shoulder", "shoulder*", "elbow*"),
    ("{Side}ForeArm", "{Side}Arm", "elbow*", "wrist*"),
    ("{Side}Hand", "{Side}ForeArm", "wrist*", "knuckle*"),
    ("{Side}FingerBase", "{Side}Hand", "knuckle*", "finger_mid*"),
    ("{Side}HandIndex1", "{Side}FingerBase", "finger_mid*", "finger_tip*"),
    ("{S}Thumb", "{Side}Hand", "thumb*", "thumb_tip*"),
]
BANDAI = [
    ("joint_Root", None, "origin", "hip"),
    ("Hips", "joint_Root", "hip", "waist"),
    ("Spine", "Hips", "waist", "chest"),
    ("Chest", "Spine", "chest", "neck"),
    ("Neck", "Chest", "neck", "head"),
    ("Head", "Neck", "head", "crown"),
    ("Shoulder_{S}", "Chest", "clav*", "shoulder*"),
    ("UpperArm_{S}", "Shoulder_{S}", "shoulder*", "elbow*"),
    ("LowerArm_{S}", "UpperArm_{S}", "elbow*", "wrist*"),
    ("Hand_{S}", "LowerArm_{S}", "wrist*", "knuckle*"),
    ("UpperLeg_{S}", "Hips", "hip*", "knee*"),
    ("LowerLeg_{S}", "UpperLeg_{S}", "knee*", "ankle*"),
    ("Foot_{S}", "LowerLeg_{S}", "ankle*", "ball*"),
    ("Toes_{S}", "Foot_{S}", "ball*", "toe_tip*"),
]


def expected(centre: tuple[str, list[str], str, str, str], left: tuple[str, ...], prefix: str = "") -> dict:
    """Role -> expected bone name(s); `centre` is pelvis, spine, chest, neck, head; `left` lists
    clavicle, upper arm, forearm, hand, thigh, shin, foot, toe with "{Side}"/"{S}"/"{s}" for the side."""
    pelvis, spine, chest, neck, head = centre
    out: dict = {"pelvis": pelvis, "spine": spine, "chest": chest, "neck": neck, "head": head}
    out = {k: [prefix + n for n in v] if isinstance(v, list) else prefix + v for k, v in out.items()}
    for side, words in SIDE_WORDS.items():
        out[side] = {r: prefix + n.format(**words) for r, n in zip(ARMS + LEGS, left, strict=True)}
    return out


FAMILIES = {
    "mixamo": (
        MIXAMO,
        "mixamorig:",
        "mixamo",
        expected(
            ("Hips", ["Spine", "Spine1"], "Spine2", "Neck", "Head"),
            (
                "{Side}Shoulder",
                "{Side}Arm",
                "{Side}ForeArm",
                "{Side}Hand",
                "{Side}UpLeg",
                "{Side}Leg",
                "{Side}Foot",
                "{Side}ToeBase",
            ),
            "mixamorig:",
        ),
    ),
    "cmu_cc": (
        CC,
        "",
        "cmu_cc",
        expected(
            (
                "CC_Base_Hip",
                ["CC_Base_Waist", "CC_Base_Spine01"],
                "CC_Base_Spine02",
                "CC_Base_NeckTwist01",
                "CC_Base_Head",
            ),
            tuple(
                f"CC_Base_{{S}}_{n}"
                for n in ("Clavicle", "Upperarm", "Forearm", "Hand", "Thigh", "Calf", "Foot", "ToeBase")
            ),
        ),
    ),
    "rigify": (
        RIGIFY,
        "",
        "rigify",
        expected(
            (
                "DEF-spine",
                ["DEF-spine.001", "DEF-spine.002"],
                "DEF-spine.003",
                "DEF-spine.004",
                "DEF-spine.006",
            ),
            tuple(
                f"DEF-{n}.{{S}}"
                for n in ("shoulder", "upper_arm", "forearm", "hand", "thigh", "shin", "foot", "toe")
            ),
        ),
    ),
    "rigify_org": (
        RIGIFY_ORG,
        "",
        None,
        expected(
            (
                "ORG-spine",
                ["ORG-spine.001", "ORG-spine.002"],
                "ORG-spine.003",
                "ORG-spine.004",
                "ORG-spine.006",
            ),
            tuple(
                f"ORG-{n}.{{S}}"
                for n in ("shoulder", "upper_arm", "forearm", "hand", "thigh", "shin", "foot", "toe")
            ),
        ),
    ),
    "ue4": (
        ue_mannequin(3, 1),
        "",
        "ue_mannequin",
        expected(
            ("pelvis", ["spine_01", "spine_02"], "spine_03", "neck_01", "head"),
            tuple(
                f"{n}_{{s}}"
                for n in ("clavicle", "upperarm", "lowerarm", "hand", "thigh", "calf", "foot", "ball")
            ),
        ),
    ),
    "ue5": (
        ue_mannequin(5, 2),
        "",
        "ue_mannequin",
        expected(
            ("pelvis", ["spine_01", "spine_02", "spine_03", "spine_04"], "spine_05", "neck_01", "head"),
            tuple(
                f"{n}_{{s}}"
                for n in ("clavicle", "upperarm", "lowerarm", "hand", "thigh", "calf", "foot", "ball")
            ),
        ),
    ),
    "cmu_bvh": (
        CMU_BVH,
        "",
        "cmu_bvh",
        expected(
            ("Hips", ["LowerBack", "Spine"], "Spine1", "Neck", "Head"),
            (
                "{Side}Shoulder",
                "{Side}Arm",
                "{Side}ForeArm",
                "{Side}Hand",
                "{Side}UpLeg",
                "{Side}Leg",
                "{Side}Foot",
                "{Side}ToeBase",
            ),
        ),
    ),
    "bandai": (
        BANDAI,
        "",
        "bandai",
        expected(
            ("Hips", ["Spine"], "Chest", "Neck", "Head"),
            tuple(
                f"{n}_{{S}}"
                for n in ("Shoulder", "UpperArm", "LowerArm", "Hand", "UpperLeg", "LowerLeg", "Foot", "Toes")
            ),
        ),
    ),
}
# Families whose roles topology alone recovers (Mixamo's HeadTop_End leaf and Rigify's B-bone
# ".001" halves need their names).
TOPOLOGY_FAMILIES = ["cmu_cc", "ue4", "ue5", "cmu_bvh", "bandai", "rigify_org"]


def family(name: str) -> Skeleton:
    spec, prefix, *_ = FAMILIES[name]
    return build(spec, prefix)


def roles_by_name(rig, skeleton: Skeleton) -> dict:
    """The detected roles as bone names, in the shape `expected` gives."""
    name = skeleton.names
    return {
        "pelvis": name[rig.pelvis],
        "spine": [name[b] for b in rig.spine],
        "chest": name[rig.chest],
        "neck": None if rig.neck is None else name[rig.neck],
        "head": name[rig.head],
        "left": {r: name[b] for r, b in rig.left.items()},
        "right": {r: name[b] for r, b in rig.right.items()},
    }


def renamed(skeleton: Skeleton, rest: np.ndarray | None = None) -> Skeleton:
    """The same skeleton with bones called b0, b1, ... (optionally another rest pose)."""
    return Skeleton(
        [f"b{i}" for i in range(len(skeleton.names))],
        skeleton.parents,
        skeleton.rest if rest is None else rest,
        skeleton.lengths,
    )


def transformed(skeleton: Skeleton, m: np.ndarray) -> Skeleton:
    """The skeleton moved by the 4x4 `m` (a rotation, or a mirror: then rest frames are re-handed)."""
    rest = m @ skeleton.rest
    if np.linalg.det(m[:3, :3]) < 0:
        rest[:, :3, 0] *= -1
    return Skeleton(skeleton.names, skeleton.parents, rest, skeleton.lengths)


def swapped_sides(roles: dict) -> dict:
    return {**roles, "left": roles["right"], "right": roles["left"]}


MIRROR_X = np.diag([-1.0, 1.0, 1.0, 1.0])


# --- every family by its names ----------------------------------------------------------------------


@pytest.mark.parametrize("name", FAMILIES)
def test_family_roles_by_name(name):
    skeleton = family(name)
    rig = detect_rig(skeleton)
    assert roles_by_name(rig, skeleton) == FAMILIES[name][3]
    assert find_rig_preset(skeleton) == FAMILIES[name][2]
    np.testing.assert_allclose(rig.up, [0, 0, 1], atol=0.05)
    np.testing.assert_allclose(rig.forward, [0, -1, 0], atol=0.05)
    assert not [n for n in rig.notes if "names put" in n]


@pytest.mark.parametrize("name", FAMILIES)
def test_patterns_alone_agree_with_presets(name):
    """With the preset unmatched (one centre bone renamed), names and topology give the same."""
    skeleton = family(name)
    rig = detect_rig(skeleton)
    names = list(skeleton.names)
    names[rig.pelvis] = "renamed_hips"
    other = Skeleton(names, skeleton.parents, skeleton.rest, skeleton.lengths)
    assert find_rig_preset(other) is None
    assert detect_rig(other).bones() == rig.bones()


@pytest.mark.parametrize("name", TOPOLOGY_FAMILIES)
def test_renamed_rig_by_topology_and_geometry(name):
    skeleton = family(name)
    rig = detect_rig(renamed(skeleton))
    assert rig.bones() == detect_rig(skeleton).bones()
    chosen = [
        skeleton.names[b] for key, b in rig.bones().items() if key != "neck"
    ]  # CC's neck is "NeckTwist01"
    assert not [
        n for n in chosen if any(w in n.lower() for w in ("twist", "share", "ik_", "index", "thumb", "eye"))
    ]


@pytest.mark.parametrize("name", TOPOLOGY_FAMILIES)
def test_mirrored_renamed_rig_swaps_sides(name):
    skeleton = family(name)
    mirrored = renamed(transformed(skeleton, MIRROR_X))
    assert roles_by_name(detect_rig(mirrored), skeleton) == swapped_sides(
        roles_by_name(detect_rig(skeleton), skeleton)
    )


def test_mirrored_named_rig_keeps_names_and_says_so():
    skeleton = transformed(family("mixamo"), MIRROR_X)
    rig = detect_rig(skeleton)
    assert skeleton.names[rig.left["foot"]] == "mixamorig:LeftFoot"
    assert any("names put the left leg on the right" in n for n in rig.notes)


@pytest.mark.parametrize(
    "axis, angle",
    [((1, 0, 0), 90.0), ((1, 0, 0), -90.0), ((0, 0, 1), 130.0), ((1, 2, 3), 77.0)],
)
def test_rotated_renamed_rig(axis, angle):
    """Y-up files, a rig facing +X, any rotation: up and handedness come from the geometry."""
    skeleton = family("cmu_cc")
    r = _rotation(axis, angle)
    rig = detect_rig(renamed(transformed(skeleton, r)))
    assert rig.bones() == detect_rig(skeleton).bones()
    np.testing.assert_allclose(rig.up, r[:3, :3] @ [0, 0, 1], atol=0.05)
    np.testing.assert_allclose(rig.forward, r[:3, :3] @ [0, -1, 0], atol=0.05)


def _rotation(axis, angle_deg: float) -> np.ndarray:
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    t = np.radians(angle_deg)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    m = np.eye(4)
    m[:3, :3] = np.eye(3) + np.sin(t) * k + (1 - np.cos(t)) * k @ k
    return m


def _collapsed_rest(skeleton: Skeleton) -> np.ndarray:
    """A rest pose that does not stand: every bone keeps its offset length but points along +Z
    (like the CMU/Character Creator BVH rest)."""
    rest = np.tile(np.eye(4), (len(skeleton.names), 1, 1))
    heads = skeleton.rest_heads
    for b, p in enumerate(skeleton.parents):
        if p >= 0:
            rest[b, :3, 3] = rest[p, :3, 3] + [0, 0, np.linalg.norm(heads[b] - heads[p])]
    rest[:, :3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]  # y axis along +Z
    return rest


def test_rest_that_does_not_stand_needs_a_pose_or_names():
    skeleton = family("bandai")
    lying = renamed(skeleton, _collapsed_rest(skeleton))
    with pytest.raises(RigError, match=r"cannot tell the left leg from the right.*pass pose="):
        detect_rig(lying)
    rig = detect_rig(lying, pose=skeleton.rest)
    assert rig.bones() == detect_rig(skeleton).bones()
    named = detect_rig(Skeleton(skeleton.names, skeleton.parents, lying.rest, skeleton.lengths))
    assert named.bones() == rig.bones() and named.up is None
    assert any("geometry not used" in n for n in named.notes)


def test_user_map_subset_is_completed():
    """One named bone per limb is enough to tell the sides when the geometry cannot."""
    skeleton = family("bandai")
    lying = renamed(skeleton, _collapsed_rest(skeleton))
    want = detect_rig(skeleton)
    subset = {"left_toe": lying.names[want.left["toe"]], "right_hand": lying.names[want.right["hand"]]}
    assert detect_rig(lying, rig_map=subset).bones() == want.bones()


def test_user_map_overrides_names():
    skeleton = family("mixamo")
    rig = detect_rig(skeleton, rig_map={"chest": "mixamorig:Spine1", "left_toe": "mixamorig:LeftToe_End"})
    assert skeleton.names[rig.chest] == "mixamorig:Spine1"
    assert [skeleton.names[b] for b in rig.spine] == ["mixamorig:Spine"]
    assert skeleton.names[rig.neck] == "mixamorig:Neck"  # the named neck, not the bone above the chest
    assert skeleton.names[rig.left["toe"]] == "mixamorig:LeftToe_End"
    assert skeleton.names[rig.left["clavicle"]] == "mixamorig:LeftShoulder"


def test_rig_map_round_trip():
    skeleton = renamed(family("cmu_cc"))
    rig = detect_rig(skeleton)
    again = detect_rig(skeleton, rig_map=rig.as_rig_map(skeleton))
    assert again.bones() == rig.bones()
    assert set(rig.as_rig_map(skeleton)) <= set(ROLE_KEYS)


def test_bones_flat_names():
    rig = detect_rig(family("ue5"))
    bones = rig.bones()
    assert [bones[f"spine_{i}"] for i in range(1, 5)] == rig.spine
    assert {k for k in bones if k.startswith("left_")} == {f"left_{r}" for r in SIDED_ROLES}
    assert len(set(bones.values())) == len(bones)


def _long_armed(tail: bool) -> Skeleton:
    """Bandai rig with arms twice as long (longer than the legs), optionally with a tail on the hips."""
    spec = BANDAI + ([("Tail", "Hips", "hip", "tail_tip")] if tail else [])
    skeleton = build(spec)
    rest, lengths = skeleton.rest.copy(), skeleton.lengths.copy()
    for s in "LR":
        arm = [skeleton.index(f"{n}_{s}") for n in ("UpperArm", "LowerArm", "Hand")]
        shoulder = skeleton.rest[arm[0], :3, 3]
        rest[arm, :3, 3] = shoulder + 2.0 * (skeleton.rest[arm, :3, 3] - shoulder)
        lengths[arm] *= 2.0
    return Skeleton(skeleton.names, skeleton.parents, rest, lengths)


def test_arms_are_the_pair_beside_the_head():
    """The longer pair is the arms here; the head chain at their junction says so."""
    skeleton = _long_armed(tail=False)
    assert detect_rig(renamed(skeleton)).bones() == detect_rig(skeleton).bones()


def test_up_tells_the_legs_when_the_structure_cannot():
    """With a tail on the hips both junctions carry a chain, so `up` decides: the legs are lower."""
    skeleton = _long_armed(tail=True)
    with pytest.raises(RigError, match=r"not a humanoid|missing role 'head'"):
        detect_rig(renamed(skeleton))
    rig = detect_rig(renamed(skeleton), up=np.array([0.0, 0.0, 2.0]))
    assert rig.bones() == detect_rig(skeleton).bones()


# --- rigs that are not (whole) humanoids -----------------------------------------------------------


def test_snake_is_not_a_humanoid():
    bones = [
        (f"b{i}", i - 1, np.array([0.0, 0.3 * i, 0.1]), np.array([0.0, 0.3 * i + 0.3, 0.1]))
        for i in range(10)
    ]
    with pytest.raises(RigError, match=r"missing role 'left_thigh'.*two pairs of mirror-image limbs.*has 0"):
        detect_rig(skeleton_of(bones))


def quadruped(tail: bool = False) -> Skeleton:
    """Four legs of three bones under a horizontal spine, a neck and head in front (facing -y), and
    with `tail` a tail from the pelvis."""
    p = {"pelvis": (0, 0.5, 1.0), "spine": (0, 0, 1.0), "chest": (0, -0.5, 1.0), "neck": (0, -0.8, 1.3)}
    p |= {"head": (0, -0.9, 1.5), "nose": (0, -1.2, 1.4), "tail": (0, 1.2, 0.8)}
    bones = [
        ("pelvis", "spine", -1),
        ("spine", "chest", 0),
        ("chest", "neck", 1),
        ("neck", "head", 2),
        ("head", "nose", 3),
    ]
    bones += [("pelvis", "tail", 0)] if tail else []
    for x in (0.2, -0.2):
        for y, parent in ((0.5, 0), (-0.5, 2)):
            joints = [(x, y, 1.0), (x, y - 0.05, 0.5), (x, y, 0.1), (x, y - 0.1, 0.0)]
            keys = [f"{k}{x}{y}" for k in ("hip", "knee", "hock", "hoof")]
            p |= dict(zip(keys, joints, strict=True))
            top = len(bones)
            bones += [(keys[0], keys[1], parent), (keys[1], keys[2], top), (keys[2], keys[3], top + 1)]
    points = {k: np.array(v, dtype=float) for k, v in p.items()}
    return skeleton_of([(f"b{i}", parent, points[h], points[t]) for i, (h, t, parent) in enumerate(bones)])


@pytest.mark.parametrize(
    "tail, message",
    [
        (False, "cannot tell the left leg from the right.*quadruped"),
        (True, "not a humanoid: the legs and the arms meet"),
    ],
)
def test_quadruped_is_not_a_humanoid(tail, message):
    with pytest.raises(RigError, match=message):
        detect_rig(quadruped(tail))


def without(skeleton: Skeleton, *words: str) -> Skeleton:
    """The skeleton without bones whose name contains any of `words`, nor their descendants."""
    keep: list[int] = []
    for b, name in enumerate(skeleton.names):
        p = skeleton.parents[b]
        if not any(w in name for w in words) and (p < 0 or p in keep):
            keep.append(b)
    parents = [keep.index(skeleton.parents[b]) if skeleton.parents[b] >= 0 else -1 for b in keep]
    return Skeleton([skeleton.names[b] for b in keep], parents, skeleton.rest[keep], skeleton.lengths[keep])


def test_one_legged_rig_names_the_missing_leg():
    skeleton = without(family("mixamo"), "RightUpLeg")
    with pytest.raises(RigError, match=r"missing role 'right_thigh'.*two pairs of mirror-image limbs.*has 1"):
        detect_rig(skeleton)


@pytest.mark.parametrize("rename", [False, True])
def test_rig_without_feet_names_the_missing_foot(rename):
    skeleton = without(family("mixamo"), "Foot", "Toe")
    with pytest.raises(RigError, match="missing role 'left_foot'"):
        detect_rig(renamed(skeleton) if rename else skeleton)


@pytest.mark.parametrize("rename", [False, True])
def test_feet_without_toes(rename):
    skeleton = without(family("bandai"), "Toes")
    rig = detect_rig(renamed(skeleton) if rename else skeleton)
    assert "toe" not in rig.left and "toe" not in rig.right
    assert skeleton.names[rig.left["foot"]] == "Foot_L"
    assert skeleton.names[rig.right["foot"]] == "Foot_R"


def test_head_on_the_chest_has_no_neck():
    spec = [
        (n, "Chest" if n == "Head" else p, "neck" if n == "Head" else h, t)
        for n, p, h, t in BANDAI
        if n != "Neck"
    ]
    rig = detect_rig(renamed(build(spec)))
    assert rig.neck is None and "neck" not in rig.bones()


# --- rig maps and presets -----------------------------------------------------------------------------


def test_rig_map_errors_name_the_key():
    skeleton = family("bandai")
    with pytest.raises(RigError, match="unknown role 'left_knee'"):
        detect_rig(skeleton, rig_map={"left_knee": "LowerLeg_L"})
    with pytest.raises(RigError, match="left_foot = 'Ankle_L' is not a bone"):
        detect_rig(skeleton, rig_map={"left_foot": "Ankle_L"})
    with pytest.raises(RigError, match=r"'left_shin' \('LowerLeg_R'\) is not below 'left_thigh'"):
        detect_rig(skeleton, rig_map={"left_shin": "LowerLeg_R"})
    with pytest.raises(RigError, match=r"'neck' \('Spine'\) is not between"):
        detect_rig(skeleton, rig_map={"neck": "Spine"})


def test_presets_load_and_match_their_family():
    assert set(rig_preset_names()) == {"bandai", "cmu_cc", "cmu_bvh", "mixamo", "rigify", "ue_mannequin"}
    for name in rig_preset_names():
        bones = load_rig_map(name)
        assert bones and set(bones) <= set(ROLE_KEYS)
    assert find_rig_preset(renamed(family("bandai"))) is None


def test_preset_schema_names_a_wrong_key(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('[bones]\nhead = "Head"\nleft_knee = "LowerLeg_L"\n', encoding="utf-8")
    with pytest.raises(PresetError, match=r"bones.left_knee"):
        load_rig_map(str(path))
    path.write_text("[bones]\nhead = 3\n", encoding="utf-8")
    with pytest.raises(PresetError, match=r"bones.head"):
        load_rig_map(str(path))
    with pytest.raises(PresetError, match=r"no rig preset 'nope'.*available: bandai"):
        load_rig_map("nope")


def test_user_map_file_subset(tmp_path):
    skeleton = family("bandai")
    path = tmp_path / "mine.toml"
    path.write_text('description = "mine"\n[bones]\nchest = "Spine"\n', encoding="utf-8")
    rig = detect_rig(skeleton, rig_map=load_rig_map(str(path)))
    assert skeleton.names[rig.chest] == "Spine" and rig.spine == []
    assert skeleton.names[rig.neck] == "Neck"


# --- the shared real clips ------------------------------------------------------------------------------


def _import_bvh(path: Path) -> tuple[Skeleton, np.ndarray]:
    """Skeleton (rest from Bone.matrix_local) and the armature-space pose at the first frame."""
    bpy = pytest.importorskip("bpy")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_anim.bvh(filepath=str(path), rotate_mode="NATIVE")
    obj = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    bones = list(obj.data.bones)
    names = [b.name for b in bones]
    parents = [names.index(b.parent.name) if b.parent else -1 for b in bones]
    skeleton = Skeleton(
        names, parents, np.array([b.matrix_local for b in bones]), np.array([b.length for b in bones])
    )
    bpy.context.scene.frame_set(bpy.context.scene.frame_start)
    return skeleton, np.array([obj.pose.bones[n].matrix for n in names])


REAL = {
    "bandai_1_walk_normal_001.bvh": "bandai",
    "bandai_2_walk-turn-left_normal_001.bvh": "bandai",
    "cmu_07_01_walk.bvh": "cmu_cc",
    "cmu_06_10_dribble_left_turns.bvh": "cmu_cc",
}


@pytest.mark.parametrize("clip", REAL)
def test_real_clip(clip):
    path = MOCAP / clip
    if not path.is_file():
        pytest.skip(f"shared mocap clip not found: {path}")
    skeleton, pose = _import_bvh(path)
    rig = detect_rig(skeleton)
    assert rig.as_rig_map(skeleton) == load_rig_map(REAL[clip])  # every role of the preset, no more
    assert rig.up is None  # these BVH rest poses do not stand
    posed = detect_rig(skeleton, pose=pose)
    assert posed.bones() == rig.bones()
    assert posed.up @ [0, 0, 1] > 0.95  # Blender's importer turns the Y-up files Z-up
    assert not [n for n in posed.notes if "names put" in n]  # names agree with the geometry
    assert detect_rig(renamed(skeleton), pose=pose).bones() == rig.bones()
    with pytest.raises(RigError, match="cannot tell the left"):
        detect_rig(renamed(skeleton))
