"""One call from a mocap Motion to its physically simulated version: the whole core pipeline.

    Motion --input checks, rig--> RigMap --model--> Character --reference--> q_ref, v_ref, a_ref
      --schedule--> contacts (detected, then the user's per-foot overrides)
      --planner (IPC/LQR footsteps, optional)--simulate--> q_sim
      --foot_settle (standing feet onto the floor, leg IK; optional)--> q
      --pose_from_model--> cleaned Motion (same skeleton; frames outside the range untouched,
        blended in and out at its edges; frames on the floor the source's) + report

`Cleaner` runs it in chunks of frames so a UI stays responsive and can cancel between chunks;
`clean_motion` runs it to the end, reporting progress through a plain callable.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .character import Character, build_character
from .contact_cases import build_layout, load_case
from .contact_schedule import ContactSchedule, detect_contacts
from .foot_settle import SettleRecord, settle_feet
from .footstep_planner import BalancePlanner, Retiming, load_planner_settings
from .input_checks import check_motion, floor_frames, pass_through
from .leg_ik import LegIK
from .metrics import (
    before_after,
    ground_support,
    metric_settings,
    motion_series,
    touchdown_delays,
    tracking_series,
)
from .motion import Motion
from .pose_from_model import motion_from_configurations
from .reference import Reference, build_reference
from .resync_blend import blended_into_resyncs
from .simulate import (
    Simulation,
    SimulationResult,
    contact_points,
    load_simulation_settings,
    point_trajectories,
)

FOOT_SIDES = ("left", "right")


class Cancelled(Exception):
    """The user cancelled; nothing was changed."""


@dataclass
class CleanSettings:
    """What the user chose. Frame numbers are the motion's (`frame_start` based), inclusive."""

    case: str = "case1"  # presets/cases/<case>.toml
    total_mass: float | None = None  # kg; None: the character preset's
    mu: float | None = None  # friction coefficient; None: the case's
    fps: float | None = None  # frame-rate override
    frames: tuple[int, int] | None = None  # range to simulate; None: all
    simulation: str = "default"  # presets/simulation/<name>.toml
    # the balance planner, with the settings the simulation preset names (its `planner`,
    # presets/planner/default.toml unless it says otherwise); False: pure tracking
    planner: bool = True
    rig_map: dict[str, str] | None = None
    # (F, 2) per frame of the motion and foot (left, right): +1 force contact, -1 force none, 0 auto
    contact_overrides: np.ndarray | None = None
    blend_frames: int = 0  # frames over which the result blends from and back to the source
    character: dict | None = None  # over presets/character/default.toml (any subset of its keys)


