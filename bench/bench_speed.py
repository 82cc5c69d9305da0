"""Wall time of the whole clean by stage on the shared clips, on one core, as markdown tables.

    uv run --no-sync python bench/bench_speed.py [CLIP.bvh ...] [--loop-clip NAME] [--case case1]

Every measurement runs in its own process (so `ru_maxrss` is that clean's peak memory) with
OMP_NUM_THREADS=1 and OPENBLAS_NUM_THREADS=1 set before numpy is imported, one after the other.
Stages: import (`load_armature`), read (`read_motion`), model (rig, character, reference), schedule
(contact detection), planner (the balance planner's preprocessing, the QP's setup and the supported
centre-of-mass path), simulate, pose (configurations back to bone poses), metrics (before
and after), bake (`write_action`), export (`export_bvh` in the source's layout). The real-time
factor is the clip's duration over the wall time of import through bake; the one "with report"
adds the metrics stage (the before and after figures of the batch command's report; the sidebar's
Clean computes the part its summary shows, about a third of that). Export (the batch command's
file) is in neither. Steps per second:
QP steps ((frames - 1) * substeps, the substeps a frame that the simulation used: its step rate at
the clip's fps) over the simulate stage. The load average (1 min, at the end of each row's process)
says how busy the machine was; the length table also gives the simulate stage's CPU time, which
another job on a busy machine disturbs less than the wall time.

`--repeat N` runs every row N times, the rows interleaved (each round cleans every clip once, then
the next round), and reports each stage's fastest of the N, the sum of those as the clean, the
largest peak memory and load, and the spread of the N cleans ((slowest - fastest) / fastest): a VM
whose speed drifts by tens of per cent within minutes (this one) slows some runs, never speeds one
up, so the fastest is the cost, and interleaving keeps a slow spell from landing on one clip.

Cost against length: one clip and the same clip looped 4x and 16x (the Motion arrays repeated in
time, the root's translation shifted horizontally by the clip's net travel plus one frame's step,
so each loop starts where the last ended). Import and read are those of the single clip; the
rest runs on the looped Motion. The loop's seams are jumps in the mocap, so the same table follows
with the project's generated walk (`core.procedural_walk`, one pivot turn, no seam) made 6.5, 26 and
104 s long, keyed on a new armature (import and read are 0 there). Linear cost: the seconds per
frame stay flat.
"""

from __future__ import annotations

import os

os.environ["OMP_NUM_THREADS"] = "1"
os.environ["OPENBLAS_NUM_THREADS"] = "1"

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from machine import machine_line

SHARED = Path(__file__).resolve().parents[2] / "shared"
STAGES = ("import", "read", "model", "schedule", "planner", "simulate", "pose", "metrics", "bake", "export")
CLEAN_STAGES = ("import", "read", "model", "schedule", "planner", "simulate", "pose", "bake")


def looped(motion, loops: int):
    """`motion` repeated `loops` times in time; the root's translation of loop k shifted by k times
    the clip's horizontal travel (plus one frame's step), in the root's pose-basis frame."""
    import numpy as np

    from foot_contact_physics.core.motion import Motion

    if loops == 1:
        return motion
    root = int(np.flatnonzero(np.asarray(motion.skeleton.parents) < 0)[0])
    loc = motion.locations[:, root]
    to_world = (motion.world @ motion.skeleton.rest[root])[:3, :3]
    step = to_world @ (loc[-1] - loc[0] + loc[-1] - loc[-2])
    step[2] = 0.0  # Blender's world is z-up: keep the height of every loop
    shift = np.linalg.solve(to_world, step)
    locations = np.concatenate([motion.locations] * loops)
    n = motion.n_frames
    for k in range(1, loops):
        locations[k * n : (k + 1) * n, root] += k * shift
    return Motion(
        motion.skeleton,
        locations,
        np.concatenate([motion.rotations] * loops),
        np.concatenate([motion.scales] * loops),
        motion.fps,
        motion.frame_start,
        motion.world,
        f"{motion.name}_x{loops}",
    )


GENERATED = Path("generated-walk")  # the clip argument that means `procedural_walk`, not a file
GENERATED_SECONDS = 6.5  # [s] of one loop of the generated walk


