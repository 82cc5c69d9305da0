"""The simulated character (paper 4.1): a Pinocchio model of a mocap armature, in metres, z up.

Frames and units. The model world is Blender's world scaled to metres (both are z up, so
`world_to_model` is a pure scaling); `armature_to_model = world_to_model @ motion.world` maps
armature space to it and `scale` converts armature units to metres.

Segments. Each body of the model is a *segment*: a joint bone (its head is the joint centre, its
pose frame is the body frame) and the bones folded into it (extra spine and neck bones, twist,
share, finger, toe-digit and face bones), each held at its mean pose over the clip. A bone belongs
to the segment of its nearest ancestor joint bone; ancestors of the pelvis belong to none (the free
flyer carries their motion). Joints: free flyer at the pelvis; universal (2-DOF) lower back, neck
and ankles (the ankle's two principal axes over the clip: a hinge ankle turned the mocap's foot
bones enough to read as skate); hinges at the knees and toes; spherical elsewhere: 48 DOF with
clavicles and toes.

Joint frames come from the clip. A joint's zero is its segment's mean rotation relative to the
parent over the clip (so the neutral configuration is the clip's average pose); its axes are the
principal axes of those rotations about the mean (a hinge: the first, the bend axis; a universal
joint: the first two). Each axis points along whichever anatomical direction of the neutral pose
(left, forward, up) it is nearest, so hinges turn about the character's left: positive angles
flex the knee and point the foot and the toes down.

A segment's world rotation in a frame is its joint bone's, or, when folded bones lie between its
joint and what it carries (a multi-bone spine, a pelvis bone under the hips), the rotation that
best fits (least squares) those bones' heads and axes and the heads of its child joints.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from scipy.spatial.transform import Rotation

from .anthropometry import Anthropometry, load_anthropometry, segment_inertia
from .foot_plate import FootPlate, PlateGrid, attach_plate, plate_grid
from .motion import Motion, Skeleton, quaternion_matrices
from .presets import PRESETS_DIR, Field, check_preset, load_preset, merged
from .rig import RigError, RigMap

DEFAULT_PRESET = PRESETS_DIR / "character" / "default.toml"

SCHEMA: dict[str, Any] = {
    "total_mass": Field(float, low=1.0),
    "sex": Field(str, choices=("male", "female")),
    "units": {
        "scale": Field(float, low=0.0),
        "typical_stature": Field(float, low=0.1),
        "min_stature": Field(float, low=0.1),
        "max_stature": Field(float, low=0.1),
        "candidates": Field(list, item=float),
    },
    "segments": {
        "shoulder_girdle_share": Field(float, low=0.0, high=0.4),
        "toe_share": Field(float, low=0.01, high=0.5),
    },
    "foot": {
        "width": Field(float, low=0.01, high=0.3),
        "heel_behind_ankle": Field(float, low=0.0, high=0.3),
        "toe_length": Field(float, low=0.0, high=0.3),
        "min_toe_bone": Field(float, low=0.0),
        "sole_below_ball": Field(float, low=0.0, high=0.2),
        "grid_length": Field(int, low=2, high=50),
        "grid_width": Field(int, low=2, high=50),
        "stance_fraction": Field(float, low=0.05, high=1.0),
        "ground_percentile": Field(float, low=0.0, high=100.0),
    },
    "reference": {"window": Field(float, low=0.0), "order": Field(int, low=1, high=6)},
}

SIDES = ("left", "right")
# (rig role, body suffix, joint suffix, joint kind) from the trunk outwards; roles in () may be absent
_LEG = (
    ("thigh", "thigh", "hip", "spherical"),
    ("shin", "shin", "knee", "hinge"),
    ("foot", "foot", "ankle", "universal"),
)
_ARM = (
    ("upper_arm", "upper_arm", "shoulder", "spherical"),
    ("forearm", "forearm", "elbow", "spherical"),
    ("hand", "hand", "wrist", "spherical"),
)
_SMALL_MOTION = np.deg2rad(2.0)  # rms rotation [rad] under which a joint's axes are anatomical, not fitted
_DEGENERATE = 0.3  # a bone shorter than this share of its segment's table length does not point anywhere


@dataclass
class Segment:
    """One body and the joint that carries it; geometry in metres, in the parent's body frame."""

    name: str  # body name, e.g. "left_shin"
    joint: str  # joint name, e.g. "left_knee"
    kind: str  # "free", "universal", "hinge" or "spherical"
    bone: int  # joint bone: its head is the joint centre, its pose frame is the body frame
    parent: int  # index of the parent segment, -1 for the pelvis
    roles: list[int] = field(default_factory=list)  # other rig bones of this body (spine, chest, head)
    bones: list[int] = field(default_factory=list)  # every bone folded in, the joint bone first
    shape: list[int] = field(default_factory=list)  # folded bones that place its roles and child joints
    placement: np.ndarray = field(default_factory=lambda: np.eye(4))  # joint frame in parent body frame
    axes: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # hinge/universal axes, joint frame
    fit: ShapeFit | None = None  # how the body's rotation is fitted when it has shape bones
    joint_id: int = 0
    frame_id: int = 0  # body frame
    mass: float = 0.0  # [kg]