@dataclass
class CleanResult:
    motion: Motion  # the whole clip, simulated frames replaced
    character: Character
    reference: Reference
    schedule: ContactSchedule  # over the simulated range, after overrides
    simulation: SimulationResult
    # (F, nq) the result's configurations: the simulation's with its standing feet settled (unless
    # the simulation preset's [settle] is off), blended into its re-syncs
    q: np.ndarray
    blended: list[int]  # frames of q blended into a re-sync (not simulated as they are)
    first_frame: int  # index into `motion` of the first simulated frame
    seconds: dict[str, float]  # wall time per stage
    retimed: list[Retiming] = field(default_factory=list)  # touchdowns the planner moved
    # `metrics.ground_support` of the simulation, with the touch tolerance it used (touch_tolerance_mm)
    support: dict[str, float] = field(default_factory=dict)
    # `metrics.touchdown_delays` of the result against the schedule: count, mean and latest delay
    # [frames], missed
    touchdowns: dict[str, float] = field(default_factory=dict)
    settled: SettleRecord | None = None  # how far core/foot_settle.py moved the feet (None: off)
    # per foot the largest turn [deg] by which the plan held a planted foot off the mocap's heading
    # (a case whose planted feet may not turn: presets/cases [planted_foot]); None: none held
    held_headings: dict[str, float] | None = None

    def metrics(self, full: bool = True) -> dict:
        """Before (the reference) and after (the result, `q`) on the same frames, and the tracking
        error between them: see core/metrics.py for every definition (`full` False: the figures a
        summary shows, `before_after`)."""
        ref = self.reference
        return before_after(self.character, ref.q, self.q, ref.fps, self.schedule, full=full)

    def write_plots(self, out_dir, title: str = "") -> list:
        """PNG plots of before and after into `out_dir` (needs matplotlib): see core/report_plots.py."""
        from .report_plots import write_report_plots

        ch, ref, sim = self.character, self.reference, self.simulation
        before = motion_series(ch, ref.q, ref.fps, self.schedule)
        after = motion_series(ch, self.q, ref.fps, self.schedule, contact_forces=sim.forces)
        return write_report_plots(out_dir, before, after, tracking_series(ch, ref.q, self.q), title=title)

    def report(self, metrics: bool = True) -> dict:
        """What a user needs (JSON-ready): frames, recoveries, solver health and, unless `metrics` is
        False, the metrics before and after."""
        sim = self.simulation
        offset = self.motion.frame_start + self.first_frame
        return {
            "frames": int(self.reference.n_frames),
            "fps": float(self.reference.fps),
            "substeps_per_frame": int(sim.substeps),  # QP steps a frame: the step rate at this fps
            "dof": int(self.character.dof),
            "total_mass_kg": float(self.character.total_mass),
            "resynced_frames": [int(f + offset) for f in sim.resynced],
            "blended_frames": [int(f + offset) for f in self.blended],
            "fall_frames": [int(f + offset) for f in sim.falls],
            # the last frame, when what was still going there was undone (simulation fall.at_end)
            "end_drift_frames": [int(f + offset) for f in sim.end_drifts],
            "failed_frames": [int(f + offset) for f in sim.failed],
            "floor_frames": [int(f + offset) for f in sim.passed],
            "relaxed_frames": {str(f + offset): groups for f, groups in sim.relaxed.items()},
            # frames with a step the default solver (DAQP) failed and OSQP then solved, unrelaxed
            "fallback_frames": [int(f + offset) for f in sim.fallbacks],
            "retimed_steps": [  # touchdowns moved: frame of the mocap's, foot, frames later (< 0 earlier)
                {"touchdown": int(r.touchdown + offset), "side": r.side, "frames": int(r.frames)}
                for r in self.retimed
            ],
            "com_path": sim.com_path_status,  # the COM term's supported path: OSQP's status, or "off"
            "max_eom_residual": float(sim.eom_residual.max()),
            "max_cone_violation": float(sim.cone_violation.max()),
            "ground_support": dict(self.support),  # where the ground pushes from (core/metrics.py)
            "touchdowns": dict(self.touchdowns),  # when the feet land against the schedule
            # how far the standing feet were moved after the simulation (core/foot_settle.py; None: off)
            "settled_feet": self.settled.summary() if self.settled is not None else None,
            # the largest turn [deg] a planted foot was held off the mocap's heading (Case 2; None: none)
            "held_headings_deg": dict(self.held_headings) if self.held_headings is not None else None,
            "mean_iterations_per_frame": float(sim.iterations.mean()),
            "seconds": self.seconds,
            **({"metrics": _plain(self.metrics())} if metrics else {}),
        }


