"""The simulation loop: the character tracks its reference through the per-step QP.

Per mocap frame f -> f + 1: n = `substeps_per_frame(step_rate, fps)` QP steps of dt = 1 / (fps * n)
[s], so that the QP steps at least `step_rate` [Hz] times a second (to within 0.5 %) at any frame
rate (the preset's 120 Hz: 4 a frame at 30 fps, 2 at 60); the reference of each substep is
interpolated on the configuration manifold between frames f and f + 1 (the mocap's, or with a
balance planner its plan for those frames), and the contacts are the schedule's at frame f. Failures
are never silent: a step the QP cannot solve even relaxed, or a fall (centre of mass too low or root
too far from the tracked root for some frames), re-syncs the state to the reference, and every such
frame is recorded in the result. Both rewind: the state re-syncs at the frame where the body began
to drift away (the onset, else at the next frame) and the frames after it are simulated again, so
that the result holds no falling poses. At the clip's last frame no later frame can show whether a
drift recovers: with the fall setting `at_end = "drift"` one past the onset limits is undone the same
way (the result ends on the reference's path), with "fall" only one that has crossed a fall limit
(the result keeps the simulated ending); either is recorded apart from the falls. Passive frames
(lying on the floor) are not simulated: the reference passes through and the state starts again
from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from .balance_metrics import ground_wrench
from .character import Character
from .com_path import supported_com_path
from .contact_cases import ContactCase, ContactLayout, ContactPoint, build_layout
from .foot_settle import SETTLE_SCHEMA
from .footstep_planner import BalancePlanner
from .integrate import semi_implicit_euler
from .point_kinematics import point_tracks
from .presets import Field, load_named
from .reference import Reference
from .tracking_qp import JointAccelBounds, TrackingQP, load_qp_settings

SIMULATION_SCHEMA = {
    "step_rate": Field(float, low=30.0, high=2000.0),
    "qp": Field(str),
    "planner": Field(str),
    "fall": {
        "height": Field(float, low=0.0),
        "distance": Field(float, low=0.0),
        "frames": Field(int, low=1),
        "onset_height": Field(float, low=0.0),
        "onset_distance": Field(float, low=0.0),
        "at_end": Field(str, choices=("drift", "fall")),
    },
    "accel_bounds": {"knee": Field(float, low=0.0), "elbow": Field(float, low=0.0)},
    "resync_blend": Field(float, low=0.0),
    "resync_on_path": Field(bool),
    "settle": SETTLE_SCHEMA,
}


# A frame rate is often a rounded frame time (BVH's 0.016667 s is 59.9988 fps) or NTSC's 1000/1001
# of a whole rate: within this fraction the step rate counts as met, so 60 fps takes 4 at 240 Hz, not 5.
STEP_RATE_TOLERANCE = 0.005


def substeps_per_frame(step_rate: float, fps: float) -> int:
    """QP steps per mocap frame so that the QP steps at least `step_rate` [Hz] times a second at
    `fps` [Hz], to within STEP_RATE_TOLERANCE: ceil(step_rate / fps), at least 1 (240 Hz: 8 at
    30 fps and at 29.97, 4 at 60, 10 at 24 and 25)."""
    return max(1, math.ceil(step_rate / fps * (1.0 - STEP_RATE_TOLERANCE)))


def load_simulation_settings(name_or_path: str | Path = "default") -> dict:
    """presets/simulation/<name>.toml (or a TOML path), checked. A `qp` or `planner` that names a
    .toml file by a relative path is taken relative to the folder of the preset that sets it (this
    one or a `based_on` base; returned as a full path)."""
    return load_named("simulation", name_or_path, SIMULATION_SCHEMA, file_keys=("qp", "planner"))


def contact_points(character: Character) -> list[ContactPoint]:
    """The QP's foot points from the character's plates.

    Friction forces act at the plate's four corners; the whole outline carries the boundary (180-degree)
    cones; the toe and heel points are the plate's front and back row centroids (the pivots).
    """
    model, points = character.model, []
    for side, plate in character.feet.items():
        rows, cols = plate.shape
        corners = {0, cols - 1, (rows - 1) * cols, rows * cols - 1}
        for i, frame in enumerate(plate.frames):
            if i in corners:
                points.append(
                    ContactPoint.on_frame(
                        model, int(frame), np.zeros(3), f"{side}_corner{i}", side, "contact"
                    )
                )
            if plate.boundary[i]:
                points.append(
                    ContactPoint.on_frame(model, int(frame), np.zeros(3), f"{side}_edge{i}", side, "boundary")
                )
        points.append(ContactPoint(plate.toe.joint, plate.toe.local, f"{side}_toe", side, "toe"))
        points.append(ContactPoint(plate.heel.joint, plate.heel.local, f"{side}_heel", side, "heel"))
    return points


def point_trajectories(model: pin.Model, q: np.ndarray, points: tuple[ContactPoint, ...]) -> np.ndarray:
    """(F, P, 3) world positions [m] of contact points along configurations q (F, nq)."""
    return point_tracks(model, q, [p.joint for p in points], [p.local for p in points])


def moved_root(
    q: np.ndarray, v: np.ndarray, a: np.ndarray, offset: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A configuration (q, v, a) with its root (the free-flyer) moved horizontally by `offset` (3, 3):
    rows position [m], velocity [m/s], acceleration [m/s^2], world x y in the first two columns.
    The root's v and a are in its own frame (Pinocchio's free-flyer), so the offset is turned into it."""
    q, v, a = q.copy(), v.copy(), a.copy()
    q[:2] += offset[0, :2]
    to_root = pin.Quaternion(q[3:7]).toRotationMatrix().T
    v[:3] += to_root[:, :2] @ offset[1, :2]
    a[:3] += to_root[:, :2] @ offset[2, :2]
    return q, v, a


