"""The balance planner: IPC and LQR (Riccati, stability, preprocessing fit), leg IK, the planned
reference (planted feet held, the body carried by its stance foot) and whole clips with it on."""

import numpy as np
import pinocchio as pin
import pytest
import scipy.linalg
from bench_push import direction, push_frame, pushed, resyncs_after, walk
from conftest import MOCAP_DIR

from foot_contact_physics.core.footstep_planner import carrying_weights, load_planner_settings
from foot_contact_physics.core.ipc import (
    IPC,
    LQRWeights,
    com_of,
    desired_velocities,
    error_model,
    lqr_gain,
    zero_order_hold,
)
from foot_contact_physics.core.leg_ik import LegIK
from foot_contact_physics.core.pipeline import Cleaner, CleanSettings
from foot_contact_physics.core.procedural_walk import procedural_walk

SETTINGS = load_planner_settings()
FACING = LQRWeights(**SETTINGS["facing"])
LATERAL = LQRWeights(**SETTINGS["lateral"])


@pytest.mark.parametrize("length", [0.4, 0.9, 1.2])
def test_lqr_gain_solves_the_riccati_equation_and_stabilises(length):
    dt = 1 / 30
    a, b = zero_order_hold(*error_model(length), dt)
    w = FACING
    q, r = np.diag([w.theta, w.velocity, w.theta_rate]), np.array([[w.control]])
    p = scipy.linalg.solve_discrete_are(a, b, q, r)
    k = lqr_gain(length, dt, w)
    residual = a.T @ p @ a - p - a.T @ p @ b @ k + q  # the DARE with K = (R + B'PB)^-1 B'PA
    assert np.abs(residual).max() < 1e-6 * np.abs(p).max()
    assert np.abs(np.linalg.eigvals(a - b @ k)).max() < 0.99  # closed loop strictly stable
    assert k[0, 0] < 0  # the cart accelerates towards the lean (u = -K e)


