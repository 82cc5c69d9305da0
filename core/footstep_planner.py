"""Balance and footstep planning (paper 4.2 and 6; Kwon & Hodgins 2010): the reference, re-planned online.

Preprocessing: the reference centre of mass (Pinocchio) and the IPC that follows it
(`core.ipc.desired_velocities`), with the pendulum length from the COM height and the facing
direction from the hips.

Online, at each mocap frame f, from the simulated state: the IPC's deviation from its track (its
cart running on from the last frame's prediction, its pendulum leaning as the simulated COM
deviates; world horizontal [m, m/s]) is rolled out over a short horizon under the LQR controllers
(ballistic where the schedule has no foot down). What the IPC does is what the character should do:
- a swinging foot lands where the cart is predicted to be at its touchdown, shifted from the mocap's
  footprint by the cart's predicted deviation (small ones left to the tracking, large ones clamped
  to `max_step_shift`; across the facing direction moved by `capture_lateral` of the way towards the
  predicted capture point's: all of it by default, none in presets/planner/paper.toml); the shift
  blends in over the swing, and the foot is kept off the floor;
- a planted foot stays where it touched down: the slower of its toe and heel points in the mocap
  (the pivot) is held in place while the mocap's foot turns about it, so skating is removed from
  the reference; under a contact case whose cones let no loaded foot turn (`hold_heading`, Case 2)
  the foot also keeps the heading it landed with (the mocap's turn is left to the hips), and turns
  back to the mocap's over its next swing;
- a stride much longer (shorter) along the facing direction than the mocap's lands later (earlier),
  at the mocap foot's mean swing speed: the planner moves that foot's touchdown in its own schedule
  and in the simulation's (`share_schedule`), and time-warps the foot's swing onto the new duration;
- the pelvis follows its stance foot's shift by the share `root_follow` (0: the mocap's pelvis);
- the legs reach these foot targets by damped least-squares IK (`core.leg_ik`).
The result is the configuration (and velocity) that the QP tracks at frame f + 1.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from .character import Character
from .ipc import GRAVITY, IPC, LQRWeights, com_of, com_velocity_of, desired_velocities, state_from_com
from .leg_ik import LegIK
from .point_kinematics import point_tracks
from .presets import Field, load_named
from .reference import Reference
from .stable_math import arctan2

SIDES = ("left", "right")
_WEIGHTS = {k: Field(float, low=0.0) for k in ("theta", "velocity", "theta_rate")} | {
    "control": Field(float, low=1e-9)
}
PLANNER_SCHEMA = {
    "facing": _WEIGHTS,
    "lateral": _WEIGHTS,
    "smoothness": Field(float, low=0.0),
    "position_gain": Field(float, low=0.0),
    "horizon": Field(float, low=0.0),
    "root_follow": Field(float, low=0.0, high=1.0),
    "max_step_shift": Field(float, low=0.0),
    "step_deadband": Field(float, low=0.0),
    "capture_lateral": Field(float, low=0.0, high=1.0),
    "max_slide_speed": Field(float, low=0.0),
    "pivot_switch": Field(float, low=0.0),
    "min_length": Field(float, low=0.05),
    "swing_clearance": Field(float, low=0.0),
    "clearance_ramp": Field(float, low=0.0),
    "clearance_lead": Field(float, low=0.0),
    "timing": {
        "enabled": Field(bool),
        "trigger": Field(float, low=0.0),
        "min_change": Field(float, low=0.0),
        "decide_at": Field(float, low=0.0, high=1.0),
        "max_shift": Field(float, low=0.0),
        "min_double_support": Field(float, low=0.0),
    },
    "ik": {
        "orientation_weight": Field(float, low=0.0),
        "height_weight": Field(float, low=0.0),
        "damping": Field(float, low=0.0),
        "singular_value": Field(float, low=0.0),
        "singular_damping": Field(float, low=0.0),
        "iterations": Field(int, low=1, high=50),
    },
}


def load_planner_settings(name_or_path: str | Path = "default") -> dict:
    """presets/planner/<name>.toml (or a TOML path), checked."""
    return load_named("planner", name_or_path, PLANNER_SCHEMA)


@dataclass
class PlanRecord:
    """What the planner changed, per mocap frame (F frames), world horizontal [m]."""

    root_shift: np.ndarray  # (F, 2) pelvis moved from the mocap's
    foot_shift: np.ndarray  # (F, 2, 2) per side (left, right): foot target moved from the mocap's
    pivot: np.ndarray  # (F, 2) per side: the point held still, 0 toe, 1 heel, -1 none (swinging)
    foot_turn: np.ndarray  # (F, 2) per side: foot target turned from the mocap's about the vertical [rad]
    landings: list[dict] = field(default_factory=list)  # per touchdown: frame, side, shift [m]
    retimed: list[Retiming] = field(default_factory=list)  # touchdowns moved (step timing)


@dataclass
class Retiming:
    """A touchdown moved: decided at `frame`, the `side` foot lifted at `lift` lands `frames` later
    (earlier when negative) than the mocap's `touchdown` [frames]."""

    frame: int
    side: str
    lift: int
    touchdown: int
    frames: int


