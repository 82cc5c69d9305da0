"""Quality metrics of a motion of the simulated character, and of one motion against another.

Everything is measured on configurations q (F, nq) of a `Character` at `fps`, in the model world
(metres, z up, the ground at `character.ground_height`); reported in mm, %, degrees. Thresholds
come from presets/metrics/default.toml (`low` = 3 cm, ZMP tolerance 3 cm, mu = 0.8).

Foot contact, on the foot-plate points (`character.feet`, the grid the simulation touches with):
- skate_mm: mean horizontal slide per frame [mm/frame, at the clip's rate] of the foot points low
  (below `low`) in both frames, each slide weighted 2 - 2^(h/low) (h the lower of the two heights,
  weight clipped to [0, 1]; PhysDiff, after Rempe et al.), averaged over those (point, frame) pairs;
- penetrate_mm: mean over frames of the depth of the deepest foot point below the ground (0 above);
- float_mm: mean height of the lowest foot point over the frames where the reference has a foot
  down (the schedule's, else the reference's own lowest point below `low`).
Balance (core/balance_metrics.py), over support frames (a foot point below `low`): zmp_out_pct,
the % whose exact rigid-body ZMP lies more than the tolerance outside the convex hull of the plate
points below `low`; pull_pct, the % whose ground force would have to pull (COM z-accel < -g);
fric_pct, the % whose horizontal COM acceleration exceeds mu (z-accel + g). Accelerations come
from q by the reference's smoothing differentiation (`reference.tangent_derivatives`).
ghost_*_pct: the ghost force (core/ghost_force.py) [% body weight], median and 95th percentile,
with every plate point of the feet the schedule has down (without one, the contacts detected on
q's own plate points).
jitter: mean norm of the third finite difference of the model's joint positions [m/s^3].

Ground support of a simulation (`ground_support`, after only: the mocap has no forces), over the
simulated contact forces and the points they act at: support_height_mm, the mean height above the
ground of where the ground pushes, weighted by each point's vertical force; above_touch_pct, the %
of the vertical ground impulse pushed from points higher than the contact case's touch tolerance,
where no velocity cone holds them (the QP's force gate lets a point push up to `gap_zero` above the
floor); above_full_pct, the % pushed from higher than `gap_full`, where the gate has begun to close;
slide_mm_s, the mean horizontal speed of the points where the ground pushes, from each frame to the
next, weighted by their vertical force (a contact that pushes holds still, but for a foot turning
on its pivot), and slide_above_touch_mm_s the same over the pushes from above the touch tolerance.
A foot that carries the body from a centimetre up is a foot that floats, and one that can turn or
slide as in the air.
Touchdowns of a simulation against its schedule (`touchdown_delays`): per scheduled touchdown of a
foot, the frames from it to the one in which the foot's lowest plate point comes within the touch
tolerance of the ground, searched from the last frame it was in the air before the touchdown to
`touchdown_window` [s] after it (negative: it lands early), and the touchdowns with no such frame
there (missed: the foot hovers or never comes down).

Tracking, between two trajectories on the same frames, over the model's joint centres (free flyer
included): rms_pos_mm (world positions), rms_local_mm (each frame's root position removed) and
rms_aligned_mm (each pose first turned about the vertical and shifted horizontally onto the other
by the closed-form point-cloud fit of Kovar et al. 2002, as the paper's Fig. 6); rms_angle_deg, the
RMS of the actuated joints' rotation differences (`pin.difference`), also per joint; and the % of
frames on which the contact states detected on both agree, per foot.

The judge-compatible variant (`judge_compatible` in the result; `mocap_metrics` for the armature's
own bones) measures skate, penetration, float and the balance checks as skeleton-only tools do: on
the heads and tails of the foot and toe bones, the ground at the 5th percentile of the reference's
lowest bone point, each foot that is down a 9 cm plate from 6 cm behind the ankle to its farthest
bone point; the ZMP is the model's, from the motion low-passed at 6 Hz before differencing, and the
first and last frames (no central difference) are not judged.

What the definitions change, measured on the seven shared clips (raw sources, bench_quality.py):
- points and ground: the plates lie on the sole and reach the toe tip; the bones' points sit in
  the foot (4 cm above the sole at the ball on the Bandai rig). Our ground is the 25th percentile
  of the lowest plate point, so a quarter of the frames dip below it: penetrate 0.6-8.3 mm for
  ours against 0.0-0.1 mm on bones, whose ground is their 5th percentile;
- the projection: q_ref's hinge ankles and toes cannot follow the captured foot's roll and yaw
  (ankle residual 3-13 degrees mean), so q_ref's bone points are 1.3-2.1 cm RMS off the clip's;
  measured on q_ref instead of the clip, float grows from 0.7 to 16.9 mm on the kick;
- ZMP: with the same 6 Hz filter, the rigid-body ZMP and a de Leva point-mass ZMP lie 8-20 mm
  apart (median) on the Bandai rig; the reference's Savitzky-Golay derivatives (0.2 s) smooth more
  and move the ZMP 24-47 mm (median) from the 6 Hz one, which cuts zmp_out by a third to a half
  on the Bandai walks; on the CC rig the point masses put the COM 7-22 cm above our model's; the
  hull of the low plate points instead of the whole plates of the feet down moves it 0-5 points.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from .balance_metrics import (
    G,
    GroundWrench,
    ZmpCheck,
    check_balance,
    ground_wrench,
    lowpassed_derivatives,
    plate_corners,
    zero_moment_point,
)
from .character import SIDES, Character
from .contact_schedule import ContactSchedule, detect_contacts
from .ghost_force import ghost_force
from .inspection import foot_points, frame_trajectories
from .presets import PRESETS_DIR, Field, load_preset
from .reference import tangent_derivatives
from .stable_math import arctan2

METRICS_PRESET = PRESETS_DIR / "metrics" / "default.toml"
SCHEMA: dict[str, Any] = {
    "low_height": Field(float, low=0.0, high=0.5),
    "zmp_tolerance": Field(float, low=0.0, high=0.5),
    "mu": Field(float, low=0.0, high=5.0),
    "ghost_sides": Field(int, low=3, high=32),
    "touchdown_window": Field(float, low=0.0, high=5.0),
    "judge_compatible": {
        "plate_width": Field(float, low=0.0, high=0.5),
        "heel_behind_ankle": Field(float, low=0.0, high=0.5),
        "ground_percentile": Field(float, low=0.0, high=100.0),
        "lowpass_hz": Field(float, low=0.1, high=100.0),
    },
}


def metric_settings(path: str | Path = METRICS_PRESET) -> dict[str, Any]:
    """The checked metric thresholds of the preset at `path`."""
    return load_preset(path, SCHEMA, "metrics")


# -- foot contact, on plain arrays -----------------------------------------------------------------


def foot_skate(points: np.ndarray, ground: float, low: float) -> float:
    """Weighted horizontal slide per frame [m] of foot points (F, P, 3) (see the module doc)."""
    z = points[..., 2] - ground
    both_low = (z[1:] < low) & (z[:-1] < low)
    slide = np.linalg.norm(points[1:, :, :2] - points[:-1, :, :2], axis=2)
    weight = np.clip(2.0 - 2.0 ** (np.minimum(z[1:], z[:-1]) / low), 0.0, 1.0)
    return float((slide * weight * both_low).sum() / max(int(both_low.sum()), 1))


def penetration(points: np.ndarray, ground: float) -> float:
    """Mean over frames of the deepest foot point's depth below the ground [m] (0 when above)."""
    return float(np.maximum(0.0, ground - points[..., 2].min(axis=1)).mean())


