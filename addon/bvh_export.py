"""Write a Motion as BVH with Blender's exporter, in the source file's axes and channel layout.

Blender's BVH importer turns a file's Y-up axes into Blender's Z-up (axis_forward -Z, axis_up Y),
and its exporter writes Blender's axes as they are. So the export goes through a temporary
armature whose rest pose is rotated back into the file's axes; pose bases are relative to the rest
pose, so the same keys then give the same motion in the file's frame.
"""

from __future__ import annotations

import re
from pathlib import Path

import bpy
import numpy as np

from ..core.motion import Motion, Skeleton
from .action_io import write_action
from .armature_build import build_armature

# Blender world (x, y, z) -> BVH file (x, z, -y): the inverse of the importer's default conversion.
BLENDER_TO_FILE = np.array(
    [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
)


def source_channel_layout(path: Path) -> bool:
    """True when every joint of the BVH at `path` has 6 channels (positions too), else False."""
    header = Path(path).read_text(errors="replace").split("MOTION", 1)[0]
    counts = [int(c) for c in re.findall(r"CHANNELS\s+(\d+)", header)]
    return len(counts) > 1 and all(c == 6 for c in counts)


def export_bvh(motion: Motion, rotation_modes: dict[str, str], path: Path, positions: bool) -> None:
    """Write `motion` to `path` in BVH file axes. `rotation_modes` per bone (the source's Euler orders);
    `positions`: 6 channels on every joint, else translation on the root only. Written to a temporary
    file, then renamed, so an interrupted export leaves no half-written file."""
    path = Path(path)
    partial = path.with_name(f".{path.name}.partial")
    sk = motion.skeleton
    in_file_axes = Skeleton(sk.names, sk.parents, BLENDER_TO_FILE @ motion.world @ sk.rest, sk.lengths)
    previous = bpy.context.view_layer.objects.active
    obj = build_armature(in_file_axes, "footcontact_export")
    action = None
    try:
        for bone in obj.pose.bones:
            bone.rotation_mode = rotation_modes.get(bone.name, "QUATERNION")
        action = write_action(obj, motion, "footcontact_export")
        result = bpy.ops.export_anim.bvh(
            filepath=str(partial),
            frame_start=motion.frame_start,
            frame_end=motion.frame_end,
            rotate_mode="NATIVE",
            root_transform_only=not positions,
        )
        if result != {"FINISHED"} or not partial.is_file():
            raise OSError(f"Blender's BVH exporter did not write {path}")
        partial.replace(path)
    finally:
        partial.unlink(missing_ok=True)
        data = obj.data
        bpy.data.objects.remove(obj)
        bpy.data.armatures.remove(data)
        if action is not None:
            bpy.data.actions.remove(action)
        if previous is not None and previous.name in bpy.data.objects:
            bpy.context.view_layer.objects.active = previous
