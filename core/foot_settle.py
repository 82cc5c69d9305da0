"""Standing feet settled onto the floor: the simulated motion's contacts shown where they act.

The QP lets a foot point push from up to the force band's height above the floor (the band that
lets a landing foot take load before it is down), and no velocity cone holds a point above the
touch tolerance, so a simulated stance foot can carry the body from 5-30 mm up and creep while it
does (docs/findings.md, "What is wrong"). This pass moves the feet of the simulated configurations
by translations (each foot's simulated orientation kept), made by the leg's IK (`core.leg_ik`, hip
to ankle: the pelvis and the upper body keep their simulated configuration). A foot is standing on
the frames the contact schedule has it down and its force points push more than `min_load` body
weights; a point pushes above `point_load` body weights. Through each stance:
- horizontally, the foot's slide is undone: the slide of its stillest pushing point (the one that
  moved least since the last frame, so a foot pivoting about a point is not turned back) adds up,
  to at most `max_hold` (further than that, the simulated foot's place is where its forces act);
- vertically, its lowest force point goes down to the reference's lowest point of that foot (the
  mocap's own floor contact; never below the floor, never up), by the share 1 - v / `still_speed`
  of the way (v that stillest point's speed [m/s]): a foot that is still moving is not pressed onto
  the floor, where it would read as sliding on it (0: all the way, always).
A leg near straight cannot lower its foot (its IK swings the foot along the arc about the hip
instead): a foot that misses its move by more than `max_miss` is moved less (`_reach`). A stance
is cut where the state was re-synced to the reference (its jump is no slide: the hold starts
again from nothing). Outside the stances the translations fade by smoothsteps (slow while the foot
is low): the horizontal one over the whole gap to the next stance's, the vertical one within
`ramp` seconds of each stance (across a gap of at most twice that, from one stance's to the
next's). The body's centre of mass moves by the legs' share of the translations only. Frames
world, lengths metres.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .contact_schedule import spans
from .ipc import GRAVITY
from .leg_ik import LegIK
from .presets import Field

SETTLE_SCHEMA = {
    "enabled": Field(bool),
    "min_load": Field(float, low=0.0),
    "point_load": Field(float, low=0.0),
    "max_hold": Field(float, low=0.0),
    "still_speed": Field(float, low=0.0),
    "ramp": Field(float, low=0.0),
    "max_miss": Field(float, low=0.0),
}


@dataclass
class SettleRecord:
    """How far the pass moved the feet, per frame and side (`sides` order) [m, world]: `shift`
    (F, S, 3) the translation asked for, `reached` (F, S, 3) the foot frame's actual move."""

    shift: np.ndarray
    reached: np.ndarray

    def summary(self) -> dict[str, float]:
        """The % of frames with a foot moved (over 0.1 mm), and over those feet the mean and
        largest vertical and horizontal move and the largest shortfall of the IK [mm]."""
        moved = np.linalg.norm(self.reached, axis=2) > 1e-4
        vertical = np.abs(self.reached[..., 2])[moved]
        horizontal = np.linalg.norm(self.reached[..., :2], axis=2)[moved]
        shortfall = np.linalg.norm(self.shift - self.reached, axis=2)
        return {
            "frames_pct": 100.0 * float(moved.any(axis=1).mean()),
            "vertical_mean_mm": 1000.0 * float(vertical.mean()) if moved.any() else 0.0,
            "vertical_max_mm": 1000.0 * float(vertical.max(initial=0.0)),
            "horizontal_mean_mm": 1000.0 * float(horizontal.mean()) if moved.any() else 0.0,
            "horizontal_max_mm": 1000.0 * float(horizontal.max(initial=0.0)),
            "shortfall_max_mm": 1000.0 * float(shortfall.max(initial=0.0)),
        }


def settled_line(summary: Mapping[str, float]) -> str:
    """One line for a user from `SettleRecord.summary()` (or the same keys read back): the mean
    move of the feet that moved, and the largest."""
    return (
        f"Feet settled {summary['horizontal_mean_mm']:.1f} mm back, {summary['vertical_mean_mm']:.1f} mm "
        f"down (max {summary['horizontal_max_mm']:.0f} / {summary['vertical_max_mm']:.0f} mm)"
    )