def floating(points: np.ndarray, ground: float, down: np.ndarray) -> float:
    """Mean height [m] of the lowest foot point (of points (F, P, 3)) above the ground over the
    frames where `down` (F,) says a foot should touch it; 0 when there is none."""
    if not down.any():
        return 0.0
    return float(np.maximum(0.0, points[down, :, 2].min(axis=1) - ground).mean())


def ground_support(
    forces: np.ndarray,
    positions: np.ndarray,
    ground: float,
    touch: float,
    full: float,
    fps: float,
    jumps: list[int] | tuple[int, ...] = (),
) -> dict[str, float]:
    """Where the ground pushes (see the module doc): forces (F, P, 3) [N, world] acting at positions
    (F, P, 3) [m, world] in frames at `fps`, the ground's height [m], the touch tolerance and the
    force gate's full height above it [m]; `jumps`: frames the state jumped to (re-syncs), whose
    step from the frame before is no slide. All 0 when nothing pushes (a clip in the air)."""
    push = np.maximum(forces[..., 2], 0.0)
    total = float(push.sum())
    keys = ("support_height_mm", "above_touch_pct", "above_full_pct", "slide_mm_s", "slide_above_touch_mm_s")
    if total <= 0.0:
        return dict.fromkeys(keys, 0.0)
    height = positions[..., 2] - ground
    speed = np.zeros(push.shape)
    speed[:-1] = np.linalg.norm(np.diff(positions[..., :2], axis=0), axis=-1) * fps
    moving = push.copy()  # weights of the slides: a frame's push, over its step to the next frame
    moving[-1] = 0.0
    moving[[f - 1 for f in jumps if 0 < f < len(push)]] = 0.0
    above = moving * (height > touch)
    return dict(
        zip(
            keys,
            (
                1000.0 * float((push * np.maximum(height, 0.0)).sum()) / total,
                100.0 * float(push[height > touch].sum()) / total,
                100.0 * float(push[height > full].sum()) / total,
                1000.0 * float((moving * speed).sum()) / max(float(moving.sum()), 1e-12),
                1000.0 * float((above * speed).sum()) / max(float(above.sum()), 1e-12),
            ),
            strict=True,
        )
    )