@dataclass(frozen=True)
class ShapeFit:
    """Vectors of a folded segment's rotation fit, body frame [m]: heads of `points` bones
    (P,) at `points_body` (P, 3) from the joint centre, and frames `axes_body` (A, 3, 3) of the
    `axes` bones, weighted by `size` [m]."""

    points: np.ndarray
    points_body: np.ndarray
    axes: np.ndarray
    axes_body: np.ndarray
    size: float


@dataclass(frozen=True)
class BoneLink:
    """Where a bone went: its segment (None for bones outside, e.g. ancestors of the pelvis), and
    whether it drives that segment's joint ("joint"), is folded into it ("member") or is "outside"
    (its keys are not simulated); `frame` is its Pinocchio frame `bone:<name>` (-1 outside)."""

    segment: str | None
    kind: str
    frame: int


@dataclass
class Character:
    """The Pinocchio model of an armature and everything needed to map the armature onto it."""

    model: pin.Model
    segments: list[Segment]  # in model order: segment i is carried by joint segments[i].joint_id
    skeleton: Skeleton
    bone_map: dict[str, BoneLink]
    feet: dict[str, FootPlate]  # "left", "right"
    scale: float  # armature units -> metres
    world_to_model: np.ndarray  # (4, 4) Blender world -> model world (a scaling)
    armature_to_model: np.ndarray  # (4, 4) armature space -> model world
    stature: float  # [m], estimated from the legs
    total_mass: float  # [kg]
    ground_height: float  # [m], model-world z of the floor the clip stands on
    settings: dict[str, Any]  # the checked preset with the caller's overrides
    bone_offsets: np.ndarray  # (B, 4, 4) bone head frame (rest, mean location) in its parent's frame [m]
    bone_in_body: np.ndarray  # (B, 4, 4) bone frame in its segment's body frame [m] (NaN outside)

    @property
    def dof(self) -> int:
        """Velocity dimension, free flyer included."""
        return self.model.nv

    @property
    def joint_names(self) -> list[str]:
        return [s.joint for s in self.segments]

    @property
    def masses(self) -> dict[str, float]:
        """Mass per body [kg]."""
        return {s.name: s.mass for s in self.segments}

    def segment(self, name: str) -> Segment:
        """The segment whose body or joint is called `name`."""
        for s in self.segments:
            if name in (s.name, s.joint):
                return s
        raise KeyError(f"no body or joint named {name!r}; bodies: {[s.name for s in self.segments]}")


def character_settings(settings: dict | None = None, path: str | Path = DEFAULT_PRESET) -> dict[str, Any]:
    """The preset at `path` with `settings` (same layout, any subset of keys) laid over it, checked."""
    base = load_preset(path, SCHEMA, "character")
    return check_preset(merged(base, settings or {}), SCHEMA, "character settings")


