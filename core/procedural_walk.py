"""A procedurally generated walk with a sharp pivot turn and deliberate foot artifacts.

The project's own clip (for the demo and for tests that must run without the shared mocap): a
humanoid armature with BVH-style bone names, in metres, Blender world (z up, facing -y). It walks
forward, turns sharply on a planted foot, and walks on; its root moves faster than its legs can
carry it (foot skate) and its height ignores the ground now and then (sinking and floating).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from .motion import Motion, Skeleton

# (name, parent, head, tail) in metres, rest pose, armature space; the character faces -y, left is +x.
_BONES = (
    ("Hips", None, (0.0, 0.0, 0.95), (0.0, 0.0, 1.05)),
    ("Spine", "Hips", (0.0, 0.0, 1.05), (0.0, 0.0, 1.20)),
    ("Chest", "Spine", (0.0, 0.0, 1.20), (0.0, 0.0, 1.42)),
    ("Neck", "Chest", (0.0, 0.0, 1.42), (0.0, 0.0, 1.52)),
    ("Head", "Neck", (0.0, 0.0, 1.52), (0.0, 0.0, 1.72)),
    ("LeftShoulder", "Chest", (0.03, 0.0, 1.38), (0.17, 0.0, 1.38)),
    ("LeftArm", "LeftShoulder", (0.17, 0.0, 1.38), (0.18, 0.0, 1.10)),
    ("LeftForeArm", "LeftArm", (0.18, 0.0, 1.10), (0.19, 0.0, 0.85)),
    ("LeftHand", "LeftForeArm", (0.19, 0.0, 0.85), (0.19, 0.0, 0.67)),
    ("RightShoulder", "Chest", (-0.03, 0.0, 1.38), (-0.17, 0.0, 1.38)),
    ("RightArm", "RightShoulder", (-0.17, 0.0, 1.38), (-0.18, 0.0, 1.10)),
    ("RightForeArm", "RightArm", (-0.18, 0.0, 1.10), (-0.19, 0.0, 0.85)),
    ("RightHand", "RightForeArm", (-0.19, 0.0, 0.85), (-0.19, 0.0, 0.67)),
    ("LeftUpLeg", "Hips", (0.09, 0.0, 0.92), (0.09, 0.0, 0.50)),
    ("LeftLeg", "LeftUpLeg", (0.09, 0.0, 0.50), (0.09, 0.02, 0.08)),
    ("LeftFoot", "LeftLeg", (0.09, 0.02, 0.08), (0.09, -0.11, 0.02)),
    ("LeftToeBase", "LeftFoot", (0.09, -0.11, 0.02), (0.09, -0.18, 0.02)),
    ("RightUpLeg", "Hips", (-0.09, 0.0, 0.92), (-0.09, 0.0, 0.50)),
    ("RightLeg", "RightUpLeg", (-0.09, 0.0, 0.50), (-0.09, 0.02, 0.08)),
    ("RightFoot", "RightLeg", (-0.09, 0.02, 0.08), (-0.09, -0.11, 0.02)),
    ("RightToeBase", "RightFoot", (-0.09, -0.11, 0.02), (-0.09, -0.18, 0.02)),
)
SOLE = 0.02  # m: height of the toe bone above the sole (foot points this low touch the ground)


def walk_skeleton() -> Skeleton:
    """The rest skeleton: bone y axes along the bones, x axes along +x (so pitch is about x)."""
    names = [b[0] for b in _BONES]
    parents = np.array([-1 if p is None else names.index(p) for _, p, _, _ in _BONES])
    rest = np.zeros((len(_BONES), 4, 4))
    lengths = np.zeros(len(_BONES))
    for i, (_, _, head, tail) in enumerate(_BONES):
        y = np.subtract(tail, head)
        lengths[i] = np.linalg.norm(y)
        y /= lengths[i]
        x = np.array([1.0, 0.0, 0.0]) if abs(y[0]) < 0.9 else np.array([0.0, -np.sign(y[0]), 0.0])
        x -= y * (x @ y)
        x /= np.linalg.norm(x)
        rest[i, :3, :3] = np.column_stack([x, y, np.cross(x, y)])
        rest[i, :3, 3] = head
        rest[i, 3, 3] = 1.0
    return Skeleton(names, parents, rest, lengths)


def procedural_walk(
    fps: float = 30.0,
    seconds: float = 6.0,
    turn_deg: float = 90.0,
    turn_seconds: float = 0.5,
    skate: float = 0.2,
    seed: int = 0,
) -> Motion:
    """Walk forward, pivot by `turn_deg` [deg] (left, about +z) over `turn_seconds` halfway, walk on.

    `skate` is the fraction by which the root outruns the legs (0 = no deliberate slide).
    """
    sk = walk_skeleton()
    n = round(seconds * fps)
    t = np.arange(n) / fps
    phase = 2 * np.pi * 0.9 * t  # 0.9 strides per second
    turn_mid = seconds / 2
    heading = np.deg2rad(turn_deg) * _smoothstep((t - turn_mid + turn_seconds / 2) / turn_seconds)
    # During the turn the body slows to a near stop on its planted foot: a pivot, not a curve.
    speed = 1.05 * (1 + skate) * (1 - 0.85 * np.exp(-(((t - turn_mid) / (0.6 * turn_seconds)) ** 2)))
    stride = 1 - 0.85 * np.exp(-(((t - turn_mid) / (0.6 * turn_seconds)) ** 2))

    pitch = {
        "LeftUpLeg": -0.35 * stride * np.sin(phase),
        "RightUpLeg": 0.35 * stride * np.sin(phase),
        "LeftLeg": 0.55 * stride * np.clip(np.sin(phase - 1.2), 0, None) + 0.05,
        "RightLeg": 0.55 * stride * np.clip(np.sin(phase - 1.2 + np.pi), 0, None) + 0.05,
        "LeftFoot": 0.15 * stride * np.sin(phase + 0.5),
        "RightFoot": -0.15 * stride * np.sin(phase + 0.5),
        "LeftArm": 0.25 * stride * np.sin(phase),
        "RightArm": -0.25 * stride * np.sin(phase),
        "LeftForeArm": np.full(n, -0.3),
        "RightForeArm": np.full(n, -0.3),
        "Spine": np.full(n, 0.04),
    }
    rotations = np.tile([1.0, 0.0, 0.0, 0.0], (n, len(sk.names), 1))
    for name, angle in pitch.items():
        rotations[:, sk.index(name)] = _quat_wxyz(Rotation.from_rotvec(np.outer(angle, [1.0, 0.0, 0.0])))
    hips = sk.index("Hips")
    rotations[:, hips] = _quat_wxyz(Rotation.from_rotvec(np.outer(heading, [0.0, 1.0, 0.0])))

    forward = np.column_stack([np.sin(heading), -np.cos(heading), np.zeros(n)])
    path = np.cumsum(forward * (speed / fps)[:, None], axis=0)
    motion = Motion(sk, np.zeros((n, len(sk.names), 3)), rotations, np.ones((n, len(sk.names), 3)), fps, 1)
    motion.locations[:, hips] = path @ sk.rest[hips, :3, :3]  # world delta -> rest frame of the root
    lowest = _lowest_foot_point(motion)
    rng = np.random.default_rng(seed)
    artifact = 0.012 * np.sin(2 * np.pi * 0.4 * t) + 0.002 * rng.standard_normal(n)  # sink and float
    motion.locations[:, hips] += np.outer(artifact - lowest, [0.0, 0.0, 1.0]) @ sk.rest[hips, :3, :3]
    motion.name = "walk_pivot_turn"
    return motion


def _lowest_foot_point(motion: Motion) -> np.ndarray:
    """(F,) height [m] of the lowest sole point (toe heads and tails, ankles) above z = 0."""
    pose = motion.pose_matrices()
    sk = motion.skeleton
    pts = []
    for side in ("Left", "Right"):
        toe = sk.index(f"{side}ToeBase")
        pts.append(pose[:, toe, :3, 3] - [0, 0, SOLE])
        pts.append(pose[:, toe, :3, 3] + pose[:, toe, :3, 1] * sk.lengths[toe] - [0, 0, SOLE])
        pts.append(pose[:, sk.index(f"{side}Foot"), :3, 3] - [0, 0, 0.08])
    return np.min(np.stack(pts, 1)[..., 2], axis=1)


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def _quat_wxyz(r: Rotation) -> np.ndarray:
    return np.roll(r.as_quat(), 1, axis=-1)
