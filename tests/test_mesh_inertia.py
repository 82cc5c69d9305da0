"""Mesh mass properties against closed-form values: boxes, prisms, spheres, capsules, cut limbs,
and a two-bone skinned mesh built in Blender and read through `addon.mesh_read`."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from foot_contact_physics.core.mesh_inertia import (
    MassProperties,
    mesh_mass_properties,
    scale_to_total_mass,
    segment_mass_properties,
)

BOX_TRIANGLES = np.array(
    [[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
     [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]]
)  # fmt: skip


def box(size: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    """A box of edge lengths `size` centred on the origin, faces outward."""
    corners = np.array([[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1]], dtype=float)
    corners = np.concatenate([corners, corners * [1, 1, -1]])
    return corners * np.asarray(size) / 2, BOX_TRIANGLES.copy()


def box_inertia(mass: float, size: tuple[float, float, float]) -> np.ndarray:
    a, b, c = size
    return mass / 12 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])


def revolution(radii: np.ndarray, heights: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """A closed surface of revolution about z: the profile (radius, height) runs from a pole
    (radius 0) at the bottom to one at the top; each ring is a regular n-gon."""
    angle = 2 * np.pi * np.arange(n) / n
    ring_r, ring_z = radii[1:-1], heights[1:-1]
    rings = np.stack(
        [np.outer(ring_r, np.cos(angle)), np.outer(ring_r, np.sin(angle)), np.repeat(ring_z[:, None], n, 1)],
        axis=-1,
    ).reshape(-1, 3)
    vertices = np.concatenate([[[0, 0, heights[0]]], rings, [[0, 0, heights[-1]]]])
    top = len(vertices) - 1
    k = np.arange(n)
    ring = [1 + i * n + k for i in range(len(ring_r))]
    triangles = [np.stack([np.zeros(n, int), np.roll(ring[0], -1), ring[0]], 1)]
    for lo, up in itertools.pairwise(ring):
        triangles.append(np.stack([lo, np.roll(lo, -1), np.roll(up, -1)], 1))
        triangles.append(np.stack([lo, np.roll(up, -1), up], 1))
    triangles.append(np.stack([np.full(n, top), ring[-1], np.roll(ring[-1], -1)], 1))
    return vertices, np.concatenate(triangles)


def cylinder(radius: float, half_height: float, n: int, rings: int = 2):
    z = np.linspace(-half_height, half_height, rings)
    return revolution(
        np.concatenate([[0], np.full(rings, radius), [0]]), np.concatenate([[z[0]], z, [z[-1]]]), n
    )


def icosphere(subdivisions: int, radius: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    t = (1 + 5**0.5) / 2
    vertices = [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
                [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]]  # fmt: skip
    faces = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
             [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
             [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]]  # fmt: skip
    vertices = np.array(vertices, float) / np.linalg.norm(vertices[0])
    faces = np.array(faces)
    for _ in range(subdivisions):
        edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        unique, index = np.unique(edges, axis=0, return_inverse=True)
        middle = vertices[unique].sum(axis=1)
        ab, bc, ca = (len(vertices) + index.reshape(-1, 3)).T
        vertices = np.concatenate([vertices, middle / np.linalg.norm(middle, axis=1, keepdims=True)])
        a, b, c = faces.T
        faces = np.concatenate(
            [np.stack(t, 1) for t in ([a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca])]
        )
    return radius * vertices, faces


def rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    x, y, z = np.asarray(axis) / np.linalg.norm(axis)
    k = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def test_box_volume_com_inertia():
    size = (0.3, 0.5, 1.1)
    props = mesh_mass_properties(*box(size), density=2.0)
    assert props.volume == pytest.approx(0.3 * 0.5 * 1.1, rel=1e-12)
    assert props.mass == pytest.approx(2 * props.volume, rel=1e-12)
    np.testing.assert_allclose(props.com, 0, atol=1e-15)
    np.testing.assert_allclose(props.inertia, box_inertia(props.mass, size), rtol=1e-12, atol=1e-15)


def test_rotated_translated_box_moves_com_and_rotates_inertia():
    size = (0.2, 0.4, 0.9)
    vertices, triangles = box(size)
    R, offset = rotation([1, 2, -0.5], 0.8), np.array([3.0, -20.0, 7.5])
    props = mesh_mass_properties(vertices @ R.T + offset, triangles)
    np.testing.assert_allclose(props.com, offset, atol=1e-12)
    expected = R @ box_inertia(props.volume, size) @ R.T
    np.testing.assert_allclose(props.inertia, expected, rtol=1e-9, atol=1e-14)


def test_prism_matches_the_regular_polygon_exactly():
    n, radius, half = 12, 0.07, 0.2
    props = mesh_mass_properties(*cylinder(radius, half, n))
    area = n / 2 * radius**2 * np.sin(2 * np.pi / n)
    polar = n * radius**4 / 12 * np.sin(2 * np.pi / n) * (2 + np.cos(2 * np.pi / n))
    h = 2 * half
    assert props.volume == pytest.approx(area * h, rel=1e-12)
    expected = np.diag([h * polar / 2 + area * h**3 / 12] * 2 + [h * polar])
    np.testing.assert_allclose(props.inertia, expected, rtol=1e-12, atol=1e-18)


def test_icosphere_converges_to_two_fifths_m_r_squared():
    radius, errors = 0.3, []
    for level in range(5):
        props = mesh_mass_properties(*icosphere(level, radius))
        # Icosahedral symmetry makes the tensor isotropic at every level.
        np.testing.assert_allclose(props.inertia, props.inertia[0, 0] * np.eye(3), atol=1e-12 * radius**5)
        errors.append(abs(props.inertia[0, 0] / (props.mass * radius**2) - 0.4) / 0.4)
    assert all(later < earlier / 3 for earlier, later in itertools.pairwise(errors))
    assert errors[-1] < 2e-3


def test_capsule_matches_the_closed_form_within_discretisation():
    r, h, n = 0.06, 0.3, 256
    phi = np.linspace(-np.pi / 2, 0, 65)
    radii = np.concatenate([r * np.cos(phi), r * np.cos(phi[::-1])])
    heights = np.concatenate([-h / 2 + r * np.sin(phi), h / 2 - r * np.sin(phi[::-1])])
    props = mesh_mass_properties(*revolution(radii, heights, n))
    m_cyl, m_sph = np.pi * r * r * h, 4 / 3 * np.pi * r**3
    axial = m_cyl * r * r / 2 + m_sph * 0.4 * r * r
    transverse = m_cyl * (r * r / 4 + h * h / 12) + m_sph * (0.4 * r * r + h * h / 4 + 3 * h * r / 8)
    assert props.volume == pytest.approx(m_cyl + m_sph, rel=1e-3)
    np.testing.assert_allclose(np.diag(props.inertia), [transverse, transverse, axial], rtol=1e-3)
    np.testing.assert_allclose(props.com, 0, atol=1e-12)


def test_open_inverted_and_flat_meshes_are_rejected():
    vertices, triangles = box((1, 1, 1))
    with pytest.raises(ValueError, match="not closed"):
        mesh_mass_properties(vertices, triangles[2:])
    with pytest.raises(ValueError, match="inside out"):
        mesh_mass_properties(vertices, triangles[:, ::-1])
    with pytest.raises(ValueError, match="not consistently oriented"):
        mesh_mass_properties(vertices, np.concatenate([triangles, triangles[:1]]))
    with pytest.raises(ValueError, match="zero or negative volume"):
        mesh_mass_properties(vertices[:3], [[0, 1, 2], [0, 2, 1]])  # a two-sided triangle


def test_fill_holes_caps_an_open_top_flat():
    vertices, triangles = box((0.4, 0.6, 0.8))
    props = mesh_mass_properties(vertices, np.delete(triangles, [2, 3], axis=0), fill_holes=True)
    assert props.volume == pytest.approx(0.4 * 0.6 * 0.8, rel=1e-12)
    np.testing.assert_allclose(props.inertia, box_inertia(props.mass, (0.4, 0.6, 0.8)), rtol=1e-12)


def test_split_vertices_along_seams_still_count_as_closed():
    vertices, triangles = box((1, 2, 3))
    # Every triangle with its own three vertices, as an importer splitting per-face normals does.
    props = mesh_mass_properties(vertices[triangles.reshape(-1)], np.arange(36).reshape(12, 3))
    assert props.volume == pytest.approx(6.0, rel=1e-12)


def test_oblique_cut_through_a_cylinder_recovers_each_half():
    """Weights crossing the plane z = k x: the upper piece of the cylinder (radius r, |z| <= H) has
    volume pi r^2 H and centre of mass (-k r^2 / 4H, 0, H/2 - k^2 r^2 / 8H)."""
    r, H, k = 0.05, 0.2, 0.8
    vertices, triangles = cylinder(r, H, n=64, rings=51)
    upper = np.clip(0.5 + (vertices[:, 2] - k * vertices[:, 0]) / 0.02, 0, 1)
    parts = segment_mass_properties(
        vertices, triangles, np.stack([upper, 1 - upper], 1), ["upper", "lower"], total_mass=2.0
    )
    assert parts["upper"].mass == pytest.approx(1.0, rel=1e-12)  # the halves are congruent
    np.testing.assert_allclose(
        parts["upper"].com, [-k * r * r / (4 * H), 0, H / 2 - k * k * r * r / (8 * H)], atol=2e-5
    )
    np.testing.assert_allclose(
        parts["lower"].com, [k * r * r / (4 * H), 0, -H / 2 + k * k * r * r / (8 * H)], atol=2e-5
    )


def test_segments_add_up_to_the_whole_mesh_exactly():
    vertices, triangles = icosphere(3, 0.25)
    centres = np.array([[0.25, 0, 0], [-0.1, 0.2, 0.1], [0, -0.1, -0.25]])
    weights = np.exp(-30 * ((vertices[:, None, :] - centres[None]) ** 2).sum(-1))
    parts = segment_mass_properties(vertices, triangles, weights, ["a", "b", "c"], total_mass=70.0)
    whole = mesh_mass_properties(
        vertices, triangles, density=70.0 / mesh_mass_properties(vertices, triangles).volume
    )
    masses = np.array([p.mass for p in parts.values()])
    assert masses.sum() == pytest.approx(70.0, rel=1e-12)
    assert masses.min() > 10.0  # three real pieces, not one piece and two slivers
    com = sum(p.mass * p.com for p in parts.values()) / masses.sum()
    np.testing.assert_allclose(com, whole.com, atol=1e-12)
    inertia = sum(
        p.inertia + p.mass * ((d := p.com - com) @ d * np.eye(3) - np.outer(d, d)) for p in parts.values()
    )
    np.testing.assert_allclose(inertia, whole.inertia, rtol=1e-10, atol=1e-12)


def test_segment_errors_name_the_problem():
    vertices, triangles = box((1, 1, 1))
    ones = np.ones((8, 1))
    with pytest.raises(ValueError, match=r"no triangle.*: b"):
        segment_mass_properties(vertices, triangles, np.hstack([ones, 0 * ones]), ["a", "b"], 1.0)
    with pytest.raises(ValueError, match="12 triangles have no weight"):
        segment_mass_properties(vertices, triangles, 0 * ones, ["a"], 1.0)
    with pytest.raises(ValueError, match="shape"):
        segment_mass_properties(vertices, triangles, ones, ["a", "b"], 1.0)


def test_scale_to_total_mass_keeps_one_density():
    parts = {
        "a": MassProperties(2.0, 2.0, np.zeros(3), np.eye(3)),
        "b": MassProperties(6.0, 6.0, np.ones(3), 2 * np.eye(3)),
    }
    scaled = scale_to_total_mass(parts, 80.0)
    assert scaled["a"].mass == pytest.approx(20.0) and scaled["b"].mass == pytest.approx(60.0)
    np.testing.assert_allclose(scaled["b"].inertia, 20 * np.eye(3))
    assert scaled["a"].volume == 2.0


def stepped_column(thigh: tuple, shin: tuple, shin_x: float):
    """A thigh box (width, depth, length) on z in [0, length] welded onto a narrower shin box
    below z = 0, shifted by `shin_x`: four square rings (shin bottom, shin top, thigh bottom,
    thigh top) and the quads between them, each ring counter-clockwise seen from +z."""
    square = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) / 2
    rings = [
        (square * shin[:2] + [shin_x, 0], -shin[2]),
        (square * shin[:2] + [shin_x, 0], 0.0),
        (square * thigh[:2], 0.0),
        (square * thigh[:2], thigh[2]),
    ]
    vertices = [[x, y, z] for xy, z in rings for x, y in xy]
    faces = [(3, 2, 1, 0), (12, 13, 14, 15)]
    for r in range(3):
        faces += [(4 * r + k, 4 * r + (k + 1) % 4, 4 * r + 4 + (k + 1) % 4, 4 * r + 4 + k) for k in range(4)]
    return vertices, faces


THIGH, SHIN, SHIN_X = (0.18, 0.2, 0.45), (0.1, 0.12, 0.4), 0.02


def build_leg(scene):
    """An armature (thigh, shin and a non-deform 'ik' bone), moved, rotated, scaled and posed, and
    the stepped column skinned to it, mirrored in the armature's x (so the shin sits at -SHIN_X)."""
    import bpy
    from mathutils import Euler, Matrix

    armature = bpy.data.objects.new("rig", bpy.data.armatures.new("rig"))
    scene.collection.objects.link(armature)
    armature.matrix_world = Matrix.LocRotScale((1, 2, 3), Euler((0, 0, 0.5)), (2, 2, 2))
    bpy.context.view_layer.objects.active = armature
    bpy.ops.object.mode_set(mode="EDIT")
    bones = armature.data.edit_bones
    for name, head, tail in [("thigh", THIGH[2], 0), ("shin", 0, -SHIN[2]), ("ik", 0, -0.1)]:
        bone = bones.new(name)
        bone.head, bone.tail = (0, 0, head), (0, 0, tail)
    bones["shin"].parent = bones["thigh"]
    bones["ik"].use_deform = False
    bpy.ops.object.mode_set(mode="OBJECT")
    armature.pose.bones["shin"].rotation_quaternion = (0.7, 0.7, 0, 0)
    armature.pose.bones["thigh"].location = (0.3, 0, 0)

    mesh = bpy.data.meshes.new("legs")
    vertices, faces = stepped_column(THIGH, SHIN, SHIN_X)
    mesh.from_pydata(vertices, [], faces)
    body = bpy.data.objects.new("legs", mesh)
    scene.collection.objects.link(body)
    body.parent = armature
    body.matrix_parent_inverse = Matrix.Identity(4)
    body.matrix_basis = Matrix.Diagonal((-1, 1, 1, 1))
    body.modifiers.new("skin", "ARMATURE").object = armature
    # Rings 0-3: shin bottom, shin top (shared half and half: the cut), thigh bottom, thigh top.
    # 'ik' (a non-deform bone) and 'mask' (no bone) must be ignored.
    ring = [list(range(4 * r, 4 * r + 4)) for r in range(4)]
    for name, members, weight in [
        ("shin", ring[0], 1.0), ("shin", ring[1], 0.5), ("thigh", ring[1], 0.5),
        ("thigh", ring[2] + ring[3], 1.0), ("ik", range(16), 1.0), ("mask", range(16), 1.0),
    ]:  # fmt: skip
        group = body.vertex_groups.get(name) or body.vertex_groups.new(name=name)
        group.add(list(members), weight, "REPLACE")
    return armature, body


