"""`footcontact demo`: the pipeline, as far as it exists, on the project's own generated clip.

Stages today: generate a walk with a sharp pivot turn and deliberate foot skate -> build its armature
-> key it as the source action -> export source.bvh -> read the action back into arrays -> build
the simulated character and its reference, measure the clip (contacts, ghost force) -> write the
arrays as a NEW action (the exact round trip every later stage relies on) -> check Blender's own
evaluation of both actions agrees -> export cleaned.bvh, save demo.blend, write report.json.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

import bpy
import numpy as np

from ..core.inspection import inspect_motion
from ..core.procedural_walk import procedural_walk
from .action_io import read_motion, write_action
from .armature_build import build_armature
from .pose_sampling import world_heads


def run_demo(out_dir: Path, fps: float = 30.0, log: Callable[[str], None] = print) -> dict:
    """Run the demo and write source.bvh, cleaned.bvh, demo.blend and report.json in `out_dir`."""
    out_dir = Path(out_dir).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    motion = procedural_walk(fps=fps)
    scene.render.fps, scene.render.fps_base = round(fps), round(fps) / fps
    scene.frame_start, scene.frame_end = motion.frame_start, motion.frame_end
    log(f"generated '{motion.name}': {motion.n_frames} frames at {fps:g} fps, {motion.n_bones} bones")

    obj = build_armature(motion.skeleton, "WalkPivotTurn")
    source = write_action(obj, motion, motion.name)
    _export_bvh(obj, out_dir / "source.bvh", motion)

    read_started = time.perf_counter()
    read = read_motion(obj)
    read_seconds = time.perf_counter() - read_started
    frames = range(read.frame_start, read.frame_end + 1)
    before = world_heads(obj, frames)
    inspection = inspect_motion(read).report()
    ghost = inspection["ghost_force"]
    log(
        f"character: {inspection['dof']} DOF, {inspection['total_mass_kg']:g} kg; ghost force of the source "
        f"median {ghost['median_pct']:.1f}%, p95 {ghost['p95_pct']:.1f}% of body weight"
    )

    write_started = time.perf_counter()
    cleaned = write_action(obj, read, f"{source.name}.physics")
    write_seconds = time.perf_counter() - write_started
    after = world_heads(obj, frames)
    error_mm = float(np.abs(after - before).max() * 1000.0)
    log(
        f"round trip: read {read_seconds * 1000:.1f} ms, write {write_seconds * 1000:.1f} ms, "
        f"largest bone-head difference {error_mm:.2e} mm over {len(frames)} frames"
    )

    _export_bvh(obj, out_dir / "cleaned.bvh", motion)
    bpy.ops.wm.save_as_mainfile(filepath=str(out_dir / "demo.blend"), check_existing=False)
    report = {
        "clip": motion.name,
        "frames": motion.n_frames,
        "fps": fps,
        "bones": motion.n_bones,
        "stages": ["generate", "bake source", "read", "character and reference", "write new action"],
        "source": inspection,
        "source_action": source.name,
        "cleaned_action": cleaned.name,
        "round_trip_max_error_mm": error_mm,
        "read_ms": read_seconds * 1000.0,
        "write_ms": write_seconds * 1000.0,
        "seconds": time.perf_counter() - started,
        "files": {
            k: str(out_dir / v)
            for k, v in (("source", "source.bvh"), ("cleaned", "cleaned.bvh"), ("blend", "demo.blend"))
        },
    }
    (out_dir / "report.json").write_text(json.dumps(report, indent=2))
    for path in (*report["files"].values(), out_dir / "report.json"):
        log(f"wrote {path}")
    return report


def _export_bvh(obj: bpy.types.Object, path: Path, motion) -> None:
    """Export the armature's active action with Blender's BVH exporter."""
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    result = bpy.ops.export_anim.bvh(
        filepath=str(path), frame_start=motion.frame_start, frame_end=motion.frame_end, rotate_mode="NATIVE"
    )
    if result != {"FINISHED"}:
        raise RuntimeError(f"Blender's BVH exporter did not finish writing {path}")