def build_character(
    motion: Motion,
    rig: RigMap,
    total_mass: float | None = None,
    settings: dict | None = None,
    segment_inertias: dict[str, tuple[float, np.ndarray, np.ndarray]] | None = None,
) -> Character:
    """Build the simulated character of `motion`'s armature, with bones given roles by `rig` (a RigMap).

    `total_mass` [kg] defaults to the preset's (70 kg). `settings` overrides presets/character/default.toml.
    `segment_inertias` replaces the anthropometric table: bone name -> (weight, com (3,), inertia
    (3, 3)), com and inertia about it in armature space at rest (armature units), the inertia for a
    density at which the piece's mass equals its weight (e.g. volume and inertia of a mesh piece at
    unit density). Masses are shared in proportion to the weights; every segment needs a piece.
    """
    settings = character_settings(settings)
    if total_mass is not None:
        settings["total_mass"] = float(total_mass)
    table = load_anthropometry(settings["sex"])
    sk = motion.skeleton
    segments = _segments_from_rig(sk, rig)
    owner = _assign_bones(sk, segments)

    world_scale = _uniform_scale(motion.world)
    unit, stature = _units(sk, segments, world_scale, settings["units"], table)
    world_to_model = np.diag([unit, unit, unit, 1.0])
    armature_to_model = world_to_model @ motion.world
    scale = unit * world_scale
    frames = _bone_frames(motion, armature_to_model, scale)

    offsets = _bone_offsets(sk, motion.locations.mean(axis=0), scale)
    mean_rot = np.array(
        [_mean_rotation(quaternion_matrices(motion.rotations[:, b])) for b in range(len(sk.names))]
    )
    in_body = _bone_in_body(sk, segments, owner, offsets, mean_rot)
    rotations = _set_placements(segments, sk, offsets, in_body, frames)  # (F, S, 3, 3) segment rotations

    neutral = _neutral_frames(segments)
    anatomy = _anatomical_axes(segments, neutral)
    local = joint_rotations(segments, rotations)
    for i, s in enumerate(segments):
        s.axes = _joint_axes(s, local[:, i], (neutral[s.parent] @ s.placement)[:3, :3], anatomy)

    grids, toe_in_foot = _foot_grids(segments, sk, frames, rotations, motion.fps, settings["foot"], scale)
    if segment_inertias is None:
        world_pieces = _table_pieces(
            segments, neutral, anatomy, grids, in_body, table, settings, stature, sk, scale
        )
        pieces = {
            name: [_to_body(p, neutral[_index(segments, name)]) for p in ps]
            for name, ps in world_pieces.items()
        }
    else:
        pieces = _mesh_pieces(segment_inertias, sk, segments, owner, in_body, scale, settings["total_mass"])
    model = _pin_model(segments, pieces, motion.name)
    bone_map = _bone_frames_in_model(model, sk, segments, owner, in_body)
    feet = {}
    for side in SIDES:
        foot, toe = _find(segments, f"{side}_foot"), _find(segments, f"{side}_toe")
        feet[side] = attach_plate(
            model,
            side,
            grids[side],
            (foot.joint_id, foot.frame_id),
            None if toe is None else (toe.joint_id, toe.frame_id),
            toe_in_foot.get(side),
        )
    character = Character(
        model=model,
        segments=segments,
        skeleton=sk,
        bone_map=bone_map,
        feet=feet,
        scale=scale,
        world_to_model=world_to_model,
        armature_to_model=armature_to_model,
        stature=stature,
        total_mass=settings["total_mass"],
        ground_height=0.0,
        settings=settings,
        bone_offsets=offsets,
        bone_in_body=in_body,
    )
    character.ground_height = _ground_height(character, frames, rotations)
    return character


def bone_frames(character: Character, motion: Motion) -> np.ndarray:
    """(F, B, 4, 4) every bone's pose frame in the model world: orthonormal axes, head in metres."""
    if motion.skeleton.names != character.skeleton.names:
        raise ValueError("the motion's skeleton is not the one the character was built from")
    return _bone_frames(motion, character.armature_to_model, character.scale)


def segment_rotations(segments: list[Segment], frames: np.ndarray) -> np.ndarray:
    """(F, S, 3, 3) world rotation of each segment's body in each frame of bone `frames` (F, B, 4, 4).

    A segment without folded shape bones turns with its joint bone; one with them gets the rotation
    R minimising sum |R u_i - v_i|^2 over the body-frame vectors u_i (shape bones' and child joints'
    heads from the joint centre, shape and joint bones' axes times the segment's size) and their
    world counterparts v_i (Wahba's problem, solved by SVD).
    """
    n_frames = frames.shape[0]
    out = np.empty((n_frames, len(segments), 3, 3))
    fitted, problems = [], []
    for i, s in enumerate(segments):
        if not s.shape:
            out[:, i] = frames[:, s.bone, :3, :3]
            continue
        fit = s.fit
        heads = frames[:, fit.points][..., :3, 3] - frames[:, s.bone, None, :3, 3]
        h = np.einsum("fpi,pj->fij", heads, fit.points_body)
        h += fit.size**2 * np.einsum("faik,ajk->fij", frames[:, fit.axes][..., :3, :3], fit.axes_body)
        fitted.append(i)
        problems.append(h)
    if fitted:  # one batched SVD for all of them
        out[:, fitted] = _project_rotations(np.stack(problems, axis=1))
    return out


def joint_rotations(segments: list[Segment], rotations: np.ndarray) -> np.ndarray:
    """(F, S, 3, 3) each joint's rotation from its zero, from segment world rotations (F, S, 3, 3):
    the body frame in the joint frame (the parent body frame times the placement). For the free
    flyer this is the pelvis' world rotation."""
    out = np.empty_like(rotations)
    for i, s in enumerate(segments):
        if s.parent < 0:
            out[:, i] = rotations[:, i]
        else:
            joint = rotations[:, s.parent] @ s.placement[:3, :3]
            out[:, i] = np.swapaxes(joint, -1, -2) @ rotations[:, i]
    return out


def kinematic_model(character: Character) -> tuple[pin.Model, list[int]]:
    """A model with a joint at every bone the character's joints and shapes depend on (free flyer at
    the pelvis, spherical elsewhere, no inertia), and the bone index of each of its joints.

    Its configuration is the bones' own rotations (`reference.kinematic_configuration`): it
    reproduces the armature exactly, where the simulated model folds and projects. For checks and
    for reading the mocap's exact bone frames in the model world."""
    segs, sk = character.segments, character.skeleton
    bones = sorted({s.bone for s in segs} | {b for s in segs for b in s.shape})
    model = pin.Model()
    joint_of: dict[int, int] = {}
    for b in bones:
        if b == segs[0].bone:
            joint_of[b] = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), sk.names[b])
            continue
        parent = int(sk.parents[b])
        placement = character.bone_offsets[b]
        joint_of[b] = model.addJoint(
            joint_of[parent], pin.JointModelSpherical(), pin.SE3(placement), sk.names[b]
        )
    return model, bones


