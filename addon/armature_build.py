"""Create a Blender armature whose rest pose is a `core.motion.Skeleton`."""

from __future__ import annotations

import bpy
import numpy as np
from mathutils import Matrix

from ..core.motion import Skeleton

MIN_LENGTH = 1e-4
"""Shortest bone built [armature units]: Blender deletes bones of (near) zero length on leaving
edit mode. Raising a length moves only the tail; the rest matrix is unchanged."""

ROTATION_MODES = ("QUATERNION", "XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX", "AXIS_ANGLE")


def build_armature(skeleton: Skeleton, name: str, rotation_mode: str = "QUATERNION") -> bpy.types.Object:
    """A new armature object named `name`, linked to the active scene, whose bones'
    `matrix_local` are `skeleton.rest` (to float32 precision) and lengths `skeleton.lengths`.

    Bones are unconnected (heads stay where the rest matrices put them), inherit rotation and
    scale and use local location, which is the convention of `Motion.pose_matrices`. Every pose
    bone gets `rotation_mode`. Leaves the object active, selected and in object mode.
    """
    if rotation_mode not in ROTATION_MODES:
        raise ValueError(f"unknown rotation mode {rotation_mode!r}: use one of {', '.join(ROTATION_MODES)}")
    rotations = skeleton.rest[:, :3, :3]
    # Blender stores bone matrices in float32: allow that much non-orthogonality, no more.
    orthonormal = np.abs(np.swapaxes(rotations, 1, 2) @ rotations - np.eye(3)).max(initial=0.0) < 1e-4
    if not orthonormal or np.any(np.linalg.det(rotations) < 0):
        raise ValueError("skeleton rest matrices must be rotations plus translations (no scale or mirror)")
    if len(set(skeleton.names)) != len(skeleton.names):
        raise ValueError("skeleton bone names must be unique")

    view_layer = bpy.context.view_layer
    if view_layer.objects.active is not None and view_layer.objects.active.mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    data = bpy.data.armatures.new(name)
    obj = bpy.data.objects.new(name, data)
    bpy.context.scene.collection.objects.link(obj)
    for other in view_layer.objects:
        other.select_set(False)
    obj.select_set(True)
    view_layer.objects.active = obj

    bpy.ops.object.mode_set(mode="EDIT")
    edit_bones = []
    for b, bone_name in enumerate(skeleton.names):
        eb = data.edit_bones.new(bone_name)
        eb.head, eb.tail = (0.0, 0.0, 0.0), (0.0, 1.0, 0.0)
        # Setting the matrix places head, tail direction and roll; the length is kept from above.
        eb.matrix = Matrix(skeleton.rest[b].tolist())
        eb.length = max(float(skeleton.lengths[b]), MIN_LENGTH)
        eb.use_connect = False
        edit_bones.append(eb)
    for b, p in enumerate(skeleton.parents):
        if p >= 0:
            edit_bones[b].parent = edit_bones[p]
    bpy.ops.object.mode_set(mode="OBJECT")

    for pb in obj.pose.bones:
        pb.rotation_mode = rotation_mode
    return obj