def touchdown_delays(
    height: np.ndarray, down: np.ndarray, tolerance: float, window: int
) -> tuple[list[int], int]:
    """Per touchdown of `down` (F,) bool (a frame down after one up), the frames from it to the frame
    where the foot lands: the first within `window` frames after it, or before it since the foot was
    last in the air, where `height` (F,) [m above the ground] is at most `tolerance` (a foot down
    through the window before the touchdown counts as `window` early); and how many touchdowns have
    none there."""
    delays, missed = [], 0
    for f in np.flatnonzero(down[1:] & ~down[:-1]) + 1:
        start = max(0, f - window)
        touching = height[start : f + window + 1] <= tolerance
        airborne = np.flatnonzero(~touching[: f - start + 1])  # up to the touchdown
        first = airborne[-1] + 1 if len(airborne) else 0
        landed = np.flatnonzero(touching[first:])
        if len(landed):
            delays.append(int(start + first + landed[0] - f))
        else:
            missed += 1
    return delays, missed


# -- tracking, on plain arrays ---------------------------------------------------------------------


@dataclass
class TrackingSeries:
    """Per-frame RMS over joints [m] of two joint-position trajectories' difference: world
    (`pos`), root removed (`local`), after the vertical alignment (`aligned`); and per frame and
    actuated joint the rotation difference `angle` (F, J) [rad] of joints `joint_names`."""

    pos: np.ndarray
    local: np.ndarray
    aligned: np.ndarray
    angle: np.ndarray
    joint_names: list[str]


def align_vertical(target: np.ndarray, moving: np.ndarray) -> np.ndarray:
    """`moving` (F, J, 3) with each frame's points turned about the vertical and shifted
    horizontally to best fit the same frame's `target` (F, J, 3) in least squares (Kovar et al.
    2002): the rotation angle is atan2(sum a_y b_x - a_x b_y, sum a_x b_x + a_y b_y) over the
    centroid-free horizontal coordinates a of the target and b of the moving points."""
    t_mid = target[..., :2].mean(axis=1, keepdims=True)
    m_mid = moving[..., :2].mean(axis=1, keepdims=True)
    a, b = target[..., :2] - t_mid, moving[..., :2] - m_mid
    sin = np.sum(a[..., 1] * b[..., 0] - a[..., 0] * b[..., 1], axis=1)
    cos = np.sum(a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1], axis=1)
    theta = arctan2(sin, cos)[:, None]
    out = moving.copy()
    out[..., 0] = np.cos(theta) * b[..., 0] - np.sin(theta) * b[..., 1] + t_mid[..., 0]
    out[..., 1] = np.sin(theta) * b[..., 0] + np.cos(theta) * b[..., 1] + t_mid[..., 1]
    return out


