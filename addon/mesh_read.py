"""Read an armature's skin in its rest pose: the meshes it deforms, triangulated, with bone weights.

The meshes are evaluated with the armature switched to its rest position, so modifiers before and
after the Armature modifier (a Mirror, a Subdivision) shape the result, then the pose is restored.
Out come plain arrays for `core.mesh_inertia`, in armature space and armature units (the armature
object's local space, as in `core.motion`). Envelope deformation is not read: only vertex groups.
"""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np


@dataclass
class SkinnedMesh:
    """The rest-pose skin of an armature, all its deformed meshes joined.

    vertices (V, 3) in armature space; triangles (T, 3) vertex indices, outward as Blender's face
    normals; weights (V, G) the vertex group weights of the deforming bones `group_names`, in the
    armature's bone order (0 where a vertex is not in a group).
    """

    vertices: np.ndarray
    triangles: np.ndarray
    weights: np.ndarray
    group_names: list[str]


def deformed_meshes(armature: bpy.types.Object) -> list[bpy.types.Object]:
    """Mesh objects in the view layer that `armature` deforms: through an Armature modifier shown in
    the viewport that names it, or as their parent of type Armature."""

    def deforms(obj: bpy.types.Object) -> bool:
        if obj.parent == armature and obj.parent_type == "ARMATURE":
            return True
        return any(m.type == "ARMATURE" and m.object == armature and m.show_viewport for m in obj.modifiers)

    view_layer = bpy.context.view_layer
    view_layer.update()  # objects linked since the last update are not listed until it syncs
    return [obj for obj in view_layer.objects if obj.type == "MESH" and deforms(obj)]


def read_skinned_mesh(
    armature: bpy.types.Object, meshes: list[bpy.types.Object] | None = None
) -> SkinnedMesh:
    """The rest-pose skin of `armature` from `meshes` (default: `deformed_meshes(armature)`).

    Only groups named like a bone with Deform on are kept, as the Armature modifier does. Raises
    ValueError when there is no mesh or no such group.
    """
    meshes = deformed_meshes(armature) if meshes is None else meshes
    if not meshes:
        raise ValueError(f"armature {armature.name!r} deforms no mesh")
    names = [
        bone.name
        for bone in armature.data.bones
        if bone.use_deform and any(bone.name in obj.vertex_groups for obj in meshes)
    ]
    if not names:
        raise ValueError(f"no mesh deformed by {armature.name!r} has a vertex group named like a deform bone")

    saved = armature.data.pose_position
    armature.data.pose_position = "REST"
    try:
        depsgraph = bpy.context.evaluated_depsgraph_get()
        to_armature = np.array(armature.matrix_world.inverted())
        parts = [_read_mesh(obj.evaluated_get(depsgraph), to_armature, names) for obj in meshes]
    finally:
        armature.data.pose_position = saved
        bpy.context.view_layer.update()

    offsets = np.cumsum([0] + [len(vertices) for vertices, _, _ in parts[:-1]])
    return SkinnedMesh(
        vertices=np.concatenate([vertices for vertices, _, _ in parts]),
        triangles=np.concatenate(
            [triangles + offset for (_, triangles, _), offset in zip(parts, offsets, strict=True)]
        ),
        weights=np.concatenate([weights for _, _, weights in parts]),
        group_names=names,
    )


def _read_mesh(
    evaluated: bpy.types.Object, to_armature: np.ndarray, names: list[str]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices (armature space), triangles and weights (V, len(names)) of one evaluated object."""
    column = {name: j for j, name in enumerate(names)}
    group_column = np.array([column.get(group.name, -1) for group in evaluated.vertex_groups], dtype=np.int64)
    mesh = evaluated.to_mesh()
    try:
        mesh.calc_loop_triangles()
        co = np.empty(3 * len(mesh.vertices), dtype=np.float32)
        mesh.vertices.foreach_get("co", co)
        triangles = np.empty(3 * len(mesh.loop_triangles), dtype=np.int32)
        mesh.loop_triangles.foreach_get("vertices", triangles)
        # Blender keeps weights per vertex with no bulk accessor; ~0.1 s per 200k weights.
        entries = [(v.index, g.group, g.weight) for v in mesh.vertices for g in v.groups]
    finally:
        evaluated.to_mesh_clear()

    matrix = to_armature @ np.array(evaluated.matrix_world)
    vertices = co.reshape(-1, 3).astype(np.float64) @ matrix[:3, :3].T + matrix[:3, 3]
    triangles = triangles.reshape(-1, 3).astype(np.int64)
    if np.linalg.det(matrix[:3, :3]) < 0:
        triangles = triangles[:, ::-1]  # a mirroring transform turns the faces inside out
    weights = np.zeros((len(vertices), len(names)))
    if entries:
        index, group, weight = np.array(entries).T
        columns = group_column[group.astype(np.int64)]
        kept = columns >= 0
        weights[index[kept].astype(np.int64), columns[kept]] = weight[kept]
    return vertices, triangles, weights
