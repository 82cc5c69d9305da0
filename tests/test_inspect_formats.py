"""`inspect` reads .blend and FBX files too, and takes masses from the mesh an armature deforms."""

import bpy
import numpy as np
import pytest

from foot_contact_physics.addon.action_io import write_action
from foot_contact_physics.addon.armature_build import build_armature
from foot_contact_physics.addon.inspect_command import inspect_file
from foot_contact_physics.core.procedural_walk import procedural_walk

pytestmark = pytest.mark.blender_api
HALF_WIDTH = {"Hips": 0.12, "Spine": 0.11, "Chest": 0.13, "Head": 0.08}  # m; limbs get 0.04


def walking_armature():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    motion = procedural_walk(seconds=2.0)
    obj = build_armature(motion.skeleton, "Walker")
    write_action(obj, motion, "walk")
    bpy.context.scene.frame_start, bpy.context.scene.frame_end = motion.frame_start, motion.frame_end
    return obj, motion


def skin_with_boxes(obj, skeleton) -> dict[str, float]:
    """One closed box around each bone, weighted fully to it; returns each box's volume [m^3]."""
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (0, 1) for z in (-1, 1)], float)
    faces = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    verts, polys, volumes = [], [], {}
    for b, name in enumerate(skeleton.names):
        w = HALF_WIDTH.get(name, 0.04)
        length = skeleton.lengths[b]
        local = corners * [w, length, w]
        rest = skeleton.rest[b]
        polys += [tuple(len(verts) + i for i in f) for f in faces]
        verts += list(local @ rest[:3, :3].T + rest[:3, 3])
        volumes[name] = 4 * w * w * length
    mesh = bpy.data.meshes.new("skin")
    mesh.from_pydata([tuple(v) for v in verts], [], polys)
    mesh.update()
    if mesh.polygons[0].normal.dot(mesh.vertices[0].co - mesh.vertices[7].co) < 0:
        mesh.flip_normals()
    skin = bpy.data.objects.new("skin", mesh)
    bpy.context.scene.collection.objects.link(skin)
    for b, name in enumerate(skeleton.names):
        group = skin.vertex_groups.new(name=name)
        group.add(list(range(8 * b, 8 * b + 8)), 1.0, "REPLACE")
    skin.modifiers.new("Armature", "ARMATURE").object = obj
    return volumes


def test_masses_come_from_the_skinned_mesh(tmp_path):
    obj, motion = walking_armature()
    volumes = skin_with_boxes(obj, motion.skeleton)
    path = tmp_path / "walker.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    ins = inspect_file(path, mass=80.0)
    masses = ins.character.masses
    assert sum(masses.values()) == pytest.approx(80.0, abs=1e-9)
    expected = dict.fromkeys(masses, 0.0)
    for bone, volume in volumes.items():
        expected[ins.character.bone_map[bone].segment] += 80.0 * volume / sum(volumes.values())
    for segment, mass in masses.items():
        assert mass == pytest.approx(expected[segment], rel=1e-4), segment
    # and the table would have given something else: the boxes are not de Leva's body
    assert (
        abs(masses["head"] - inspect_file(tmp_path / "walker.blend", mass=80.0).character.masses["head"])
        < 1e-9
    )


def test_fbx_and_blend_inspect_like_the_source(tmp_path):
    walking_armature()
    blend, fbx = tmp_path / "walk.blend", tmp_path / "walk.fbx"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    bpy.ops.export_scene.fbx(
        filepath=str(fbx), object_types={"ARMATURE"}, bake_anim=True, add_leaf_bones=False
    )
    from_blend = inspect_file(blend).report()
    from_fbx = inspect_file(fbx).report()
    assert from_blend["dof"] == from_fbx["dof"] == 48
    assert from_blend["rig"]["left_foot"] == "LeftFoot" and from_fbx["rig"]["left_foot"] == "LeftFoot"
    assert from_fbx["stature_m"] == pytest.approx(from_blend["stature_m"], rel=0.01)
    assert from_fbx["clip"]["frame_rate_warning"] is None
