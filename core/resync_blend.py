"""The result run into each re-sync: the simulated motion, not the mocap's, up to the state's jump.

A re-sync (core/simulate.py) starts the state again from the reference, so the simulated motion
jumps there. Over the `frames` frames before a re-synced frame r (never back past the previous
re-sync) the result takes that jump up by a weight w rising to 1 at r - 1, on the configuration
manifold, while each frame keeps its own simulated motion:
- the root and every joint outside the legs move by w times their error at r - 1 (from the result
  there to the state the re-sync starts from);
- a swinging leg's joints by w^2 of theirs (late: a foot the simulation kept off the floor stays up
  until the re-sync is near);
- a planted foot (the schedule has it down) is held by the legs' IK (`core.leg_ik`) where the
  result has it, moved horizontally and turned by w of its own error at r - 1: it slides once,
  evenly, onto the re-sync's foot, and keeps its height until r.
A cross-fade towards the reference's own frames (the version before) put the mocap's motion into
those frames, with its friction and ZMP (docs/findings.md, "What the re-syncs are").
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .leg_ik import LegIK

_HORIZONTAL = np.array([1.0, 1.0, 0.0])


def blended_into_resyncs(
    model: pin.Model,
    q: np.ndarray,
    target: np.ndarray,
    resynced: list[int],
    frames: int,
    ik: LegIK,
    down: np.ndarray,
    sides: tuple[str, ...],
) -> tuple[np.ndarray, list[int]]:
    """q (F, nq) run into each re-synced frame of `resynced` over the `frames` frames before it, as
    the module says; `target` (F, nq) the states the re-syncs start from, `down` (F, len(sides))
    the feet the schedule has down. Returns the blended copy and the frames it changed."""
    out, changed, previous = q.copy(), [], 0
    data = ik.data
    legs = np.zeros(model.nv, bool)
    for side in sides:
        legs[ik.columns[side]] = True
    for r in sorted(set(resynced)):
        first = max(previous, r - frames)
        previous = r
        if r - 1 < first:
            continue
        error = pin.difference(model, q[r - 1], target[r - 1])
        ends = {side: [] for side in sides}  # each foot at r - 1: in the result, in the re-sync's state
        for placements in (q[r - 1], target[r - 1]):
            pin.framesForwardKinematics(model, data, placements)
            for side in sides:
                ends[side].append(data.oMf[ik.feet[side]].copy())
        for f in range(first, r):
            w = (f - first + 1) / (r - first)
            step = w * error
            step[legs] *= w
            moved = pin.integrate(model, q[f], step)
            pin.framesForwardKinematics(model, data, q[f])
            held = {}
            for k, side in enumerate(sides):
                if down[f, k]:
                    now, (was, goes) = data.oMf[ik.feet[side]], ends[side]
                    turn = pin.exp3(w * pin.log3(was.rotation.T @ goes.rotation))
                    shift = w * _HORIZONTAL * (goes.translation - was.translation)
                    held[side] = pin.SE3(now.rotation @ turn, now.translation + shift)
            out[f] = ik.solve(moved, held) if held else moved
            changed.append(f)
    return out, changed
