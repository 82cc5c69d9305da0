"""Quality metrics of every shared clip, ours next to the outside judge's, as markdown tables.

    uv run --no-sync python bench/bench_quality.py [--clips DIR] [--judge PATH]
    uv run --no-sync python bench/bench_quality.py --cleaned [--cases case1 case2 ...] [--out DIR]
        [--only-clips NAME ...] [--no-planner] [--simulation NAME|FILE.toml]

Without --cleaned, per source clip, columns:
- ours: `core.metrics.motion_metrics` on the reference q_ref with its contact schedule (foot-plate
  points, the character's ground, exact rigid-body ZMP from the reference's derivatives);
- compat q_ref: its judge-compatible variant on the same q_ref (foot and toe bones' heads and tails
  as the model moves them, the judge's ground and plates, 6 Hz low-pass before differencing);
- compat raw: the same variant on the clip's own bones (`mocap_metrics`), before the projection of
  the mocap onto the model's joints (hinge ankles and toes);
- judge: `evaluate.py SOURCE` run as a subprocess (the project does not import it).
`compat raw / judge` is the agreement asserted in tests/test_metrics.py.

With --cleaned, every clip is cleaned for each case by the core pipeline and written as BVH in the
source's layout (`addon/bvh_export.export_bvh`, as `footcontact clean` does); the judge measures the
source and each cleaned file (its ground and "low" frames are the source's). One table per case:
"source -> cleaned" per judge metric, the simulation's re-syncs (frames reset to the reference) and
the % of its vertical ground impulse pushed from above the case's touch tolerance (ours,
`core.metrics.ground_support`: a foot that carries the body from there floats), how fast the points
the ground pushes slide (force-weighted, mm/s) and its feet's mean delay against the mocap's
touchdowns (`core.metrics.touchdown_delays`). Under each table, per clip,
the frames it re-synced at and the falls and end drifts that made it (`resync_causes`).
`--only-clips` limits a case to clips whose names contain one of the words (e.g. "turn"); `--plots
DIR` also writes each clean's report figures (`CleanResult.write_plots`) to DIR/<clip>/<case>_*.png.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from machine import machine_line

from foot_contact_physics.addon.action_io import read_motion
from foot_contact_physics.addon.bvh_export import export_bvh, source_channel_layout
from foot_contact_physics.addon.inspect_command import mesh_inertias
from foot_contact_physics.addon.scene_import import load_armature
from foot_contact_physics.core.character import bone_frames
from foot_contact_physics.core.inspection import inspect_motion
from foot_contact_physics.core.metrics import mocap_metrics, motion_metrics
from foot_contact_physics.core.motion import Motion
from foot_contact_physics.core.pipeline import CleanSettings, clean_motion

SHARED = Path(__file__).resolve().parents[2] / "shared"
SHARED_ROWS = ("skate_mm", "penetrate_mm", "float_mm", "zmp_out_pct", "pull_pct", "fric_pct")
OURS_ONLY = ("ghost_median_pct", "ghost_p95_pct", "jitter_m_s3", "support_frames")
CLEANED_ROWS = ("skate_mm", "penetrate_mm", "float_mm", "zmp_out_pct", "fric_pct")


def run_judge(judge: Path, clip: Path, cleaned: Path | None = None) -> dict:
    """The judge's JSON line for the source clip alone, or for `cleaned` against it."""
    command = [sys.executable, str(judge), str(clip), *([str(cleaned)] if cleaned else [])]
    out = subprocess.run(command, capture_output=True, text=True, check=True, timeout=300)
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


@dataclasses.dataclass(frozen=True)
class Cleaned:
    """One clean: the BVH written, its re-syncs, wall seconds (clean and export), where its ground
    force pushed from and when its feet landed (`CleanResult.support` and `.touchdowns`)."""

    path: Path
    resyncs: int
    seconds: float
    resynced: str  # the frames re-synced at and the falls and end drifts that made them (`resync_causes`)
    support: dict[str, float]
    touchdowns: dict[str, float]


