"""Render the source and the cleaned poses of a shared turn headless, side by side, with Workbench.

    uv run --no-sync python scripts/render_poses.py [--clip BVH] [--out PNG] [--frames N N N]

The clip is imported with Blender's BVH importer, read with `addon.action_io.read_motion`, cleaned
with `core.pipeline.clean_motion` and baked with `write_action` on the armature; a duplicate keeps
the source action. At each chosen frame (by default three around the fastest turn of the hips)
both armatures' evaluated bones are drawn as capsules, the source in orange beside the cleaned
in blue, on a light floor with Workbench shadows so the feet's contact reads.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import bpy
import numpy as np
from mathutils import Matrix, Vector

from foot_contact_physics.addon.action_io import read_motion, write_action
from foot_contact_physics.core.pipeline import CleanSettings, clean_motion

ROOT = Path(__file__).resolve().parent.parent
CLIP = ROOT.parent / "shared" / "mocap" / "bandai_2_walk-turn-left_normal_001.bvh"
OUT = ROOT / "docs" / "turn_source_vs_cleaned.png"
SOURCE_COLOUR = (0.93, 0.45, 0.13, 1.0)
CLEANED_COLOUR = (0.15, 0.45, 0.85, 1.0)
RADIUS = 0.035  # capsule radius [m], scaled by the armature's units
PAIR_GAP = 1.0  # source to cleaned, side by side [m]
COLUMN_GAP = 2.6  # frame to frame [m]


def import_clip(path: Path) -> bpy.types.Object:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_anim.bvh(
        filepath=str(path), rotate_mode="NATIVE", update_scene_fps=True, update_scene_duration=True
    )
    return bpy.context.active_object


def clean_and_duplicate(obj: bpy.types.Object) -> tuple[bpy.types.Object, bpy.types.Object, str]:
    """(source, cleaned, metrics line): `obj` gets the cleaned action, a duplicate keeps the source's."""
    source_action = obj.animation_data.action
    motion = read_motion(obj)
    result = clean_motion(motion, CleanSettings())
    source = obj.copy()
    source.data = obj.data.copy()
    source.name = "Source"
    bpy.context.scene.collection.objects.link(source)
    source.animation_data.action = source_action
    if hasattr(source.animation_data, "action_slot") and source.animation_data.action_suitable_slots:
        source.animation_data.action_slot = source.animation_data.action_suitable_slots[0]
    write_action(obj, result.motion, f"{source_action.name}.physics")
    obj.name = "Cleaned"
    before, after = result.metrics()["before"], result.metrics()["after"]
    summary = (
        f"skate {before['skate_mm']:.1f} -> {after['skate_mm']:.1f} mm, "
        f"penetration {before['penetrate_mm']:.1f} -> {after['penetrate_mm']:.1f} mm"
    )
    print(f"cleaned {motion.n_frames} frames: {summary}")
    return source, obj, summary


def pelvis(obj: bpy.types.Object) -> bpy.types.PoseBone:
    """The first bone that branches into three (legs and spine): a BVH root above it is not body."""
    return next(pb for pb in obj.pose.bones if len(pb.children) >= 3)


def bone_segments(obj: bpy.types.Object, frame: int) -> list[tuple[Vector, Vector]]:
    """World (head, tail) of the pelvis and every bone below it at `frame`, as the action poses it;
    the pelvis first."""
    bpy.context.scene.frame_set(frame)
    world, root = obj.matrix_world, pelvis(obj)
    return [(world @ pb.head, world @ pb.tail) for pb in (root, *root.children_recursive)]


def turn_frames(obj: bpy.types.Object, count: int = 3, step: int = 8) -> list[int]:
    """`count` frames `step` apart, centred on the frame where the pelvis turns fastest."""
    first, last = (round(f) for f in obj.animation_data.action.frame_range)
    hips = pelvis(obj)
    bpy.context.scene.frame_set(first)
    # The pelvis axis nearest the floor's plane: its heading gives the yaw whatever the rig's axes.
    rest = (obj.matrix_world @ hips.matrix).to_3x3()
    axis = min(range(3), key=lambda i: abs(rest.col[i].normalized().z))
    yaw = []
    for frame in range(first, last + 1):
        bpy.context.scene.frame_set(frame)
        heading = (obj.matrix_world @ hips.matrix).to_3x3().col[axis]
        yaw.append(math.atan2(heading.y, heading.x))
    rate = np.abs(np.diff(np.unwrap(yaw)))
    rate = np.convolve(rate, np.ones(9) / 9, mode="same")
    centre = first + int(np.argmax(rate))
    half = (count - 1) * step // 2
    centre = min(max(centre, first + half), last - half)
    return [centre - half + i * step for i in range(count)]


def capsule_mesh(name: str, segments: list[tuple[Vector, Vector]], radius: float) -> bpy.types.Mesh:
    """One mesh: a cylinder and two spheres per segment."""
    import bmesh  # the bpy module puts bmesh on the path once imported

    bm = bmesh.new()
    for head, tail in segments:
        axis = tail - head
        for point in (head, tail):
            bmesh.ops.create_uvsphere(
                bm, u_segments=16, v_segments=8, radius=radius, matrix=Matrix.Translation(point)
            )
        if axis.length < 1e-6:
            continue
        rotation = axis.to_track_quat("Z", "Y").to_matrix().to_4x4()
        matrix = Matrix.Translation((head + tail) / 2) @ rotation
        bmesh.ops.create_cone(
            bm, cap_ends=False, segments=16, radius1=radius, radius2=radius, depth=axis.length, matrix=matrix
        )
    mesh = bpy.data.meshes.new(name)
    bm.to_mesh(mesh)
    bm.free()
    for polygon in mesh.polygons:
        polygon.use_smooth = True
    return mesh


