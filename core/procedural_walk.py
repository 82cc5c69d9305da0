"""A procedurally generated walk with a sharp pivot turn and deliberate foot artifacts.

The project's own clip (for the demo and for tests that must run without the shared mocap): a
humanoid armature with BVH-style bone names, in metres, Blender world (z up, facing -y). It walks
forward, slows, turns sharply while one foot stays planted and pivots about the vertical, and walks
on. Feet are placed on footsteps and the legs reach them by two-bone IK, so a clean clip has planted
feet; then the artifacts are added on purpose: planted feet slide (`skate`), and sink and float.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
from scipy.spatial.transform import Rotation

from .ipc import GRAVITY
from .motion import Motion, Skeleton, quaternions_from_matrices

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
    sink: float = 0.012,
    seed: int = 0,
) -> Motion:
    """Walk forward, pivot left by `turn_deg` [deg] about +z over `turn_seconds` [s] halfway, walk on.

    `skate` [m/s per m/s of walking speed]: how fast a planted foot slides; `sink` [m]: amplitude of
    the planted feet's error in height (below and above the ground).
    """
    sk = walk_skeleton()
    n = round(seconds * fps)
    t = np.arange(n) / fps
    gait = _Gait(seconds, turn_deg, turn_seconds)
    rng = np.random.default_rng(seed)
    height_error = sink * np.sin(2 * np.pi * 0.4 * t) + 0.1 * sink * rng.standard_normal(n)

    pose = np.repeat(sk.rest[None], n, axis=0)  # armature-space pose matrices, filled bone by bone
    yaw = _rz(gait.heading(t))
    pelvis = gait.pelvis(t)
    for b, name in enumerate(sk.names):
        swing = _arm_swing(name, gait.phase(t), gait.stride_scale(t))
        pose[:, b, :3, :3] = yaw @ _rx(swing) @ sk.rest[b, :3, :3]
    hips = sk.index("Hips")
    pose[:, hips, :3, 3] = pelvis
    for side, sign in (("Left", 1.0), ("Right", -1.0)):
        ankle, foot_yaw = gait.foot(t, sign, skate, height_error)
        _place_leg(sk, pose, side, ankle, _rz(foot_yaw), yaw)
    motion = _motion_from_pose(sk, pose, fps)
    motion.name = "walk_pivot_turn"
    return motion


def turn_window(turn_seconds: float = 0.5, seconds: float = 6.0) -> tuple[float, float]:
    """Start and end [s] of the pivot turn of `procedural_walk(seconds=..., turn_seconds=...)`."""
    mid = _Gait.turn_middle(seconds)
    return mid - turn_seconds / 2, mid + turn_seconds / 2


class _Gait:
    """Timing and paths of the walk: heading, pelvis path, footsteps (world, metres, seconds)."""

    stride = 1.0  # s per stride (two steps)
    stance = 0.6  # fraction of a stride a foot is down
    speed = 1.0  # m/s away from the turn
    ankle_height = 0.08  # m, flat foot on the ground
    pelvis_height = 0.85  # m
    ball_to_ankle = 0.13  # m, horizontal, in the rest pose

    def __init__(self, seconds: float, turn_deg: float, turn_seconds: float) -> None:
        # The turn happens in the middle of a stance of the left foot, which pivots on its ball.
        self.turn_mid = self.turn_middle(seconds)
        self.turn = np.deg2rad(turn_deg)
        self.turn_seconds = turn_seconds
        dense = np.linspace(0, seconds + self.stride, 4000)
        forward = np.column_stack([np.sin(self.heading(dense)), -np.cos(self.heading(dense))])
        step = np.gradient(dense)[:, None] * self.speed * self.stride_scale(dense)[:, None] * forward
        self._dense, self._path = dense, np.cumsum(step, axis=0)
        self._body = _pendulum_over(self._path, dense[1] - dense[0], self.pelvis_height / GRAVITY)

    @classmethod
    def turn_middle(cls, seconds: float) -> float:
        """[s] the middle of the turn: halfway through a stance of the left foot near the middle."""
        return float((np.floor(seconds / 2 / cls.stride) + cls.stance / 2) * cls.stride)

    def heading(self, t: np.ndarray) -> np.ndarray:
        """Yaw [rad] about +z; 0 faces -y."""
        return self.turn * _smoothstep((t - self.turn_mid + self.turn_seconds / 2) / self.turn_seconds)

    def stride_scale(self, t: np.ndarray) -> np.ndarray:
        """1 while walking; at a turn of 90 degrees or more near 0, where the body nearly stops on its
        planted foot (less for a gentler turn, not at all on a straight walk)."""
        dip = 0.9 * min(1.0, abs(self.turn) / (np.pi / 2))
        return 1 - dip * np.exp(-(((t - self.turn_mid) / (0.8 * self.turn_seconds)) ** 2))

    def phase(self, t: np.ndarray) -> np.ndarray:
        return 2 * np.pi * t / self.stride

    def ground_path(self, t: np.ndarray) -> np.ndarray:
        """(F, 2) horizontal pelvis position [m]."""
        return self._at(t, self._path)

    def pelvis(self, t: np.ndarray) -> np.ndarray:
        """(F, 3) pelvis position [m]: horizontally where a linear inverted pendulum of the pelvis's
        height keeps its ZMP on the ground path, so the body leans back as it slows into the turn and
        forward as it walks off (a body that stops upright over its feet cannot be simulated: the
        character used to fall at the turn)."""
        bob = 0.015 * np.cos(2 * self.phase(t)) * self.stride_scale(t)
        return np.column_stack([self._at(t, self._body), self.pelvis_height + bob])

    def _at(self, t: np.ndarray, track: np.ndarray) -> np.ndarray:
        """(F, 2) a dense (D, 2) track at times t [s], linearly interpolated."""
        return np.column_stack([np.interp(t, self._dense, track[:, i]) for i in range(2)])

    def foot(self, t: np.ndarray, sign: float, skate: float, height_error: np.ndarray):
        """Ankle track (F, 3) and foot yaw (F,) of the left (sign +1) or right (-1) foot.

        A planted foot turns with the body about the ball of the foot (a pivot), as people do.
        """
        offset = _offset(sign)
        cycle = t / self.stride + offset
        k = np.floor(cycle)
        u = cycle - k  # 0..1 within this foot's stride; down while u < stance
        down = u < self.stance
        lift_off = (k + self.stance - offset) * self.stride
        landing = (k + 1 - offset) * self.stride
        s = _smoothstep((u - self.stance) / (1 - self.stance))
        # The planted foot slides along the walking direction, faster the faster the walk; the swing
        # runs from where the slide left the foot to where the next stance's slide starts it.
        start = self._planted_ankle(k, lift_off, sign) + self._slide(k, lift_off, sign, skate)
        end = self._planted_ankle(k + 1, landing, sign) + self._slide(k + 1, landing, sign, skate)
        planted = self._planted_ankle(k, t, sign) + self._slide(k, t, sign, skate)
        ankle = np.where(down[:, None], planted, (1 - s)[:, None] * start + s[:, None] * end)
        yaw = np.where(down, self.heading(t), (1 - s) * self.heading(lift_off) + s * self.heading(landing))
        z = self.ankle_height + 0.09 * np.sin(np.pi * s) * ~down + down * height_error
        return np.column_stack([ankle, z]), yaw

    def _stance_middle(self, k: np.ndarray, sign: float) -> np.ndarray:
        """[s] the middle of the stance of step `k` of the left (sign +1) or right (-1) foot."""
        return (k + self.stance / 2 - _offset(sign)) * self.stride

    def _slide(self, k: np.ndarray, t: np.ndarray, sign: float, skate: float) -> np.ndarray:
        """(F, 2) [m] how far the mocap's foot of step `k` has slid at time `t` of its stance, along
        the heading: skate * speed [m/s] about the stance's middle."""
        amount = skate * self.speed * self.stride_scale(t) * (t - self._stance_middle(k, sign))
        yaw = self.heading(t)
        return amount[:, None] * np.column_stack([np.sin(yaw), -np.cos(yaw)])

    def _planted_ankle(self, k: np.ndarray, t: np.ndarray, sign: float) -> np.ndarray:
        """(F, 2) ankle of step `k` at time `t`: its ball stays put while the foot yaws with the body."""
        mid = self._stance_middle(k, sign)
        ball = self._footstep(mid, sign) - self.ball_to_ankle * _heading_vector(self.heading(mid))
        return ball + self.ball_to_ankle * _heading_vector(self.heading(t))

    def _footstep(self, t_mid: np.ndarray, sign: float) -> np.ndarray:
        yaw = self.heading(t_mid)
        lateral = np.column_stack([np.cos(yaw), np.sin(yaw)]) * (0.09 * sign)
        return self.ground_path(t_mid) + lateral


