"""Blender's own evaluation of an armature's pose, sampled per frame (the ground truth for checks)."""

from __future__ import annotations

import bpy
import numpy as np


def world_heads(obj: bpy.types.Object, frames: range) -> np.ndarray:
    """(F, B, 3) world-space bone heads of `obj` as Blender evaluates them at `frames`.

    Bones are in `obj.pose.bones` order; units are the scene's (armature units times object scale).
    """
    scene = bpy.context.scene
    current = scene.frame_current
    out = np.empty((len(frames), len(obj.pose.bones), 3))
    flat = np.empty(len(obj.pose.bones) * 16)
    try:
        for i, frame in enumerate(frames):
            scene.frame_set(frame)
            obj.pose.bones.foreach_get("matrix", flat)
            pose = flat.reshape(-1, 4, 4).transpose(0, 2, 1)  # foreach_get gives column-major matrices
            world = np.array(obj.matrix_world)
            out[i] = pose[:, :3, 3] @ world[:3, :3].T + world[:3, 3]
    finally:
        scene.frame_set(current)
    return out
