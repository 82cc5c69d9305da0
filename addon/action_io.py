"""Exact transfer between an armature's action and `core.motion.Motion`, in bulk.

Reading takes keyframes with `foreach_get` instead of stepping the scene; writing makes a new
action with `keyframe_points.add` + `foreach_set`. Both action APIs are handled: legacy
(`Action.fcurves`, Blender 4.2 LTS) and slotted (slots, layers -> strips -> channelbags, 4.4+;
the only one in 5.0). Pose channels are in each bone's rest frame and armature units; rotations
cross as unit quaternions (w, x, y, z) whatever the bone's rotation mode.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Sequence

import bpy
import numpy as np

from ..core.motion import Motion, Skeleton, quaternion_matrices
from ..core.stable_math import arctan2

EULER_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
_INTERPOLATION = bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items
_LINEAR = _INTERPOLATION["LINEAR"].value
_PLAIN = [_INTERPOLATION[name].value for name in ("CONSTANT", "LINEAR", "BEZIER")]
# Blender keys are float32 and an infinite value is stored as the largest float32.
_INFINITE_KEY = float(np.finfo(np.float32).max)


def action_api() -> str:
    """'slotted' when actions have slots and layers (Blender 4.4+), else 'legacy'."""
    return "slotted" if "slots" in bpy.types.Action.bl_rna.properties else "legacy"


def assigned_fcurves(obj: bpy.types.Object) -> Sequence[bpy.types.FCurve]:
    """The F-curves of `obj`'s active action that Blender evaluates for it (its slot's, if slotted)."""
    anim_data = obj.animation_data
    action = anim_data.action if anim_data else None
    if action is None:
        return ()
    if action_api() == "legacy":
        return action.fcurves
    from bpy_extras import anim_utils

    channelbag = anim_utils.action_get_channelbag_for_slot(action, anim_data.action_slot)
    return channelbag.fcurves if channelbag else ()


def action_fcurves(action: bpy.types.Action) -> list[bpy.types.FCurve]:
    """Every F-curve of `action`: of every slot, layer and strip when slotted."""
    if action_api() == "legacy":
        return list(action.fcurves)
    return [
        fc
        for layer in action.layers
        for strip in layer.strips
        for bag in strip.channelbags
        for fc in bag.fcurves
    ]


def keys_digest(action: bpy.types.Action) -> str:
    """SHA-256 of every key of `action` (frames, values, handles, interpolation): equal digests mean
    the keys are unchanged, which is how the tools prove an original action was left alone."""
    digest = hashlib.sha256()
    for fc in sorted(action_fcurves(action), key=lambda fc: (fc.data_path, fc.array_index)):
        digest.update(f"{fc.data_path}[{fc.array_index}]".encode())
        points = fc.keyframe_points
        for prop, width in (("co", 2), ("handle_left", 2), ("handle_right", 2), ("interpolation", 1)):
            values = np.empty(width * len(points), dtype=np.float32 if width == 2 else np.int32)
            points.foreach_get(prop, values)
            digest.update(values.tobytes())
    return digest.hexdigest()


def read_motion(
    obj: bpy.types.Object, fps: float | None = None, frame_range: tuple[int, int] | None = None
) -> Motion:
    """The armature's active action as a Motion: every bone's pose basis on every integer frame.

    `fps` [frames/s] defaults to the scene's `fps / fps_base`; `frame_range` (first, last,
    inclusive) to the action's frame range. Channels without an F-curve (or with a muted one) take
    the pose bone's current value; a connected bone's location is read as zero, since Blender
    ignores it. NLA tracks, drivers and constraints are not the action's and are not read.
    """
    action = _active_action(obj)
    fcurves = assigned_fcurves(obj)
    first, last = _frame_span(obj, action, fcurves, frame_range)
    if fps is None:
        render = (obj.users_scene[0] if obj.users_scene else bpy.context.scene).render
        fps = render.fps / render.fps_base

    skeleton = _skeleton(obj.data)
    curves = {(fc.data_path, fc.array_index): fc for fc in fcurves if not _is_ignored(fc)}
    frames = np.arange(first, last + 1, dtype=np.float64)
    shape = (len(frames), len(skeleton.names))
    locations, scales, rotations = np.empty((*shape, 3)), np.empty((*shape, 3)), np.empty((*shape, 4))
    for b, name in enumerate(skeleton.names):
        pb = obj.pose.bones[name]
        prefix = _bone_path(name)
        locations[:, b] = _channels(curves, prefix + "location", pb.location, frames)
        if pb.bone.use_connect:
            locations[:, b] = 0.0
        scales[:, b] = _channels(curves, prefix + "scale", pb.scale, frames)
        if pb.rotation_mode == "QUATERNION":
            raw = _channels(curves, prefix + "rotation_quaternion", pb.rotation_quaternion, frames)
            rotations[:, b] = _normalised_quaternions(raw)
        elif pb.rotation_mode == "AXIS_ANGLE":
            raw = _channels(curves, prefix + "rotation_axis_angle", pb.rotation_axis_angle, frames)
            rotations[:, b] = axis_angle_to_quaternions(raw)
        else:
            raw = _channels(curves, prefix + "rotation_euler", pb.rotation_euler, frames)
            rotations[:, b] = euler_to_quaternions(raw, pb.rotation_mode)
    return Motion(
        skeleton=skeleton,
        locations=locations,
        rotations=rotations,
        scales=scales,
        fps=float(fps),
        frame_start=first,
        world=np.array(obj.matrix_world),
        name=action.name,
    )


def write_action(obj: bpy.types.Object, motion: Motion, name: str) -> bpy.types.Action:
    """Key `motion` into a new action named `name` and make it the armature's active action.

    Each bone gets location, scale and the rotation channels of its pose bone's current rotation
    mode (quaternions kept on one hemisphere frame to frame, Euler angles and axis-angles
    continuous), LINEAR, in F-curve groups named after the bones. A channel whose values are all
    equal (in float32, the key precision) is keyed on the first and last frame only, which
    evaluates the same. The previous action is left untouched and gets a fake user so it survives.
    """
    _require_armature(obj)
    missing = [n for n in motion.skeleton.names if n not in obj.pose.bones]
    if missing:
        raise ValueError(
            f"armature {obj.name!r} lacks the motion's bones {missing[:5]}; use the armature it came from"
        )
    anim_data = obj.animation_data_create()
    if anim_data.use_tweak_mode:
        raise ValueError(f"armature {obj.name!r} is in NLA tweak mode; exit tweak mode before baking")
    if anim_data.action is not None:
        anim_data.action.use_fake_user = True

    action = bpy.data.actions.new(name)
    new_fcurve, slot = _fcurve_factory(obj, action)
    frames = motion.frame_start + np.arange(motion.n_frames, dtype=np.float64)
    modes = [obj.pose.bones[bone].rotation_mode for bone in motion.skeleton.names]
    rotation_channels = _rotation_channels(motion.rotations, modes)
    for b, bone in enumerate(motion.skeleton.names):
        path, values = rotation_channels[b]
        channels = (("location", motion.locations[:, b]), (path, values), ("scale", motion.scales[:, b]))
        for prop, columns in channels:
            for index in range(columns.shape[1]):
                _key(new_fcurve(_bone_path(bone) + prop, index, bone), frames, columns[:, index])
    anim_data.action = action
    if slot is not None:
        anim_data.action_slot = slot
    return action


def euler_to_quaternions(euler: np.ndarray, order: str) -> np.ndarray:
    """Unit quaternions (..., 4) w, x, y, z of Euler angles (..., 3) x, y, z [rad] in Blender's
    `order` ("XYZ": turn about X first, then Y, then Z, so R = Rz Ry Rx)."""
    half = 0.5 * np.asarray(euler, dtype=np.float64)
    q = np.zeros((*half.shape[:-1], 4))
    q[..., 0] = 1.0
    for letter in order:
        axis = "XYZ".index(letter)
        turn = np.zeros_like(q)
        turn[..., 0] = np.cos(half[..., axis])
        turn[..., 1 + axis] = np.sin(half[..., axis])
        q = _quaternion_product(turn, q)
    return q


def quaternions_to_euler(q: np.ndarray, order: str) -> np.ndarray:
    """Euler angles (F, ..., 3) [rad] in `order` of unit quaternions (F, ..., 4), continuous along
    the first axis: each frame takes the one of Blender's two solutions nearest the previous
    frame's, then angles are unwrapped by whole turns (as `Euler.make_compatible` does)."""
    first, second = _matrix_to_euler_pair(quaternion_matrices(q), order)
    chosen = np.empty_like(first)
    chosen[0] = first[0]
    for f in range(1, len(q)):
        d1 = np.abs(_wrap(first[f] - chosen[f - 1])).sum(-1)
        d2 = np.abs(_wrap(second[f] - chosen[f - 1])).sum(-1)
        chosen[f] = np.where((d2 < d1)[..., None], second[f], first[f])
    return np.unwrap(chosen, axis=0)


