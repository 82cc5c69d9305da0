"""Action <-> Motion round trips are exact under Blender's own evaluation, with either action API.

Every test compares what Blender evaluates (`frame_set`, then pose matrices) for the original action
with what it evaluates for the action written from the arrays read out of it.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from foot_contact_physics.addon import action_io  # noqa: E402
from foot_contact_physics.addon.action_io import read_motion, write_action  # noqa: E402
from foot_contact_physics.addon.armature_build import ROTATION_MODES, build_armature  # noqa: E402
from foot_contact_physics.core.motion import Motion, Skeleton, quaternion_matrices  # noqa: E402

pytestmark = pytest.mark.blender_api

MOCAP_DIR = Path(__file__).resolve().parents[2] / "shared" / "mocap"
CLIPS = sorted(p.name for p in MOCAP_DIR.glob("*.bvh")) or ["(no clip)"]


def import_bvh(path: Path) -> bpy.types.Object:
    bpy.ops.import_anim.bvh(
        filepath=str(path), rotate_mode="NATIVE", update_scene_fps=True, update_scene_duration=True
    )
    return bpy.context.object


def evaluated_pose(obj: bpy.types.Object, names: list[str], frames) -> np.ndarray:
    """(F, B, 4, 4) armature-space pose matrices Blender evaluates, bones in `names` order."""
    scene = bpy.context.scene
    pose_names = [pb.name for pb in obj.pose.bones]
    order = [pose_names.index(n) for n in names]
    buffer = np.empty(16 * len(pose_names), dtype=np.float32)
    out = np.empty((len(frames), len(names), 4, 4))
    for i, frame in enumerate(frames):
        scene.frame_set(frame)
        obj.pose.bones.foreach_get("matrix", buffer)
        out[i] = buffer.reshape(-1, 4, 4).transpose(0, 2, 1)[order]  # Blender stores columns
    return out


def world_heads_tails(obj: bpy.types.Object, skeleton: Skeleton, frames) -> np.ndarray:
    """(F, B, 2, 3) world bone heads and tails as Blender evaluates them."""
    pose = np.array(obj.matrix_world) @ evaluated_pose(obj, skeleton.names, frames)
    heads = pose[..., :3, 3]
    tails = heads + pose[..., :3, 1] * skeleton.lengths[:, None]
    return np.stack([heads, tails], axis=-2)


def bvh_header(path: Path) -> tuple[int, float]:
    """(frame count, frame time [s]) from a BVH file's MOTION header."""
    text = path.read_text()
    frames = int(re.search(r"Frames:\s*(\d+)", text).group(1))
    frame_time = float(re.search(r"Frame Time:\s*([0-9.eE+-]+)", text).group(1))
    return frames, frame_time


def units_per_mm(skeleton: Skeleton) -> float:
    """Armature units per millimetre, from the rest height of a human (1-2.2 m): the BVH importer
    keeps the file's units, centimetres for every clip in the shared folder."""
    height = np.ptp(skeleton.rest_heads, axis=0).max()
    return 0.1 if height > 20.0 else 0.001


@pytest.mark.parametrize("clip", CLIPS)
def test_clip_round_trip_and_core_fk_reproduce_every_bone_at_every_frame(clip, mocap_dir, empty_scene):
    path = mocap_dir / clip
    obj = import_bvh(path)
    original = obj.animation_data.action
    original_keys = action_io.keys_digest(original)
    motion = read_motion(obj)
    n_frames, frame_time = bvh_header(path)
    assert motion.n_frames == n_frames
    assert motion.fps == pytest.approx(1.0 / frame_time, rel=1e-4)
    frames = range(motion.frame_start, motion.frame_end + 1)
    reference = world_heads_tails(obj, motion.skeleton, frames)
    tolerance = 0.1 * units_per_mm(motion.skeleton)
    fk_error = np.linalg.norm(motion.world_heads() - reference[..., 0, :], axis=-1).max()
    assert fk_error < tolerance, f"core forward kinematics off by {fk_error} units"

    written = write_action(obj, motion, f"{original.name}.roundtrip")
    assert obj.animation_data.action == written and written != original
    error = np.linalg.norm(world_heads_tails(obj, motion.skeleton, frames) - reference, axis=-1)
    assert error[..., 0].max() < tolerance, f"heads off by {error[..., 0].max()} units"
    assert error[..., 1].max() < tolerance, f"tails off by {error[..., 1].max()} units"

    assert original.use_fake_user and bpy.data.actions.get(original.name) == original
    assert action_io.keys_digest(original) == original_keys


def random_skeleton(rng: np.random.Generator, n_bones: int = 9) -> Skeleton:
    parents = [-1] + [int(rng.integers(0, b)) for b in range(1, n_bones)]
    rest = np.tile(np.eye(4), (n_bones, 1, 1))
    for b, p in enumerate(parents):
        rest[b, :3, :3] = quaternion_matrices(rng.normal(size=4))
        rest[b, :3, 3] = rng.normal(size=3) * 0.4 + (rest[p, :3, 3] if p >= 0 else 0.0)
    return Skeleton([f"bone.{b:02d}" for b in range(n_bones)], parents, rest, rng.uniform(0.1, 0.8, n_bones))


