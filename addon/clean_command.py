"""Clean one file in this Blender session: import, simulate, bake a new action, write the output.

The output is the input's kind: BVH with the input's skeleton and channel layout, FBX through
Blender's exporter with the cleaned action baked on the armature, or a copy of the .blend with
the cleaned action beside the original. `footcontact clean` (addon/batch.py) runs this in its
worker processes, one file at a time.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path

import bpy

from ..core.input_checks import input_report
from ..core.motion import Motion
from ..core.pipeline import CleanSettings, clean_motion
from .action_io import read_motion, write_action
from .bvh_export import export_bvh, source_channel_layout
from .contact_strip import RESULT_KEY, SOURCE_KEY, overrides_for, source_action
from .dependencies import software
from .inspect_command import mesh_inertias
from .operators import assign_action
from .scene_import import load_armature


def clean_file(
    source: Path,
    output: Path,
    settings: CleanSettings,
    progress: Callable[[float, str], bool | None] | None = None,
) -> dict:
    """Clean `source` into `output` (same kind of file, written in place: the caller picks a
    temporary name). Returns the core report with the case, the number of frames with contact
    overrides, the total wall time [s] and `input` (`core.input_checks.input_report`: notes, frames
    on the floor, which keep the source's keys, and flight frames). `progress(fraction, stage)` as
    in `clean_motion`.

    A .blend is handled as the sidebar's operator would: the source action is cleaned even when an
    earlier physics result is active, with the contact overrides the animator stored on it, and
    the new result is marked as the source's, replacing the earlier one."""
    started = time.perf_counter()
    if progress is not None:
        progress(0.0, "loading")
    obj = load_armature(source)
    original = _activate_source(obj)
    motion = read_motion(obj, fps=settings.fps)
    motion.name = original.name
    overrides = overrides_for(original, motion.frame_start, motion.n_frames)
    if overrides is not None:
        settings = dataclasses.replace(settings, contact_overrides=overrides)
    result = clean_motion(motion, settings, progress=progress, segment_inertias=mesh_inertias(obj))
    checked = input_report(motion, result)
    cleaned = result.motion  # the frames on the floor keep the source's keys (core.pipeline)
    if progress is not None:
        progress(1.0, "writing")
    suffix = Path(source).suffix.lower()
    baked = _one_frame_early(cleaned) if suffix == ".fbx" else cleaned
    physics = write_action(obj, baked, f"{original.name}.physics")
    physics[SOURCE_KEY], original[RESULT_KEY] = original, physics.name
    scene = bpy.context.scene
    if settings.fps:
        scene.render.fps, scene.render.fps_base = round(settings.fps), round(settings.fps) / settings.fps
    if suffix == ".bvh":
        modes = {bone.name: bone.rotation_mode for bone in obj.pose.bones}
        export_bvh(cleaned, modes, output, source_channel_layout(source))
    elif suffix == ".fbx":
        _export_fbx(baked, output)
    else:
        _save_blend(output)
    overridden = 0 if overrides is None else int(overrides.any(axis=1).sum())
    report = {"case": settings.case, "overridden_frames": overridden, **result.report(), "input": checked}
    report["software"] = software(bpy.app.version_string)
    report["seconds"]["total"] = time.perf_counter() - started
    return report


def _activate_source(obj: bpy.types.Object) -> bpy.types.Action:
    """Make the armature's source action active (see `contact_strip.source_action`) and drop an
    earlier result that nothing else uses, so the new result takes its name."""
    shown, source = obj.animation_data.action, source_action(obj)
    if source is not None and source != shown:
        assign_action(obj, source)
        if shown.users == 0:
            bpy.data.actions.remove(shown)
    return obj.animation_data.action


def _one_frame_early(motion: Motion) -> Motion:
    """`motion` keyed one frame earlier. Blender's FBX exporter writes frame f at time f / fps and
    its importer reads time t at frame t * fps + 1 (its `anim_offset`): so the output's times are
    the source file's, and it imports on the same frames."""
    return dataclasses.replace(motion, frame_start=motion.frame_start - 1)


def _export_fbx(motion: Motion, path: Path) -> None:
    """The imported scene, with the armature's active (cleaned) action baked on every frame of
    `motion`'s range."""
    scene = bpy.context.scene
    # The exporter bakes the scene's frame range; the importer may leave a different one.
    scene.frame_start, scene.frame_end = motion.frame_start, motion.frame_end
    result = bpy.ops.export_scene.fbx(
        filepath=str(path),
        bake_anim=True,
        # Only the active action, not the original kept beside it nor NLA strips.
        bake_anim_use_all_actions=False,
        bake_anim_use_nla_strips=False,
        bake_anim_simplify_factor=0.0,  # a key on every frame, as simulated
        bake_anim_force_startend_keying=True,
        # The imported armature already holds any leaf bones the source had.
        add_leaf_bones=False,
    )
    if result != {"FINISHED"} or not path.is_file():
        raise OSError(f"Blender's FBX exporter did not write {path}")


def _save_blend(path: Path) -> None:
    """The opened .blend saved as a copy: the cleaned action is active, the original kept (fake user).
    Relative paths (textures, libraries) are remapped to the copy's folder."""
    result = bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True, relative_remap=True)
    if result != {"FINISHED"} or not path.is_file():
        raise OSError(f"Blender could not save {path}")
