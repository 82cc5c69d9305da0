"""The generated clip has what the demo promises: a pivot turn, foot skate, sinking and floating."""

import numpy as np

from foot_contact_physics.core.procedural_walk import SOLE, _Gait, procedural_walk


def foot_track(motion, bone):
    return motion.world_heads()[:, motion.skeleton.index(bone)]


def test_walk_turns_left_by_the_requested_angle():
    motion = procedural_walk(fps=30.0, seconds=6.0, turn_deg=90.0)
    hips = foot_track(motion, "Hips")
    start = hips[20] - hips[0]
    end = hips[-1] - hips[-21]
    turn = np.degrees(np.arctan2(np.cross(start[:2], end[:2]), start[:2] @ end[:2]))
    assert 80.0 < turn < 100.0
    assert motion.n_frames == 180 and motion.fps == 30.0


def test_walk_has_deliberate_foot_artifacts():
    motion = procedural_walk(skate=0.2)
    toes = np.stack([foot_track(motion, "LeftToeBase"), foot_track(motion, "RightToeBase")], 1)
    low = toes[..., 2] - SOLE < 0.03
    slide = np.linalg.norm(np.diff(toes[..., :2], axis=0), axis=-1)[low[1:] & low[:-1]]
    assert np.median(slide) * motion.fps > 0.05  # m/s: a planted toe that should not move does
    sole = toes[..., 2].min(axis=1) - SOLE
    assert sole.min() < -0.005 and sole.max() > 0.005  # sinks below and floats above the ground


def test_no_skate_setting_reduces_the_slide():
    def slide(skate):
        motion = procedural_walk(skate=skate)
        toe = foot_track(motion, "LeftToeBase")
        low = toe[:, 2] - SOLE < 0.03
        return np.linalg.norm(np.diff(toe[:, :2], axis=0), axis=1)[low[1:] & low[:-1]].mean()

    assert slide(0.0) < slide(0.4)


def test_clean_walk_pivots_on_the_ball_of_a_planted_foot():
    motion = procedural_walk(skate=0.0, sink=0.0, turn_deg=90.0)
    heads = motion.world_heads()
    names = motion.skeleton.names
    ankle, ball = heads[:, names.index("LeftFoot")], heads[:, names.index("LeftToeBase")]
    yaw = np.unwrap(np.arctan2(ankle[:, 0] - ball[:, 0], ankle[:, 1] - ball[:, 1]))
    planted = ankle[:, 2] < ankle[:, 2].min() + 1e-6
    turning = int(np.argmax(np.abs(np.diff(yaw))))
    assert planted[turning] and planted[turning + 1]
    # the stance around the fastest turn: consecutive planted frames
    lo, hi = turning, turning + 1
    while lo > 0 and planted[lo - 1]:
        lo -= 1
    while hi < len(planted) - 1 and planted[hi + 1]:
        hi += 1
    assert np.degrees(abs(yaw[hi] - yaw[lo])) > 85.0
    assert np.ptp(ball[lo : hi + 1], axis=0).max() < 1e-6  # the ball does not slide


def test_the_body_leans_back_as_it_slows_into_the_turn_and_forward_as_it_walks_off():
    """The pelvis moves as a linear inverted pendulum whose ZMP (x - h/g x'') stays on the walk's
    path (within 3 mm, sampled between the solved points): several centimetres behind the path
    while the walk slows into the turn, ahead of it as it walks off, on it at a steady pace."""
    gait = _Gait(6.0, 90.0, 0.5)
    t = np.linspace(0.5, 5.5, 2001)
    dt = t[1] - t[0]
    pelvis, path = gait.pelvis(t)[:, :2], gait.ground_path(t)
    accel = np.gradient(np.gradient(pelvis, dt, axis=0), dt, axis=0)
    zmp = pelvis - gait.pelvis_height / 9.81 * accel
    assert np.linalg.norm(zmp - path, axis=1)[2:-2].max() < 0.003
    velocity = np.gradient(path, dt, axis=0)
    along = np.sum((pelvis - path) * velocity, axis=1) / np.linalg.norm(velocity, axis=1)
    slowing = (t > gait.turn_mid - 0.5) & (t < gait.turn_mid - 0.3)
    speeding = (t > gait.turn_mid + 0.3) & (t < gait.turn_mid + 0.5)
    steady = np.abs(t - gait.turn_mid) > 1.8
    assert along[slowing].max() < -0.03 and along[speeding].min() > 0.03
    assert np.abs(pelvis - path)[steady].max() < 0.005


def test_a_skating_foot_slides_and_does_not_jump():
    """The injected skate moves a planted foot at skate * speed; the swing starts and ends where the
    slide has the foot, so no frame moves a low toe by much more than a planted one moves."""
    motion = procedural_walk(skate=0.4, sink=0.0, turn_deg=0.0)
    toe = foot_track(motion, "LeftToeBase")
    low = toe[:, 2] - SOLE < 0.01
    step = np.linalg.norm(np.diff(toe[:, :2], axis=0), axis=1)[low[1:] & low[:-1]]
    assert step.max() < 1.3 * 0.4 * 1.0 / motion.fps