@dataclass
class SimulationResult:
    """What the simulation did, per mocap frame (F frames): state, forces and every recovery."""

    q: np.ndarray  # (F, nq) simulated configurations
    v: np.ndarray  # (F, nv)
    forces: np.ndarray  # (F, Pf, 3) contact forces [N, world] at the layout's force points
    force_positions: np.ndarray  # (F, Pf, 3) where they act [m, world]
    iterations: np.ndarray  # (F,) OSQP iterations over the frame's substeps
    eom_residual: np.ndarray  # (F,) largest relative equation-of-motion residual of the frame
    cone_violation: np.ndarray  # (F,) largest velocity-cone shortfall [m/s^2] (<= 0 when met)
    resynced: list[int] = field(default_factory=list)  # frames whose state was reset to the reference
    falls: list[int] = field(default_factory=list)  # fall seen here; re-synced at its onset or the next frame
    # the last frame, when a drift (or a fall short of `frames`) still going there was undone (fall.at_end)
    end_drifts: list[int] = field(default_factory=list)
    failed: list[int] = field(default_factory=list)  # frames with a step the QP could not solve
    relaxed: dict[int, list[str]] = field(default_factory=dict)  # frame -> constraint groups dropped
    fallbacks: list[int] = field(default_factory=list)  # frames with a step DAQP failed and OSQP solved
    pushes: list[int] = field(default_factory=list)  # frames where an external impulse was applied
    passed: list[int] = field(default_factory=list)  # frames not simulated (the reference passes through)
    # the COM term's target path (F, 2) [m, world] (core/com_path.py) and OSQP's status for it
    # ("off": the term tracks the mocap's COM, or there is no COM term)
    com_path: np.ndarray | None = None
    com_path_status: str = "off"
    substeps: int = 0  # QP steps per frame of the last frame simulated (step_rate and fps decide it)