def measure(clip: Path, loops: int, case: str) -> dict:
    """One whole clean of `clip` (looped `loops` times; GENERATED: the generated walk that long) in
    this process: seconds per stage."""
    from foot_contact_physics.addon.action_io import read_motion, write_action
    from foot_contact_physics.addon.armature_build import build_armature
    from foot_contact_physics.addon.bvh_export import export_bvh, source_channel_layout
    from foot_contact_physics.addon.scene_import import load_armature
    from foot_contact_physics.core.pipeline import Cleaner, CleanSettings
    from foot_contact_physics.core.procedural_walk import procedural_walk

    seconds = {}
    clock = time.perf_counter
    if clip == GENERATED:
        motion = procedural_walk(seconds=GENERATED_SECONDS * loops)
        obj = build_armature(motion.skeleton, motion.name)
        seconds["import"] = seconds["read"] = 0.0
    else:
        t = clock()
        obj = load_armature(clip)
        seconds["import"] = clock() - t
        t = clock()
        motion = read_motion(obj)
        motion.name = clip.stem
        seconds["read"] = clock() - t
        motion = looped(motion, loops)
    cleaner = Cleaner(motion, CleanSettings(case=case))
    cpu = time.process_time()
    while not cleaner.done:
        cleaner.advance(10)
    simulate_cpu = time.process_time() - cpu
    result = cleaner.result()
    for stage in ("model", "schedule", "planner", "simulate", "pose"):
        seconds[stage] = result.seconds[stage]
    t = clock()
    result.metrics()
    seconds["metrics"] = clock() - t
    t = clock()
    write_action(obj, result.motion, f"{motion.name}.physics")
    seconds["bake"] = clock() - t
    modes = {bone.name: bone.rotation_mode for bone in obj.pose.bones}
    with tempfile.TemporaryDirectory() as tmp:
        t = clock()
        layout = False if clip == GENERATED else source_channel_layout(clip)
        export_bvh(result.motion, modes, Path(tmp) / "out.bvh", layout)
        seconds["export"] = clock() - t
    substeps = result.simulation.substeps  # what the simulation used at the clip's fps
    return {
        "clip": clip.stem,
        "loops": loops,
        "frames": motion.n_frames,
        "fps": motion.fps,
        "substeps": substeps,
        "steps": (motion.n_frames - 1) * substeps,
        "resyncs": len(result.simulation.resynced),
        "seconds": seconds,
        "simulate_cpu": simulate_cpu,
        "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "load": os.getloadavg(),
    }


