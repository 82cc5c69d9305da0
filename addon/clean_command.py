"""`footcontact clean IN -o OUT`: simulate a clip and write it as BVH with the input's skeleton."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

import bpy

from ..core.pipeline import CleanResult, CleanSettings, clean_motion
from .action_io import read_motion, write_action
from .bvh_export import export_bvh, source_channel_layout
from .inspect_command import mesh_inertias
from .scene_import import load_armature


def clean_file(
    source: Path, output: Path, settings: CleanSettings, log: Callable[[str], None] = print
) -> tuple[CleanResult, dict]:
    """Clean `source` into `output` (.bvh); returns the result and its JSON report."""
    started = time.perf_counter()
    obj = load_armature(source)
    original = obj.animation_data.action
    motion = read_motion(obj, fps=settings.fps)
    motion.name = original.name
    result = clean_motion(motion, settings, segment_inertias=mesh_inertias(obj))
    write_action(obj, result.motion, f"{original.name}.physics")
    scene = bpy.context.scene
    if settings.fps:
        scene.render.fps, scene.render.fps_base = round(settings.fps), round(settings.fps) / settings.fps
    positions = source.suffix.lower() == ".bvh" and source_channel_layout(source)
    modes = {bone.name: bone.rotation_mode for bone in obj.pose.bones}
    export_bvh(result.motion, modes, output, positions)
    report = {"source": str(source), "output": str(output), "case": settings.case, **result.report()}
    report["seconds"]["total"] = time.perf_counter() - started
    log(_summary(report))
    return result, report


def run_clean(source: Path, output: Path, settings: CleanSettings, report_path: Path | None) -> int:
    _, report = clean_file(source, output, settings)
    if report_path is not None:
        report_path.write_text(json.dumps(report, indent=2))
    return 0


def _summary(r: dict) -> str:
    recoveries = len(r["resynced_frames"])
    return (
        f"{r['source']} -> {r['output']}: {r['frames']} frames, {r['case']}, "
        f"{recoveries} re-synced ({len(r['fall_frames'])} falls, {len(r['failed_frames'])} failed steps), "
        f"{len(r['relaxed_frames'])} frames relaxed; simulated in {r['seconds']['simulate']:.2f} s"
    )
