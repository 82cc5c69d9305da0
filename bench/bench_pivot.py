"""The paper's central claim on a generated pivot: a planted foot turning 90 degrees about the vertical
in half a second, per contact case, as a markdown table.

    uv run --no-sync python bench/bench_pivot.py [--cases case1 case2 case3 case4] [--no-planner]
        [--simulation NAME]

Clip: `procedural_walk` without skate or sink (fps 30): the left foot is planted through the turn and
the mocap turns it about its ball. Over the turn's frames, per case:
- yaw followed: the simulated left foot's change of heading (heel -> toe, on the ground) over the
  reference's [%], summed over the frame steps that do not end in a re-sync (a re-sync puts the
  foot back on the mocap's, which is not following); the claim is >= 80 % with Case 1 and < 20 %
  with Case 2 (the pivot is blocked);
- on the floor: the part of it turned in frame steps where the foot's lowest point stays within the
  touch tolerance of the ground, i.e. pivoting on the floor rather than turning lifted [%];
- toe and heel slip [mm]: horizontal path of the foot's toe and heel points over the frames in which the
  site stays within the case's touch tolerance of the ground (a lifted heel may swing, a touching one
  must not slide); the claim is < 5 mm;
- lowest and deepest: the highest of the foot's lowest point per frame (how far it lifted) and its
  deepest penetration [mm];
- pushed from above: the % of the turning foot's vertical ground impulse over the turn pushed from
  points higher than the touch tolerance, where no velocity cone holds them
  (`core.metrics.ground_support`);
- re-syncs in the whole clip.
"""

from __future__ import annotations

import argparse

import numpy as np
from machine import machine_line

from foot_contact_physics.core.footstep_planner import foot_heading
from foot_contact_physics.core.metrics import ground_support
from foot_contact_physics.core.pipeline import Cleaner, CleanSettings
from foot_contact_physics.core.procedural_walk import procedural_walk, turn_window
from foot_contact_physics.core.simulate import point_trajectories

FPS = 30.0
TURN_DEG, TURN_SECONDS = 90.0, 0.5


def pivot_clip():
    """The generated pivot clip and its turn's frames (first, last)."""
    motion = procedural_walk(fps=FPS, turn_deg=TURN_DEG, turn_seconds=TURN_SECONDS, skate=0.0, sink=0.0)
    start, stop = turn_window(TURN_SECONDS)
    return motion, (int(np.floor(start * FPS)), int(np.ceil(stop * FPS)))


def foot_tracks(cleaner: Cleaner, q: np.ndarray, side: str = "left") -> dict[str, np.ndarray]:
    """World positions (F, n, 3) [m] of a foot's points, and (F, 3) of its toe and heel points."""
    layout = cleaner.simulation.layout
    foot = layout.feet.index(side)
    points = [p for p in layout.points if p.foot == side]
    ends = [layout.points[layout.toe[foot]], layout.points[layout.heel[foot]]]
    tracks = point_trajectories(cleaner.character.model, q, tuple(points + ends))
    return {"points": tracks[:, : len(points)], "toe": tracks[:, -2], "heel": tracks[:, -1]}


def touching_steps(height: np.ndarray, tolerance: float) -> np.ndarray:
    """(F - 1,) bool: the frame steps in which a height (F,) [m above the ground] stays within
    `tolerance` of it in both frames."""
    touching = height <= tolerance
    return touching[1:] & touching[:-1]


def touching_slip(site: np.ndarray, ground: float, tolerance: float) -> float:
    """Horizontal path [m] of a site (F, 3) over the frame pairs in which it touches the ground."""
    both = touching_steps(site[:, 2] - ground, tolerance)
    return float(np.linalg.norm(np.diff(site[:, :2], axis=0), axis=1)[both].sum())


def measure(case: str, planner: bool, simulation: str = "default") -> dict:
    motion, (first, last) = pivot_clip()
    cleaner = Cleaner(motion, CleanSettings(case=case, planner=planner, simulation=simulation))
    sim = cleaner.simulation
    sim.advance(cleaner.reference.n_frames)
    span = slice(first, last + 1)
    ours, ref = foot_tracks(cleaner, sim.result.q[span]), foot_tracks(cleaner, cleaner.reference.q[span])
    ground, tolerance = cleaner.character.ground_height, sim.layout.case.touch_tolerance
    turned = np.diff(foot_heading(ours["toe"], ours["heel"]))
    wanted = foot_heading(ref["toe"], ref["heel"])
    lowest = ours["points"][..., 2].min(axis=1) - ground
    kept = ~np.isin(np.arange(first + 1, last + 1), sim.result.resynced)
    on_floor = kept & touching_steps(lowest, tolerance)
    total = wanted[-1] - wanted[0]
    foot = [k for k, i in enumerate(sim.layout.force_points) if sim.layout.points[i].foot == "left"]
    r, full = sim.result, sim.qp.settings.limits.gap_full
    support = ground_support(
        r.forces[span, foot],
        r.force_positions[span, foot],
        ground,
        tolerance,
        full,
        cleaner.reference.fps,
        [f - first for f in r.resynced if first < f <= last],
    )
    return {
        "frames": f"{first}-{last}",
        "ref_yaw_deg": float(np.degrees(total)),
        "followed_pct": float(100 * turned[kept].sum() / total),
        "on_floor_pct": float(100 * turned[on_floor].sum() / total),
        "toe_slip_mm": 1000 * touching_slip(ours["toe"], ground, tolerance),
        "heel_slip_mm": 1000 * touching_slip(ours["heel"], ground, tolerance),
        "lift_mm": 1000 * float(lowest.max()),
        "deepest_mm": 1000 * float(max(0.0, -lowest.min())),
        "above_pct": support["above_touch_pct"],
        "resyncs": len(sim.result.resynced),
        "resyncs_in_turn": int((~kept).sum()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="+", default=["case1", "case2", "case3", "case4"])
    parser.add_argument("--no-planner", action="store_true")
    parser.add_argument("--simulation", default="default", help="simulation preset (e.g. paper)")
    args = parser.parse_args()
    planner = not args.no_planner
    print(f"{machine_line()}\nplanner: {'on' if planner else 'off'}; simulation: {args.simulation}\n")
    columns = (
        "turn frames",
        "ref yaw deg",
        "yaw followed %",
        "on the floor %",
        "toe slip mm",
        "heel slip mm",
    )
    tail = "lift mm | deepest mm | pushed from above % | re-syncs (in the turn)"
    print(f"| case | {' | '.join(columns)} | {tail} |")
    print("|---|---|" + "---:|" * (len(columns) + 3))
    for case in args.cases:
        m = measure(case, planner, args.simulation)
        cells = (
            m["frames"],
            f"{m['ref_yaw_deg']:.1f}",
            f"{m['followed_pct']:.0f}",
            f"{m['on_floor_pct']:.0f}",
            f"{m['toe_slip_mm']:.1f}",
            f"{m['heel_slip_mm']:.1f}",
            f"{m['lift_mm']:.1f}",
            f"{m['deepest_mm']:.2f}",
            f"{m['above_pct']:.0f}",
            f"{m['resyncs']} ({m['resyncs_in_turn']})",
        )
        print(f"| {case} | {' | '.join(cells)} |", flush=True)


if __name__ == "__main__":
    main()