ROTATION_PATHS = {"QUATERNION": "rotation_quaternion", "AXIS_ANGLE": "rotation_axis_angle"}


def key_sparse_action(obj: bpy.types.Object, rng: np.random.Generator, last_frame: int = 30) -> None:
    """Random keys on 2-5 frames per channel (BEZIER, as Blender inserts them) on every bone's
    location and rotation and on every other bone's scale; then some curves LINEAR or CONSTANT,
    one with linear extrapolation, one with a noise modifier and one flat, to cover every sampling
    path."""
    for b, pb in enumerate(obj.pose.bones):
        rotation = ROTATION_PATHS.get(pb.rotation_mode, "rotation_euler")
        channels = [("location", 3), (rotation, 4 if rotation != "rotation_euler" else 3)]
        if b % 2:
            channels.append(("scale", 3))
        else:
            pb.scale = rng.uniform(0.7, 1.4, size=3)  # unkeyed: read from the pose bone
        for path, size in channels:
            for index in range(size):
                keyed = rng.choice(np.arange(1, last_frame + 1), size=rng.integers(2, 6), replace=False)
                for frame in sorted(keyed):
                    value = {"location": 0.3 * rng.normal(), "scale": rng.uniform(0.7, 1.4)}.get(path)
                    getattr(pb, path)[index] = rng.uniform(-4.0, 4.0) if value is None else value
                    pb.keyframe_insert(path, index=index, frame=float(frame))
    curves = list(action_io.assigned_fcurves(obj))
    for fc in curves[::2]:
        for point in fc.keyframe_points:
            point.interpolation = "LINEAR"
    for point in curves[1].keyframe_points:
        point.interpolation = "CONSTANT"
    curves[3].extrapolation = "LINEAR"
    curves[5].modifiers.new("NOISE").strength = 0.5
    for point in curves[7].keyframe_points:  # a flat BEZIER curve
        point.co.y = 0.25
    curves[7].update()


def connect_last_bone(obj: bpy.types.Object) -> None:
    """Connect the last child bone to its parent (its head moves to the parent's tail): Blender then
    ignores that bone's location channels."""
    bpy.ops.object.mode_set(mode="EDIT")
    child = next(eb for eb in reversed(obj.data.edit_bones) if eb.parent is not None)
    child.use_connect = True
    bpy.ops.object.mode_set(mode="OBJECT")


@pytest.mark.parametrize("rotation_mode", [*ROTATION_MODES, "MIXED"])
def test_generated_armature_round_trip_is_exact(rotation_mode, empty_scene):
    rng = np.random.default_rng(ROTATION_MODES.index(rotation_mode) if rotation_mode in ROTATION_MODES else 8)
    skeleton = random_skeleton(rng)
    obj = build_armature(skeleton, "generated", "QUATERNION" if rotation_mode == "MIXED" else rotation_mode)
    if rotation_mode == "MIXED":
        for b, pb in enumerate(obj.pose.bones):
            pb.rotation_mode = ROTATION_MODES[b % len(ROTATION_MODES)]
    connect_last_bone(obj)
    key_sparse_action(obj, rng)
    original = obj.animation_data.action
    original_keys = action_io.keys_digest(original)

    frames = range(-3, 35)  # past the keys on both sides: extrapolation is read too
    motion = read_motion(obj, frame_range=(frames[0], frames[-1]))
    names = motion.skeleton.names
    reference = evaluated_pose(obj, names, frames)
    assert np.abs(motion.pose_matrices() - reference).max() < 1e-4  # read + core FK match Blender
    part = read_motion(obj, fps=120.0, frame_range=(5, 9))
    assert part.fps == 120.0 and part.frame_start == 5 and part.skeleton.names == names
    assert np.abs(part.pose_matrices() - reference[8:13]).max() < 1e-4
    write_action(obj, motion, "generated.roundtrip")
    assert np.abs(evaluated_pose(obj, names, frames) - reference).max() < 1e-4
    assert action_io.keys_digest(original) == original_keys


def test_built_armature_reproduces_the_skeleton(empty_scene):
    skeleton = random_skeleton(np.random.default_rng(42), n_bones=12)
    obj = build_armature(skeleton, "built")
    bones = [obj.data.bones[name] for name in skeleton.names]  # Blender orders bones by hierarchy
    assert len(obj.data.bones) == len(bones)
    rest = np.array([np.array(b.matrix_local) for b in bones])
    assert np.abs(rest - skeleton.rest).max() < 1e-5
    assert np.abs(np.array([b.length for b in bones]) - skeleton.lengths).max() < 1e-6
    parents = [skeleton.names.index(b.parent.name) if b.parent else -1 for b in bones]
    assert parents == list(skeleton.parents)
    assert {pb.rotation_mode for pb in obj.pose.bones} == {"QUATERNION"}


