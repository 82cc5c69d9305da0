"""The reference motion of the simulated character: q_ref, v_ref, a_ref per frame.

q_ref: from the pelvis outwards, each segment's world rotation (`character.segment_rotations`)
relative to its parent's projected one is projected onto its joint: a hinge keeps the twist about
its axis (swing-twist decomposition, the closest rotation about that axis in the quaternion
metric), a universal joint the closest pair of angles (the same metric, by alternating exact
one-axis solves), a spherical joint everything; the free flyer takes the pelvis' position and
rotation. Projecting against the projected parent lets a spherical joint take up what the hinge or
universal joint above it could not follow, so its body keeps the mocap's world rotation. The
angle [rad] between each relative rotation and its projection is the residual, per frame and joint.

v_ref, a_ref: the tangent steps `pin.difference(q[t], q[t+1])` are summed into a path in the
tangent space, which a Savitzky-Golay filter differentiates once and twice. Velocities follow
Pinocchio's convention (the free flyer's in its own frame) [m/s, rad/s]; accelerations [m/s^2,
rad/s^2]. The frame rate is a parameter: a clip whose header lies about its rate is re-timed here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.signal import savgol_filter
from scipy.spatial.transform import Rotation

from .character import Character, bone_frames, kinematic_model, segment_rotations
from .motion import Motion
from .stable_math import arctan2

_UNIVERSAL_SWEEPS = 20  # alternating solves; each one is exact, a few reach 1e-9 rad


@dataclass
class Reference:
    """The reference trajectory: configurations q (F, nq), velocities v and accelerations a (F, nv)
    at `fps`, and the projection residual (F, n_joints) [rad], one column per name in `joint_names`
    (the model's joints in order, the free flyer first)."""

    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    fps: float
    frame_start: int
    residual: np.ndarray
    joint_names: list[str]

    @property
    def n_frames(self) -> int:
        return self.q.shape[0]

    def residual_summary(self) -> dict[str, tuple[float, float]]:
        """Per joint (mean, max) of the residual over frames [rad]."""
        return {
            name: (float(self.residual[:, j].mean()), float(self.residual[:, j].max()))
            for j, name in enumerate(self.joint_names)
        }


def build_reference(character: Character, motion: Motion, fps: float | None = None) -> Reference:
    """The reference of `motion` (the armature `character` was built from) at `fps` frames per
    second (default: the motion's own rate)."""
    fps = float(motion.fps if fps is None else fps)
    if not fps > 0:
        raise ValueError(f"frame rate must be positive, got {fps}")
    q, residual = project_configurations(character, bone_frames(character, motion))
    settings = character.settings["reference"]
    v, a = tangent_derivatives(character.model, q, fps, settings["window"], settings["order"])
    return Reference(q, v, a, fps, motion.frame_start, residual, character.joint_names)


def project_configurations(character: Character, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Configurations (F, nq) of the model and the residual (F, n_joints) [rad] from bone frames
    (F, B, 4, 4) in the model world, each joint against its parent as projected."""
    segments, model = character.segments, character.model
    targets = segment_rotations(segments, frames)
    n_frames = frames.shape[0]
    q = np.zeros((n_frames, model.nq))
    residual = np.zeros((n_frames, len(segments)))
    projected = np.empty_like(targets)
    for i, s in enumerate(segments):
        start = model.joints[s.joint_id].idx_q
        if s.parent < 0:
            local = targets[:, i]
        else:
            joint = projected[:, s.parent] @ s.placement[:3, :3]
            local = np.swapaxes(joint, -1, -2) @ targets[:, i]
        quat = _continuous(Rotation.from_matrix(local).as_quat())
        if s.kind == "free":
            q[:, start : start + 3] = frames[:, s.bone, :3, 3]
            q[:, start + 3 : start + 7] = quat
            achieved = local
        elif s.kind == "spherical":
            q[:, start : start + 4] = quat
            achieved = local
        elif s.kind == "hinge":
            q[:, start], residual[:, i] = project_hinge(quat, s.axes[0])
            achieved = Rotation.from_rotvec(np.outer(q[:, start], s.axes[0])).as_matrix()
        else:
            angles, residual[:, i] = project_universal(quat, s.axes[0], s.axes[1])
            q[:, start : start + 2] = angles
            achieved = (
                Rotation.from_rotvec(np.outer(angles[:, 0], s.axes[0]))
                * Rotation.from_rotvec(np.outer(angles[:, 1], s.axes[1]))
            ).as_matrix()
        projected[:, i] = achieved if s.parent < 0 else joint @ achieved
    return q, residual


def tangent_derivatives(
    model: pin.Model, q: np.ndarray, fps: float, window: float, order: int
) -> tuple[np.ndarray, np.ndarray]:
    """Velocities and accelerations (F, nv) of configurations q (F, nq) sampled at `fps`, by a
    Savitzky-Golay filter of `window` seconds (odd frames, at least order + 2) and polynomial
    `order` on the tangent path; central differences when the clip is shorter than that."""
    if len(q) < 2:
        return np.zeros((len(q), model.nv)), np.zeros((len(q), model.nv))
    steps = np.array([pin.difference(model, q[t], q[t + 1]) for t in range(len(q) - 1)])
    path = np.vstack([np.zeros((1, model.nv)), np.cumsum(steps, axis=0)])
    frames = max(order + 2, round(window * fps))
    frames += 1 - frames % 2
    if frames > len(q):
        v = np.gradient(path, axis=0) * fps
        return v, np.gradient(v, axis=0) * fps
    v = savgol_filter(path, frames, order, deriv=1, delta=1.0 / fps, axis=0)
    a = savgol_filter(path, frames, order, deriv=2, delta=1.0 / fps, axis=0)
    return v, a


def kinematic_configuration(character: Character, motion: Motion) -> tuple[pin.Model, list[int], np.ndarray]:
    """`character.kinematic_model` and its configurations (F, nq): the pelvis' world pose and every
    other bone's own rotation, unprojected, so its forward kinematics is the armature's."""
    model, bones = kinematic_model(character)
    frames = bone_frames(character, motion)
    quats = motion.rotations[:, bones]
    q = np.zeros((motion.n_frames, model.nq))
    for j, b in enumerate(bones, start=1):
        start = model.joints[j].idx_q
        if j == 1:
            q[:, :3] = frames[:, b, :3, 3]
            q[:, 3:7] = Rotation.from_matrix(frames[:, b, :3, :3]).as_quat()
        else:
            q[:, start : start + 4] = np.concatenate([quats[:, j - 1, 1:], quats[:, j - 1, :1]], axis=-1)
    return model, bones, q


def project_hinge(quat: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Swing-twist: twist angles (F,) [rad] about `axis` of quaternions (F, 4) (x, y, z, w, w >= 0)
    and the swing left over (F,) [rad]."""
    along, w = quat[:, :3] @ axis, quat[:, 3]
    angle = np.unwrap(2.0 * arctan2(along, w))
    return angle, 2.0 * np.arccos(np.clip(np.hypot(along, w), 0.0, 1.0))


def project_universal(quat: np.ndarray, a1: np.ndarray, a2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Angles (F, 2) [rad] of R(a1, t1) R(a2, t2) nearest to quaternions (F, 4) (x, y, z, w), and
    the angle left over (F,) [rad]: alternately the exact best t2 for t1 and t1 for t2. Plain
    quaternion algebra on the (F, 4) arrays (scipy's Rotation costs ~0.1 ms a call here)."""
    target = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    t1 = np.zeros(len(quat))
    t2 = np.zeros(len(quat))
    for _ in range(_UNIVERSAL_SWEEPS):
        rest = _product(_about(a1, -t1), target)
        t2 = 2.0 * arctan2(rest[:, :3] @ a2, rest[:, 3])
        rest = _product(target, _about(a2, -t2))
        t1 = 2.0 * arctan2(rest[:, :3] @ a1, rest[:, 3])
    t1, t2 = (np.unwrap(_wrap(t)) for t in (t1, t2))
    left = _product(_about(a2, -t2), _product(_about(a1, -t1), target))  # fitted^-1 target
    angle = 2.0 * arctan2(np.linalg.norm(left[:, :3], axis=1), np.abs(left[:, 3]))
    return np.column_stack([t1, t2]), angle


def _about(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Quaternions (F, 4) (x, y, z, w) of rotations by `angle` (F,) [rad] about the unit `axis` (3,)."""
    half = 0.5 * angle
    return np.column_stack([np.outer(np.sin(half), axis), np.cos(half)])


def _product(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton products p q of quaternions (F, 4) (x, y, z, w): the rotation q, then p."""
    px, py, pz, pw = p.T
    qx, qy, qz, qw = q.T
    return np.column_stack(
        [
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy + py * qw + pz * qx - px * qz,
            pw * qz + pz * qw + px * qy - py * qx,
            pw * qw - px * qx - py * qy - pz * qz,
        ]
    )


def _continuous(quat: np.ndarray) -> np.ndarray:
    """Quaternions (F, 4) (x, y, z, w) signed to start with w >= 0 and stay on one hemisphere."""
    quat = quat * np.where(quat[:1, 3] < 0, -1.0, 1.0)
    flips = np.sum(quat[1:] * quat[:-1], axis=-1) < 0
    sign = np.concatenate([[1.0], np.where(np.cumsum(flips) % 2, -1.0, 1.0)])
    return quat * sign[:, None]


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2 * np.pi) - np.pi