def settle_feet(
    q: np.ndarray,
    forces: np.ndarray,
    positions: np.ndarray,
    force_foot: np.ndarray,
    down: np.ndarray,
    reference_lowest: np.ndarray,
    restarts: list[int],
    ik: LegIK,
    sides: tuple[str, ...],
    body_mass: float,
    fps: float,
    settings: dict,
) -> tuple[np.ndarray, SettleRecord]:
    """q (F, nq) with its standing feet settled (module doc). `forces` (F, Pf, 3) [N, world] act at
    `positions` (F, Pf, 3) [m, world, the floor at z = 0] of the force points at q; `force_foot`
    (Pf,) indexes `sides` (S), whose feet `ik` moves; `down` (F, S) is the contact schedule and
    `reference_lowest` (F, S) [m above the floor] the reference's lowest force point, per side;
    a stance is cut at each of the `restarts` (frames where the state was reset to the reference,
    so that no slide is read across the jump); `body_mass` [kg], `fps` [1/s]."""
    load = forces[..., 2] / (body_mass * GRAVITY)  # [body weights]
    ramp = max(1, round(settings["ramp"] * fps))
    shift = np.zeros((len(q), len(sides), 3))
    for k in range(len(sides)):
        mine = force_foot == k
        standing = down[:, k] & (np.maximum(load[:, mine], 0.0).sum(axis=1) > settings["min_load"])
        stances = [
            piece
            for first, end in spans(standing)
            for piece in _cut(first, end - 1, [r for r in restarts if first < r <= end - 1])
        ]
        shift[:, k] = _stance_shift(
            load[:, mine], positions[:, mine], stances, reference_lowest[:, k], ramp, fps, settings
        )
        _fill_gaps(shift[:, k], stances, ramp)
        shift[:, k, 2] = np.maximum(shift[:, k, 2], -positions[:, mine, 2].min(axis=1))  # not below the floor
    out, reached = q.copy(), np.zeros_like(shift)
    for f in np.flatnonzero(np.abs(shift).max(axis=(1, 2)) > 1e-5):
        out[f], reached[f] = _reach(ik, q[f], shift[f], sides, settings["max_miss"])
    return out, SettleRecord(shift, reached)


def _reach(
    ik: LegIK, q: np.ndarray, shift: np.ndarray, sides: tuple[str, ...], max_miss: float
) -> tuple[np.ndarray, np.ndarray]:
    """q (nq,) with each side's foot moved by `shift` (S, 3) [m, world] as far as its leg reaches
    it, and the moves made (S, 3). A leg near straight cannot lower its foot, and its IK then
    swings it sideways instead: a side that misses its move by more than `max_miss` [m] is asked
    for less, in turn: the part of the move that its leg made, the horizontal move alone, nothing."""
    now = ik.placements(q)
    asked = shift.copy()
    stage = np.zeros(len(sides), dtype=int)  # 0 as asked, 1 the part made, 2 horizontal only, 3 none
    while True:
        targets = {
            side: pin.SE3(now[side].rotation, now[side].translation + asked[k])
            for k, side in enumerate(sides)
            if np.abs(asked[k]).max() > 1e-5
        }
        moved_q = ik.solve(q, targets) if targets else q.copy()
        after = ik.placements(moved_q)
        moved = np.array([after[side].translation - now[side].translation for side in sides])
        missed = np.linalg.norm(asked - moved, axis=1) > max_miss
        if not missed.any():
            return moved_q, moved
        for k in np.flatnonzero(missed):  # stage 3 moves nothing, so it never misses
            stage[k] += 1
            if stage[k] == 1:
                length = np.linalg.norm(asked[k])
                asked[k] *= np.clip(moved[k] @ asked[k] / length, 0.0, length) / length
            elif stage[k] == 2:
                asked[k] = np.append(shift[k, :2], 0.0)
            else:
                asked[k] = 0.0