def clean_cases(
    clip: Path,
    cases: list[str],
    out_dir: Path,
    plots: Path | None = None,
    planner: bool = True,
    simulation: str = "default",
    jitter: tuple[float, int] | None = None,
) -> dict[str, Cleaned]:
    """Per case, the clean (`Cleaned`; its BVH written into `out_dir`) with the simulation preset
    `simulation` (a name or a .toml file). With
    `plots`, the report's figures go to plots/<clip>/<case>_<figure>.png. With `jitter` (amplitude
    [m], seed), the mocap's root path is moved by seeded noise first (`jittered`)."""
    obj = load_armature(clip)
    motion = read_motion(obj)
    motion.name = clip.stem
    if jitter is not None:
        motion = jittered(motion, *jitter)
    modes = {bone.name: bone.rotation_mode for bone in obj.pose.bones}
    inertias = mesh_inertias(obj)
    done = {}
    for case in cases:
        start = time.perf_counter()
        settings = CleanSettings(case=case, planner=planner, simulation=simulation)
        result = clean_motion(motion, settings, segment_inertias=inertias)
        path = out_dir / f"{clip.stem}.{case}.bvh"
        export_bvh(result.motion, modes, path, source_channel_layout(clip))
        seconds = time.perf_counter() - start
        sim = result.simulation
        resynced = resync_causes(sim.resynced, sim.falls, sim.end_drifts, sim.failed)
        done[case] = Cleaned(path, len(sim.resynced), seconds, resynced, result.support, result.touchdowns)
        if plots is not None:
            _write_plots(result, plots / clip.stem, case, f"{clip.stem} ({case})")
    return done


def resync_causes(resynced: list[int], falls: list[int], end_drifts: list[int], failed: list[int]) -> str:
    """The frames re-synced at, and what the simulation saw that made it re-sync (the frames a fall
    was seen at, the clip's last frame for a drift still going there, steps the QP could not
    solve), each list in the order met: e.g. "at 71, 77, 350; falls seen 100, 92; end drift"."""
    if not resynced:
        return "none"
    parts = [f"at {', '.join(map(str, resynced))}"]
    if falls:
        parts.append(f"falls seen {', '.join(map(str, falls))}")
    if end_drifts:
        parts.append("end drift" + (f" x{len(end_drifts)}" if len(end_drifts) > 1 else ""))
    if failed:
        parts.append(f"failed steps {', '.join(map(str, failed))}")
    return "; ".join(parts)


def jittered(motion: Motion, amplitude: float, seed: int) -> Motion:
    """A copy of `motion` whose root bones' translations are moved by noise uniform in
    [-amplitude, amplitude] world metres per axis and frame (seeded): round-off sized changes to the
    input, to see how much a clean depends on them."""
    rng = np.random.default_rng(seed)
    roots = np.flatnonzero(np.asarray(motion.skeleton.parents) < 0)
    unit = float(np.linalg.norm(motion.world[:3, 0]))  # metres per armature unit
    locations = motion.locations.copy()
    locations[:, roots] += rng.uniform(-amplitude, amplitude, locations[:, roots].shape) / unit
    return dataclasses.replace(motion, locations=locations)


def _write_plots(result, out_dir: Path, case: str, title: str) -> None:
    for path in result.write_plots(out_dir / ".figures", title=title):
        path.replace(out_dir / f"{case}_{path.name}")
    (out_dir / ".figures").rmdir()