# -- structure -----------------------------------------------------------------------------------


def _segments_from_rig(sk: Skeleton, rig: RigMap) -> list[Segment]:
    segments: list[Segment] = []

    def add(name: str, joint: str, kind: str, bone: int, parent: int, roles=()) -> int:
        segments.append(Segment(name, joint, kind, int(bone), parent, roles=[int(r) for r in roles]))
        return len(segments) - 1

    pelvis = add("pelvis", "root", "free", rig.pelvis, -1)
    for side in SIDES:
        parent, roles = pelvis, getattr(rig, side)
        for role, body, joint, kind in _LEG:
            parent = add(f"{side}_{body}", f"{side}_{joint}", kind, _role(roles, role, side), parent)
        if roles.get("toe") is not None:
            add(f"{side}_toe", f"{side}_toes", "hinge", roles["toe"], parent)
    spine = [int(b) for b in rig.spine]
    torso_bone, torso_roles = (spine[0], [*spine[1:], rig.chest]) if spine else (rig.chest, [])
    torso = add("torso", "lower_back", "universal", torso_bone, pelvis, torso_roles)
    neck = getattr(rig, "neck", None)
    add(
        "head",
        "neck",
        "universal",
        rig.head if neck is None else neck,
        torso,
        [] if neck is None else [rig.head],
    )
    for side in SIDES:
        parent, roles = torso, getattr(rig, side)
        if roles.get("clavicle") is not None:
            parent = add(f"{side}_clavicle", f"{side}_shoulder_girdle", "spherical", roles["clavicle"], torso)
        for role, body, joint, kind in _ARM:
            parent = add(f"{side}_{body}", f"{side}_{joint}", kind, _role(roles, role, side), parent)
    _check_tree(sk, segments)
    return segments


def _role(roles: dict, role: str, side: str) -> int:
    if roles.get(role) is None:
        raise RigError(f"the rig map has no {side} {role}: the character needs one")
    return int(roles[role])


def _check_tree(sk: Skeleton, segments: list[Segment]) -> None:
    used = [s.bone for s in segments] + [r for s in segments for r in s.roles]
    if len(set(used)) != len(used):
        raise RigError("the rig map gives one bone two roles")
    for s in segments:
        if s.parent >= 0 and not _descends(sk, s.bone, segments[s.parent].bone):
            names = sk.names[s.bone], sk.names[segments[s.parent].bone]
            raise RigError(
                f"bone {names[0]!r} ({s.name}) is not below {names[1]!r} ({segments[s.parent].name})"
            )
        for r in s.roles:
            if not _descends(sk, r, s.bone):
                raise RigError(f"bone {sk.names[r]!r} is not below {sk.names[s.bone]!r} ({s.name})")


def _descends(sk: Skeleton, bone: int, ancestor: int) -> bool:
    while bone >= 0:
        bone = int(sk.parents[bone])
        if bone == ancestor:
            return True
    return False


def _assign_bones(sk: Skeleton, segments: list[Segment]) -> np.ndarray:
    """Owner segment per bone (-1 outside); fills each segment's `bones` and `shape`."""
    joint_bones = {s.bone: i for i, s in enumerate(segments)}
    owner = np.full(len(sk.names), -1)
    for b in range(len(sk.names)):
        p = int(sk.parents[b])
        owner[b] = joint_bones[b] if b in joint_bones else (owner[p] if p >= 0 else -1)
    for i, s in enumerate(segments):
        s.bones = [s.bone] + [b for b in range(len(sk.names)) if owner[b] == i and b != s.bone]
        targets = [*s.roles, *(c.bone for c in segments if c.parent == i)]
        shape: set[int] = set()
        for t in targets:
            b = t if t in s.roles else int(sk.parents[t])
            while b != s.bone:
                shape.add(b)
                b = int(sk.parents[b])
        s.shape = sorted(shape)
    for s in segments:
        if s.parent >= 0 and owner[int(sk.parents[s.bone])] != s.parent:
            raise RigError(f"bone {sk.names[s.bone]!r} ({s.name}) hangs from another simulated segment")
    return owner


# -- units and frames ----------------------------------------------------------------------------


def _uniform_scale(world: np.ndarray) -> float:
    s = float(np.cbrt(abs(np.linalg.det(world[:3, :3]))))
    if s <= 0 or not np.allclose(world[:3, :3].T @ world[:3, :3], s * s * np.eye(3), atol=1e-6 * s * s):
        raise ValueError("the armature object is sheared or scaled unevenly: apply its scale first")
    return s


