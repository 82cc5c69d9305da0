"""Peak memory and preparation time of the sidebar's clean on a 10-minute 120 fps clip, as markdown.

    uv run --no-sync python bench/bench_long_clip.py [--minutes 10] [--fps 120] [--simulate 5]

The clip is the project's straight procedural walk (6 s) looped to length (`bench_speed.looped`),
keyed on an armature in background Blender. Measured in this process: keying it (`write_action`),
reading it back (`read_motion`), preparing the clean as `footcontact.clean` does when it starts
(`operators.start_job`: input checks, model, reference, contact schedule, planner, frame-rate
check; the core's own stage times in the second table), then simulating for `--simulate` seconds
in the operator's chunks (frames per second of simulation). Peak RSS is the process's high-water
mark (/proc/self/status VmHWM, reset before the clip is made), so it includes Blender itself.
"""

from __future__ import annotations

import argparse
import gc
import sys
import time
from pathlib import Path

from machine import machine_line

sys.path.insert(0, str(Path(__file__).resolve().parent))


def memory_mb() -> tuple[float, float]:
    """(RSS now, peak RSS) of this process [MB], after a garbage collection."""
    gc.collect()
    fields = dict(line.split(":", 1) for line in Path("/proc/self/status").read_text().splitlines())
    return tuple(int(fields[key].split()[0]) / 1024 for key in ("VmRSS", "VmHWM"))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0, help="clip length [min]")
    parser.add_argument("--fps", type=float, default=120.0, help="clip frame rate [frames/s]")
    parser.add_argument("--simulate", type=float, default=5.0, help="seconds of chunks to time [s]")
    args = parser.parse_args(argv)

    import bpy
    from bench_speed import looped

    import foot_contact_physics
    from foot_contact_physics.addon.action_io import read_motion, write_action
    from foot_contact_physics.addon.armature_build import build_armature
    from foot_contact_physics.addon.operators import TICK_SECONDS, start_job
    from foot_contact_physics.core.procedural_walk import procedural_walk

    foot_contact_physics.register()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = round(args.fps), round(args.fps) / args.fps
    Path("/proc/self/clear_refs").write_text("5")
    blender_mb = memory_mb()[0]

    seconds = {}
    started = time.perf_counter()
    loop = procedural_walk(fps=args.fps, seconds=6.0, turn_deg=0.0)
    motion = looped(loop, max(1, round(args.minutes * 60 / 6.0)))
    obj = build_armature(motion.skeleton, "Walker")
    write_action(obj, motion, "long_walk")
    frames = motion.n_frames
    del motion, loop
    seconds["key"] = time.perf_counter() - started
    started = time.perf_counter()
    read = read_motion(obj)
    seconds["read"] = time.perf_counter() - started
    del read
    keyed_mb = memory_mb()[0]

    started = time.perf_counter()
    job = start_job(bpy.context)
    seconds["prepare"] = time.perf_counter() - started
    prepared_mb = memory_mb()[0]
    started = time.perf_counter()
    while time.perf_counter() - started < args.simulate:
        job.step(TICK_SECONDS)
    rate = job.frames_done()[0] / (time.perf_counter() - started)
    peak_mb = memory_mb()[1]

    print(machine_line())
    print(f"### Long clip: {args.minutes:g} min at {args.fps:g} fps ({frames} frames)\n")
    print(
        "| key s | read s | prepare s | RSS Blender MB | RSS keyed MB | RSS prepared MB | peak RSS MB |"
        " simulate frames/s | hours to simulate all |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    print(
        f"| {seconds['key']:.1f} | {seconds['read']:.1f} | {seconds['prepare']:.1f} | {blender_mb:.0f} | "
        f"{keyed_mb:.0f} | {prepared_mb:.0f} | {peak_mb:.0f} | {rate:.1f} | {frames / rate / 3600:.1f} |"
    )
    stages = {k: v for k, v in job.cleaner.seconds.items() if k != "simulate"}
    print(
        "\nThe core's preparation stages [s] (the rest of prepare: reading, input checks, frame-rate check)\n"
    )
    print("| " + " | ".join(stages) + " |")
    print("|" + "---|" * len(stages))
    print("| " + " | ".join(f"{v:.1f}" for v in stages.values()) + " |")


if __name__ == "__main__":
    main()