def case_table(case: str, rows: list[tuple[str, dict, dict, Cleaned]]) -> str:
    """rows: (clip, judge on source, judge on cleaned, the clean). The last columns but one are
    ours: the re-syncs, the % of the ground force pushed from above the touch tolerance, how fast
    the pushing points slide [mm/s], and the touchdowns' mean delay [frames] (missed ones in
    brackets)."""
    head = " | ".join((*CLEANED_ROWS, "rms_local_mm"))
    lines = [
        f"### {case}: judge on source -> cleaned",
        "",
        f"| clip | frames | {head} | re-syncs | pushed from above the floor % | pushing points slide mm/s |"
        " touchdown delay frames | clean s |",
        "|---|" + "---:|" * (len(CLEANED_ROWS) + 7),
    ]
    for name, source, cleaned, clean in rows:
        cells = [f"{source[k]:.2f} -> {cleaned[k]:.2f}" for k in CLEANED_ROWS]
        cells.append(f"{cleaned['rms_local_mm']:.1f}")
        landed = clean.touchdowns
        delay = f"{landed['mean_delay_frames']:+.1f}" + (f" ({landed['missed']})" if landed["missed"] else "")
        above, slide = f"{clean.support['above_touch_pct']:.0f}", f"{clean.support['slide_mm_s']:.0f}"
        cells += [str(clean.resyncs), above, slide, delay, f"{clean.seconds:.1f}"]
        lines.append(f"| {name} | {source['frames']} | {' | '.join(cells)} |")
    return "\n".join(lines)


def main_cleaned(args: argparse.Namespace, clips: list[Path]) -> None:
    out_dir = args.out or Path(tempfile.mkdtemp(prefix="bench_quality_"))
    out_dir.mkdir(parents=True, exist_ok=True)
    print(machine_line())
    print(f"cleaned BVH files in {out_dir}; simulation {args.simulation}")
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}\n")
    cases = {clip.name: [c for c in args.cases if _selected(clip, c, args)] for clip in clips}
    with ThreadPoolExecutor(max_workers=max(1, (os.cpu_count() or 1) - 1)) as pool:
        sources = {clip.name: pool.submit(run_judge, args.judge, clip) for clip in clips}
        judged = {}
        for clip in clips:
            planner = not args.no_planner
            cleaned = clean_cases(clip, cases[clip.name], out_dir, args.plots, planner, args.simulation)
            for case, clean in cleaned.items():
                judged[clip.name, case] = (pool.submit(run_judge, args.judge, clip, clean.path), clean)
        for case in args.cases:
            rows = []
            for clip in clips:
                if (clip.name, case) in judged:
                    future, clean = judged[clip.name, case]
                    rows.append((clip.stem, sources[clip.name].result(), future.result(), clean))
            print(case_table(case, rows), end="\n\n")
            print("re-syncs:")
            print("\n".join(f"- {name}: {clean.resynced}" for name, _, _, clean in rows), end="\n\n")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


def _selected(clip: Path, case: str, args: argparse.Namespace) -> bool:
    """Case 1 on every clip; the other cases on the clips `--only-clips` names (all without it)."""
    if case == args.cases[0] or not args.only_clips:
        return True
    return any(word in clip.stem for word in args.only_clips)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clips", type=Path, default=SHARED / "mocap")
    parser.add_argument("--judge", type=Path, default=SHARED / "tools" / "evaluate.py")
    parser.add_argument("--cleaned", action="store_true", help="clean every clip and judge the result")
    parser.add_argument("--cases", nargs="+", default=["case1", "case2", "case3", "case4"])
    parser.add_argument("--only-clips", nargs="*", default=[], help="clips for the cases after the first")
    parser.add_argument("--out", type=Path, help="where the cleaned BVH files go (default: a temp dir)")
    parser.add_argument("--plots", type=Path, help="with --cleaned: write each clean's report figures here")
    parser.add_argument("--no-planner", action="store_true", help="with --cleaned: pure tracking")
    parser.add_argument(
        "--simulation",
        default="default",
        help="with --cleaned: simulation preset, a name or a .toml file (e.g. one naming a QP preset "
        "with the balance terms on)",
    )
    args = parser.parse_args()
    clips = sorted(args.clips.glob("*.bvh"))
    if not clips:
        sys.exit(f"no BVH clips in {args.clips}")
    if args.cleaned:
        main_cleaned(args, clips)
        return
    with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        judged = {clip.name: pool.submit(run_judge, args.judge, clip) for clip in clips}
        measured = {clip.name: measure(clip) for clip in clips}
        print(machine_line() + "\n")
        for name, (ours, raw, seconds) in measured.items():
            print(clip_table(name, ours, raw, judged[name].result(), seconds), end="\n\n")


if __name__ == "__main__":
    main()