def _units(sk: Skeleton, segments: list[Segment], world_scale: float, units: dict, table: Anthropometry):
    """(Blender world units -> metres, stature [m]) from the rest skeleton: the trunk (mid-hip to
    neck joint) and the legs (hip to knee to ankle) over their share of stature in the table."""
    heads = sk.rest_heads
    bone = {s.name: s.bone for s in segments}
    mid_hip = 0.5 * (heads[bone["left_thigh"]] + heads[bone["right_thigh"]])
    measured = np.linalg.norm(heads[bone["head"]] - mid_hip)
    for side in SIDES:
        hip, knee, ankle = (heads[bone[f"{side}_{b}"]] for b in ("thigh", "shin", "foot"))
        measured += 0.5 * (np.linalg.norm(knee - hip) + np.linalg.norm(ankle - knee))
    rows = ("lower_trunk", "middle_trunk", "upper_trunk", "thigh", "shank")
    share = sum(table.rows[r].length for r in rows) / table.stature
    stature = float(measured) * world_scale / share
    if units["scale"] > 0:
        return units["scale"], stature * units["scale"]
    best = min(units["candidates"], key=lambda c: abs(np.log(stature * c / units["typical_stature"])))
    if units["min_stature"] <= stature * best <= units["max_stature"]:
        return best, stature * best
    return units["typical_stature"] / stature, units["typical_stature"]


def _bone_frames(motion: Motion, armature_to_model: np.ndarray, scale: float) -> np.ndarray:
    frames = armature_to_model @ motion.pose_matrices()
    frames[..., :3, :3] /= scale
    return frames


def _bone_offsets(sk: Skeleton, locations: np.ndarray, scale: float) -> np.ndarray:
    """Each bone's frame before its rotation, in its parent's frame (armature space for roots) [m]."""
    out = np.empty_like(sk.rest)
    for b, p in enumerate(sk.parents):
        local = sk.rest[b] if p < 0 else np.linalg.inv(sk.rest[p]) @ sk.rest[b]
        local = local.copy()
        local[:3, 3] += local[:3, :3] @ locations[b]
        local[:3, 3] *= scale
        out[b] = local
    return out


def _bone_in_body(sk, segments, owner, offsets, mean_rot) -> np.ndarray:
    out = np.full((len(sk.names), 4, 4), np.nan)
    joint_bones = {s.bone for s in segments}
    for b in range(len(sk.names)):
        if owner[b] < 0:
            continue
        if b in joint_bones:
            out[b] = np.eye(4)
        else:
            rot = np.eye(4)
            rot[:3, :3] = mean_rot[b]
            out[b] = out[int(sk.parents[b])] @ offsets[b] @ rot
    return out


def _set_placements(segments, sk, offsets, in_body, frames) -> np.ndarray:
    """Joint placements (zero = clip-mean relative rotation) and the shape fits of folded segments;
    returns the segments' world rotations (F, S, 3, 3) (`segment_rotations`, which the placements
    do not change)."""
    for i, s in enumerate(segments):
        if s.shape:
            children = [c.bone for c in segments if c.parent == i]
            points = [*s.shape, *children]
            points_body = [in_body[b][:3, 3] for b in s.shape] + [
                (in_body[int(sk.parents[c])] @ offsets[c])[:3, 3] for c in children
            ]
            s.fit = ShapeFit(
                points=np.array(points),
                points_body=np.array(points_body),
                axes=np.array([s.bone, *s.shape]),
                axes_body=np.array([in_body[b][:3, :3] for b in (s.bone, *s.shape)]),
                size=max(0.05, max(float(np.linalg.norm(p)) for p in points_body)),
            )
        if s.parent >= 0:
            s.placement = in_body[int(sk.parents[s.bone])] @ offsets[s.bone]
    rotations = segment_rotations(segments, frames)
    local = joint_rotations(segments, rotations)
    for i, s in enumerate(segments[1:], start=1):
        s.placement = s.placement.copy()
        s.placement[:3, :3] = s.placement[:3, :3] @ _mean_rotation(local[:, i])
    return rotations


def _neutral_frames(segments: list[Segment]) -> np.ndarray:
    """(S, 4, 4) body frames at the neutral configuration, pelvis at the origin."""
    out = np.empty((len(segments), 4, 4))
    for i, s in enumerate(segments):
        out[i] = np.eye(4) if s.parent < 0 else out[s.parent] @ s.placement
    return out