class Simulation:
    """Simulate `reference` with contacts `active` (F, P) over the layout's points, frame by frame.
    `positions` (F, P, 3): those points' world positions along the reference [m], when the caller
    has them already (the contact schedule is made from them); None: computed here.

    Call `advance(n)` until `done`; it is resumable so that a UI can run it in chunks and cancel.
    """

    def __init__(
        self,
        character: Character,
        reference: Reference,
        layout: ContactLayout,
        active: np.ndarray,
        settings: dict | None = None,
        planner: BalancePlanner | None = None,
        passive: np.ndarray | None = None,
        positions: np.ndarray | None = None,
    ) -> None:
        self.settings = settings or load_simulation_settings()
        self.planner = planner
        # (F,) frames not simulated (contacts the model lacks, e.g. lying on the floor): the
        # reference passes through and the state re-starts from it after them
        self.passive = np.zeros(reference.n_frames, bool) if passive is None else np.asarray(passive, bool)
        self.character, self.reference, self.layout = character, reference, layout
        self.active = np.array(active, dtype=bool)  # a copy: the planner may retime steps in it
        model = character.model
        self.model, self.data = model, model.createData()
        ends = {role: character.segment(role).frame_id for role in ("left_foot", "right_foot", "head")}
        self.qp = TrackingQP(
            model,
            layout,
            load_qp_settings(self.settings["qp"]),
            ends,
            accel_bounds=_accel_bounds(character, self.settings["accel_bounds"]),
            ground=character.ground_height,
        )
        n, nf = reference.n_frames, len(layout.force_points)
        self.result = SimulationResult(
            q=np.empty((n, model.nq)),
            v=np.empty((n, model.nv)),
            forces=np.zeros((n, nf, 3)),
            force_positions=np.zeros((n, nf, 3)),
            iterations=np.zeros(n, dtype=int),
            eom_residual=np.zeros(n),
            cone_violation=np.zeros(n),
        )
        self.frame = 0
        self.q, self.v = reference.q[0].copy(), reference.v[0].copy()
        self.qp.reset(self.q, self.v, self.active[0])
        if planner is not None:  # the planner has the reference's COM already
            planner.share_schedule(self.active, [p.foot for p in layout.points])
            self._com_ref = planner.com
        else:
            self._com_ref = np.array([pin.centerOfMass(model, self.data, q).copy() for q in reference.q])
        self._com_offset = self._supported_com_offset(positions)
        self._root_on_path = float(self.qp.settings.centroidal["root_on_path"])
        self._fallen_for = 0
        self._onset: int | None = None  # first frame of the current drift away from the reference
        self._restarted = 0  # the frame the state last started from the reference
        self._reached = 0  # the furthest frame simulated (a rewind goes back, progress does not)

    @property
    def done(self) -> bool:
        return self.frame >= self.reference.n_frames

    @property
    def progress(self) -> float:
        return max(self.frame, self._reached) / self.reference.n_frames

    def advance(self, frames: int = 1) -> None:
        """Simulate up to `frames` more mocap frames (and the ones a rewind simulates again)."""
        goal = max(self.frame, self._reached) + frames
        while not self.done and max(self.frame, self._reached) < goal:
            self.step()

    def step(self) -> None:
        """Simulate frame `frame` -> `frame` + 1 (after a rewind `frame` went back: an earlier one)."""
        f, ref, r = self.frame, self.reference, self.result
        substeps = substeps_per_frame(self.settings["step_rate"], ref.fps)  # read afresh: a UI may set it
        dt = 1.0 / (ref.fps * substeps)
        last = min(f + 1, ref.n_frames - 1)
        if self.passive[f]:
            r.q[f], r.v[f] = ref.q[f], ref.v[f]
            r.passed.append(f)
            self._restart(last)
            self.frame += 1
            return
        r.q[f], r.v[f] = self.q, self.v
        if self.planner is None:
            (q_a, v_a), (q_b, v_b) = (ref.q[f], ref.v[f]), (ref.q[last], ref.v[last])
        else:
            (q_a, v_a), (q_b, v_b) = self.planner.current(), self.planner.plan(f, self.q, self.v)
        r.substeps = substeps
        for i in range(substeps):
            s = i / substeps
            q_ref = pin.interpolate(self.model, q_a, q_b, s)
            v_ref = (1 - s) * v_a + s * v_b
            a_ref = (1 - s) * ref.a[f] + s * ref.a[last]
            if self._com_offset is not None:
                offset = self.qp.com_offset
                np.add((1 - s) * self._com_offset[f], s * self._com_offset[last], out=offset)
                if self._root_on_path > 0.0:
                    q_ref, v_ref, a_ref = moved_root(q_ref, v_ref, a_ref, self._root_on_path * offset)
            # a foot the schedule has in the air still cannot pass through the floor: it may push
            # where it touches
            step = self.qp.step(self.q, self.v, q_ref, v_ref, a_ref, self.active[f], dt, touching=True)
            r.iterations[f] += step.iterations
            if step.solved:  # an unsolved step is not integrated: the state re-syncs instead
                r.eom_residual[f] = max(r.eom_residual[f], step.eom_residual)
            r.cone_violation[f] = max(r.cone_violation[f], step.cone_violation)
            if step.fallback and (not r.fallbacks or r.fallbacks[-1] != f):
                r.fallbacks.append(f)
            if step.relaxed:
                groups = r.relaxed.setdefault(f, [])
                groups += [g for g in step.relaxed if g not in groups]
            if i == 0:
                r.forces[f] = step.forces
                # PointKinematics lists the force points first
                r.force_positions[f] = self.qp.kin.position[: len(self.layout.force_points)]
            if not step.solved:
                r.failed.append(f)
                self._rewind(self._restart_frame(last))
                return
            self.q, self.v = semi_implicit_euler(self.model, self.q, self.v, step.qdd, dt)
        fallen = self._fallen(last, q_b)
        if fallen or (f == last and self._drifting_at_end()):
            (r.falls if fallen else r.end_drifts).append(f)
            self._rewind(self._restart_frame(last))
            return
        self.frame += 1
        self._reached = max(self._reached, self.frame)

    def push(self, impulse: np.ndarray) -> None:
        """An external impulse (3,) [N s, world] at the root (pelvis) origin, now: the velocity
        jumps by M^-1 J^T [impulse, 0] (J the root joint's world-aligned Jacobian)."""
        m, d = self.model, self.data
        pin.computeJointJacobians(m, d, self.q)
        jac = pin.getJointJacobian(m, d, 1, pin.LOCAL_WORLD_ALIGNED)
        wrench = np.concatenate([np.asarray(impulse, dtype=float), np.zeros(3)])
        self.v = self.v + pin.computeMinverse(m, d, self.q) @ (jac.T @ wrench)
        self.result.pushes.append(self.frame)

    def _supported_com_offset(self, positions: np.ndarray | None) -> np.ndarray | None:
        """(F, 3, 3) per frame the COM term's target minus the reference's COM (position [m],
        velocity [m/s], acceleration [m/s^2]; world): the path of core/com_path.py over the mocap's
        schedule and contact points (and `support_angular` of its angular momentum's rate). None when
        the QP has no COM term or tracks the mocap's COM."""
        ce, layout, ref = self.qp.settings.centroidal, self.layout, self.reference
        if ce["com_weight"] <= 0 or not ce["supported_com"]:
            return None
        force = layout.force_points
        if positions is None:
            points = point_trajectories(self.model, ref.q, tuple(layout.points[i] for i in force))
        else:
            points = positions[:, force]
        moment = None
        if ce["support_angular"] > 0:  # the reference's rate of angular momentum, per unit mass
            torque = ground_wrench(self.model, ref.q, ref.v, ref.a).torque[:, :2]
            moment = torque * (ce["support_angular"] / pin.computeTotalMass(self.model))
        path, status = supported_com_path(
            self._com_ref,
            points,
            self.active[:, force],
            ref.fps,
            self.character.ground_height,
            ce["support_margin"],
            ce["com_accel_weight"],
            moment,
        )
        self.result.com_path, self.result.com_path_status = path, status
        offset = np.zeros((ref.n_frames, 3, 3))
        offset[:, 0, :2] = path - self._com_ref[:, :2]
        if ref.n_frames > 1:
            offset[:, 1] = np.gradient(offset[:, 0], axis=0) * ref.fps
            offset[:, 2] = np.gradient(offset[:, 1], axis=0) * ref.fps
        return offset

    def _fallen(self, f: int, target: np.ndarray) -> bool:
        """Fallen: COM too low against the reference's at frame f, or root too far from `target`.
        Also keeps the onset: the first frame of the run in which either exceeds its onset limit."""
        fall = self.settings["fall"]
        com = pin.centerOfMass(self.model, self.data, self.q)
        sink = self._com_ref[f, 2] - com[2]
        away = np.linalg.norm(self.q[:3] - target[:3])
        if sink <= fall["onset_height"] and away <= fall["onset_distance"]:
            self._onset = None
        elif self._onset is None:
            self._onset = f
        self._fallen_for = self._fallen_for + 1 if (sink > fall["height"] or away > fall["distance"]) else 0
        return self._fallen_for >= fall["frames"]

    def _drifting_at_end(self) -> bool:
        """At the clip's last frame (after `_fallen`), whether to undo what is still going there: a
        drift past the onset limits (`at_end = "drift"`), or only a fall limit crossed ("fall")."""
        if self.settings["fall"]["at_end"] == "drift":
            return self._onset is not None
        return self._fallen_for > 0

    def _restart_frame(self, last: int) -> int:
        """Where to re-sync after a fall or a failed step: at the drift's onset, unless the drift
        began right where the state last started (that start itself is what fails, as at a jump in
        the mocap: rewinding there again would only fail again), then at the next frame `last`."""
        onset = self._onset
        return onset if onset is not None and onset > self._restarted + 1 else last

    def _rewind(self, f: int) -> None:
        """Re-sync at frame f (after the last start, at most one past the current frame) and simulate
        the frames from there again: their per-frame records are dropped (the falls and failures
        that caused re-syncs stay listed)."""
        f = min(max(f, self._restarted + 1), self.frame + 1)
        r = self.result
        if f >= self.reference.n_frames:  # the last frame failed: there is no next one
            self.frame = f
            return
        r.iterations[f:], r.eom_residual[f:], r.cone_violation[f:] = 0, 0.0, 0.0
        r.forces[f:] = 0.0
        for k in [k for k in r.relaxed if k >= f]:
            del r.relaxed[k]
        r.fallbacks[:] = [k for k in r.fallbacks if k < f]
        self.frame = f
        r.resynced.append(f)
        self._restart(f)

    def _restart_state(self, f: int) -> tuple[np.ndarray, np.ndarray]:
        """The state (q, v) a re-sync at frame f starts from: the reference's, with (`resync_on_path`)
        the root's velocity moved by the supported path's velocity offset at f (world, horizontal),
        so that the centre of mass moves as the path does, the COM term's target."""
        q, v = self.reference.q[f].copy(), self.reference.v[f].copy()
        if not self.settings["resync_on_path"] or self._com_offset is None:
            return q, v
        offset = np.zeros((3, 3))
        offset[1] = self._com_offset[f, 1]
        return moved_root(q, v, self.reference.a[f], offset)[:2]

    def _restart(self, f: int) -> None:
        """Go on from `_restart_state(f)` (the QP, the fall count and the plan start there too)."""
        self.q, self.v = self._restart_state(f)
        if self.planner is not None:  # first: undoing a retimed step restores the schedule's rows
            self.planner.reset(f)
        self.qp.reset(self.q, self.v, self.active[f])
        self._fallen_for, self._onset, self._restarted = 0, None, f


def simulate(
    character: Character,
    reference: Reference,
    case: ContactCase,
    active: np.ndarray,
    settings: dict | None = None,
) -> SimulationResult:
    """Run a whole clip (see `Simulation`); `active` (F, P) over `contact_points(character)`."""
    sim = Simulation(character, reference, build_layout(contact_points(character), case), active, settings)
    sim.advance(reference.n_frames)
    return sim.result


def _accel_bounds(character: Character, limits: dict) -> JointAccelBounds:
    model, index, bound = character.model, [], []
    for role, limit in (("knee", limits["knee"]), ("elbow", limits["elbow"])):
        for side in ("left", "right"):
            name = f"{side}_{role}"
            if not model.existJointName(name):
                continue
            joint = model.joints[model.getJointId(name)]
            index += range(joint.idx_v, joint.idx_v + joint.nv)
            bound += [limit] * joint.nv
    bound = np.asarray(bound, dtype=float)
    return JointAccelBounds(np.asarray(index, dtype=int), -bound, bound)