def _offset(sign: float) -> float:
    """[strides] the right foot (sign -1) is half a stride behind the left (+1)."""
    return 0.0 if sign > 0 else 0.5


def _pendulum_over(path: np.ndarray, dt: float, c: float) -> np.ndarray:
    """(D, 2) [m] the horizontal track x of a linear inverted pendulum (c = height / g [s^2]) whose
    ZMP x - c x'' follows `path` (D, 2), sampled every `dt` [s]; x = path at both ends. Solved on
    the samples (central second differences, a banded system): x is the path smoothed ahead and
    behind over sqrt(c) (0.3 s), as a body must anticipate where it will stand."""
    n, k = len(path), c / dt**2
    bands = np.zeros((3, n))
    bands[0, 2:], bands[1], bands[2, :-2] = -k, 1.0 + 2.0 * k, -k
    bands[1, [0, -1]] = 1.0  # the ends: the rows of x = path
    return scipy.linalg.solve_banded((1, 1), bands, path)


def _heading_vector(yaw: np.ndarray) -> np.ndarray:
    """(F, 2) unit horizontal vector pointing backwards (+y at yaw 0): from the ball to the ankle."""
    return np.column_stack([-np.sin(yaw), np.cos(yaw)])


def _arm_swing(name: str, phase: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Pitch [rad] about the lateral axis of arms and spine (legs are placed by IK)."""
    sign = 1.0 if name.startswith("Left") else -1.0
    if name.endswith("Arm") and "Fore" not in name:
        return 0.25 * sign * np.sin(phase) * scale
    if name.endswith("ForeArm"):
        return 0.25 * sign * np.sin(phase) * scale - 0.3
    if name == "Spine":
        return np.full_like(phase, 0.04)
    return np.zeros_like(phase)


def _place_leg(sk: Skeleton, pose: np.ndarray, side: str, ankle: np.ndarray, foot_rot, body_rot) -> None:
    """Two-bone IK: thigh and shin reach `ankle` (F, 3), knee bending forward; foot and toe flat."""
    thigh, shin, foot, toe = (sk.index(side + b) for b in ("UpLeg", "Leg", "Foot", "ToeBase"))
    hips = sk.index("Hips")
    body = pose[:, hips, :3, :3] @ sk.rest[hips, :3, :3].T
    hip = pose[:, hips, :3, 3] + body @ (sk.rest_heads[thigh] - sk.rest_heads[hips])
    l1, l2 = sk.lengths[thigh], sk.lengths[shin]
    reach = ankle - hip
    d = np.clip(np.linalg.norm(reach, axis=1), 0.3 * (l1 + l2), 0.999 * (l1 + l2))
    u = reach / np.linalg.norm(reach, axis=1, keepdims=True)
    forward = body_rot[:, :, 1] * -1.0  # the body faces its -y
    bend = forward - u * np.sum(forward * u, axis=1, keepdims=True)
    bend /= np.linalg.norm(bend, axis=1, keepdims=True)
    cos_hip = np.clip((l1 * l1 + d * d - l2 * l2) / (2 * l1 * d), -1, 1)
    knee = hip + l1 * (cos_hip[:, None] * u + np.sqrt(1 - cos_hip**2)[:, None] * bend)
    ankle_reached = hip + u * d[:, None]
    lateral = body_rot[:, :, 0]
    for bone, start, end in ((thigh, hip, knee), (shin, knee, ankle_reached)):
        y = (end - start) / np.linalg.norm(end - start, axis=1, keepdims=True)
        x = lateral - y * np.sum(lateral * y, axis=1, keepdims=True)
        x /= np.linalg.norm(x, axis=1, keepdims=True)
        pose[:, bone, :3, :3] = np.stack([x, y, np.cross(x, y)], axis=2) @ _rest_twist(sk, bone)
    for bone in (foot, toe):
        pose[:, bone, :3, :3] = foot_rot @ sk.rest[bone, :3, :3]


def _rest_twist(sk: Skeleton, bone: int) -> np.ndarray:
    """The bone's rest rotation relative to the frame (x lateral, y along the bone) built in IK."""
    rest = sk.rest[bone, :3, :3]
    y = rest[:, 1]
    x = np.array([1.0, 0.0, 0.0]) - y * y[0]
    x /= np.linalg.norm(x)
    frame = np.column_stack([x, y, np.cross(x, y)])
    return frame.T @ rest


def _motion_from_pose(sk: Skeleton, pose: np.ndarray, fps: float) -> Motion:
    """Pose bases from armature-space pose rotations and the root position (children follow)."""
    n, b = pose.shape[:2]
    rotations = np.empty((n, b, 3, 3))
    for i, p in enumerate(sk.parents):
        rest = sk.rest[i, :3, :3]
        parent_frame = rest if p < 0 else pose[:, p, :3, :3] @ sk.rest[p, :3, :3].T @ rest
        rotations[:, i] = np.swapaxes(parent_frame, -1, -2) @ pose[:, i, :3, :3]
    locations = np.zeros((n, b, 3))
    root = int(np.flatnonzero(sk.parents < 0)[0])
    locations[:, root] = (pose[:, root, :3, 3] - sk.rest_heads[root]) @ sk.rest[root, :3, :3]
    return Motion(sk, locations, quaternions_from_matrices(rotations), np.ones((n, b, 3)), fps, 1)


def _rz(angle: np.ndarray) -> np.ndarray:
    return Rotation.from_rotvec(np.outer(angle, [0.0, 0.0, 1.0])).as_matrix()


def _rx(angle: np.ndarray) -> np.ndarray:
    return Rotation.from_rotvec(np.outer(angle, [1.0, 0.0, 0.0])).as_matrix()


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)