def _anatomical_axes(segments: list[Segment], neutral: np.ndarray) -> np.ndarray:
    """(3, 3) columns left, forward, up of the neutral pose (pelvis-to-neck up, hip-to-hip left)."""
    left = neutral[_index(segments, "left_thigh"), :3, 3] - neutral[_index(segments, "right_thigh"), :3, 3]
    mid_hip = 0.5 * (
        neutral[_index(segments, "left_thigh"), :3, 3] + neutral[_index(segments, "right_thigh"), :3, 3]
    )
    up = neutral[_index(segments, "head"), :3, 3] - mid_hip
    up /= np.linalg.norm(up)
    left -= up * (left @ up)
    left /= np.linalg.norm(left)
    return np.column_stack([left, np.cross(left, up), up])


def _joint_axes(s: Segment, local: np.ndarray, joint_world: np.ndarray, anatomy: np.ndarray) -> np.ndarray:
    """Hinge or universal axes (k, 3) in the joint frame: principal axes of the joint's rotations
    `local` (F, 3, 3) over the clip; `joint_world` is the joint frame's neutral-pose rotation."""
    count = {"hinge": 1, "universal": 2}.get(s.kind, 0)
    if count == 0:
        return np.zeros((0, 3))
    w = Rotation.from_matrix(local).as_rotvec()
    values, vectors = np.linalg.eigh(w.T @ w / len(w))
    order = np.argsort(values)[::-1]
    if values[order[count - 1]] < _SMALL_MOTION**2:
        # too little motion to tell the bend axis: anatomical left (then forward)
        axes = (joint_world.T @ anatomy[:, :count]).T
    else:
        axes = vectors[:, order[:count]].T
    oriented = []
    for a in axes:
        world = joint_world @ a
        nearest = np.argmax(np.abs(anatomy.T @ world))
        oriented.append(a * np.sign(anatomy[:, nearest] @ world))
    return np.array(oriented)


def _foot_grids(segments, sk, frames, rotations, fps, foot_settings, scale):
    """Per side the plate grid in the foot frame and the toe's frame in the foot's at stance
    (`rotations` (F, S, 3, 3): the segments' world rotations)."""
    grids: dict[str, PlateGrid] = {}
    toe_in_foot: dict[str, np.ndarray] = {}
    for side in SIDES:
        fi = _index(segments, f"{side}_foot")
        foot = segments[fi]
        ankle = frames[:, foot.bone, :3, 3]
        speed = np.linalg.norm(np.gradient(ankle, axis=0), axis=1) * fps
        stance = np.argsort(speed)[: max(3, int(foot_settings["stance_fraction"] * len(speed)))]
        up = rotations[stance, fi, 2, :].mean(axis=0)  # world z seen from the foot: rows of R
        toe = _find(segments, f"{side}_toe")
        tip = None
        if toe is not None:
            ti = segments.index(toe)
            relative = np.swapaxes(rotations[stance, fi], -1, -2) @ rotations[stance, ti]
            pose = np.eye(4)
            pose[:3, :3] = _mean_rotation(relative)
            pose[:3, 3] = toe.placement[:3, 3]
            toe_in_foot[side] = pose
            ball = toe.placement[:3, 3]
            toe_bone = sk.lengths[toe.bone] * scale
            if toe_bone >= foot_settings["min_toe_bone"]:
                tip = (pose @ np.array([0.0, toe_bone, 0.0, 1.0]))[:3]
        else:
            ball = np.array([0.0, sk.lengths[foot.bone] * scale, 0.0])
        grids[side] = plate_grid(ball, up, foot_settings, tip)
    return grids, toe_in_foot


def _ground_height(character: Character, frames: np.ndarray, rotations: np.ndarray) -> float:
    """Floor height [m]: a low percentile (`foot.ground_percentile`) over frames of the lowest plate
    point of either foot (a foot is down in most frames of a clip, so it lands on stance frames);
    `rotations` (F, S, 3, 3) are the segments' world rotations."""
    joint_segment = {s.joint_id: i for i, s in enumerate(character.segments)}
    lowest = np.full(frames.shape[0], np.inf)
    for plate in character.feet.values():
        for joint, local in zip(plate.joints, plate.local, strict=True):
            i = joint_segment[int(joint)]
            z = rotations[:, i, 2, :] @ local + frames[:, character.segments[i].bone, 2, 3]
            lowest = np.minimum(lowest, z)
    return float(np.percentile(lowest, character.settings["foot"]["ground_percentile"]))


# -- masses --------------------------------------------------------------------------------------


