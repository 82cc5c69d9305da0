"""Push recovery: the largest horizontal impulse at the pelvis a walking character survives.

    uv run --no-sync python bench/bench_push.py [--clip PATH] [--frame N] [--jobs N] [--simulation NAME]

A walk (the project's own procedural walk without its turn, or a BVH given with --clip) is cleaned
with Case 1; at frame N (default: the left foot's first lift-off after one second, so a push to the
left meets the foot that can step that way) the simulation receives an impulse J [N s] at the root,
forward (along the walking direction) or sideways (to the left), and runs on to the clip's end. The
character survives when no re-sync (fall or failed step) that the same clean without the push does
not have starts in the `WINDOW` seconds after the push: a re-sync starts at its drift's onset, so a
body that leaves the mocap's path in the window and falls just after it has not survived. For the
planner on and off, impulses from 10 to 150 N s in steps of 10 are tried; the table gives the
largest impulse below which every one was survived, and whether 40 N s (the issue's test, for 70 kg)
is. The last column counts the re-syncs up to the clip's end instead (a fall that starts after the
window, or a drift still going when the clip ends, is a push not recovered from), trying impulses
upwards until the first one that fails.
"""

from __future__ import annotations

import argparse
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from machine import machine_line

from foot_contact_physics.core.motion import Motion
from foot_contact_physics.core.pipeline import Cleaner, CleanSettings
from foot_contact_physics.core.procedural_walk import procedural_walk


def walk(clip: str | None) -> Motion:
    if clip is None:
        return procedural_walk(seconds=4.0, turn_deg=0.0, skate=0.0, sink=0.0)
    from foot_contact_physics.addon.action_io import read_motion
    from foot_contact_physics.addon.scene_import import load_armature

    return read_motion(load_armature(Path(clip)))


WINDOW = 1.0  # [s] after the push: the recovering steps


def pushed(
    motion: Motion, planner: bool, frame: int, impulse: np.ndarray, simulation: str = "default"
) -> Cleaner:
    """The clean (simulation preset `simulation`) simulated to `frame`, pushed by `impulse` [N s,
    world] there, and run the window on (`advance` it further to the end for its result)."""
    cleaner = Cleaner(motion, CleanSettings(planner=planner, simulation=simulation))
    cleaner.advance(frame)
    if np.any(impulse):
        cleaner.simulation.push(impulse)
    cleaner.advance(int(WINDOW * motion.fps))
    return cleaner


def resyncs_after(
    motion: Motion,
    planner: bool,
    frame: int,
    impulse: np.ndarray,
    to_end: bool = False,
    simulation: str = "default",
) -> set[int]:
    """The frames re-synced from (each a drift's onset) within the window after a push of `impulse`
    [N s, world] at `frame`, the clean run on to the clip's end (with `to_end`, every one from the
    push on: a fall that starts later, or a drift still going at the end, counts)."""
    return _resynced_in_window_and_to_end(motion, planner, frame, impulse, to_end, simulation)[
        1 if to_end else 0
    ]


def _resynced_in_window_and_to_end(
    motion: Motion,
    planner: bool,
    frame: int,
    impulse: np.ndarray,
    to_end: bool,
    simulation: str = "default",
) -> tuple[set[int], set[int] | None]:
    """One clean pushed at `frame` and run on to the clip's end: the frames re-synced from that lie
    in the window (a drift that starts there and falls after it counts), and (with `to_end`) all
    from the push on."""
    cleaner = pushed(motion, planner, frame, impulse, simulation)
    while not cleaner.done:
        cleaner.advance(50)
    after = {f for f in cleaner.simulation.result.resynced if f >= frame}
    window = {f for f in after if f <= frame + round(WINDOW * motion.fps)}
    return window, after if to_end else None


def direction(motion: Motion, frame: int, sideways: bool) -> np.ndarray:
    cleaner = Cleaner(motion, CleanSettings(planner=False))
    q = cleaner.reference.q
    forward = q[min(frame + 5, len(q) - 1), :2] - q[max(frame - 5, 0), :2]
    forward /= np.linalg.norm(forward)
    d = np.array([-forward[1], forward[0]]) if sideways else forward
    return np.array([d[0], d[1], 0.0])


IMPULSES = np.arange(10.0, 151.0, 10.0)  # [N s]


def largest(args: tuple) -> tuple[str, bool, float, bool, float]:
    """(direction, planner on, largest impulse below which all were survived in the window,
    whether 40 N s was, the same largest impulse counting re-syncs up to the clip's end)."""
    clip, planner, frame, sideways, simulation = args
    motion = walk(clip)
    unit = direction(motion, frame, sideways)
    baseline, whole = _resynced_in_window_and_to_end(motion, planner, frame, 0 * unit, True, simulation)
    survived, to_end, counting = [], 0.0, True
    for j in IMPULSES:  # in increasing order: to the end only up to the first that is not survived
        window, rest = _resynced_in_window_and_to_end(motion, planner, frame, j * unit, counting, simulation)
        survived.append(window <= baseline)
        counting = counting and rest <= whole
        to_end = float(j) if counting else to_end
    at_40 = bool(survived[int(np.flatnonzero(IMPULSES == 40.0)[0])])
    return ("sideways" if sideways else "forward", planner, _below(survived), at_40, to_end)


def _below(survived: list[bool]) -> float:
    """The largest impulse [N s] below which every one of IMPULSES was survived."""
    failed = [j for j, ok in zip(IMPULSES, survived, strict=True) if not ok]
    return (min(failed) - 10.0) if failed else float(IMPULSES[-1])


def push_frame(motion: Motion) -> int:
    """The left foot's first lift-off after one second."""
    cleaner = Cleaner(motion, CleanSettings(planner=False))
    down = cleaner.schedule.foot("left").active
    start = int(motion.fps)
    lifts = np.flatnonzero(down[start - 1 : -1] & ~down[start:]) + start
    return int(lifts[0]) if len(lifts) else start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clip")
    parser.add_argument("--frame", type=int)
    parser.add_argument("--jobs", type=int, default=os.cpu_count())
    parser.add_argument("--simulation", default="default", help="simulation preset (e.g. paper)")
    a = parser.parse_args()
    frame = a.frame if a.frame is not None else push_frame(walk(a.clip))
    runs = [(a.clip, p, frame, side, a.simulation) for p in (True, False) for side in (False, True)]
    with ProcessPoolExecutor(a.jobs) as pool:
        rows = list(pool.map(largest, runs))
    print(machine_line())
    print(f"Push at frame {frame} of {a.clip or 'the procedural walk'}, simulation {a.simulation}")
    print()
    print(
        "| direction | planner | every impulse up to [N s] survived (1 s) | survives 40 N s (1 s) "
        "| ... survived to the clip's end [N s] |"
    )
    print("|---|---|---:|---|---:|")
    for side, planner, value, ok, to_end in rows:
        survives = "yes" if ok else "no"
        print(f"| {side} | {'on' if planner else 'off'} | {value:.0f} | {survives} | {to_end:.0f} |")


if __name__ == "__main__":
    main()