class BalancePlanner:
    """The IPC planner over `reference`; `foot_down[side]` (F,) bool is the contact schedule per foot.
    `hold_heading`: a planted foot keeps its touchdown heading (the contact case lets no foot pivot)."""

    def __init__(
        self,
        character: Character,
        reference: Reference,
        foot_down: dict[str, np.ndarray],
        settings: dict | None = None,
        hold_heading: bool = False,
    ) -> None:
        self.settings = s = settings or load_planner_settings()
        self.hold_heading = hold_heading
        self.character, self.reference = character, reference
        model = character.model
        self.model, self.data = model, model.createData()
        n = reference.n_frames
        self.foot_down = {side: np.array(foot_down[side], dtype=bool) for side in SIDES}  # edited by retiming
        self._index_schedule()
        self._clock = {side: np.arange(n, dtype=float) for side in SIDES}  # the mocap frame each foot is at
        self._schedule: tuple[np.ndarray, dict[str, np.ndarray]] | None = None  # see share_schedule
        self._decided: dict[tuple[str, int], int] = {}  # (side, lift) of steps timed -> their last frame
        self._saved: dict[tuple[str, int], tuple] = {}  # per retimed step: what it overwrote
        self.flight = ~(self.foot_down["left"] | self.foot_down["right"])
        self.ik = LegIK.of(character, SIDES, s["ik"])
        self._pivots = {side: (character.feet[side].toe, character.feet[side].heel) for side in SIDES}
        self._reference_kinematics()
        ground = character.ground_height
        self.lengths = np.maximum(self.com[:, 2] - ground, s["min_length"])
        self.ipc = IPC(1.0 / reference.fps, LQRWeights(**s["facing"]), LQRWeights(**s["lateral"]))
        self.track = desired_velocities(
            self.ipc,
            self.com[:, :2],
            self.com_velocity[:, :2],
            self.lengths,
            self.headings,
            self.flight,
            s["smoothness"],
        )
        self._steps = self.ipc.transitions(self.lengths, self.headings, self.flight)
        self.horizon = max(1, round(s["horizon"] * reference.fps))
        self.record = PlanRecord(np.zeros((n, 2)), np.zeros((n, 2, 2)), np.full((n, 2), -1), np.zeros((n, 2)))
        self.reset(0)

    # --- preprocessing ----------------------------------------------------------------------

    def _reference_kinematics(self) -> None:
        """COM (F, 3), its velocity, facing (F, 2), foot placements and pivot points of the reference."""
        m, d, ref = self.model, self.data, self.reference
        n = ref.n_frames
        self.com, self.com_velocity = np.empty((n, 3)), np.empty((n, 3))
        self.headings = np.empty((n, 2))
        self.feet_ref = {side: [] for side in SIDES}
        self.pivots_ref = np.empty((n, 2, 2, 3))  # frame, side, (toe, heel), xyz
        hips = [m.getJointId(f"{side}_hip") for side in SIDES]
        for f in range(n):
            self.com[f] = pin.centerOfMass(m, d, ref.q[f], ref.v[f])
            self.com_velocity[f] = d.vcom[0]
            pin.updateFramePlacements(m, d)
            lateral = d.oMi[hips[0]].translation - d.oMi[hips[1]].translation
            self.headings[f] = (lateral[1], -lateral[0])
            for i, side in enumerate(SIDES):
                self.feet_ref[side].append(d.oMf[self.ik.feet[side]].copy())
                for k, point in enumerate(self._pivots[side]):
                    self.pivots_ref[f, i, k] = d.oMi[point.joint].act(point.local)
        plates = [self.character.feet[side] for side in SIDES]
        heights = point_tracks(
            m, ref.q, np.concatenate([p.joints for p in plates]), np.concatenate([p.local for p in plates])
        )[..., 2]
        first = len(plates[0].joints)
        self.sole_height = np.column_stack([heights[:, :first].min(axis=1), heights[:, first:].min(axis=1)])
        self.sole_height -= self.character.ground_height  # lowest plate point above the ground [m]
        self.pivot_speed = np.linalg.norm(np.gradient(self.pivots_ref[..., :2], axis=0), axis=-1) * ref.fps
        self.foot_heading = foot_heading(self.pivots_ref[:, :, 0], self.pivots_ref[:, :, 1])  # (F, 2)
        # a body lying on the floor has its hips one above the other: no heading there, so such a
        # frame keeps the last one before it (or the first one after it)
        norm = np.linalg.norm(self.headings, axis=1)
        level = norm > 1e-6 * max(float(norm.max()), 1e-12)
        if not level.all():
            if not level.any():
                raise ValueError("no frame of the clip has its hips side by side: cannot tell the facing")
            last, first = _last_true(level), _next_true(level)
            nearest = np.where(last >= 0, last, first)
            self.headings, norm = self.headings[nearest], norm[nearest]
        self.headings /= norm[:, None]

    def _index_schedule(self) -> None:
        """Per frame the last and next frames each foot is down, and the carrying weights."""
        self._last_down = {side: _last_true(self.foot_down[side]) for side in SIDES}
        self._next_down = {side: _next_true(self.foot_down[side]) for side in SIDES}
        self.carry = carrying_weights(self.foot_down["left"], self.foot_down["right"])

    def share_schedule(self, active: np.ndarray, point_feet: list[str]) -> None:
        """The simulation's schedule `active` (F, P) bool, whose columns belong to the feet
        `point_feet`: a retimed step edits its rows in place."""
        feet = np.asarray(point_feet)
        self._schedule = (active, {side: np.flatnonzero(feet == side) for side in SIDES})

    # --- online -----------------------------------------------------------------------------

    def reset(self, f: int) -> None:
        """Start again at frame f (after a re-sync): the plan equals the reference there, and steps
        not finished before f get their timing back from the mocap (and are timed again)."""
        for key in [key for key, end in self._decided.items() if end >= f]:
            self._undo_retiming(key)
        self._started = f  # steps lifted before it keep the mocap's timing
        self._q_plan, self._v_plan = self.reference.q[f].copy(), self.reference.v[f].copy()
        self._shift = {side: np.zeros(2) for side in SIDES}  # current foot target shift
        self._lift = {side: np.zeros(2) for side in SIDES}  # shift when the foot left the ground
        self._anchor = {side: None for side in SIDES}  # (pivot index, world xy) of a planted foot
        self._landed = {side: 0.0 for side in SIDES}  # the mocap foot's heading at touchdown [rad]
        self._turn = {side: 0.0 for side in SIDES}  # foot target turned from the mocap's [rad]
        self._lift_turn = {side: 0.0 for side in SIDES}  # ... when the foot left the ground
        self._lift_pivot = {side: 0 for side in SIDES}  # the pivot it left the ground from
        self._centre = {side: np.zeros(2) for side in SIDES}  # world xy the turn is about [m]
        self._ik_delta = np.zeros(self.model.nv)
        self._cart = (np.zeros(2), np.zeros(2))  # the IPC cart's deviation: position [m], velocity [m/s]

    def current(self) -> tuple[np.ndarray, np.ndarray]:
        """The planned configuration and velocity of the frame the simulation is at."""
        return self._q_plan, self._v_plan

    def plan(self, f: int, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The configuration (nq,) and velocity (nv,) to track at frame f + 1, from the simulated
        state (q, v) at frame f."""
        ref, m, d = self.reference, self.model, self.data
        nxt = min(f + 1, ref.n_frames - 1)
        com = pin.centerOfMass(m, d, q, v)
        com_v = d.vcom[0]
        track, length = self.track.states, self.lengths[f]
        # the IPC's deviation from its track: its cart (where the feet go) runs on from the last
        # frame's prediction; its pendulum leans and turns as the simulated COM deviates
        offset = com[:2] - com_of(track[f], length)
        delta = state_from_com(offset, com_v[:2] - com_velocity_of(track[f], length), *self._cart, length)
        stop = min(ref.n_frames, f + 1 + self.horizon)
        span = slice(f, stop - 1)
        desired = self.track.desired[span] - self.settings["position_gain"] * offset
        rolled = self.ipc.rollout(track[f] + delta, desired, self._steps[0][span], self._steps[1][span])
        deviation = rolled[: stop - f] - track[f:stop]  # (H + 1, 8): deviation of the IPC from its track
        step = deviation[min(1, len(deviation) - 1)]
        self._cart = (step[0:2].copy(), step[4:6].copy())

        targets = {}
        for i, side in enumerate(SIDES):
            shift = self._foot_shift(side, i, f, nxt, deviation)
            self._shift[side] = shift
            self.record.foot_shift[nxt, i] = shift
            target = self._foot_ref(side, nxt)
            target.translation = target.translation + np.array(
                [shift[0], shift[1], self._lift_height(side, i, nxt)]
            )
            self.record.foot_turn[nxt, i] = self._turn[side]
            targets[side] = _turned(target, self._turn[side], self._centre[side])
        # the body is carried by its stance foot: the pelvis moves as that foot's target does
        w = self.carry[nxt]
        carried = w * self._shift["left"] + (1.0 - w) * self._shift["right"]
        root_shift = self.settings["root_follow"] * carried
        root_rate = (root_shift - self.record.root_shift[f]) * ref.fps if nxt > f else np.zeros(2)
        q_plan = ref.q[nxt].copy()
        q_plan[:2] += root_shift
        self.record.root_shift[nxt] = root_shift
        q_ik = self.ik.solve(q_plan, targets)
        ik_delta = pin.difference(m, q_plan, q_ik)
        v_plan = ref.v[nxt].copy()
        rotation = pin.Quaternion(q_plan[3:7]).toRotationMatrix()  # free-flyer v is in the root frame
        v_plan[:3] += rotation.T @ np.array([root_rate[0], root_rate[1], 0.0])
        if nxt > f:
            v_plan[6:] += (ik_delta[6:] - self._ik_delta[6:]) * ref.fps
        self._ik_delta = ik_delta
        self._q_plan, self._v_plan = q_ik, v_plan
        return q_ik, v_plan

    def _lift_height(self, side: str, i: int, f: int) -> float:
        """Upward shift [m] of a swinging foot whose mocap sole comes within `swing_clearance` of the
        ground before its scheduled touchdown (it would hit the floor and drag), ramped in after
        lift-off and out before touchdown, gone `clearance_lead` before it."""
        if self.foot_down[side][f]:
            return 0.0
        lifted, landing = self._last_down[side][f], self._next_down[side][f]
        fps = self.reference.fps
        ramp = max(1.0, self.settings["clearance_ramp"] * fps)
        since = np.inf if lifted < 0 else f - lifted
        until = np.inf if landing < 0 else max(0.0, landing - f - self.settings["clearance_lead"] * fps)
        envelope = min(1.0, since / ramp, until / ramp)
        g = round(self._clock[side][f])
        return envelope * max(0.0, self.settings["swing_clearance"] - self.sole_height[g, i])

    def _foot_ref(self, side: str, f: int) -> pin.SE3:
        """The mocap's foot placement (world) at frame f on the foot's clock (interpolated)."""
        t = self._clock[side][f]
        a = int(t)
        if a == t:
            return self.feet_ref[side][a].copy()
        return pin.SE3.Interpolate(self.feet_ref[side][a], self.feet_ref[side][a + 1], t - a)

    def _foot_shift(self, side: str, i: int, f: int, nxt: int, deviation: np.ndarray) -> np.ndarray:
        """Horizontal shift (2,) [m] of the foot target at frame `nxt` from the mocap's foot."""
        down = self.foot_down[side]
        if down[nxt]:
            g = round(self._clock[side][nxt])
            pivots = self.pivots_ref[g, i]
            speed = self.pivot_speed[g, i]
            k = int(np.argmin(speed))  # the slower of toe and heel in the mocap is the pivot
            anchor = self._anchor[side]
            if anchor is not None and speed[anchor[0]] - speed[k] < self.settings["pivot_switch"]:
                k = anchor[0]  # a foot that slides or turns about evenly keeps its pivot
            self.record.pivot[nxt, i] = k
            if anchor is None:  # touchdown: the pivot is held where the plan put the foot
                # (a foot still turned back from its last stance lands with the heading it has)
                self._landed[side] = self.foot_heading[g, i] + self._turn[side]
                held = _turned_xy(pivots[k, :2] + self._shift[side], self._turn[side], self._centre[side])
                anchor = self._anchor[side] = (k, held)
                self.record.landings.append(
                    {"frame": int(nxt), "side": side, "shift_m": float(np.linalg.norm(self._shift[side]))}
                )
            elif anchor[0] != k:  # the pivot changes: the new one is held where the target has it
                held = _turned_xy(pivots[k, :2] + self._shift[side], self._turn[side], anchor[1])
                anchor = self._anchor[side] = (k, held)
            if self.hold_heading:
                self._turn[side] = self._landed[side] - self.foot_heading[g, i]
            shift = anchor[1] - pivots[k, :2]
            # a mocap foot that moves fast is stepping, not skating: follow it (the anchor moves along)
            limit = self.settings["max_slide_speed"] / self.reference.fps
            change = shift - self._shift[side]
            if np.linalg.norm(change) > limit:
                shift = self._shift[side] + change * (limit / np.linalg.norm(change))
                self._anchor[side] = (k, pivots[k, :2] + shift)
            self._centre[side] = self._anchor[side][1]
            return shift
        if self._anchor[side] is not None:  # lift-off
            self._lift[side] = self._shift[side].copy()
            self._lift_turn[side], self._lift_pivot[side] = self._turn[side], self._anchor[side][0]
            self._anchor[side] = None
        touchdown, lift = self._next_down[side][nxt], self._last_down[side][nxt]
        if touchdown < 0:
            return self._swing(side, i, nxt, self._lift[side], 0.0)
        step = self._landing_step(side, f, touchdown, deviation)
        timing = self.settings["timing"]
        if (
            timing["enabled"]
            and lift >= self._started
            and (side, lift) not in self._decided
            and nxt - lift >= timing["decide_at"] * (touchdown - lift)
        ):
            moved = self._retime(side, i, nxt, lift, touchdown, step)
            if moved:
                touchdown += moved
                step = self._landing_step(side, f, touchdown, deviation)
        start = lift  # -1 when the foot was never down
        phase = np.clip((nxt - start) / max(touchdown - start, 1), 0.0, 1.0)
        smooth = phase * phase * (3.0 - 2.0 * phase)
        return self._swing(side, i, nxt, self._lift[side] + step * smooth, smooth)

    def _swing(self, side: str, i: int, nxt: int, shift: np.ndarray, done: float) -> np.ndarray:
        """`shift` (2,) [m] of a swinging foot, passed through; sets its turn: the one it lifted off
        with, undone by the share `done` of the swing, about the pivot it lifted from (moving with it)."""
        self._turn[side] = self._lift_turn[side] * (1.0 - done)
        g = round(self._clock[side][nxt])
        self._centre[side] = self.pivots_ref[g, i, self._lift_pivot[side], :2] + shift
        return shift

    def _landing_step(self, side: str, f: int, touchdown: int, deviation: np.ndarray) -> np.ndarray:
        """(2,) [m] the landing shift a swinging foot adds to its lift-off shift: the IPC cart's
        predicted deviation at `touchdown`, moved across the facing direction by `capture_lateral`
        of the way to the predicted capture point's (c + c' / sqrt(g / l)), less the dead band, at
        most `max_step_shift`."""
        ahead = min(touchdown - f, len(deviation) - 1)
        landing = deviation[ahead, 0:2]
        share = self.settings["capture_lateral"]
        if share > 0.0:
            length = self.lengths[f]
            predicted = deviation[ahead]
            capture = com_of(predicted, length) + com_velocity_of(predicted, length) / np.sqrt(
                GRAVITY / length
            )
            facing = self.headings[min(touchdown, len(self.headings) - 1)]
            across = np.array([-facing[1], facing[0]])
            landing = landing + share * ((capture - landing) @ across) * across
        size, band = np.linalg.norm(landing), self.settings["step_deadband"]
        landing = landing * max(0.0, 1.0 - band / size) if size > 0 else landing  # small ones: the mocap's
        step = landing - self._lift[side]
        limit = self.settings["max_step_shift"]
        if np.linalg.norm(step) > limit:
            step *= limit / np.linalg.norm(step)
        return step

    def _retime(self, side: str, i: int, nxt: int, lift: int, touchdown: int, step: np.ndarray) -> int:
        """Time the step lifted at `lift` (mocap touchdown `touchdown`), decided at frame `nxt`: a
        stride lengthened by `step` (2,) [m] along the facing direction by more than `trigger` of
        the mocap's step length (and `min_change`) lands later, one shortened lands earlier, by the
        frames the mocap foot's mean swing speed needs for that length, within the caps. Returns
        the frames moved."""
        timing, fps = self.settings["timing"], self.reference.fps
        self._decided[(side, lift)] = touchdown
        feet = self.feet_ref[side]
        length = float(np.linalg.norm(feet[touchdown].translation[:2] - feet[lift].translation[:2]))
        extra = float(step @ self.headings[touchdown])
        if length <= 0.0 or abs(extra) <= max(timing["trigger"] * length, timing["min_change"]):
            return 0
        frames = round(extra / length * (touchdown - lift))
        cap = round(timing["max_shift"] * fps)
        other = self.foot_down[SIDES[1 - i]]
        if frames > 0:  # the other foot stands until `min_double_support` after the new touchdown
            lifts = np.flatnonzero(~other[touchdown:])
            standing = lifts[0] if len(lifts) else len(other) - touchdown
            frames = min(frames, cap, standing - round(timing["min_double_support"] * fps))
        else:  # the other foot stands from the new touchdown on, which is still ahead
            away = np.flatnonzero(~other[:touchdown])
            first = max(away[-1] + 1 if len(away) else 0, nxt + 1)
            frames = max(frames, -cap, first - touchdown)
        if frames == 0 or (frames > 0) != (extra > 0):
            return 0
        self._move_touchdown(side, lift, touchdown, frames)
        self.record.retimed.append(Retiming(nxt, side, lift, touchdown, frames))
        return frames

    def _move_touchdown(self, side: str, lift: int, touchdown: int, frames: int) -> None:
        """Land the step lifted at `lift` at `touchdown` + `frames` in both schedules, its swing
        time-warped onto the new duration (the foot's clock)."""
        new = touchdown + frames
        a, b = min(touchdown, new), max(touchdown, new)
        down, clock = self.foot_down[side], self._clock[side]
        rows = None
        if self._schedule is not None:
            active, columns = self._schedule
            rows = active[a:b, columns[side]].copy()
            active[a:b, columns[side]] = active[touchdown, columns[side]] if frames < 0 else False
        self._saved[(side, lift)] = (a, b, down[a:b].copy(), rows, clock[lift : b + 1].copy())
        down[a:b] = frames < 0
        g = np.arange(lift, b + 1)
        clock[lift : b + 1] = np.minimum(lift + (g - lift) * (touchdown - lift) / (new - lift), touchdown)
        self._decided[(side, lift)] = b
        self._index_schedule()

    def _undo_retiming(self, key: tuple[str, int]) -> None:
        """Give the step `key` (side, lift) the mocap's timing back and forget it was timed."""
        del self._decided[key]
        saved = self._saved.pop(key, None)
        if saved is None:
            return
        side, lift = key
        a, b, down, rows, clock = saved
        self.foot_down[side][a:b] = down
        self._clock[side][lift : b + 1] = clock
        if rows is not None:
            active, columns = self._schedule
            active[a:b, columns[side]] = rows
        self.record.retimed = [r for r in self.record.retimed if (r.side, r.lift) != key]
        self._index_schedule()


def carrying_weights(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """(F,) share of the body carried by the left foot: 1 on the left foot alone, 0 on the right
    alone, linear across double support from the foot that was alone to the next; held in flight."""
    n = len(left)
    w = np.full(n, np.nan)
    w[left & ~right] = 1.0
    w[right & ~left] = 0.0
    known = np.flatnonzero(~np.isnan(w))
    if not len(known):
        return np.full(n, 0.5)
    w[: known[0]] = w[known[0]]
    w[known[-1] :] = w[known[-1]]
    both = left & right
    inside = np.flatnonzero(np.isnan(w) & both)
    w[inside] = np.interp(inside, known, w[known])
    rest = np.flatnonzero(np.isnan(w))  # flight: the last known share
    w[rest] = w[known[np.searchsorted(known, rest) - 1]]
    return w


def _next_true(mask: np.ndarray) -> np.ndarray:
    """(F,) per frame the first frame at or after it where `mask` is True, -1 where none is."""
    n = len(mask)
    first = np.minimum.accumulate(np.where(mask, np.arange(n), n)[::-1])[::-1]
    return np.where(first < n, first, -1)


def _last_true(mask: np.ndarray) -> np.ndarray:
    """(F,) per frame the last frame at or before it where `mask` is True, -1 where none is."""
    return np.maximum.accumulate(np.where(mask, np.arange(len(mask)), -1))


def foot_heading(toe: np.ndarray, heel: np.ndarray) -> np.ndarray:
    """Yaw [rad] of heel -> toe on the ground, unwrapped over frames (axis 0), from world points
    toe and heel (F, ..., 3) [m]: (F, ...)."""
    ahead = toe[..., :2] - heel[..., :2]
    return np.unwrap(arctan2(ahead[..., 1], ahead[..., 0]), axis=0)


def _turned_xy(point: np.ndarray, angle: float, centre: np.ndarray) -> np.ndarray:
    """World xy `point` (2,) [m] turned by `angle` [rad] about the vertical through `centre` (2,)."""
    if angle == 0.0:
        return np.array(point, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    d = point - centre
    return centre + np.array([c * d[0] - s * d[1], s * d[0] + c * d[1]])


def _turned(placement: pin.SE3, angle: float, centre: np.ndarray) -> pin.SE3:
    """A world placement turned by `angle` [rad] about the vertical through `centre` (2,) [m]; its
    translation turned by `_turned_xy`, as the held pivots are. (This once blamed the one-SE3 form
    for Case 2 cleans differing from run to run; numpy's arctan2 did that, core/stable_math.py. The
    one-SE3 form is as repeatable, but rounds Case 2's results otherwise in the last bits.)"""
    if angle == 0.0:
        return placement
    turn = pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, angle), np.zeros(3))
    out = turn * placement
    xy = _turned_xy(placement.translation[:2], angle, centre)
    out.translation = np.array([xy[0], xy[1], placement.translation[2]])
    return out
