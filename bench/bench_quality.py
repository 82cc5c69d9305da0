"""Quality metrics of every shared clip, ours next to the outside judge's, as markdown tables.

    uv run --no-sync python bench/bench_quality.py [--clips DIR] [--judge PATH]

Per clip (source only for now), columns:
- ours: `core.metrics.motion_metrics` on the reference q_ref with its contact schedule (foot-plate
  points, the character's ground, exact rigid-body ZMP from the reference's derivatives);
- compat q_ref: its judge-compatible variant on the same q_ref (foot and toe bones' heads and tails
  as the model moves them, the judge's ground and plates, 6 Hz low-pass before differencing);
- compat raw: the same variant on the clip's own bones (`mocap_metrics`), before the projection of
  the mocap onto the model's joints (hinge ankles and toes);
- judge: `evaluate.py SOURCE` run as a subprocess (the project does not import it).
`compat raw / judge` is the agreement asserted in tests/test_metrics.py.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from foot_contact_physics.addon.action_io import read_motion
from foot_contact_physics.addon.scene_import import load_armature
from foot_contact_physics.core.character import bone_frames
from foot_contact_physics.core.inspection import inspect_motion
from foot_contact_physics.core.metrics import mocap_metrics, motion_metrics

SHARED = Path(__file__).resolve().parents[2] / "shared"
SHARED_ROWS = ("skate_mm", "penetrate_mm", "float_mm", "zmp_out_pct", "pull_pct", "fric_pct")
OURS_ONLY = ("ghost_median_pct", "ghost_p95_pct", "jitter_m_s3", "support_frames")


def run_judge(judge: Path, clip: Path) -> dict:
    """The judge's JSON line for the source clip alone."""
    out = subprocess.run(
        [sys.executable, str(judge), str(clip)], capture_output=True, text=True, check=True, timeout=300
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def measure(clip: Path) -> tuple[dict, dict, float]:
    """Our metrics of the clip's reference, the judge-compatible ones of its raw bones, seconds."""
    motion = read_motion(load_armature(clip))
    motion.name = clip.stem
    inspection = inspect_motion(motion)
    start = time.perf_counter()
    ref = inspection.reference
    ours = motion_metrics(inspection.character, ref.q, ref.fps, inspection.schedule)
    raw = mocap_metrics(inspection.character, bone_frames(inspection.character, motion), ref.q, ref.fps)
    return ours, raw, time.perf_counter() - start


def clip_table(name: str, ours: dict, raw: dict, judge: dict, seconds: float) -> str:
    compat = ours["judge_compatible"]
    lines = [
        f"### {name} ({ours['frames']} frames at {ours['fps']:g} fps; our metrics in {seconds:.2f} s)",
        "",
        "| metric | ours | compat q_ref | compat raw | judge | compat raw / judge |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for key in SHARED_ROWS:
        ratio = f"{raw[key] / judge[key]:.3f}" if judge[key] else "-"
        lines.append(
            f"| {key} | {ours[key]:.2f} | {compat[key]:.2f} | {raw[key]:.2f} | {judge[key]:.2f} | {ratio} |"
        )
    for key in OURS_ONLY:
        lines.append(f"| {key} | {ours[key]:.2f} | | | | |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clips", type=Path, default=SHARED / "mocap")
    parser.add_argument("--judge", type=Path, default=SHARED / "tools" / "evaluate.py")
    args = parser.parse_args()
    clips = sorted(args.clips.glob("*.bvh"))
    if not clips:
        sys.exit(f"no BVH clips in {args.clips}")
    with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        judged = {clip.name: pool.submit(run_judge, args.judge, clip) for clip in clips}
        measured = {clip.name: measure(clip) for clip in clips}
        print(f"machine: {platform.platform()}, {os.cpu_count()} CPUs, {platform.processor() or 'cpu ?'}")
        print(f"python {platform.python_version()}\n")
        for name, (ours, raw, seconds) in measured.items():
            print(clip_table(name, ours, raw, judged[name].result(), seconds), end="\n\n")


if __name__ == "__main__":
    main()
