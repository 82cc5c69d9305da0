"""How much a clean depends on round-off, as a markdown table: every shared clip cleaned as it is
and again `--runs` times with its mocap's root path moved by seeded noise of `--amplitude` metres
(default a micrometre: far below any mocap's precision, about what another CPU's or library's
round-off does to a long simulation), judged by the outside judge each time.

    uv run --no-sync python bench/bench_sensitivity.py [--runs 4] [--amplitude 1e-6] [--case case1]
        [--simulation NAME|FILE.toml] [--only-clips WORD ...] [--clips DIR] [--judge PATH]

Per clip: the re-syncs of the clip as it is, then of each jittered run (seeds 1..runs), and per
judge figure its value as it is and its range over all runs. A clip whose figures spread is one
whose result a single run does not measure: a balance on a knife edge (a fall or not, decided by
round-off), where a change to the method has to be judged by the spread, not by one number.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from bench_quality import SHARED, clean_cases, run_judge
from machine import machine_line

FIGURES = ("skate_mm", "zmp_out_pct", "fric_pct", "rms_local_mm")


def spread_table(case: str, amplitude: float, rows: list[tuple[str, list[int], list[dict]]]) -> str:
    """rows: (clip, re-syncs per run, judge on the cleaned file per run); run 0 is the clip as it is."""
    head = " | ".join(f"{k} (range)" for k in FIGURES)
    lines = [
        f"### {case}: as is, and with the root path jittered by {amplitude:g} m",
        "",
        f"| clip | re-syncs (jittered) | {head} |",
        "|---|---|" + "---|" * len(FIGURES),
    ]
    for name, resyncs, judged in rows:
        cells = [f"{resyncs[0]} ({', '.join(str(r) for r in resyncs[1:])})"]
        for key in FIGURES:
            values = [j[key] for j in judged]
            cells.append(f"{values[0]:.2f} ({min(values):.2f}-{max(values):.2f})")
        lines.append(f"| {name} | {' | '.join(cells)} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clips", type=Path, default=SHARED / "mocap")
    parser.add_argument("--judge", type=Path, default=SHARED / "tools" / "evaluate.py")
    parser.add_argument("--runs", type=int, default=4, help="jittered runs per clip (seeds 1..runs)")
    parser.add_argument("--amplitude", type=float, default=1e-6, help="[m] of the root path's noise")
    parser.add_argument("--case", default="case1")
    parser.add_argument("--simulation", default="default", help="simulation preset, a name or a .toml file")
    parser.add_argument("--only-clips", nargs="*", default=[], help="clips whose names hold one of these")
    args = parser.parse_args()
    clips = [
        c
        for c in sorted(args.clips.glob("*.bvh"))
        if not args.only_clips or any(word in c.stem for word in args.only_clips)
    ]
    if not clips:
        sys.exit(f"no BVH clips in {args.clips}")
    print(machine_line())
    print(f"simulation {args.simulation}")
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}\n")
    rows = []
    workers = max(1, (os.cpu_count() or 1) - 1)
    with tempfile.TemporaryDirectory() as tmp, ThreadPoolExecutor(max_workers=workers) as pool:
        for clip in clips:
            resyncs, futures = [], []
            for seed in range(args.runs + 1):
                out = Path(tmp) / f"run{seed}"
                out.mkdir(exist_ok=True)
                jitter = (args.amplitude, seed) if seed else None
                cleans = clean_cases(clip, [args.case], out, simulation=args.simulation, jitter=jitter)
                clean = cleans[args.case]
                resyncs.append(clean.resyncs)
                futures.append(pool.submit(run_judge, args.judge, clip, clean.path))
            rows.append((clip.stem, resyncs, [f.result() for f in futures]))
    print(spread_table(args.case, args.amplitude, rows), end="\n\n")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
