"""What a clip must be before the pipeline cleans it, and what is reported about it afterwards.

`check_motion` runs first (`Cleaner`): it raises `InputError` with one line saying what is wrong
and what to do (keys that are not finite, a clip too short for the reference's filter, bones the
character model measures that have no length, a rig that is not a humanoid). `input_report` then
describes a cleaned clip: the unit its armature was read in, bones of zero length that were kept,
frames where the body lies or sits on the floor (not modelled: `pass_through` puts the source back
there) and long flight phases. Limits are in `presets/checks/input.toml`.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import numpy as np

from .character import Character, bone_frames, character_settings
from .contact_schedule import frame_runs
from .motion import Motion
from .presets import PRESETS_DIR, Field, load_preset
from .rig import CHAIN_LINKS, RigMap, detect_rig

if TYPE_CHECKING:
    from .pipeline import CleanResult

INPUT_SCHEMA = {
    "zero_length": Field(float, low=0.0, high=0.1),
    "floor": {"pelvis": Field(float, low=0.0, high=1.0), "head": Field(float, low=0.0, high=1.0)},
    "flight": {"long_seconds": Field(float, low=0.0)},
}
_CHANNELS = {"locations": "location", "rotations": "rotation", "scales": "scale"}
_AXES = {"locations": "xyz", "rotations": "wxyz", "scales": "xyz"}


class InputError(ValueError):
    """A clip the pipeline cannot clean; the message says what is wrong and what to do, in one line."""


def input_limits() -> dict[str, Any]:
    """The limits of `presets/checks/input.toml`."""
    return load_preset(PRESETS_DIR / "checks" / "input.toml", INPUT_SCHEMA)


def check_motion(motion: Motion, settings: Any = None) -> RigMap:
    """Raise `InputError` (or the rig's `RigError`) when `motion` cannot be cleaned; returns its rig.

    `settings` is the pipeline's `CleanSettings` (or None): its `rig_map` and `character` are used.
    """
    check_finite(motion)
    check_length(motion, getattr(settings, "character", None))
    rig = detect_rig(
        motion.skeleton, rig_map=getattr(settings, "rig_map", None), pose=motion.pose_matrices()[0]
    )
    check_measured_bones(motion, rig)
    return rig


def check_finite(motion: Motion) -> None:
    """Every key and rest matrix finite, every rotation a non-zero quaternion; else `InputError`
    naming the first bad bone, channel and frame."""
    sk = motion.skeleton
    bad_rest = np.flatnonzero(~np.isfinite(sk.rest).all(axis=(1, 2)) | ~np.isfinite(sk.lengths))
    if bad_rest.size:
        raise InputError(
            f"bone '{sk.names[bad_rest[0]]}' has a rest pose that is not a number (NaN or infinite): "
            "the file's skeleton is broken; fix it and export again"
        )
    if not np.isfinite(motion.world).all():
        raise InputError("the armature's object transform is not a number (NaN or infinite); reset it")
    masks = {}
    for attr in _CHANNELS:
        values = getattr(motion, attr)
        bad = ~np.isfinite(values)
        if attr == "rotations":  # a zero quaternion is no rotation either
            bad[..., 0] |= ~bad.any(-1) & (np.linalg.norm(np.where(bad, 0.0, values), axis=-1) < 1e-12)
        masks[attr] = bad
    broken = np.any([m.any(-1) for m in masks.values()], axis=0)  # (F, B)
    if not broken.any():
        return
    frame = int(np.flatnonzero(broken.any(axis=1))[0])
    bone = int(np.flatnonzero(broken[frame])[0])
    attr = next(a for a, m in masks.items() if m[frame, bone].any())
    axis = int(np.flatnonzero(masks[attr][frame, bone])[0])
    value = getattr(motion, attr)[frame, bone, axis]
    count = int(broken[:, bone].sum())
    what = "zero-quaternion" if np.isfinite(value) else ("NaN" if np.isnan(value) else "infinite")
    raise InputError(
        f"bone '{sk.names[bone]}' has {what} keys ({_CHANNELS[attr]} {_AXES[attr][axis]}) from frame "
        f"{motion.frame_start + frame} ({count} frame{'s' if count > 1 else ''} in all): fix or delete those "
        "keys in the source and export again"
    )


def min_frames(character: dict | None = None) -> int:
    """The fewest frames the pipeline cleans: the shortest Savitzky-Golay window (order + 2 frames,
    odd) that fits the reference's polynomial, so velocities and accelerations are fitted, not
    guessed. `character` overrides presets/character/default.toml as in `CleanSettings`."""
    order = character_settings(character)["reference"]["order"]
    frames = order + 2
    return frames + 1 - frames % 2


def check_length(motion: Motion, character: dict | None = None) -> None:
    """`InputError` when the clip is shorter than `min_frames`."""
    need = min_frames(character)
    if motion.n_frames < need:
        frames = "1 frame" if motion.n_frames == 1 else f"{motion.n_frames} frames"
        raise InputError(
            f"the clip has {frames}; cleaning needs at least {need} (the reference's velocities are "
            f"fitted over {need} frames): use a longer clip"
        )


def zero_length_bones(motion: Motion) -> list[str]:
    """Names of bones whose rest length is below `zero_length` of the skeleton's extent."""
    sk = motion.skeleton
    return [sk.names[b] for b in np.flatnonzero(sk.lengths <= _tiny(motion))]


def check_measured_bones(motion: Motion, rig: RigMap) -> None:
    """`InputError` naming the first bone the character model measures (thigh to next joint, ...,
    pelvis to head) whose joints coincide in the rest pose."""
    sk, tiny = motion.skeleton, _tiny(motion)
    heads = sk.rest_heads
    for side, roles in (("left", rig.left), ("right", rig.right)):
        for role, end in CHAIN_LINKS:  # the bones the character model measures
            if role not in roles:
                continue
            bone = roles[role]
            if end in roles:
                length, where = np.linalg.norm(heads[roles[end]] - heads[bone]), f"'{sk.names[roles[end]]}'"
            else:
                length, where = sk.lengths[bone], "its tail"
            if length <= tiny:
                raise InputError(
                    f"bone '{sk.names[bone]}' ({side}_{role}) has zero length ({where} sits on its head) "
                    f"and the character needs it: fix the rest pose, or map {side}_{role} to another bone "
                    "in a rig map"
                )
    hips = 0.5 * (heads[rig.left["thigh"]] + heads[rig.right["thigh"]])
    if np.linalg.norm(heads[rig.head] - hips) <= tiny:
        raise InputError(
            f"the head '{sk.names[rig.head]}' sits on the hips: the trunk has zero length; fix the rest pose"
        )


def floor_frames(character: Character, motion: Motion) -> list[int]:
    """Frame numbers of `motion` (frame_start based) where the pelvis or the head is lower above the
    floor than the `[floor]` shares of the stature: the body lies or sits on the ground."""
    limits = input_limits()["floor"]
    frames = bone_frames(character, motion)
    head = character.segment("head")
    head_bone = head.roles[0] if head.roles else head.bone
    hips = [character.segment(f"{side}_thigh").bone for side in ("left", "right")]
    pelvis_z = frames[:, hips, 2, 3].mean(axis=1) - character.ground_height
    head_z = frames[:, head_bone, 2, 3] - character.ground_height
    low = (pelvis_z < limits["pelvis"] * character.stature) | (head_z < limits["head"] * character.stature)
    return [int(f) + motion.frame_start for f in np.flatnonzero(low)]


def pass_through(source: Motion, cleaned: Motion, frames: list[int]) -> Motion:
    """`cleaned` with the keys of `frames` (frame numbers) put back from `source` (same skeleton and
    frames): what the pipeline does not model stays as it was."""
    out = dataclasses.replace(
        cleaned,
        locations=cleaned.locations.copy(),
        rotations=cleaned.rotations.copy(),
        scales=cleaned.scales.copy(),
    )
    k = np.asarray(frames, dtype=int) - source.frame_start
    out.locations[k], out.rotations[k], out.scales[k] = (
        source.locations[k],
        source.rotations[k],
        source.scales[k],
    )
    return out


def unit_note(character: Character) -> str | None:
    """One line on how the armature's units were read, when that is not plainly metres."""
    units = character.settings["units"]
    unit = float(character.world_to_model[0, 0])
    if units["scale"] > 0 or np.isclose(unit, 1.0):
        return None
    declared = character.stature / unit  # in Blender world units (the object's scale applied)
    if any(np.isclose(unit, c) for c in units["candidates"]):
        why = f" (the file's declared unit looks {unit:g} times too small)" if unit > 1 else ""
        return (
            f"the skeleton is {declared:.4g} units tall: read as 1 unit = {unit:g} m{why}, "
            f"stature {character.stature:.2f} m"
        )
    return (
        f"the skeleton is {declared:.4g} units tall, which fits no unit tried: rescaled to "
        f"{character.stature:.2f} m; if that is wrong, set [units] scale in the character preset"
    )


def input_report(source: Motion, result: CleanResult) -> dict[str, Any]:
    """What a user should know about a cleaned clip (JSON-ready): `notes` (one line each),
    `floor_frames` and `flight_frames` (frame numbers of `source`)."""
    limits = input_limits()
    character = result.character
    notes = [note] if (note := unit_note(character)) else []
    zero = zero_length_bones(source)
    if zero:
        notes.append(
            f"zero-length bones kept as they are (the model does not need their length): {', '.join(zero)}"
        )
    floor = floor_frames(character, source)
    if floor:
        listed = ", ".join(_frames(a, b) for a, b in frame_runs(floor))
        notes.append(
            f"the body lies or sits on the floor on frames {listed}: contacts other than the feet are "
            "not modelled, so those frames are the source's"
        )
    offset = source.frame_start + result.first_frame
    flight = [int(f) + offset for f in np.flatnonzero(result.schedule.flight)]
    fps = result.reference.fps
    for a, b in result.schedule.flight_spans():
        if (b - a) / fps >= limits["flight"]["long_seconds"]:
            notes.append(
                f"no foot touches the ground on frames {_frames(a + offset, b - 1 + offset)} "
                f"({(b - a) / fps:.2f} s): the flight is simulated without contacts; check the re-synced "
                "frames there"
            )
    return {"notes": notes, "floor_frames": floor, "flight_frames": flight}


def _frames(first: int, last: int) -> str:
    return f"{first}-{last}" if last > first else f"{first}"


def _tiny(motion: Motion) -> float:
    """A rest-pose distance that counts as zero (armature units)."""
    points = np.vstack([motion.skeleton.rest_heads, motion.skeleton.rest_tails])
    extent = float(np.ptp(points, axis=0).max()) if len(points) else 0.0
    return input_limits()["zero_length"] * max(extent, 1e-12)