class Cleaner:
    """The pipeline for one motion, resumable: `advance(n)` simulates n more frames."""

    def __init__(self, motion: Motion, settings: CleanSettings | None = None, segment_inertias=None) -> None:
        rig = check_motion(motion, settings)  # one clear line for a clip that cannot be cleaned
        self.settings = s = settings or CleanSettings()
        self.source = motion
        self.seconds: dict[str, float] = {}
        started = time.perf_counter()
        first, last = _frame_span(motion, s.frames)
        self.first_frame = first
        clip = _slice(motion, first, last)
        self.character = build_character(
            clip, rig, total_mass=s.total_mass, settings=s.character, segment_inertias=segment_inertias
        )
        self.reference = build_reference(self.character, clip, fps=s.fps)
        self.floor = floor_frames(self.character, clip)  # lying or sitting: not simulated
        self.clip = clip
        self.seconds["model"] = time.perf_counter() - started

        started = time.perf_counter()
        case = load_case(s.case)
        if s.mu is not None:
            case = dataclasses.replace(case, mu=float(s.mu))
        layout = build_layout(contact_points(self.character), case)
        positions = point_trajectories(self.character.model, self.reference.q, layout.points)
        names, feet = [p.name for p in layout.points], [p.foot for p in layout.points]
        self.schedule = detect_contacts(
            positions, self.reference.fps, names, feet, self.character.ground_height
        )
        if s.contact_overrides is not None:
            _apply_overrides(self.schedule, np.asarray(s.contact_overrides)[first : last + 1])
        self.seconds["schedule"] = time.perf_counter() - started
        started = time.perf_counter()
        simulation = load_simulation_settings(s.simulation)
        planner = None
        if s.planner:
            feet = {side: self.schedule.foot(side).active for side in FOOT_SIDES}
            planner = BalancePlanner(
                self.character,
                self.reference,
                feet,
                load_planner_settings(simulation["planner"]),
                hold_heading=not case.planted_turns,
            )
        self.simulation = Simulation(
            self.character,
            self.reference,
            layout,
            self.schedule.active,
            simulation,
            planner,
            passive=np.isin(np.arange(clip.n_frames) + clip.frame_start, self.floor),
            positions=positions,
        )
        self.positions = positions  # (F, P, 3) the reference's contact points [m, world]
        self.seconds["planner"] = time.perf_counter() - started
        self.seconds["simulate"] = 0.0

    @property
    def done(self) -> bool:
        return self.simulation.done

    @property
    def progress(self) -> float:
        """0..1, the simulated share of the frames."""
        return self.simulation.progress

    def advance(self, frames: int = 10) -> None:
        started = time.perf_counter()
        self.simulation.advance(frames)
        self.seconds["simulate"] += time.perf_counter() - started

    def result(self) -> CleanResult:
        """The cleaned motion; the simulation must be done."""
        if not self.done:
            raise RuntimeError("the simulation has not reached the last frame")
        started = time.perf_counter()
        sim = self.simulation
        ik, down = self._legs()
        q, settled = self._settled(ik, down) if sim.settings["settle"]["enabled"] else (sim.result.q, None)
        blend = round(sim.settings["resync_blend"] * self.reference.fps)
        q, blended = blended_into_resyncs(
            self.character.model, q, self.reference.q, sim.result.resynced, blend, ik, down, FOOT_SIDES
        )
        simulated = motion_from_configurations(self.character, self.clip, q)
        motion = _splice(self.source, simulated, self.first_frame, self.settings.blend_frames)
        motion = pass_through(self.source, motion, self.floor)
        self.seconds["pose"] = time.perf_counter() - started
        return CleanResult(
            motion,
            self.character,
            self.reference,
            self.schedule,
            self.simulation.result,
            q,
            blended,
            self.first_frame,
            dict(self.seconds),
            [] if self.simulation.planner is None else list(self.simulation.planner.record.retimed),
            self._ground_support(),
            self._touchdowns(q),
            settled,
            self._held_headings(),
        )

    def _held_headings(self) -> dict[str, float] | None:
        """Per foot the largest turn [deg] the plan held a planted foot off the mocap's heading, when
        the planner holds headings (the case's planted feet may not turn); None otherwise."""
        planner = self.simulation.planner
        if planner is None or not planner.hold_heading:
            return None
        turn = np.degrees(np.abs(planner.record.foot_turn)).max(axis=0)
        return {side: round(float(t), 1) for side, t in zip(FOOT_SIDES, turn, strict=True)}

    def _legs(self) -> tuple[LegIK, np.ndarray]:
        """The legs' IK (the planner's, done with its run, or one with its settings) and (F, 2) the
        feet the simulation's schedule has down (the planner's retimed steps included)."""
        sim = self.simulation
        side_of_point = np.array([FOOT_SIDES.index(p.foot) for p in sim.layout.points])
        down = np.stack(
            [sim.active[:, side_of_point == k].any(axis=1) for k in range(len(FOOT_SIDES))], axis=1
        )
        if sim.planner is not None:
            return sim.planner.ik, down
        settings = load_planner_settings(sim.settings["planner"])["ik"]
        return LegIK.of(self.character, FOOT_SIDES, settings), down

    def _settled(self, ik: LegIK, down: np.ndarray) -> tuple[np.ndarray, SettleRecord]:
        """The simulated configurations with their standing feet settled (core/foot_settle.py), on
        the schedule the simulation ran (the planner's retimed steps included)."""
        sim, ground = self.simulation, self.character.ground_height
        layout, result = sim.layout, sim.result
        feet = np.array([FOOT_SIDES.index(p.foot) for p in layout.points])[layout.force_points]
        mocap = self.positions[:, layout.force_points, 2] - ground
        reference_lowest = np.stack([mocap[:, feet == k].min(axis=1) for k in range(len(FOOT_SIDES))], axis=1)
        return settle_feet(
            result.q,
            result.forces,
            result.force_positions - np.array([0.0, 0.0, ground]),
            feet,
            down,
            reference_lowest,
            sorted(set(result.resynced)),
            ik,
            FOOT_SIDES,
            self.character.total_mass,
            self.reference.fps,
            sim.settings["settle"],
        )

    def _touchdowns(self, q: np.ndarray) -> dict[str, float]:
        """When the result's feet (configurations `q`) land against the schedule's touchdowns."""
        layout, ground = self.simulation.layout, self.character.ground_height
        touch = layout.case.touch_tolerance
        window = round(metric_settings()["touchdown_window"] * self.reference.fps)
        delays, missed = [], 0
        for side in FOOT_SIDES:
            points = tuple(p for p in layout.points if p.foot == side)
            lowest = point_trajectories(self.character.model, q, points)[..., 2].min(axis=1) - ground
            late, none = touchdown_delays(lowest, self.schedule.foot(side).active, touch, window)
            delays, missed = delays + late, missed + none
        return {
            "count": len(delays) + missed,
            "mean_delay_frames": float(np.mean(delays)) if delays else 0.0,
            "max_delay_frames": float(max(delays, default=0)),
            "missed": missed,
        }

    def _ground_support(self) -> dict[str, float]:
        """`metrics.ground_support` of the simulation, and the touch tolerance it measured against."""
        sim, full = self.simulation, self.simulation.qp.settings.limits.gap_full
        touch, ground = sim.layout.case.touch_tolerance, self.character.ground_height
        r = sim.result
        jumps = sorted({*r.resynced, *r.passed})
        support = ground_support(r.forces, r.force_positions, ground, touch, full, self.reference.fps, jumps)
        return {**support, "touch_tolerance_mm": 1000.0 * touch}