def test_two_bone_skin_read_from_blender_splits_into_its_boxes(empty_scene):
    from foot_contact_physics.addon.mesh_read import read_skinned_mesh

    armature, _ = build_leg(empty_scene)
    skin = read_skinned_mesh(armature)
    assert skin.group_names == ["thigh", "shin"]
    assert armature.data.pose_position == "POSE"
    assert skin.vertices.shape == (16, 3) and skin.triangles.shape == (28, 3)

    parts = segment_mass_properties(skin.vertices, skin.triangles, skin.weights, skin.group_names, 10.0)
    volumes = {"thigh": np.prod(THIGH), "shin": np.prod(SHIN)}
    total = sum(volumes.values())
    expected_com = {"thigh": [0, 0, THIGH[2] / 2], "shin": [-SHIN_X, 0, -SHIN[2] / 2]}
    # The cut is the flat shin-top ring, so the split is exact up to Blender's float32 positions.
    for name, size in [("thigh", THIGH), ("shin", SHIN)]:
        mass = 10.0 * volumes[name] / total
        assert parts[name].volume == pytest.approx(volumes[name], rel=1e-5)
        assert parts[name].mass == pytest.approx(mass, rel=1e-5)
        np.testing.assert_allclose(parts[name].com, expected_com[name], atol=1e-6)
        np.testing.assert_allclose(parts[name].inertia, box_inertia(mass, size), rtol=1e-5, atol=1e-7)


def test_deformed_meshes_are_found_and_joined(empty_scene):
    import bpy

    from foot_contact_physics.addon.mesh_read import deformed_meshes, read_skinned_mesh

    armature, body = build_leg(empty_scene)
    empty_scene.collection.objects.link(bpy.data.objects.new("prop", bpy.data.meshes.new("prop")))
    cloak = bpy.data.objects.new("cloak", bpy.data.meshes.new("cloak"))
    empty_scene.collection.objects.link(cloak)
    cloak.parent, cloak.parent_type = armature, "ARMATURE"
    assert set(deformed_meshes(armature)) == {body, cloak}

    once, twice = read_skinned_mesh(armature, [body]), read_skinned_mesh(armature, [body, body])
    np.testing.assert_array_equal(twice.triangles, np.concatenate([once.triangles, once.triangles + 16]))
    np.testing.assert_array_equal(twice.weights, np.concatenate([once.weights, once.weights]))
    np.testing.assert_array_equal(twice.vertices, np.concatenate([once.vertices, once.vertices]))
