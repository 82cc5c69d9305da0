"""Push recovery: the largest horizontal impulse at the pelvis a walking character survives.

    uv run --no-sync python bench/bench_push.py [--clip PATH] [--frame N ...] [--jobs N] [--simulation NAME]

A walk (the project's own procedural walk without its turn, or a BVH given with --clip) is cleaned
with Case 1; at frame N the simulation receives an impulse J [N s] at the root, forward (along the
walking direction), backward or sideways (to the left), and runs on to the clip's end. By default N
is the left foot's first lift-off after one second (so a push to the left meets the foot that can
step that way) and `SPREAD` frames before and after it: the limits hang on the push's timing, so
the first table gives the smallest limit over the frames and the second each frame's. The
character survives when no re-sync (fall or failed step) that the same clean without the push does
not have starts in the `WINDOW` seconds after the push: a re-sync starts at its drift's onset, so a
body that leaves the mocap's path in the window and falls just after it has not survived. For the
planner on and off, impulses from 10 to 150 N s in steps of 10 are tried; the tables give the
largest impulse below which every one was survived, and whether 40 N s (the issue's test, for
70 kg) is. The "to the clip's end" column counts the re-syncs up to the clip's end instead (a fall
that starts after the window, or a drift still going when the clip ends, is a push not recovered
from), trying impulses upwards until the first one that fails. The unpushed clean's own re-syncs
from the push frame on are listed too: a push is judged against them, so a clean that re-syncs
without a push says little.

Where 40 N s is not survived to the clip's end, the same push is simulated again with the fall
limits off, and the table says how the body falls: the first frame after the push at which it is past
the simulation's fall limits (its root further from the mocap's than `distance`, or its centre of
mass lower than the mocap's by `height`, presets/simulation [fall]), and where its root is then
against the mocap's, along and across the walk (a body can fall behind its mocap as well as over).
"""

from __future__ import annotations

import argparse
import os
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pinocchio as pin
from machine import machine_line

from foot_contact_physics.core.motion import Motion
from foot_contact_physics.core.pipeline import Cleaner, CleanSettings
from foot_contact_physics.core.procedural_walk import procedural_walk
from foot_contact_physics.core.simulate import load_simulation_settings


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


def walk_axes(q: np.ndarray, frame: int) -> tuple[np.ndarray, np.ndarray]:
    """(forward, left) (2,) [world, horizontal unit vectors]: the walk's direction at `frame`, from
    the reference's root positions `q` (F, nq) 5 frames either side, and its left."""
    forward = q[min(frame + 5, len(q) - 1), :2] - q[max(frame - 5, 0), :2]
    forward /= np.linalg.norm(forward)
    return forward, np.array([-forward[1], forward[0]])


def direction(motion: Motion, frame: int, sideways: bool) -> np.ndarray:
    """The unit push (3,) [world] along the walk at `frame`, or (`sideways`) to its left."""
    forward, left = walk_axes(Cleaner(motion, CleanSettings(planner=False)).reference.q, frame)
    d = left if sideways else forward
    return np.array([d[0], d[1], 0.0])


DIRECTIONS = ("forward", "backward", "sideways")


def push_direction(motion: Motion, frame: int, name: str) -> np.ndarray:
    """The unit push (3,) [world] of DIRECTIONS' `name` at `frame`: along the walk, against it, or to
    its left."""
    if name == "backward":
        return -direction(motion, frame, sideways=False)
    return direction(motion, frame, sideways=name == "sideways")


IMPULSES = np.arange(10.0, 151.0, 10.0)  # [N s]
ISSUE_IMPULSE = 40.0  # [N s] the issue's test, for 70 kg


def how_it_falls(
    motion: Motion, planner: bool, frame: int, impulse: np.ndarray, simulation: str = "default"
) -> tuple[int, float, float, float] | None:
    """The push of `impulse` [N s, world] at `frame` simulated with the fall limits off: (frames after
    the push at which the body is first past the preset's fall limits, its root's offset from the
    mocap's along and across the walk [m] then (across: to the walk's left), its centre of mass's sink
    below the mocap's [m]), or None when it never is."""
    limits = load_simulation_settings(simulation)["fall"]
    base = str(Path(simulation).resolve()) if simulation.endswith(".toml") else simulation
    with tempfile.TemporaryDirectory() as folder:
        preset = Path(folder) / "no_fall_limits.toml"
        keys = ("height", "distance", "onset_height", "onset_distance")
        limits_off = "".join(f"{key} = 1e3\n" for key in keys)
        preset.write_text(f'based_on = "{base}"\n[fall]\n{limits_off}')
        cleaner = pushed(motion, planner, frame, impulse, str(preset))
        while not cleaner.done:
            cleaner.advance(50)
    q, reference = cleaner.simulation.result.q, cleaner.reference.q
    model = cleaner.character.model
    data = model.createData()
    forward, left = walk_axes(reference, frame)
    for f in range(frame, len(q)):
        sink = pin.centerOfMass(model, data, reference[f])[2] - pin.centerOfMass(model, data, q[f])[2]
        offset = q[f, :3] - reference[f, :3]
        if sink > limits["height"] or np.linalg.norm(offset) > limits["distance"]:
            return f - frame, float(offset[:2] @ forward), float(offset[:2] @ left), float(sink)
    return None