def _stance_shift(
    load: np.ndarray,
    points: np.ndarray,
    stances: list[tuple[int, int]],
    target: np.ndarray,
    ramp: int,
    fps: float,
    settings: dict,
) -> np.ndarray:
    """(F, 3) translation of one foot through its `stances` (inclusive frame runs), 0 elsewhere:
    `load` (F, n) [body weights] of its points at `points` (F, n, 3) [m, the floor at 0], `target`
    (F,) the height [m] its lowest point goes down to. Across a gap of 1 to 2 `ramp` frames the
    horizontal hold carries on from the last stance (not from a stance cut at a restart)."""
    shift = np.zeros((len(load), 3))
    pushing = load > settings["point_load"]
    lowest = points[..., 2].min(axis=1)
    down_to = np.minimum(np.maximum(target, 0.0), np.maximum(lowest, 0.0))
    for i, (first, last) in enumerate(stances):
        if i > 0 and 1 <= first - stances[i - 1][1] - 1 <= 2 * ramp:  # a short gap: the hold carries on
            shift[first, :2] = shift[stances[i - 1][1], :2]
        for f in range(first, last + 1):
            still = 1.0
            if f > first:
                both = pushing[f] & pushing[f - 1]
                moved = points[f, :, :2] - points[f - 1, :, :2]
                slides = moved[both] if both.any() else moved
                slide = slides[np.argmin(np.linalg.norm(slides, axis=1))]
                shift[f, :2] = shift[f - 1, :2] - (slide if both.any() else 0.0)
                held = np.linalg.norm(shift[f, :2])
                if held > settings["max_hold"]:
                    shift[f, :2] *= settings["max_hold"] / held
                if settings["still_speed"] > 0.0:
                    still = max(0.0, 1.0 - np.linalg.norm(slide) * fps / settings["still_speed"])
            shift[f, 2] = (down_to[f] - lowest[f]) * still
    return shift


def _cut(first: int, last: int, at: list[int]) -> list[tuple[int, int]]:
    """The inclusive run first..last cut before each frame of `at` (sorted, within it): the pieces
    are adjacent, so the gap filling leaves them as they are."""
    starts = [first, *at]
    return [(a, b - 1) for a, b in zip(starts, [*at, last + 1], strict=True)]


def _fill_gaps(shift: np.ndarray, stances: list[tuple[int, int]], ramp: int) -> None:
    """Fill the frames of `shift` (F, 3) outside `stances` (inclusive runs) by smoothsteps: across a
    gap the horizontal translation goes from one stance's last to the next's first; the vertical one
    fades out within `ramp` frames after a stance and in within `ramp` before one, or across a gap of
    at most 2 `ramp` frames goes from one to the other. Before the first stance and after the last,
    both fade within `ramp` frames."""
    n = len(shift)
    for i, (first, last) in enumerate(stances):
        if i == 0:
            for f in range(max(0, first - ramp), first):
                shift[f] = shift[first] * _smooth(1 - (first - f) / (ramp + 1))
        if i + 1 == len(stances):
            for f in range(last + 1, min(n, last + 1 + ramp)):
                shift[f] = shift[last] * _smooth(1 - (f - last) / (ramp + 1))
            continue
        nxt = stances[i + 1][0]
        gap = nxt - last
        for f in range(last + 1, nxt):
            s = _smooth((f - last) / gap)
            shift[f, :2] = (1 - s) * shift[last, :2] + s * shift[nxt, :2]
            if gap - 1 <= 2 * ramp:
                shift[f, 2] = (1 - s) * shift[last, 2] + s * shift[nxt, 2]
            else:
                out = _smooth(1 - (f - last) / (ramp + 1)) if f - last <= ramp else 0.0
                into = _smooth(1 - (nxt - f) / (ramp + 1)) if nxt - f <= ramp else 0.0
                shift[f, 2] = out * shift[last, 2] + into * shift[nxt, 2]


def _smooth(t: float) -> float:
    """Smoothstep of t in [0, 1]: 0 -> 0, 1 -> 1, with zero slope at both ends."""
    return t * t * (3.0 - 2.0 * t)