def axis_angle_to_quaternions(axis_angle: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) of Blender axis-angles (..., 4) = angle [rad], axis x, y, z;
    a zero axis gives the identity, as in Blender."""
    axis_angle = np.asarray(axis_angle, dtype=np.float64)
    norm = np.linalg.norm(axis_angle[..., 1:], axis=-1, keepdims=True)
    half = 0.5 * axis_angle[..., :1]
    q = np.concatenate([np.cos(half), np.sin(half) * axis_angle[..., 1:] / np.where(norm > 0, norm, 1)], -1)
    q[norm[..., 0] == 0] = (1.0, 0.0, 0.0, 0.0)
    return q


def quaternions_to_axis_angle(q: np.ndarray) -> np.ndarray:
    """Blender axis-angles (F, ..., 4) = angle [rad], unit axis, of unit quaternions (F, ..., 4),
    continuous along the first axis: the axis never flips (the angle changes sign instead) and the
    angle is unwrapped by whole turns. A null rotation keeps the axis of the nearest earlier frame
    that has one (of the first such frame before any; +Y, Blender's default, if none has)."""
    q = np.asarray(q, dtype=np.float64)
    sin_half = np.linalg.norm(q[..., 1:], axis=-1)
    defined = sin_half > 0
    axis = np.where(
        defined[..., None], q[..., 1:] / np.where(defined, sin_half, 1)[..., None], (0.0, 1.0, 0.0)
    )
    frame = np.arange(len(q)).reshape(-1, *[1] * (q.ndim - 2))
    latest = np.maximum.accumulate(np.where(defined, frame, -1), axis=0)
    source = np.where(latest >= 0, latest, np.argmax(defined, axis=0))
    axis = np.take_along_axis(axis, source[..., None], axis=0)
    angle = 2.0 * arctan2(sin_half, q[..., 0])
    sign = _continuity_signs(np.sum(axis[1:] * axis[:-1], axis=-1) < 0)
    angle = np.unwrap(angle * sign, axis=0)
    return np.concatenate([angle[..., None], axis * sign[..., None]], -1)


def _require_armature(obj: bpy.types.Object | None) -> None:
    if obj is None or obj.type != "ARMATURE":
        kind = "nothing" if obj is None else f"{obj.name!r}, a {obj.type.lower()} object"
        raise ValueError(f"expected an armature, got {kind}; select the armature that carries the motion")


def _active_action(obj: bpy.types.Object) -> bpy.types.Action:
    _require_armature(obj)
    anim_data = obj.animation_data
    if anim_data is None or anim_data.action is None:
        raise ValueError(f"armature {obj.name!r} has no active action; assign one in the Action editor")
    if action_api() == "slotted" and anim_data.action_slot is None:
        raise ValueError(
            f"action {anim_data.action.name!r} has no slot for {obj.name!r}; pick one in the Action editor"
        )
    return anim_data.action


def _frame_span(
    obj: bpy.types.Object,
    action: bpy.types.Action,
    fcurves: Sequence[bpy.types.FCurve],
    frame_range: tuple[int, int] | None,
) -> tuple[int, int]:
    if frame_range is None:
        if not any(len(fc.keyframe_points) for fc in fcurves):
            raise ValueError(
                f"action {action.name!r} has no keys for {obj.name!r}; key it or give a frame range"
            )
        first, last = (round(frame) for frame in action.frame_range)
    else:
        first, last = (int(frame) for frame in frame_range)
    if last < first:
        raise ValueError(f"frame range {first}..{last} is empty; give a range whose last frame >= its first")
    return first, last


def _skeleton(armature: bpy.types.Armature) -> Skeleton:
    """Bones parent before child, otherwise in the armature's order."""
    order: list[bpy.types.Bone] = []
    placed: set[str] = set()
    for bone in armature.bones:
        chain = []
        while bone is not None and bone.name not in placed:
            chain.append(bone)
            bone = bone.parent
        for ancestor in reversed(chain):
            order.append(ancestor)
            placed.add(ancestor.name)
    index = {bone.name: i for i, bone in enumerate(order)}
    return Skeleton(
        names=[bone.name for bone in order],
        parents=[index[bone.parent.name] if bone.parent else -1 for bone in order],
        rest=np.array([np.array(bone.matrix_local) for bone in order]).reshape(-1, 4, 4),
        lengths=[bone.length for bone in order],
    )


def _bone_path(name: str) -> str:
    return f'pose.bones["{bpy.utils.escape_identifier(name)}"].'


def _is_ignored(fc: bpy.types.FCurve) -> bool:
    """Blender skips muted curves, curves in muted groups and curves with nothing to evaluate."""
    return fc.mute or (fc.group is not None and fc.group.mute) or len(fc.keyframe_points) == 0


def _channels(
    curves: dict[tuple[str, int], bpy.types.FCurve], path: str, current: Sequence[float], frames: np.ndarray
) -> np.ndarray:
    """(F, n) values of the n array elements of property `path` at `frames`."""
    out = np.empty((len(frames), len(current)))
    for index, value in enumerate(current):
        fc = curves.get((path, index))
        out[:, index] = value if fc is None else _finite(fc, _sample(fc, frames), frames)
    return out


def _finite(fc: bpy.types.FCurve, values: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """`values` of `fc` at `frames`; ValueError naming the bone, channel and first frame when the
    curve reaches Blender's stored infinity (NaN is left to the core's input check)."""
    bad = np.flatnonzero(np.abs(values) >= _INFINITE_KEY)
    if bad.size:
        bone, _, prop = fc.data_path.removeprefix('pose.bones["').rpartition('"].')
        count = f"{bad.size} frame{'s' if bad.size > 1 else ''}"
        raise ValueError(
            f"bone '{bpy.utils.unescape_identifier(bone)}' has infinite keys ({prop} {fc.array_index}) from "
            f"frame {int(frames[bad[0]])} ({count} in all): fix or delete those keys in the source "
            "and export again"
        )
    return values


def _sample(fc: bpy.types.FCurve, frames: np.ndarray) -> np.ndarray:
    """F-curve values at consecutive integer `frames`: the key's value where a key sits on the
    frame; elsewhere numpy's linear interpolation when the curve is plain linear with constant
    extrapolation, else `FCurve.evaluate`."""
    if len(fc.modifiers):
        return np.array([fc.evaluate(f) for f in frames])
    points = fc.keyframe_points
    co = np.empty(2 * len(points), dtype=np.float32)
    points.foreach_get("co", co)
    key_frames, key_values = co[0::2].astype(np.float64), co[1::2].astype(np.float64)
    out = np.full(len(frames), np.nan)
    slot = key_frames - frames[0]
    on_frame = (slot == np.round(slot)) & (slot >= 0) & (slot < len(frames))
    out[slot[on_frame].astype(np.int64)] = key_values[on_frame]
    todo = np.isnan(out)
    if not todo.any():
        return out
    interpolation = np.empty(len(points), dtype=np.uint8)
    points.foreach_get("interpolation", interpolation)
    if fc.extrapolation == "CONSTANT" and np.all(interpolation[:-1] == _LINEAR):
        out[todo] = np.interp(frames[todo], key_frames, key_values)
    elif np.all(np.isin(interpolation, _PLAIN)) and _is_flat(points, co[1]):
        out[todo] = co[1]
    else:
        out[todo] = [fc.evaluate(f) for f in frames[todo]]
    return out


def _is_flat(points: bpy.types.FCurveKeyframePoints, value: float) -> bool:
    """Whether every key and handle is at height `value`: then a curve of constant, linear and
    Bezier segments is that constant between and beyond its keys (a Bezier stays within the hull
    of its control points). Easings are excluded: an elastic one oscillates even from a value to
    itself."""
    heights = np.empty(6 * len(points), dtype=np.float32)
    for i, prop in enumerate(("co", "handle_left", "handle_right")):
        points.foreach_get(prop, heights[2 * i * len(points) : 2 * (i + 1) * len(points)])
    return bool(np.all(heights.reshape(3, -1, 2)[..., 1] == value))


def _fcurve_factory(
    obj: bpy.types.Object, action: bpy.types.Action
) -> tuple[Callable[[str, int, str], bpy.types.FCurve], bpy.types.ActionSlot | None]:
    """A function (data_path, index, group) -> new F-curve of the new `action` for `obj`, and the
    slot to assign the action with (None with the legacy API)."""
    if action_api() == "legacy":
        action.id_root = "OBJECT"
        return (lambda path, index, group: action.fcurves.new(path, index=index, action_group=group)), None
    from bpy_extras import anim_utils

    current = obj.animation_data.action_slot
    slot = action.slots.new(id_type="OBJECT", name=current.name_display if current else obj.name)
    fcurves = anim_utils.action_ensure_channelbag_for_slot(action, slot).fcurves
    return (lambda path, index, group: fcurves.new(path, index=index, group_name=group)), slot


def _rotation_channels(q: np.ndarray, modes: list[str]) -> dict[int, tuple[str, np.ndarray]]:
    """Per bone, the data path and (F, n) key values of quaternions (F, B, 4) in the bone's
    rotation mode (bones of one mode converted together)."""
    q = _normalised_quaternions(q)
    q = q * _continuity_signs(np.sum(q[1:] * q[:-1], axis=-1) < 0)[..., None]
    channels: dict[int, tuple[str, np.ndarray]] = {}
    for mode in set(modes):
        bones = [b for b, m in enumerate(modes) if m == mode]
        if mode == "QUATERNION":
            path, values = "rotation_quaternion", q[:, bones]
        elif mode == "AXIS_ANGLE":
            path, values = "rotation_axis_angle", quaternions_to_axis_angle(q[:, bones])
        else:
            path, values = "rotation_euler", quaternions_to_euler(q[:, bones], mode)
        for column, b in enumerate(bones):
            channels[b] = (path, values[:, column])
    return channels


def _key(fc: bpy.types.FCurve, frames: np.ndarray, values: np.ndarray) -> None:
    """Fill an empty F-curve with LINEAR keys; a constant channel gets its first and last key."""
    values = values.astype(np.float32)
    if len(values) > 2 and np.all(values == values[0]):
        frames, values = frames[[0, -1]], values[[0, -1]]
    points = fc.keyframe_points
    points.add(len(frames))
    points.foreach_set("co", np.column_stack([frames, values]).astype(np.float32).ravel())
    # uint8 is the keyframe's own enum storage, which lets foreach_set copy the buffer directly.
    points.foreach_set("interpolation", np.full(len(frames), _LINEAR, dtype=np.uint8))
    fc.update()  # handles, for whoever later switches the keys to Bezier


def _continuity_signs(flips: np.ndarray) -> np.ndarray:
    """(F, ...) signs +-1 that undo a sign flip between each frame and the next, from the (F-1, ...)
    booleans `flips` (True where frame f+1 flips relative to frame f)."""
    return np.concatenate([np.ones((1, *flips.shape[1:])), np.where(np.cumsum(flips, 0) % 2, -1.0, 1.0)])


def _normalised_quaternions(q: np.ndarray) -> np.ndarray:
    """Unit quaternions as Blender normalises them: a zero quaternion becomes (0, 1, 0, 0)."""
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    out = q / np.where(norm > 0, norm, 1)
    out[norm[..., 0] == 0] = (0.0, 1.0, 0.0, 0.0)
    return out


def _quaternion_product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        -1,
    )


def _matrix_to_euler_pair(m: np.ndarray, order: str) -> tuple[np.ndarray, np.ndarray]:
    """Both Euler solutions (..., 3) of rotation matrices (..., 3, 3), as Blender's
    `mat3_normalized_to_eulO2` computes them (one solution twice at gimbal lock)."""
    i, j, k = ("XYZ".index(c) for c in order)
    parity = 1.0 if order in ("XYZ", "YZX", "ZXY") else -1.0
    cy = np.hypot(m[..., i, i], m[..., j, i])
    regular = cy > 16.0 * np.finfo(np.float32).eps
    b1 = arctan2(-parity * m[..., k, i], cy)
    a1 = np.where(
        regular,
        arctan2(parity * m[..., k, j], m[..., k, k]),
        arctan2(-parity * m[..., j, k], m[..., j, j]),
    )
    c1 = np.where(regular, arctan2(parity * m[..., j, i], m[..., i, i]), 0.0)
    a2 = np.where(regular, arctan2(-parity * m[..., k, j], -m[..., k, k]), a1)
    b2 = np.where(regular, arctan2(-parity * m[..., k, i], -cy), b1)
    c2 = np.where(regular, arctan2(-parity * m[..., j, i], -m[..., i, i]), c1)
    first, second = np.empty((*m.shape[:-2], 3)), np.empty((*m.shape[:-2], 3))
    first[..., i], first[..., j], first[..., k] = a1, b1, c1
    second[..., i], second[..., j], second[..., k] = a2, b2, c2
    return first, second


def _wrap(angle: np.ndarray) -> np.ndarray:
    """Angles [rad] wrapped to [-pi, pi)."""
    return (angle + np.pi) % (2 * np.pi) - np.pi