def clean_motion(
    motion: Motion,
    settings: CleanSettings | None = None,
    progress: Callable[[float, str], bool | None] | None = None,
    segment_inertias=None,
    chunk: int = 10,
) -> CleanResult:
    """Run the pipeline to the end. `progress(fraction, message)` returning False cancels (Cancelled)."""
    cleaner = Cleaner(motion, settings, segment_inertias)
    while not cleaner.done:
        cleaner.advance(chunk)
        if progress is not None and progress(cleaner.progress, "simulating") is False:
            raise Cancelled("cancelled by the user")
    return cleaner.result()


def _plain(value):
    """numpy scalars and arrays inside a report, as JSON-ready Python numbers and lists."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def _frame_span(motion: Motion, frames: tuple[int, int] | None) -> tuple[int, int]:
    """Indices (first, last) into the motion's frames of the frame numbers `frames`."""
    if frames is None:
        first, last = 0, motion.n_frames - 1
    else:
        first, last = frames[0] - motion.frame_start, frames[1] - motion.frame_start
    if not 0 <= first < last < motion.n_frames:
        raise ValueError(
            f"frame range {frames} is outside the clip ({motion.frame_start}-{motion.frame_end}) or shorter "
            "than two frames"
        )
    return first, last


def _slice(motion: Motion, first: int, last: int) -> Motion:
    k = slice(first, last + 1)
    return Motion(
        motion.skeleton,
        motion.locations[k],
        motion.rotations[k],
        motion.scales[k],
        motion.fps,
        motion.frame_start + first,
        motion.world,
        motion.name,
    )


def _apply_overrides(schedule: ContactSchedule, overrides: np.ndarray) -> None:
    """Force each foot's points down (+1) or up (-1) on the frames the user chose."""
    for column, side in enumerate(FOOT_SIDES):
        points = [i for i, foot in enumerate(schedule.point_feet) if foot == side]
        schedule.active[np.ix_(overrides[:, column] > 0, points)] = True
        schedule.active[np.ix_(overrides[:, column] < 0, points)] = False


def _splice(source: Motion, simulated: Motion, first: int, blend: int) -> Motion:
    """`source` with frames first.. replaced by `simulated`, cross-faded over `blend` frames at each
    edge that lies inside the clip (quaternion slerp and linear location)."""
    out = Motion(
        source.skeleton,
        source.locations.copy(),
        source.rotations.copy(),
        source.scales.copy(),
        source.fps,
        source.frame_start,
        source.world,
        source.name,
    )
    n = simulated.n_frames
    weight = np.ones(n)
    if blend > 0:
        ramp = np.clip((np.arange(n) + 1) / (blend + 1), 0, 1)
        if first > 0:
            weight = np.minimum(weight, ramp)
        if first + n < source.n_frames:
            weight = np.minimum(weight, ramp[::-1])
    k = slice(first, first + n)
    w = weight[:, None, None]
    out.locations[k] = (1 - w) * source.locations[k] + w * simulated.locations
    out.rotations[k] = _slerp(source.rotations[k], simulated.rotations, w)
    return out


def _slerp(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Normalised linear blend (nlerp) of quaternions on the nearer hemisphere, weights w in [0, 1]."""
    b = np.where((a * b).sum(-1, keepdims=True) < 0, -b, b)
    q = (1 - w) * a + w * b
    return q / np.linalg.norm(q, axis=-1, keepdims=True)
