"""`footcontact demo`: the whole pipeline on the project's own generated clip.

A walk with a sharp pivot turn and deliberate foot skate, sinking and floating is generated and
keyed on an armature (the source action), read back into arrays, cleaned by the physics pipeline
(character, reference, contact schedule, per-frame QP simulation) and baked as a NEW action beside
the source. Written: source.bvh, cleaned.bvh, demo.blend (both actions), report.json (before and
after metrics, recoveries, timings) and PNG plots.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

import bpy

from ..core.foot_settle import settled_line
from ..core.pipeline import clean_motion
from ..core.procedural_walk import procedural_walk
from .action_io import read_motion, write_action
from .armature_build import build_armature
from .bvh_export import export_bvh
from .dependencies import software


def run_demo(out_dir: Path, fps: float = 30.0, log: Callable[[str], None] = print) -> dict:
    """Run the demo and write its files into `out_dir`; returns the report."""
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
    modes = {bone.name: bone.rotation_mode for bone in obj.pose.bones}
    export_bvh(motion, modes, out_dir / "source.bvh", positions=False)

    read = read_motion(obj)
    result = clean_motion(read, progress=lambda fraction, _: log(f"  simulated {fraction:4.0%}"), chunk=60)
    cleaned = write_action(obj, result.motion, f"{source.name}.physics")
    export_bvh(result.motion, modes, out_dir / "cleaned.bvh", positions=False)
    bpy.ops.wm.save_as_mainfile(filepath=str(out_dir / "demo.blend"), check_existing=False)
    plots = result.write_plots(out_dir, title=motion.name)

    report = {
        "clip": motion.name,
        "source_action": source.name,
        "cleaned_action": cleaned.name,
        **result.report(),
        "files": {
            "source": str(out_dir / "source.bvh"),
            "cleaned": str(out_dir / "cleaned.bvh"),
            "blend": str(out_dir / "demo.blend"),
            "plots": [str(p) for p in plots],
        },
        "software": software(bpy.app.version_string),
    }
    report["seconds"]["total"] = time.perf_counter() - started
    (out_dir / "report.json").write_text(json.dumps(report, indent=2))
    before, after = report["metrics"]["before"], report["metrics"]["after"]
    log("                 before   after")
    for key, unit in (("skate_mm", "mm"), ("penetrate_mm", "mm"), ("float_mm", "mm"), ("zmp_out_pct", "%")):
        log(f"  {key:<13} {before[key]:7.2f} {after[key]:7.2f} {unit}")
    log(
        f"  tracking rms_local {report['metrics']['tracking']['rms_local_mm']:.1f} mm; "
        f"re-synced frames {report['resynced_frames'] or 'none'}"
    )
    support, landed = report["ground_support"], report["touchdowns"]
    log(
        f"  ground force pushed from above the floor: {support['above_touch_pct']:.0f} % "
        f"(mean height {support['support_height_mm']:.1f} mm); pushing points slide "
        f"{support['slide_mm_s']:.0f} mm/s"
    )
    log(
        f"  {landed['count']} touchdowns, {landed['mean_delay_frames']:+.1f} frames from the mocap's on "
        f"average (latest {landed['max_delay_frames']:+.0f}), {landed['missed']} missed"
    )
    if report["settled_feet"] is not None:
        log(f"  {settled_line(report['settled_feet'])}")
    for path in (
        out_dir / "source.bvh",
        out_dir / "cleaned.bvh",
        out_dir / "demo.blend",
        *plots,
        out_dir / "report.json",
    ):
        log(f"wrote {path}")
    return report