def largest(args: tuple) -> tuple:
    """(direction, planner on, largest impulse below which all were survived in the window, whether
    ISSUE_IMPULSE was, the same largest impulse counting re-syncs up to the clip's end, the unpushed
    clean's re-syncs from the push frame on, and `how_it_falls` at ISSUE_IMPULSE when it was not
    survived to the end)."""
    clip, planner, frame, name, simulation = args
    motion = walk(clip)
    unit = push_direction(motion, frame, name)
    baseline, whole = _resynced_in_window_and_to_end(motion, planner, frame, 0 * unit, True, simulation)
    survived, to_end, counting = [], 0.0, True
    for j in IMPULSES:  # in increasing order: to the end only up to the first that is not survived
        window, rest = _resynced_in_window_and_to_end(motion, planner, frame, j * unit, counting, simulation)
        survived.append(window <= baseline)
        counting = counting and rest <= whole
        to_end = float(j) if counting else to_end
    at_issue = bool(survived[int(np.flatnonzero(IMPULSES == ISSUE_IMPULSE)[0])])
    fall = None
    if to_end < ISSUE_IMPULSE:
        fall = how_it_falls(motion, planner, frame, ISSUE_IMPULSE * unit, simulation)
    return name, planner, _below(survived), at_issue, to_end, sorted(whole), fall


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


SPREAD = 2  # [frames] by default the push also comes this much earlier and later: the limits hang on it


def _fall_text(fall: tuple | None, to_end: float, fps: float) -> str:
    """The table's last cell: how a failed ISSUE_IMPULSE falls (`how_it_falls`)."""
    if fall is None:
        return "stands" if to_end < ISSUE_IMPULSE else ""
    after, along, across, sink = fall
    height = f"{100 * abs(sink):.0f} cm {'below' if sink > 0 else 'above'}"
    return (
        f"past a fall limit {after / fps:.2f} s after the push: root {100 * along:+.0f} cm along "
        f"and {100 * across:+.0f} cm across the walk from the mocap's, centre of mass {height} it"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clip")
    parser.add_argument(
        "--frame", type=int, nargs="+", help=f"push frames (default: push_frame and {SPREAD} either side)"
    )
    parser.add_argument("--jobs", type=int, default=os.cpu_count())
    parser.add_argument("--simulation", default="default", help="simulation preset (e.g. paper)")
    a = parser.parse_args()
    motion = walk(a.clip)
    if a.frame:
        frames = a.frame
    else:
        middle = push_frame(motion)
        frames = [middle - SPREAD, middle, middle + SPREAD]
    keys = [(p, name) for p in (True, False) for name in DIRECTIONS]
    cases = [(frame, p, name) for frame in frames for p, name in keys]
    with ProcessPoolExecutor(a.jobs) as pool:
        results = pool.map(largest, [(a.clip, p, frame, name, a.simulation) for frame, p, name in cases])
        rows = dict(zip(cases, results, strict=True))
    fps = motion.fps
    print(machine_line())
    listed = ", ".join(str(f) for f in frames)
    print(f"Pushes at frames {listed} of {a.clip or 'the procedural walk'}, simulation {a.simulation}")
    print()
    print("Every push frame (the smallest limit over them):")
    print()
    print(
        "| direction | planner | every impulse up to [N s] survived (1 s) | survives 40 N s (1 s) "
        "| ... survived to the clip's end [N s] | unpushed re-syncs |"
    )
    print("|---|---|---:|---|---:|---|")
    for p, name in keys:
        cells = [rows[(frame, p, name)] for frame in frames]
        value = min(c[2] for c in cells)
        survives = "yes" if all(c[3] for c in cells) else "no"
        to_end = min(c[4] for c in cells)
        unpushed = "; ".join(
            f"{frame}: {', '.join(str(f) for f in c[5]) or 'none'}"
            for frame, c in zip(frames, cells, strict=True)
        )
        print(f"| {name} | {'on' if p else 'off'} | {value:.0f} | {survives} | {to_end:.0f} | {unpushed} |")
    print()
    print("Per push frame (the limits, and how a 40 N s not survived to the end falls without fall limits):")
    print()
    print(
        "| frame | direction | planner | survived (1 s) [N s] | to the end [N s] | 40 N s, fall limits off |"
    )
    print("|---|---|---|---:|---:|---|")
    for frame in frames:
        for p, name in keys:
            _, _, value, _, to_end, _, fall = rows[(frame, p, name)]
            print(
                f"| {frame} | {name} | {'on' if p else 'off'} | {value:.0f} | {to_end:.0f} "
                f"| {_fall_text(fall, to_end, fps)} |"
            )


if __name__ == "__main__":
    main()