def add_object(name: str, data, colour: tuple[float, ...], offset: Vector) -> bpy.types.Object:
    obj = bpy.data.objects.new(name, data)
    obj.color = colour
    obj.location = offset
    bpy.context.scene.collection.objects.link(obj)
    return obj


def label(text: str, location: Vector, size: float) -> None:
    curve = bpy.data.curves.new(text, "FONT")
    curve.body, curve.size, curve.align_x = text, size, "CENTER"
    obj = add_object(text, curve, (0.1, 0.1, 0.1, 1.0), location)
    obj.rotation_euler = (math.radians(90), 0.0, 0.0)


def build_scene(
    source: bpy.types.Object, cleaned: bpy.types.Object, frames: list[int], floor: float
) -> float:
    """Capsule snapshots of both armatures at `frames`, laid out along x, labels at `floor` + their
    height; returns the armature's units per metre (from a 1.7 m stature)."""
    heights = [tail.z for _, tail in bone_segments(source, frames[0])]
    scale = (max(heights) - min(heights)) / 1.7 or 1.0
    for column, frame in enumerate(frames):
        centre = Vector(bone_segments(source, frame)[0][0].xy.to_3d())
        for k, (obj, colour) in enumerate(((source, SOURCE_COLOUR), (cleaned, CLEANED_COLOUR))):
            offset = Vector(((COLUMN_GAP * column + PAIR_GAP * (k - 0.5)) * scale, 0.0, 0.0)) - centre
            mesh = capsule_mesh(f"{obj.name}_{frame}", bone_segments(obj, frame), RADIUS * scale)
            add_object(f"{obj.name}_{frame}", mesh, colour, offset)
        label(
            f"frame {frame}", Vector((COLUMN_GAP * column * scale, 0.0, floor + 1.95 * scale)), 0.14 * scale
        )
    source.hide_render = cleaned.hide_render = True
    return scale


def add_floor_camera(frames: list[int], scale: float, floor: float) -> None:
    width = COLUMN_GAP * len(frames) * scale
    bpy.ops.mesh.primitive_plane_add(size=1.0, location=(width / 2 - COLUMN_GAP * scale / 2, 0.0, floor))
    plane = bpy.context.active_object
    plane.scale = (width + 2 * scale, 4 * scale, 1.0)
    plane.color = (1.0, 1.0, 1.0, 1.0)

    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    camera.data.type = "ORTHO"
    camera.data.ortho_scale = width * 1.02
    centre = Vector((width / 2 - COLUMN_GAP * scale / 2, 0.0, floor + 0.95 * scale))
    direction = Vector((0.0, -1.0, 0.55)).normalized()
    camera.location = centre + direction * 10 * scale
    camera.rotation_euler = (-direction).to_track_quat("-Z", "Y").to_euler()
    camera.data.clip_end = 100 * scale
    bpy.context.scene.collection.objects.link(camera)
    bpy.context.scene.camera = camera


def render(out: Path, width: int, height: int) -> None:
    scene = bpy.context.scene
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    scene.render.film_transparent = False
    shading = scene.display.shading
    shading.light, shading.color_type = "STUDIO", "OBJECT"
    shading.show_shadows, shading.shadow_intensity = True, 0.45
    shading.show_cavity = True
    shading.studio_light = "paint.sl"  # of the bundled studio lights, the one that lights a floor best
    scene.view_settings.view_transform = "Standard"  # white stays white (AgX would grey it)
    scene.display.light_direction = (0.4, 0.5, 0.8)
    scene.world = bpy.data.worlds.new("World")
    scene.world.color = (1.0, 1.0, 1.0)
    scene.render.filepath = str(out)
    scene.render.image_settings.file_format = "PNG"
    out.parent.mkdir(parents=True, exist_ok=True)
    bpy.ops.render.render(write_still=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clip", type=Path, default=CLIP)
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--frames", type=int, nargs="+", help="frames to show (default: around the turn)")
    parser.add_argument("--size", type=int, nargs=2, default=(1200, 500), metavar=("W", "H"))
    args = parser.parse_args()
    obj = import_clip(args.clip)
    frames = args.frames or turn_frames(obj)
    source, cleaned, summary = clean_and_duplicate(obj)
    floor = min(min(h.z, t.z) for f in frames for h, t in bone_segments(source, f))
    scale = build_scene(source, cleaned, frames, floor)
    add_floor_camera(frames, scale, floor)
    legend = f"{args.clip.stem}: orange source, blue cleaned (whole clip: {summary})"
    middle = COLUMN_GAP * (len(frames) - 1) / 2 * scale
    label(legend, Vector((middle, 0.0, floor + 2.25 * scale)), 0.11 * scale)
    render(args.out, *args.size)
    print(f"frames {frames}: wrote {args.out}")


if __name__ == "__main__":
    main()
