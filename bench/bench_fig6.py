"""The paper's Fig. 6: tracking accuracy of the four contact cases on the two turning clips.

    uv run --no-sync python bench/bench_fig6.py [--clips DIR] [--cases case1 ...] [--plots DIR]
        [--jobs N] [--simulation NAME]

Each turning clip is cleaned by the core pipeline once per case (`CleanSettings(case=...)`); the
simulation q is measured against the reference q_ref on the model's joint centres by
`core.metrics.tracking_series`:
- position error: per frame, the RMS over joints [mm] after each simulated pose is turned about the
  vertical and shifted horizontally onto the reference (Kovar et al. 2002; `aligned`);
- angle error: per frame, the RMS over actuated joints [deg] of their rotation differences
  (`angle`, from `pin.difference`).
The table gives the mean ± standard deviation over frames of each per-frame series, the total RMS
over frames and joints from `compare_metrics`, and the re-syncs (frames reset to the reference,
where the error drops to zero; marked x on the plots).
One PNG per clip (`--plots`, default docs/) draws both per-frame series, one line per case.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import subprocess
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from machine import machine_line

SHARED = Path(__file__).resolve().parents[2] / "shared"
DOCS = Path(__file__).resolve().parents[1] / "docs"
CLIPS = ("bandai_2_walk-turn-left_normal_001", "bandai_2_walk-turn-right_normal_001")
CASES = ("case1", "case2", "case3", "case4")


@dataclass
class CaseErrors:
    """Per-frame errors of one clean: position [mm] and angle [deg], each (F,); totals from
    `compare_metrics` (RMS over frames and joints); re-syncs; the clip's frame rate [Hz]."""

    clip: str
    case: str
    position_mm: np.ndarray
    angle_deg: np.ndarray
    total_aligned_mm: float
    total_angle_deg: float
    resyncs: list[int]
    fps: float


def measure(clip: Path, case: str, simulation: str = "default") -> CaseErrors:
    """Clean `clip` with `case` (and the simulation preset `simulation`) and measure the simulation
    against the reference."""
    from foot_contact_physics.addon.action_io import read_motion
    from foot_contact_physics.addon.scene_import import load_armature
    from foot_contact_physics.core.metrics import compare_metrics, tracking_series
    from foot_contact_physics.core.pipeline import CleanSettings, clean_motion

    with contextlib.redirect_stdout(io.StringIO()):  # Blender's BVH importer narrates its parsing
        armature = load_armature(clip)
    motion = read_motion(armature)
    motion.name = clip.stem
    result = clean_motion(motion, CleanSettings(case=case, simulation=simulation))
    q_ref, q_sim, fps = result.reference.q, result.q, result.reference.fps
    n = min(len(q_ref), len(q_sim))
    series = tracking_series(result.character, q_ref[:n], q_sim[:n])
    totals = compare_metrics(result.character, q_ref[:n], q_sim[:n], fps)
    return CaseErrors(
        clip=clip.stem,
        case=case,
        position_mm=1000.0 * series.aligned,
        angle_deg=np.degrees(np.sqrt(np.mean(series.angle**2, axis=1))),
        total_aligned_mm=totals["rms_aligned_mm"],
        total_angle_deg=totals["rms_angle_deg"],
        resyncs=[int(f) for f in result.simulation.resynced],
        fps=fps,
    )


def short_name(clip: str) -> str:
    """The motion's name, e.g. "turn-left" from "bandai_2_walk-turn-left_normal_001"."""
    return clip.split("walk-")[-1].split("_")[0]


def code_state() -> str:
    """The checkout's commit and uncommitted files: the numbers move with the presets."""
    root = Path(__file__).resolve().parents[1]

    def git(*command: str) -> str:
        out = subprocess.run(["git", *command], cwd=root, capture_output=True, text=True, timeout=30)
        return out.stdout.rstrip() if out.returncode == 0 else ""  # porcelain lines start with a space

    commit = git("rev-parse", "--short", "HEAD")
    if not commit:
        return f"code: {root} (not a git checkout)"
    changed = [line[3:] for line in git("status", "--porcelain").splitlines()]
    return f"code: commit {commit}; uncommitted: {', '.join(changed) or 'none'}"


def table(rows: list[CaseErrors]) -> str:
    lines = [
        "| clip | case | frames | position RMS mean ± std [mm] | angle RMS mean ± std [deg] "
        "| total position RMS [mm] | total angle RMS [deg] | re-syncs |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {short_name(r.clip)} | {r.case} | {len(r.position_mm)} "
            f"| {r.position_mm.mean():.1f} ± {r.position_mm.std():.1f} "
            f"| {r.angle_deg.mean():.2f} ± {r.angle_deg.std():.2f} "
            f"| {r.total_aligned_mm:.1f} | {r.total_angle_deg:.2f} | {len(r.resyncs)} |"
        )
    return "\n".join(lines)


def case1_verdict(rows: list[CaseErrors]) -> str:
    """Per clip, error and total (mean over frames, RMS), whether Case 1 is lowest; if not, which is."""
    lines = []
    for clip in dict.fromkeys(r.clip for r in rows):
        of_clip = [r for r in rows if r.clip == clip]
        for label, total in (
            ("position mean", lambda r: r.position_mm.mean()),
            ("position RMS", lambda r: r.total_aligned_mm),
            ("angle mean", lambda r: r.angle_deg.mean()),
            ("angle RMS", lambda r: r.total_angle_deg),
        ):
            best = min(of_clip, key=total)
            verdict = "Case 1 is lowest" if best.case == "case1" else f"Case 1 is NOT lowest ({best.case} is)"
            lines.append(f"- {short_name(clip)}, {label}: {verdict}")
    return "\n".join(lines)


def plot_clip(rows: list[CaseErrors], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    for r in rows:
        t = np.arange(len(r.position_mm)) / r.fps
        for ax, err in ((top, r.position_mm), (bottom, r.angle_deg)):
            (line,) = ax.plot(t, err, label=r.case, linewidth=1.2)
            ax.plot(t[r.resyncs], err[r.resyncs], "x", color=line.get_color(), markersize=8)
    top.set(title="Joint position error (RMS over joints, after vertical alignment)", ylabel="error [mm]")
    bottom.set(title="Joint angle error (RMS over actuated joints)", ylabel="error [deg]", xlabel="time [s]")
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left")
    fig.suptitle(f"{rows[0].clip}: reference vs simulation, Cases 1-4 (x: re-sync to the reference)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clips", type=Path, default=SHARED / "mocap")
    parser.add_argument("--cases", nargs="+", default=list(CASES))
    parser.add_argument("--plots", type=Path, default=DOCS)
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--simulation", default="default", help="simulation preset (e.g. paper)")
    args = parser.parse_args()

    print(machine_line())
    print(f"{args.jobs} worker processes; simulation {args.simulation}")
    print(code_state())
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}\n")
    jobs = [(args.clips / f"{clip}.bvh", case, args.simulation) for clip in CLIPS for case in args.cases]
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        rows = list(pool.map(measure, *zip(*jobs, strict=True)))
    print(table(rows), end="\n\n")
    print("Does Case 1 (the paper's model) have the lowest totals?")
    print(case1_verdict(rows), end="\n\n")
    args.plots.mkdir(parents=True, exist_ok=True)
    for clip in CLIPS:
        path = args.plots / f"fig6_{short_name(clip)}.png"
        plot_clip([r for r in rows if r.clip == clip], path)
        print(f"plot: {path}")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