def _table_pieces(
    segments, neutral, anatomy, grids, in_body, table: Anthropometry, settings, stature, sk, scale
):
    """Per body a list of (mass, com, inertia) in the neutral-pose world, from the table.

    Landmarks: the hip joints' mid-point and the neck joint (cervicale) bound the trunk, split into
    lower (pelvis), middle and upper trunk (torso) in the table's length ratios; the vertex and
    third metacarpale lie one table length (scaled by stature) beyond the neck and wrist joints;
    the foot runs from the plate's heel to its toe tip.
    """
    rows, share = table.rows, settings["segments"]
    total = settings["total_mass"] / sum(table.mass_fractions().values())
    pos = {s.name: neutral[i, :3, 3] for i, s in enumerate(segments)}
    forward, up = anatomy[:, 1], anatomy[:, 2]
    pieces: dict[str, list] = {s.name: [] for s in segments}

    def add(body: str, row: str, fraction: float, origin, end, sagittal=forward) -> None:
        mass = total * rows[row].mass_fraction * fraction
        com, inertia = segment_inertia(rows[row], mass, origin, end, sagittal)
        pieces[body].append((mass, com, inertia))

    mid_hip = 0.5 * (pos["left_thigh"] + pos["right_thigh"])
    cervicale = pos["head"]
    trunk = np.cumsum([rows[r].length for r in ("lower_trunk", "middle_trunk", "upper_trunk")])
    omphalion, xiphion = (mid_hip + (cervicale - mid_hip) * t / trunk[-1] for t in trunk[:2])
    add("pelvis", "lower_trunk", 1.0, omphalion, mid_hip)
    add("torso", "middle_trunk", 1.0, xiphion, omphalion)
    clavicles = [side for side in SIDES if f"{side}_clavicle" in pieces]
    add("torso", "upper_trunk", 1.0 - share["shoulder_girdle_share"] * len(clavicles), cervicale, xiphion)

    head_length = rows["head"].length * stature / table.stature
    head = _index(segments, "head")
    crown = [(neutral[head] @ in_body[b])[:3, 3] - cervicale for b in segments[head].roles]
    head_dir = crown[0] if crown and np.linalg.norm(crown[0]) > 0.1 * head_length else up
    add("head", "head", 1.0, cervicale + head_dir / np.linalg.norm(head_dir) * head_length, cervicale)

    hand_length = rows["hand"].length * stature / table.stature
    for side in SIDES:
        p = {k: pos[f"{side}_{k}"] for k in ("upper_arm", "forearm", "hand", "thigh", "shin", "foot")}
        if side in clavicles:
            mass = total * rows["upper_trunk"].mass_fraction * share["shoulder_girdle_share"]
            pieces[f"{side}_clavicle"].append(_rod(mass, pos[f"{side}_clavicle"], p["upper_arm"], 0.03))
        add(f"{side}_upper_arm", "upper_arm", 1.0, p["upper_arm"], p["forearm"])
        add(f"{side}_forearm", "forearm", 1.0, p["forearm"], p["hand"])
        hand = _index(segments, f"{side}_hand")
        # a hand bone that is too short (a BVH end joint) says nothing: carry on along the forearm
        long_enough = sk.lengths[segments[hand].bone] * scale >= _DEGENERATE * hand_length
        hand_dir = neutral[hand, :3, 1] if long_enough else p["hand"] - p["forearm"]
        add(
            f"{side}_hand",
            "hand",
            1.0,
            p["hand"],
            p["hand"] + hand_dir / np.linalg.norm(hand_dir) * hand_length,
        )
        add(f"{side}_thigh", "thigh", 1.0, p["thigh"], p["shin"])
        add(f"{side}_shin", "shank", 1.0, p["shin"], p["foot"])
        foot_mass = total * rows["foot"].mass_fraction
        _add_foot(pieces, side, segments, neutral, grids[side], foot_mass, rows["foot"], share["toe_share"])
    return pieces


def _add_foot(pieces, side, segments, neutral, grid: PlateGrid, mass, row, toe_share) -> None:
    """The foot row from heel to toe tip (sagittal radius about the sole normal); with a toe body,
    `toe_share` of the mass goes to it as a slab from the ball to the toe tip."""
    foot = neutral[_index(segments, f"{side}_foot")]
    heel, tip = (foot[:3, :3] @ p + foot[:3, 3] for p in (grid.heel, grid.toe))
    toe = _find(segments, f"{side}_toe")
    toe_mass = 0.0 if toe is None else mass * toe_share
    com, inertia = segment_inertia(row, mass - toe_mass, heel, tip, foot[:3, :3] @ grid.sole[:3, 2])
    pieces[f"{side}_foot"].append((mass - toe_mass, com, inertia))
    if toe is not None:
        ball = neutral[segments.index(toe), :3, 3]
        pieces[f"{side}_toe"].append(_rod(toe_mass, ball, tip, 0.5 * np.ptp(grid.points @ grid.sole[:3, 1])))


def _to_body(piece, frame: np.ndarray):
    """A (mass, com, inertia) piece from the neutral-pose world into the body `frame` (4, 4)."""
    mass, com, inertia = piece
    rot = frame[:3, :3]
    return mass, rot.T @ (com - frame[:3, 3]), rot.T @ inertia @ rot