def spinning_motion(skeleton: Skeleton, n_frames: int = 80) -> Motion:
    """Every bone turns 0.25 rad a frame (over 3 turns) about its own fixed axis, with the
    quaternion's sign flipped on every third frame, which encodes the same rotation."""
    rng = np.random.default_rng(7)
    axes = rng.normal(size=(skeleton.rest.shape[0], 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    half = 0.125 * np.arange(n_frames)[:, None, None]
    rotations = np.concatenate([np.cos(half) * np.ones_like(axes[:, :1]), np.sin(half) * axes], axis=-1)
    rotations[::3] *= -1.0
    locations = np.zeros((n_frames, len(axes), 3))
    locations[:, 0] = np.linspace(0.0, 2.0, n_frames)[:, None]
    return Motion(skeleton, locations, rotations, np.ones_like(locations), fps=24.0)


def written_curves(obj: bpy.types.Object, bone: str, path: str) -> list[bpy.types.FCurve]:
    """The active action's F-curves of one pose-bone property, by array index."""
    data_path = f'pose.bones["{bone}"].{path}'
    curves = [fc for fc in action_io.assigned_fcurves(obj) if fc.data_path == data_path]
    return sorted(curves, key=lambda fc: fc.array_index)


@pytest.mark.parametrize("rotation_mode", ROTATION_MODES)
def test_written_rotations_are_continuous_and_linear(rotation_mode, empty_scene):
    skeleton = random_skeleton(np.random.default_rng(3), n_bones=4)
    obj = build_armature(skeleton, "spinner", rotation_mode)
    motion = spinning_motion(skeleton)
    written = write_action(obj, motion, "spin")
    frames = range(motion.frame_start, motion.frame_end + 1)
    assert np.abs(evaluated_pose(obj, skeleton.names, frames) - motion.pose_matrices()).max() < 1e-4

    path = ROTATION_PATHS.get(rotation_mode, "rotation_euler")
    for name in skeleton.names:
        values = np.array([[fc.evaluate(f) for fc in written_curves(obj, name, path)] for f in frames])
        if rotation_mode == "QUATERNION":
            assert np.all(np.sum(values[1:] * values[:-1], axis=1) > 0)  # one hemisphere
        elif rotation_mode == "AXIS_ANGLE":
            assert np.all(np.sum(values[1:, 1:] * values[:-1, 1:], axis=1) > 0)  # axis never flips
            assert np.ptp(values[:, 0]) > 2 * np.pi and np.abs(np.diff(values[:, 0])).max() < 0.3
        else:
            assert np.ptp(values, axis=0).max() > 2 * np.pi  # unwrapped past a whole turn ...
            assert np.abs(np.diff(values, axis=0)).max() < np.pi  # ... with no jump of a turn
        scale_keys = [len(fc.keyframe_points) for fc in written_curves(obj, name, "scale")]
        assert scale_keys == [2, 2, 2]  # constant: first and last frame only
    root_keys = [len(fc.keyframe_points) for fc in written_curves(obj, skeleton.names[0], "location")]
    assert root_keys == [motion.n_frames] * 3

    for fc in action_io.assigned_fcurves(obj):
        assert fc.group.name == re.match(r'pose\.bones\["(.*)"\]', fc.data_path).group(1)
        interpolation = np.empty(len(fc.keyframe_points), dtype=np.int32)
        fc.keyframe_points.foreach_get("interpolation", interpolation)
        assert set(interpolation) == {
            bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items["LINEAR"].value
        }
    assert obj.animation_data.action == written


def test_the_action_api_of_this_blender_is_used(empty_scene):
    expected = "slotted" if bpy.app.version >= (4, 4, 0) else "legacy"
    assert action_io.action_api() == expected
    skeleton = random_skeleton(np.random.default_rng(1), n_bones=3)
    obj = build_armature(skeleton, "api")
    written = write_action(obj, spinning_motion(skeleton, n_frames=5), "api")
    n_curves = 3 * (3 + 4 + 3)  # location, quaternion, scale per bone
    if expected == "legacy":
        assert len(written.fcurves) == n_curves
    else:
        slot = written.slots[0]
        assert obj.animation_data.action_slot == slot and slot.target_id_type == "OBJECT"
        assert len(written.layers[0].strips[0].channelbag(slot).fcurves) == n_curves
    if bpy.app.version >= (5, 0, 0):
        assert "fcurves" not in bpy.types.Action.bl_rna.properties


def test_clear_errors(empty_scene):
    mesh = bpy.data.objects.new("mesh", bpy.data.meshes.new("mesh"))
    with pytest.raises(ValueError, match="expected an armature"):
        read_motion(mesh)
    obj = build_armature(random_skeleton(np.random.default_rng(2), n_bones=2), "bare")
    with pytest.raises(ValueError, match="no active action"):
        read_motion(obj)
    obj.pose.bones[0].keyframe_insert("location", frame=1.0)
    with pytest.raises(ValueError, match="empty"):
        read_motion(obj, frame_range=(5, 2))