def walk_com(n: int, fps: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A walking COM: 1.2 m/s along a path that turns 90 degrees, swaying 3 cm sideways."""
    t = np.arange(n) / fps
    yaw = 0.5 * np.pi * np.clip((t - 2.0) / 1.0, 0.0, 1.0)
    heading = np.stack([np.cos(yaw), np.sin(yaw)], axis=1)
    lateral = np.stack([-heading[:, 1], heading[:, 0]], axis=1)
    path = np.cumsum(1.2 * heading / fps, axis=0)
    com = path + 0.03 * np.sin(np.pi * t / 0.55)[:, None] * lateral
    return com, np.gradient(com, 1 / fps, axis=0), heading


def test_preprocessing_makes_the_pendulum_follow_the_com():
    fps, n = 30.0, 180
    com, velocity, heading = walk_com(n, fps)
    lengths = np.full(n, 0.95)
    ipc = IPC(1 / fps, FACING, LATERAL)
    args = (ipc, com, velocity, lengths, heading, np.zeros(n, bool), SETTINGS["smoothness"])
    track = desired_velocities(*args)
    error = np.linalg.norm(com_of(track.states, lengths) - com, axis=1)
    assert error.mean() < 0.002 and error.max() < 0.01  # [m]
    # the closed-loop dynamics hold between the fitted states
    for k in range(n - 1):
        m, b = ipc.transition(lengths[k], heading[k])
        assert np.allclose(track.states[k + 1], m @ track.states[k] + b @ track.desired[k], atol=1e-8)
    # windows chained at their states fit as well as one window over the clip
    chained = desired_velocities(*args, window=70, overlap=20)
    chained_error = np.linalg.norm(com_of(chained.states, lengths) - com, axis=1)
    assert chained_error.max() < 0.01


@pytest.mark.parametrize("axis", [0, 1])
def test_a_pushed_pendulum_steps_ahead_and_recovers_its_velocity(axis):
    """A velocity kick of 0.5 m/s: the cart (where the feet go) runs ahead of the COM to catch it,
    and the LQR brings the velocity back to the desired one."""
    fps, n = 30.0, 90
    ipc = IPC(1 / fps, FACING, LATERAL)
    z = np.zeros(8)
    z[6 + axis] = 0.5 / 0.95  # lean rate: COM velocity 0.5 m/s, cart at rest
    heading = np.tile([1.0, 0.0], (n, 1))
    rolled = ipc.rollout(z, np.zeros((n, 2)), *ipc.transitions(np.full(n, 0.95), heading, np.zeros(n, bool)))
    cart, com = rolled[:, axis], com_of(rolled, 0.95)[:, axis]
    assert cart[10] > com[10] > 0  # the step lands beyond the COM, in the push's direction
    assert abs(rolled[-1, 4 + axis]) < 0.05 * 0.5  # velocity recovered within 3 s
    assert np.abs(rolled[:, 2 + axis]).max() < 0.3  # lean stays small [rad]


def test_carrying_weights_follow_single_and_double_support():
    left = np.array([1, 1, 1, 1, 0, 0, 0, 1, 1], bool)
    right = np.array([0, 0, 1, 1, 1, 1, 0, 0, 0], bool)
    w = carrying_weights(left, right)
    assert np.all(w[:2] == 1.0) and np.all(w[4:6] == 0.0) and np.all(w[7:] == 1.0)
    assert 0.0 < w[2] < w[1] and w[3] < w[2]  # double support hands the body over
    assert w[6] == 0.0  # flight holds the last single support


@pytest.fixture(scope="module")
def demo_cleaner():
    """The project's walk with a pivot turn and deliberate skate (feet slide 0.2 m/s per m/s)."""
    return Cleaner(procedural_walk(seconds=4.0), CleanSettings())


def test_leg_ik_reaches_moved_feet_and_leaves_the_rest(demo_cleaner):
    ch, ref = demo_cleaner.character, demo_cleaner.reference
    model = ch.model
    feet = {side: ch.segment(f"{side}_foot").frame_id for side in ("left", "right")}
    hips = {side: model.getJointId(f"{side}_hip") for side in ("left", "right")}
    ik = LegIK(
        model,
        feet,
        hips,
        orientation_weight=0.05,
        height_weight=1.0,
        damping=0.005,
        singular_value=0.0,
        singular_damping=0.0,
        iterations=10,
    )
    q0 = ref.q[40]
    targets = ik.placements(q0)
    targets["left"].translation += np.array([0.04, 0.03, 0.02])
    targets["right"].translation += np.array([-0.03, -0.02, 0.0])
    q = ik.solve(q0, targets)
    reached = ik.placements(q)
    for side in feet:
        assert np.linalg.norm(reached[side].translation - targets[side].translation) < 1e-3
        assert np.linalg.norm(pin.log3(reached[side].rotation.T @ targets[side].rotation)) < 0.1
    moved = np.flatnonzero(np.abs(pin.difference(model, q0, q)) > 1e-12)
    legs = np.concatenate([ik.columns[side] for side in feet])
    assert set(moved) <= set(legs)  # pelvis, spine and arms untouched


def test_planned_stance_feet_stay_planted_on_a_skating_reference(demo_cleaner):
    """The mocap's planted feet slide; the planned ones must not: the pivot point the plan holds
    (its target: the mocap's pivot moved by the plan's foot shift) stays still. (The leg IK puts the
    legs on it where they reach: test_leg_ik_reaches_moved_feet_and_leaves_the_rest.)"""
    sim = demo_cleaner.simulation
    planner = sim.planner
    n = demo_cleaner.reference.n_frames
    checked = 0
    while not sim.done:
        sim.step()  # frame by frame: a rewind goes back and plans the frames again
    for i, side in enumerate(("left", "right")):
        down = planner.foot_down[side]
        starts = np.flatnonzero(np.diff(down.astype(int)) == 1) + 1
        for start in starts:
            stop = start + np.argmin(down[start:]) if not down[start:].all() else n
            if stop - start < 6 or start < 2 or any(start - 2 <= r <= stop for r in sim.result.resynced):
                continue  # a re-sync restarts the plan from the mocap
            turn = planner.feet_ref[side][start].rotation.T @ planner.feet_ref[side][stop - 1].rotation
            if np.linalg.norm(pin.log3(turn)) > np.radians(20):
                continue  # the pivot turn: see test_pivot_turn_stance_follows_the_mocap_at_the_slide_cap
            frames = range(start + 1, stop - 1)
            pivot = planner.pivots_ref[frames, i]
            k = planner.record.pivot[frames, i]  # the held pivot per frame
            held = pivot[np.arange(len(k)), k, :2] + planner.record.foot_shift[frames, i]
            same = k[1:] == k[:-1]  # the same pivot from one frame to the next
            held_steps = np.linalg.norm(np.diff(held, axis=0), axis=1)[same]
            mocap_steps = np.linalg.norm(np.diff(pivot[np.arange(len(k)), k, :2], axis=0), axis=1)[same]
            if mocap_steps.sum() < 0.02:
                continue
            checked += 1
            assert np.median(held_steps) < 5e-4, (side, start)  # [m per frame]
            assert held_steps.sum() < mocap_steps.sum() / 2, (side, start)
    assert checked >= 3  # stances where the mocap skates more than 2 cm


def test_a_case_without_pivots_plans_planted_feet_at_their_landing_heading(demo_cleaner):
    """Case 2 lets no loaded foot turn: each planted foot's target keeps the heading it landed with
    (the mocap's foot heading plus the plan's turn is constant through the stance), the pivot turn
    is held back in full, and the foot turns back to the mocap's over its swing. Case 1 (the
    fixture) never turns a target."""
    demo_cleaner.simulation.advance(demo_cleaner.reference.n_frames)
    assert not demo_cleaner.simulation.planner.record.foot_turn.any()
    cleaner = Cleaner(procedural_walk(seconds=4.0), CleanSettings(case="case2"))
    sim = cleaner.simulation
    sim.advance(cleaner.reference.n_frames)
    planner, n = sim.planner, cleaner.reference.n_frames
    assert not planner.record.retimed  # the plan's frames are the mocap's (the foot clock is identity)
    turn = planner.record.foot_turn
    largest = 0.0
    for i, side in enumerate(("left", "right")):
        down = planner.foot_down[side]
        starts = np.flatnonzero(np.diff(down.astype(int)) == 1) + 1
        for start in starts:
            stop = start + np.argmin(down[start:]) if not down[start:].all() else n
            resyncs = [r for r in sim.result.resynced if start - 2 <= r]
            end = min([stop, *resyncs])  # a re-sync restarts the plan from the mocap
            if end - start < 2:
                continue
            held = planner.foot_heading[start:end, i] + turn[start:end, i]
            assert np.ptp(held) < 1e-9, (side, start)
            largest = max(largest, float(np.abs(turn[end - 1, i])))
            nxt = stop + np.argmax(down[stop:]) if down[stop:].any() else None
            if end == stop and nxt is not None and nxt - stop >= 4 and not any(r <= nxt for r in resyncs):
                # turned back over the swing: what is left at touchdown is a small part of it
                assert abs(turn[nxt - 1, i]) <= 0.1 * abs(turn[stop - 1, i]) + 1e-9, (side, stop)
    assert largest > np.radians(60)  # the pivot turn's stance was held against the mocap's turn
    held = cleaner.result().report(metrics=False)["held_headings_deg"]  # what the user is told
    assert held["left"] == pytest.approx(np.degrees(np.abs(turn[:, 0]).max()), abs=0.05) and held["left"] > 60
    assert demo_cleaner.result().report(metrics=False)["held_headings_deg"] is None  # Case 1 holds none


def test_the_swing_clearance_is_gone_its_lead_before_touchdown(demo_cleaner):
    """The generated walk's swinging feet come within the clearance of the floor in their last two
    frames before a touchdown, and are lifted there by default; with a lead of one frame the lift
    is gone in the last frame and smaller in the one before (the ramp ends a frame earlier)."""
    planner = demo_cleaner.simulation.planner
    down = planner.foot_down["left"]
    f = int((np.flatnonzero(down[1:] & ~down[:-1]) + 1)[1])
    before = [planner._lift_height("left", 0, k) for k in (f - 2, f - 1)]
    saved = planner.settings
    planner.settings = {**saved, "clearance_lead": 1 / demo_cleaner.reference.fps}
    try:
        led = [planner._lift_height("left", 0, k) for k in (f - 2, f - 1)]
    finally:
        planner.settings = saved
    assert min(before) > 0.005  # [m]
    assert led[1] == 0.0 and 0.0 < led[0] < before[0]


def test_planner_switch_chooses_pure_tracking():
    motion = procedural_walk(seconds=1.0)
    off = Cleaner(motion, CleanSettings(planner=False))
    on = Cleaner(motion, CleanSettings())
    assert off.simulation.planner is None and on.simulation.planner is not None
    for cleaner in (off, on):
        cleaner.advance(20)
    assert not np.allclose(off.simulation.q, on.simulation.q)


def shared_clip_cleaner(name: str, **settings) -> Cleaner:
    """A Cleaner (default settings, but `settings`) of the shared mocap clip `name`; skips when bpy or
    it is absent."""
    bpy_io = pytest.importorskip("foot_contact_physics.addon.scene_import")
    path = MOCAP_DIR / name
    if not path.is_file():
        pytest.skip(f"mocap clip not found: {path}")
    from foot_contact_physics.addon.action_io import read_motion

    return Cleaner(read_motion(bpy_io.load_armature(path)), CleanSettings(**settings))


def test_the_kick_stands_through_its_spins(tmp_path):
    """The kick's stance foot spins at up to 19 rad/s. With its yaw row lighter while it spins faster
    than `spin_from` (presets/qp), its contacts turn it on the floor and the whole clip runs without a
    re-sync, a fall or a failed step; the same clean with the yaw row at full weight (the preset's
    spin_yaw_share = 1) falls in its first kick's spin (frames 70-76) and re-syncs."""
    cleaner = shared_clip_cleaner("bandai_1_kick_normal_001.bvh")
    cleaner.advance(cleaner.reference.n_frames)
    result = cleaner.simulation.result
    assert result.resynced == [] and result.falls == [] and result.failed == []
    (tmp_path / "qp.toml").write_text('based_on = "default"\n[end_effectors]\nspin_yaw_share = 1.0\n')
    (tmp_path / "sim.toml").write_text('based_on = "default"\nqp = "qp.toml"\n')
    held = shared_clip_cleaner("bandai_1_kick_normal_001.bvh", simulation=str(tmp_path / "sim.toml"))
    held.advance(held.reference.n_frames)
    assert held.simulation.result.falls and 60 <= min(held.simulation.result.resynced) <= 90


@pytest.mark.parametrize("clip", ["bandai_1_walk_normal_001.bvh", "bandai_2_walk-turn-left_normal_001.bvh"])
def test_walks_run_without_resyncs_with_the_planner(clip):
    cleaner = shared_clip_cleaner(clip)
    cleaner.advance(cleaner.reference.n_frames)
    result = cleaner.simulation.result
    assert result.resynced == [] and result.falls == [] and result.failed == []
    landings = cleaner.simulation.planner.record.landings
    assert len(landings) >= 3


def test_pivot_turn_stance_follows_the_mocap_at_the_slide_cap(demo_cleaner):
    """Known gap: in the pivot turn the mocap turns the foot about its ball while its heel is lower,
    so the heel is held and the target is dragged at the planner's slide cap (max_slide_speed)."""
    sim, planner = demo_cleaner.simulation, demo_cleaner.simulation.planner
    sim.advance(demo_cleaner.reference.n_frames)
    fps, cap = demo_cleaner.reference.fps, planner.settings["max_slide_speed"]
    change = np.linalg.norm(np.diff(planner.record.foot_shift, axis=0), axis=2) * fps  # [m/s]
    stance = np.stack([planner.foot_down[s][1:] & planner.foot_down[s][:-1] for s in ("left", "right")], 1)
    resynced = np.zeros(len(change), bool)
    for f in sim.result.resynced:  # the plan restarts from the mocap there
        resynced[max(f - 2, 0) : f + 2] = True
    assert change[stance & ~resynced[:, None]].max() <= cap + 1e-9


def test_a_sideways_push_is_caught_by_an_adjusted_step():
    """20 N s to the left (70 kg: 0.29 m/s) as the left foot lifts (bench/bench_push.py's test): with
    the planner the left foot lands further left and the walk goes on to the clip's end without a
    re-sync the unpushed walk does not have; pure tracking falls within the second. (From 30 N s on,
    the issue's 40 among them, the body leaves the mocap's path while it steps and falls within the
    second, the other way: the step after the catching one lands short of the body swinging back;
    docs/findings.md, "Balance terms and capture steps".)"""
    motion = walk(None)
    frame = push_frame(motion)
    left = direction(motion, frame, sideways=True)
    unpushed = resyncs_after(motion, True, frame, 0.0 * left, to_end=True)
    assert resyncs_after(motion, True, frame, 20.0 * left, to_end=True) <= unpushed
    sim = pushed(motion, True, frame, 20.0 * left).simulation
    landing = next(d for d in sim.planner.record.landings if d["side"] == "left" and d["frame"] > frame)
    shift = sim.planner.record.foot_shift[landing["frame"], 0]
    assert shift @ left[:2] > 0.05  # the step moved more than 5 cm the way of the push
    pure = resyncs_after(motion, None, frame, 20.0 * left)
    assert not pure <= resyncs_after(motion, None, frame, 0.0 * left)  # pure tracking falls


def test_the_default_recovers_from_a_sideways_push_by_stepping_to_the_capture_point():
    """20 N s to the left as the left foot lifts: by default (the QP's balance terms, and sideways
    landings aimed at the predicted capture point) the walk goes on to the clip's end without a
    re-sync the unpushed walk does not have, where `--simulation paper` (the paper's objective and
    IPC steps) ends in a drift undone; the default's left foot lands further out (9.2 cm against
    2.1 when measured)."""
    motion = walk(None)
    frame = push_frame(motion)
    left = direction(motion, frame, sideways=True)
    landed = {}
    for simulation in ("default", "paper"):
        unpushed = resyncs_after(motion, True, frame, 0.0 * left, to_end=True, simulation=simulation)
        after = resyncs_after(motion, True, frame, 20.0 * left, to_end=True, simulation=simulation)
        assert (after <= unpushed) == (simulation == "default"), simulation
        sim = pushed(motion, True, frame, 20.0 * left, simulation).simulation
        assert sim.planner.settings["capture_lateral"] == (1.0 if simulation == "default" else 0.0)
        touchdown = next(d for d in sim.planner.record.landings if d["side"] == "left" and d["frame"] > frame)
        landed[simulation] = sim.planner.record.foot_shift[touchdown["frame"], 0] @ left[:2]
    assert landed["default"] > landed["paper"] + 0.03  # at least 3 cm further the way of the push


def test_a_forward_push_is_recovered_from_to_the_clips_end():
    """40 N s forward as the left foot lifts: the walk goes on to the clip's end (2.4 s more)
    without a re-sync that the unpushed walk does not have, with the planner and without it."""
    motion = walk(None)
    frame = push_frame(motion)
    forward = direction(motion, frame, sideways=False)
    for planner in (True, False):
        unpushed = resyncs_after(motion, planner, frame, 0.0 * forward, to_end=True)
        assert resyncs_after(motion, planner, frame, 40.0 * forward, to_end=True) <= unpushed


def test_a_much_shorter_stride_lands_earlier_at_the_mocap_swing_speed():
    """60 N s forward 4 frames after the left foot lifts: the sped-up body plans the left foot's next
    stride more than `trigger` of the mocap's step shorter, so its touchdown moves earlier, in the
    planner's schedule and the simulation's, its swing warped onto the shorter duration; a reset
    before it undoes the move. (It changes none of the shared clips. The push is made under the
    `paper` preset: with the default's balance terms and capture steps no forward push of 40-80 N s
    0-10 frames after the lift retimes a step.)"""
    motion = walk(None)
    frame = push_frame(motion) + 4
    impulse = 60.0 * direction(motion, frame, sideways=False)
    cleaner = pushed(motion, True, frame, impulse, simulation="paper")
    sim, planner = cleaner.simulation, cleaner.simulation.planner
    while not cleaner.done:
        cleaner.advance(50)
    moved = planner.record.retimed[0]
    listed = cleaner.result().report(metrics=False)["retimed_steps"][0]  # what the user is told
    touchdown = moved.touchdown + motion.frame_start
    assert listed == {"touchdown": touchdown, "side": "left", "frames": moved.frames}
    assert moved.side == "left" and moved.frames < 0
    new = moved.touchdown + moved.frames
    down = planner.foot_down["left"]
    assert down[new : moved.touchdown + 1].all() and not down[new - 1]
    columns = [k for k, p in enumerate(sim.layout.points) if p.foot == "left"]
    assert np.array_equal(sim.active[:, columns].any(axis=1), down)
    clock = planner._clock["left"][moved.lift : new + 1]
    assert clock[0] == moved.lift and clock[-1] == moved.touchdown and np.all(np.diff(clock) > 0)
    planner.reset(moved.lift)
    assert planner.record.retimed == [] and not planner.foot_down["left"][new]
    assert not sim.active[new, columns].any()


def test_a_straight_stance_leg_is_planned_without_swinging():
    """The kick's left leg stands straight while the planner holds the foot 4-5 cm from the mocap's
    (frames 40-50): the IK cannot reach there along the leg's length. The plan's leg joints must
    move about as smoothly as the mocap's (plain damped least squares swung the hip and ankle by
    30-50 degrees in one frame)."""
    cleaner = shared_clip_cleaner("bandai_1_kick_normal_001.bvh")
    sim, model, ref = cleaner.simulation, cleaner.character.model, cleaner.reference
    cols = sim.planner.ik.columns["left"]
    plans = {}
    while sim.frame < 56:
        sim.step()
        plans[sim.frame] = sim.planner.current()[0].copy()
    assert not any(f < 56 for f in sim.result.resynced)  # one pass over the frames
    shift = np.linalg.norm(sim.planner.record.foot_shift[40:50, 0], axis=1)
    assert shift.max() > 0.03  # the held foot is well away from the mocap's
    worst = 0.0
    for f in range(30, 55):
        planned = np.abs(pin.difference(model, plans[f], plans[f + 1])[cols]).max()
        mocap = np.abs(pin.difference(model, ref.q[f], ref.q[f + 1])[cols]).max()
        worst = max(worst, planned - mocap)
    assert np.degrees(worst) < 8.0