def _rod(mass: float, a: np.ndarray, b: np.ndarray, radius: float):
    """(mass, com, inertia) of a uniform solid cylinder of `radius` from a to b."""
    axis = b - a
    length = float(np.linalg.norm(axis))
    u = axis / length
    across = mass * (length**2 / 12 + radius**2 / 4)
    along = mass * radius**2 / 2
    return mass, 0.5 * (a + b), across * (np.eye(3) - np.outer(u, u)) + along * np.outer(u, u)


def _mesh_pieces(segment_inertias, sk, segments, owner, in_body, scale, total_mass):
    """Per body a list of (mass, com, inertia) in the body frame, from pieces on bones given in
    armature rest space; masses in proportion to the pieces' weights."""
    unknown = [b for b in segment_inertias if b not in sk.names]
    if unknown:
        raise ValueError(f"segment_inertias names bones the armature does not have: {unknown[:5]}")
    weight_sum = sum(float(w) for w, _, _ in segment_inertias.values())
    pieces: dict[str, list] = {s.name: [] for s in segments}
    for name, (weight, com, inertia) in segment_inertias.items():
        b = sk.index(name)
        if owner[b] < 0 or weight <= 0:
            continue
        mass = total_mass * float(weight) / weight_sum
        local = np.linalg.inv(sk.rest[b]) @ np.append(np.asarray(com, dtype=float), 1.0)  # bone rest frame
        rot = in_body[b][:3, :3] @ sk.rest[b][:3, :3].T  # armature axes -> body axes
        com_body = in_body[b][:3, :3] @ (local[:3] * scale) + in_body[b][:3, 3]
        inertia_body = rot @ np.asarray(inertia, dtype=float) @ rot.T * (mass / float(weight)) * scale**2
        pieces[segments[owner[b]].name].append((mass, com_body, inertia_body))
    missing = [s.name for s in segments if not pieces[s.name]]
    if missing:
        raise ValueError(f"segment_inertias has no piece on the bodies {missing}")
    return pieces


# -- the Pinocchio model -------------------------------------------------------------------------


def _pin_model(segments, pieces, name: str) -> pin.Model:
    """Joints, bodies (inertia from the body-frame pieces) and joint and body frames."""
    model = pin.Model()
    model.name = name or "character"
    for s in segments:
        parent = 0 if s.parent < 0 else segments[s.parent].joint_id
        placement = pin.SE3.Identity() if s.parent < 0 else pin.SE3(s.placement[:3, :3], s.placement[:3, 3])
        s.joint_id = model.addJoint(parent, _joint_model(s), placement, s.joint)
        joint_frame = model.addJointFrame(s.joint_id, 0 if s.parent < 0 else segments[s.parent].frame_id)
        inertia = pin.Inertia.Zero()
        for mass, com, tensor in pieces[s.name]:
            inertia += pin.Inertia(mass, np.asarray(com, dtype=float), np.asarray(tensor, dtype=float))
        model.appendBodyToJoint(s.joint_id, inertia, pin.SE3.Identity())
        s.frame_id = model.addBodyFrame(s.name, s.joint_id, pin.SE3.Identity(), joint_frame)
        s.mass = inertia.mass
    return model


def _joint_model(s: Segment):
    if s.kind == "free":
        return pin.JointModelFreeFlyer()
    if s.kind == "hinge":
        return pin.JointModelRevoluteUnaligned(s.axes[0])
    if s.kind == "universal":
        return pin.JointModelUniversal(s.axes[0], s.axes[1])
    return pin.JointModelSpherical()


def _bone_frames_in_model(model, sk, segments, owner, in_body) -> dict[str, BoneLink]:
    joint_bones = {s.bone for s in segments}
    links = {}
    for b, name in enumerate(sk.names):
        if owner[b] < 0:
            links[name] = BoneLink(None, "outside", -1)
            continue
        s = segments[owner[b]]
        frame = model.addFrame(
            pin.Frame(
                f"bone:{name}",
                s.joint_id,
                s.frame_id,
                pin.SE3(in_body[b][:3, :3], in_body[b][:3, 3]),
                pin.FrameType.OP_FRAME,
            )
        )
        links[name] = BoneLink(s.name, "joint" if b in joint_bones else "member", frame)
    return links


# -- small numerics ------------------------------------------------------------------------------


def _project_rotations(m: np.ndarray) -> np.ndarray:
    """Nearest rotations (..., 3, 3) to matrices (..., 3, 3) in the Frobenius norm (via SVD)."""
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt))
    u = u.copy()
    u[..., :, 2] *= d[..., None]
    return u @ vt


def _mean_rotation(rotations: np.ndarray) -> np.ndarray:
    """Chordal L2 mean of rotations (F, 3, 3): the rotation nearest to their average."""
    return _project_rotations(rotations.mean(axis=0))


def _index(segments: list[Segment], name: str) -> int:
    return next(i for i, s in enumerate(segments) if s.name == name)


def _find(segments: list[Segment], name: str) -> Segment | None:
    return next((s for s in segments if s.name == name), None)
