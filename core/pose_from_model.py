"""Simulated configurations back to the armature's bones: the Motion that gets baked.

Bones that drive a model joint, and folded bones that carry one (a spine bone between two spine
joints), take their pose from the simulated bodies (Pinocchio frame `bone:<name>`), so every body is
baked where it was simulated and the baked motion keeps the simulation's balance. The other folded
bones (fingers, twist, share, face) and bones outside the model (ancestors of the pelvis) keep their
source keys: they pass through unchanged and ride on the simulated bodies.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .character import Character
from .motion import Motion, quaternion_matrices, quaternions_from_matrices


def motion_from_configurations(character: Character, source: Motion, q: np.ndarray) -> Motion:
    """A copy of `source` whose simulated bones follow configurations q (F, nq) frame by frame."""
    sk = source.skeleton
    if q.shape[0] != source.n_frames:
        raise ValueError(f"{q.shape[0]} configurations for a motion of {source.n_frames} frames")
    model, data = character.model, character.model.createData()
    driven = {b: character.bone_map[sk.names[b]].frame for b in _driven_bones(character, sk)}
    model_to_armature = np.linalg.inv(character.armature_to_model)
    frames = list(driven.values())
    targets = np.empty((source.n_frames, len(driven), 4, 4))
    for f in range(source.n_frames):
        pin.framesForwardKinematics(model, data, q[f])
        targets[f] = [data.oMf[frame].homogeneous for frame in frames]
    targets = model_to_armature @ targets
    targets[..., :3, :3] /= np.linalg.norm(targets[..., :3, :3], axis=-2, keepdims=True)

    out = Motion(
        sk,
        source.locations.copy(),
        source.rotations.copy(),
        source.scales.copy(),
        source.fps,
        source.frame_start,
        source.world.copy(),
        source.name,
    )
    basis = source.basis_matrices()
    pose = np.empty_like(basis)
    slot = {b: k for k, b in enumerate(driven)}
    for b, p in enumerate(sk.parents):
        offset = sk.rest[b] if p < 0 else np.linalg.inv(sk.rest[p]) @ sk.rest[b]
        frame_of_parent = offset if p < 0 else pose[:, p] @ offset
        if b in slot:
            local = np.linalg.inv(frame_of_parent) @ targets[:, slot[b]]
            out.rotations[:, b] = quaternions_from_matrices(local[:, :3, :3] / source.scales[:, b, None, :])
            out.locations[:, b] = local[:, :3, 3]
            basis[:, b] = _basis(out, b)
        pose[:, b] = frame_of_parent @ basis[:, b]
    return out


def _driven_bones(character: Character, sk) -> list[int]:
    """Bones baked from the model: joint bones and the folded bones on the way to one."""
    kinds = [character.bone_map[n].kind if n in character.bone_map else "outside" for n in sk.names]
    carries = [k == "joint" for k in kinds]
    for b in range(len(sk.names) - 1, -1, -1):
        p = sk.parents[b]
        if p >= 0 and carries[b] and kinds[p] == "member":
            carries[p] = True
    return [b for b in range(len(sk.names)) if carries[b]]


def _basis(motion: Motion, b: int) -> np.ndarray:
    m = np.zeros((motion.n_frames, 4, 4))
    m[:, :3, :3] = quaternion_matrices(motion.rotations[:, b]) * motion.scales[:, b, None, :]
    m[:, :3, 3] = motion.locations[:, b]
    m[:, 3, 3] = 1.0
    return m