def position_errors(reference: np.ndarray, other: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-frame RMS over joints [m] of `other` - `reference` joint positions (F, J, 3), joint 0
    the root: world, root removed, and after `align_vertical` of `other` onto `reference`."""
    d = other - reference
    local = d - d[:, :1]
    aligned = align_vertical(reference, other) - reference
    return tuple(np.sqrt((x**2).sum(axis=2).mean(axis=1)) for x in (d, local, aligned))


def rms(per_frame: np.ndarray) -> float:
    """RMS over frames of per-frame RMS values (= the RMS over frames and joints)."""
    return float(np.sqrt(np.mean(np.square(per_frame)))) if len(per_frame) else 0.0


def jitter(positions: np.ndarray, fps: float) -> float:
    """Mean norm [m/s^3] of the third finite difference of point positions (F, J, 3) at `fps`."""
    if len(positions) < 4:
        return 0.0
    third = positions[3:] - 3 * positions[2:-1] + 3 * positions[1:-2] - positions[:-3]
    return float(np.linalg.norm(third, axis=2).mean() * fps**3)


def contact_agreement(a: ContactSchedule, b: ContactSchedule) -> dict[str, float]:
    """Per foot, % of the common frames on which two schedules agree on whether it is down."""
    n = min(len(a.active), len(b.active))
    return {
        side: 100.0 * float(np.mean(a.foot(side).active[:n] == b.foot(side).active[:n]))
        for side in dict.fromkeys(a.point_feet)
    }


# -- kinematics of the character -------------------------------------------------------------------


def joint_positions(model: pin.Model, q: np.ndarray) -> np.ndarray:
    """(F, J, 3) world positions [m] of the model's joint centres (the free flyer first)."""
    data = model.createData()
    out = np.empty((q.shape[0], model.njoints - 1, 3))
    for f in range(q.shape[0]):
        pin.forwardKinematics(model, data, q[f])
        out[f] = [data.oMi[j].translation for j in range(1, model.njoints)]
    return out


def joint_angle_errors(model: pin.Model, q_ref: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(F, J) rotation difference [rad] per actuated joint (the free flyer excluded): the norm of
    that joint's block of `pin.difference(q_ref, q)`, the angle of the relative rotation."""
    blocks = [(model.idx_vs[j], model.nvs[j]) for j in range(2, model.njoints)]
    out = np.empty((q.shape[0], len(blocks)))
    for f in range(q.shape[0]):
        d = pin.difference(model, q_ref[f], q[f])
        out[f] = [np.linalg.norm(d[i : i + n]) for i, n in blocks]
    return out


def foot_bones(character: Character) -> list[tuple[str, int]]:
    """(side, bone index) of each side's foot bone, then its toe bone when the toe is simulated."""
    out = []
    for side in SIDES:
        for role in ("foot", "toe"):
            seg = next((s for s in character.segments if s.name == f"{side}_{role}"), None)
            if seg is not None:
                out.append((side, seg.bone))
    return out


def bone_points(character: Character, q: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """(F, P, 3) heads and tails [m] of the `foot_bones` as the model moves them along q, and each
    point's side; per side the foot bone's head (the ankle) comes first."""
    model, bones = character.model, foot_bones(character)
    frames = [character.bone_map[character.skeleton.names[b]].frame for _, b in bones]
    lengths = [character.skeleton.lengths[b] * character.scale for _, b in bones]
    data = model.createData()
    out = np.empty((q.shape[0], 2 * len(bones), 3))
    for f in range(q.shape[0]):
        pin.framesForwardKinematics(model, data, q[f])
        for k, (frame, length) in enumerate(zip(frames, lengths, strict=True)):
            placement = data.oMf[frame]
            out[f, 2 * k] = placement.translation
            out[f, 2 * k + 1] = placement.translation + placement.rotation[:, 1] * length
    return out, [side for side, _ in bones for _ in range(2)]


def mocap_bone_points(character: Character, frames: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """`bone_points` of the armature itself, from its bone frames (F, B, 4, 4) in the model world
    (`character.bone_frames`): the clip as captured, before the projection onto the model's joints."""
    bones = foot_bones(character)
    out = np.empty((frames.shape[0], 2 * len(bones), 3))
    for k, (_, b) in enumerate(bones):
        out[:, 2 * k] = frames[:, b, :3, 3]
        out[:, 2 * k + 1] = (
            frames[:, b, :3, 3] + frames[:, b, :3, 1] * character.skeleton.lengths[b] * character.scale
        )
    return out, [side for side, _ in bones for _ in range(2)]


# -- per-frame series and the metrics of one motion ------------------------------------------------


@dataclass
class MotionSeries:
    """What the metrics of one motion are computed from, per frame (F), left foot first.

    `foot_height` (F, 2) lowest plate point above the ground [m]; `foot_speed` (F, 2) horizontal
    speed of the sole's centre [m/s]; `foot_down` (F, 2) contact state (the schedule's, else the
    plate below `low`); `plates` (F, P, 3) plate points [m] and `plate_sides` (P,); `wrench` the
    ground wrench; `zmp` (F, 2) [m]; `polygons` per frame the support points (K, 2) [m];
    `balance` the ZMP and cone checks; `vertical_force` (F,) [N] (from the contact forces when
    given, `force_source` says which); `body_weight` [N]; `joints` (F, J, 3) joint positions [m];
    v, a (F, nv) the velocities and accelerations the balance was computed from."""

    fps: float
    ground: float
    foot_height: np.ndarray
    foot_speed: np.ndarray
    foot_down: np.ndarray
    plates: np.ndarray
    plate_sides: list[str]
    wrench: GroundWrench
    zmp: np.ndarray
    polygons: list[np.ndarray]
    balance: ZmpCheck
    vertical_force: np.ndarray
    force_source: str
    body_weight: float
    joints: np.ndarray
    v: np.ndarray
    a: np.ndarray


def motion_series(
    character: Character,
    q: np.ndarray,
    fps: float,
    schedule: ContactSchedule | None = None,
    contact_forces: np.ndarray | None = None,
    settings: dict | None = None,
) -> MotionSeries:
    """The per-frame series of configurations q (F, nq) at `fps`. `contact_forces`: world ground
    forces [N], (F, 3) in total or (F, ..., 3) per point, summed for the vertical force."""
    settings = settings or metric_settings()
    model, ground, low = character.model, character.ground_height, settings["low_height"]
    frames, _, feet = foot_points(character)
    soles = [character.feet[side].sole.frame for side in SIDES]
    tracks = frame_trajectories(model, q, frames + soles)
    plates, sole = tracks[:, : len(frames)], tracks[:, len(frames) :]
    side_cols = [np.array([f == side for f in feet]) for side in SIDES]
    height = np.column_stack([plates[:, cols, 2].min(axis=1) - ground for cols in side_cols])
    speed = np.linalg.norm(np.gradient(sole[..., :2], axis=0), axis=2) * fps if len(q) > 1 else 0 * height
    if schedule is not None:
        if len(schedule.active) < len(q):
            raise ValueError(f"the schedule has {len(schedule.active)} frames, the motion {len(q)}")
        down = np.column_stack([schedule.foot(side).active[: len(q)] for side in SIDES])
    else:
        down = height < low
    v, a = tangent_derivatives(model, q, fps, **character.settings["reference"])
    wrench = ground_wrench(model, q, v, a)
    zmp = zero_moment_point(wrench.com, wrench.force, wrench.torque, ground)
    contact = plates[..., 2] - ground < low
    polygons = [plates[f, contact[f], :2] for f in range(len(q))]
    balance = check_balance(zmp, wrench.force, polygons, settings["mu"], settings["zmp_tolerance"])
    vertical = wrench.force[:, 2] if contact_forces is None else _vertical(contact_forces, len(q))
    return MotionSeries(
        fps=float(fps),
        ground=ground,
        foot_height=height,
        foot_speed=speed,
        foot_down=down,
        plates=plates,
        plate_sides=feet,
        wrench=wrench,
        zmp=zmp,
        polygons=polygons,
        balance=balance,
        vertical_force=vertical,
        force_source="COM acceleration" if contact_forces is None else "contact forces",
        body_weight=pin.computeTotalMass(model) * G,
        joints=joint_positions(model, q),
        v=v,
        a=a,
    )


def motion_metrics(
    character: Character,
    q: np.ndarray,
    fps: float,
    schedule: ContactSchedule | None = None,
    q_ref: np.ndarray | None = None,
    settings: dict | None = None,
    full: bool = True,
) -> dict[str, Any]:
    """The metrics of one motion (see the module doc) as a JSON-ready dict [mm, %, m/s^3].

    `schedule`: the reference's contact schedule (any points, read per foot); it says where the
    float is measured and which feet carry the ghost force. `q_ref`: the reference
    q was made from (default q itself); without a schedule its own low frames say where a foot is
    down, and it gives the judge-compatible variant its ground. `full` False: the foot-contact and
    balance figures only (no ghost force, jitter or judge-compatible variant).
    """
    settings = settings or metric_settings()
    series = motion_series(character, q, fps, schedule, settings=settings)
    return _metrics_of(character, q, series, schedule, q if q_ref is None else q_ref, settings, full)


def compare_metrics(
    character: Character, q_ref: np.ndarray, q: np.ndarray, fps: float, full: bool = True
) -> dict[str, Any]:
    """Tracking error of q against q_ref on their common frames (see the module doc); the contact
    states are those `detect_contacts` finds on each one's plate points. `full` False: the joint
    position errors only (no angles, no contact agreement)."""
    n = min(len(q_ref), len(q))
    tracking = tracking_series(character, q_ref[:n], q[:n], angles=full)
    out: dict[str, Any] = {
        "frames": n,
        "rms_pos_mm": 1000.0 * rms(tracking.pos),
        "rms_local_mm": 1000.0 * rms(tracking.local),
        "rms_aligned_mm": 1000.0 * rms(tracking.aligned),
    }
    if not full:
        return out
    schedules = [_own_schedule(character, x[:n], fps) for x in (q_ref, q)]
    per_joint = np.sqrt(np.mean(tracking.angle**2, axis=0)) if n else np.zeros(len(tracking.joint_names))
    out["rms_angle_deg"] = float(np.degrees(np.sqrt(np.mean(tracking.angle**2)))) if n else 0.0
    names = tracking.joint_names
    out["rms_angle_per_joint_deg"] = dict(zip(names, np.degrees(per_joint).tolist(), strict=True))
    out["contact_agreement_pct"] = contact_agreement(*schedules)
    return out


def tracking_series(
    character: Character, q_ref: np.ndarray, q: np.ndarray, angles: bool = True
) -> TrackingSeries:
    """Per-frame tracking errors of q against q_ref (same frames) on the model's joints (`angles`
    False: the positions only, `angle` (F, 0) and no joint names)."""
    model = character.model
    pos, local, aligned = position_errors(joint_positions(model, q_ref), joint_positions(model, q))
    if not angles:
        return TrackingSeries(pos, local, aligned, np.zeros((len(q), 0)), [])
    angle = joint_angle_errors(model, q_ref, q)
    return TrackingSeries(pos, local, aligned, angle, list(model.names[2:]))


def before_after(
    character: Character,
    q_ref: np.ndarray,
    q_sim: np.ndarray,
    fps: float,
    schedule: ContactSchedule | None,
    settings: dict | None = None,
    full: bool = True,
) -> dict[str, dict[str, Any]]:
    """{"before": metrics of q_ref, "after": of q_sim, "tracking": q_sim against q_ref}, all on
    the frames both have; the float of both is measured where the reference has a foot down.
    `full` False: the figures a summary shows (see `motion_metrics`, `compare_metrics`), at about
    half the cost."""
    settings = settings or metric_settings()
    n = min(len(q_ref), len(q_sim))
    cut = None if schedule is None else _first_frames(schedule, n)
    ref, sim = q_ref[:n], q_sim[:n]
    return {
        "before": motion_metrics(character, ref, fps, cut, settings=settings, full=full),
        "after": motion_metrics(character, sim, fps, cut, q_ref=ref, settings=settings, full=full),
        "tracking": compare_metrics(character, ref, sim, fps, full=full),
    }


def _metrics_of(
    character: Character,
    q: np.ndarray,
    series: MotionSeries,
    schedule: ContactSchedule | None,
    q_ref: np.ndarray,
    settings: dict,
    full: bool = True,
) -> dict[str, Any]:
    ground, low, fps = series.ground, settings["low_height"], series.fps
    plates, frames = series.plates, foot_points(character)[0]
    if schedule is not None:
        down = series.foot_down.any(axis=1)
    else:
        ref_plates = plates if q_ref is q else frame_trajectories(character.model, q_ref, frames)
        down = ref_plates[..., 2].min(axis=1) - ground < low
    out: dict[str, Any] = {
        "frames": len(q),
        "fps": fps,
        "skate_mm": 1000.0 * foot_skate(plates, ground, low),
        "penetrate_mm": 1000.0 * penetration(plates, ground),
        "float_mm": 1000.0 * floating(plates, ground, down),
        **series.balance.percentages(),
        "support_frames": int(series.balance.support.sum()),
    }
    if not full:
        return out
    if schedule is not None:
        ghost_points = series.foot_down[:, [SIDES.index(side) for side in series.plate_sides]]
    else:
        ghost_points = _own_schedule(character, q, fps).active
    mu, sides = settings["mu"], settings["ghost_sides"]
    ghost = ghost_force(character.model, q, series.v, series.a, frames, ghost_points, mu, sides)
    out["ghost_median_pct"] = float(np.median(ghost.percent))
    out["ghost_p95_pct"] = float(np.percentile(ghost.percent, 95))
    out["jitter_m_s3"] = jitter(series.joints, fps)
    points, sides = bone_points(character, q)
    ref_points = points if q_ref is q else bone_points(character, q_ref)[0]
    wrench = _judge_wrench(character, q, fps, settings)
    out["judge_compatible"] = judge_compatible_metrics(points, sides, ref_points, wrench, settings)
    return out


def judge_compatible_metrics(
    points: np.ndarray, sides: list[str], ref_points: np.ndarray, wrench: GroundWrench, settings: dict
) -> dict[str, float]:
    """Skate, penetration, float and balance of foot-bone points (F, P, 3) (per side the ankle
    first) with the judge's ground and plates, the ground and the down frames taken from the
    reference's `ref_points` (F, P, 3); ZMP and forces from `wrench` (see the module doc)."""
    jc, low = settings["judge_compatible"], settings["low_height"]
    ground = float(np.percentile(ref_points[..., 2].min(axis=1), jc["ground_percentile"]))
    down = ref_points[: len(points), :, 2].min(axis=1) - ground < low
    columns = [[k for k, s in enumerate(sides) if s == side] for side in dict.fromkeys(sides)]
    polygons = [np.zeros((0, 2))] * len(points)
    for f in range(1, len(points) - 1):  # the end frames have no central difference: not judged
        corners = [
            plate_corners(
                points[f, cols[0], :2], points[f, cols, :2], jc["plate_width"], jc["heel_behind_ankle"]
            )
            for cols in columns
            if points[f, cols, 2].min() - ground < low
        ]
        if corners:
            polygons[f] = np.concatenate(corners)
    zmp = zero_moment_point(wrench.com, wrench.force, wrench.torque, ground)
    balance = check_balance(zmp, wrench.force, polygons, settings["mu"], settings["zmp_tolerance"])
    return {
        "ground_m": ground,
        "skate_mm": 1000.0 * foot_skate(points, ground, low),
        "penetrate_mm": 1000.0 * penetration(points, ground),
        "float_mm": 1000.0 * floating(points, ground, down),
        **balance.percentages(),
    }


def mocap_metrics(
    character: Character, frames: np.ndarray, q_ref: np.ndarray, fps: float, settings: dict | None = None
) -> dict[str, float]:
    """The judge-compatible metrics of the clip as captured: foot-bone points from the armature's
    bone frames (F, B, 4, 4) (`character.bone_frames`), ZMP from the reference q_ref (F, nq)."""
    settings = settings or metric_settings()
    points, sides = mocap_bone_points(character, frames)
    return judge_compatible_metrics(
        points, sides, points, _judge_wrench(character, q_ref, fps, settings), settings
    )


def _judge_wrench(character: Character, q: np.ndarray, fps: float, settings: dict) -> GroundWrench:
    v, a = lowpassed_derivatives(character.model, q, fps, settings["judge_compatible"]["lowpass_hz"])
    return ground_wrench(character.model, q, v, a)


def _own_schedule(character: Character, q: np.ndarray, fps: float) -> ContactSchedule:
    """The contact schedule detected on q's own plate points."""
    frames, names, feet = foot_points(character)
    positions = frame_trajectories(character.model, q, frames)
    return detect_contacts(positions, fps, names, feet, ground=character.ground_height)


def _first_frames(schedule: ContactSchedule, n: int) -> ContactSchedule:
    return ContactSchedule(schedule.active[:n], schedule.point_names, schedule.point_feet, schedule.fps)


def _vertical(contact_forces: np.ndarray, n: int) -> np.ndarray:
    forces = np.asarray(contact_forces, dtype=float)
    if forces.shape[0] != n or forces.shape[-1] != 3:
        raise ValueError(f"contact forces must be (frames={n}, ..., 3), got {forces.shape}")
    return forces.reshape(n, -1, 3)[..., 2].sum(axis=1)