def run_child(clip: Path, loops: int, case: str) -> dict:
    """`measure` in a fresh process, so that its peak memory is its own."""
    out = subprocess.run(
        [sys.executable, __file__, "--child", str(clip), "--loops", str(loops), "--case", case],
        capture_output=True,
        text=True,
        timeout=3600,
    )
    if out.returncode:
        sys.exit(f"{clip.name} x{loops} failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def run_rows(jobs: list[tuple[Path, int]], case: str, repeat: int) -> list[dict]:
    """Each (clip, loops) job run `repeat` times, round by round, reduced by `fastest`."""
    runs: list[list[dict]] = [[] for _ in jobs]
    for _ in range(repeat):
        for i, (clip, loops) in enumerate(jobs):
            runs[i].append(run_child(clip, loops, case))
    return [fastest(r) for r in runs]


def fastest(runs: list[dict]) -> dict:
    """One row from repeated runs of the same clean: each stage's fastest, the largest peak memory
    and 1-min load, and `spread`, (slowest - fastest) / fastest of the runs' cleans."""
    if len({r["resyncs"] for r in runs}) > 1:  # the clean is deterministic: a difference is a bug
        sys.exit(f"{runs[0]['clip']}: re-syncs differ between runs: {[r['resyncs'] for r in runs]}")
    row = dict(runs[0])
    row["seconds"] = {k: min(r["seconds"][k] for r in runs) for k in STAGES}
    row["simulate_cpu"] = min(r["simulate_cpu"] for r in runs)
    row["peak_mb"] = max(r["peak_mb"] for r in runs)
    row["load"] = max((r["load"] for r in runs), key=lambda load: load[0])
    cleans = [sum(r["seconds"][k] for k in CLEAN_STAGES) for r in runs]
    row["spread"] = (max(cleans) - min(cleans)) / min(cleans)
    row["runs"] = len(runs)
    return row


def spread_text(rows: list[dict]) -> str:
    """How far the repeated cleans of a row differed ("" for single runs)."""
    if not rows or rows[0]["runs"] == 1:
        return ""
    spreads = [100 * r["spread"] for r in rows]
    return f"; the repeated cleans of a row differed by {min(spreads):.0f}-{max(spreads):.0f} %"


def load_text(rows: list[dict]) -> str:
    loads = [r["load"][0] for r in rows]
    return f"1-min load average during the rows: {min(loads):.2f}-{max(loads):.2f}"


def stage_table(rows: list[dict]) -> str:
    head = "| clip | frames | fps | clip s | " + " | ".join(f"{s} s" for s in STAGES)
    head += " | steps/s | real-time x | with report | peak MB | load |"
    lines = [head, "|---" + "|---:" * (len(STAGES) + 9) + "|"]
    for r in rows:
        s = r["seconds"]
        duration = r["frames"] / r["fps"]
        clean = sum(s[k] for k in CLEAN_STAGES)
        cells = [r["clip"], str(r["frames"]), f"{r['fps']:g}", f"{duration:.2f}"]
        cells += [f"{s[k]:.3f}" for k in STAGES]
        cells += [
            f"{r['steps'] / s['simulate']:.0f}",
            f"{duration / clean:.2f}",
            f"{duration / (clean + s['metrics']):.2f}",
            f"{r['peak_mb']:.0f}",
            f"{r['load'][0]:.2f}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def length_table(rows: list[dict]) -> str:
    lines = [
        "| clip | loops | frames | simulate s | clean s (model..bake) | ms/frame simulate | "
        "ms/frame simulate, CPU | ms/frame clean | re-syncs | peak MB | load |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        s = r["seconds"]
        clean = sum(s[k] for k in CLEAN_STAGES if k not in ("import", "read"))
        lines.append(
            f"| {r['clip']} | {r['loops']} | {r['frames']} | {s['simulate']:.2f} | {clean:.2f} | "
            f"{1000 * s['simulate'] / r['frames']:.2f} | {1000 * r['simulate_cpu'] / r['frames']:.2f} | "
            f"{1000 * clean / r['frames']:.2f} | "
            f"{r['resyncs']} | {r['peak_mb']:.0f} | {r['load'][0]:.2f} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("clips", nargs="*", type=Path, help="BVH files (default: every shared clip)")
    parser.add_argument("--loop-clip", type=Path, default=SHARED / "mocap" / "bandai_1_walk_normal_001.bvh")
    parser.add_argument("--case", default="case1")
    parser.add_argument("--length-only", action="store_true", help="only the cost-against-length table")
    parser.add_argument(
        "--repeat", type=int, default=1, help="run every row this many times, interleaved; report the fastest"
    )
    parser.add_argument("--child", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--loops", type=int, default=1, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.repeat < 1:
        parser.error("--repeat must be at least 1")
    if args.child is not None:
        print(json.dumps(measure(args.child, args.loops, args.case)))
        return
    clips = args.clips or sorted((SHARED / "mocap").glob("*.bvh"))
    if not clips and not args.length_only:
        sys.exit(f"no clips: {SHARED / 'mocap'} has no .bvh files (name some on the command line)")
    print(machine_line())
    print("one core (OMP_NUM_THREADS=1, OPENBLAS_NUM_THREADS=1)")
    print(f"case {args.case}; load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    if args.repeat > 1:
        print(f"each row the fastest of {args.repeat} interleaved runs, stage by stage")
    print()
    if not args.length_only:
        rows = run_rows([(clip, 1) for clip in clips], args.case, args.repeat)
        print(stage_table(rows))
        print(f"\n{load_text(rows)}{spread_text(rows)}\n")
    for clip in (args.loop_clip, GENERATED):
        loop_rows = run_rows([(clip, n) for n in (1, 4, 16)], args.case, args.repeat)
        print(length_table(loop_rows))
        print(f"\n{load_text(loop_rows)}{spread_text(loop_rows)}\n")


if __name__ == "__main__":
    main()
