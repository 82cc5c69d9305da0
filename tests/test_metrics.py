"""Metrics: zero on motion built to be clean, growing with an injected artifact, equal to analytic
values; and, on the shared clips, agreement of the judge-compatible variant with the outside judge."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from foot_contact_physics.core.balance_metrics import (
    G,
    ground_wrench,
    hull_distance,
    lowpassed_derivatives,
    plate_corners,
    zero_moment_point,
)
from foot_contact_physics.core.character import build_character
from foot_contact_physics.core.contact_schedule import ContactSchedule
from foot_contact_physics.core.inspection import foot_points, frame_trajectories
from foot_contact_physics.core.metrics import (
    align_vertical,
    before_after,
    compare_metrics,
    contact_agreement,
    floating,
    foot_skate,
    ground_support,
    jitter,
    metric_settings,
    motion_metrics,
    penetration,
    position_errors,
    touchdown_delays,
)
from foot_contact_physics.core.presets import PresetError
from foot_contact_physics.core.procedural_walk import SOLE, procedural_walk
from foot_contact_physics.core.reference import build_reference
from foot_contact_physics.core.rig import detect_rig

SHARED = Path(__file__).resolve().parents[2] / "shared"
LOW = 0.03


def walk(**artifacts):
    """(character, q_ref, fps) of a straight procedural walk (no turn) with the given artifacts."""
    motion = procedural_walk(seconds=3.0, turn_deg=0.0, **{"skate": 0.0, "sink": 0.0, **artifacts})
    character = build_character(
        motion, detect_rig(motion.skeleton), settings={"foot": {"sole_below_ball": SOLE}}
    )
    reference = build_reference(character, motion)
    return character, reference.q, reference.fps


@pytest.fixture(scope="module")
def clean():
    return walk()


def standing(character, q, frames=30):
    """The walk's double-support pose (both feet lowest) held still for `frames` frames."""
    plates = frame_trajectories(character.model, q, foot_points(character)[0])
    half = plates.shape[1] // 2
    both = np.maximum(plates[:, :half, 2].min(axis=1), plates[:, half:, 2].min(axis=1))
    return np.tile(q[np.argmin(both)], (frames, 1))


def turned(q, angle, shift):
    """q with the whole motion turned by `angle` [rad] about the world z axis and shifted by `shift`."""
    out = q.copy()
    turn = Rotation.from_rotvec([0.0, 0.0, angle])
    out[:, :3] = turn.apply(q[:, :3]) + shift
    out[:, 3:7] = (turn * Rotation.from_quat(q[:, 3:7])).as_quat()
    return out


# -- foot contact on plain arrays --------------------------------------------------------------------


@pytest.mark.parametrize("height", [0.0, 0.01, 0.025])
def test_skate_is_the_weighted_slide_of_low_points(height):
    frames, step = 20, 0.004
    points = np.zeros((frames, 1, 3))
    points[:, 0, 0] = step * np.arange(frames)
    points[:, 0, 2] = height
    expected = step * min(1.0, 2.0 - 2.0 ** (height / LOW))
    assert foot_skate(points, 0.0, LOW) == pytest.approx(expected, rel=1e-12)


def test_skate_ignores_still_and_high_points():
    still = np.zeros((10, 2, 3))
    high = np.zeros((10, 1, 3))
    high[:, 0, 0] = np.arange(10) * 0.1
    high[:, 0, 2] = LOW + 0.001
    assert foot_skate(still, 0.0, LOW) == 0.0
    assert foot_skate(high, 0.0, LOW) == 0.0


def test_penetration_is_the_mean_deepest_depth():
    points = np.zeros((4, 2, 3))
    points[:, 0, 2] = [-0.01, 0.02, -0.03, 0.0]
    points[:, 1, 2] = [0.05, -0.02, 0.01, 0.0]
    assert penetration(points, 0.0) == pytest.approx((0.01 + 0.02 + 0.03) / 4)
    assert penetration(points + np.array([0.0, 0.0, 0.1]), 0.1) == pytest.approx((0.01 + 0.02 + 0.03) / 4)


def test_float_is_the_lowest_height_where_a_foot_should_be_down():
    points = np.zeros((4, 2, 3))
    points[:, :, 2] = [[0.01, 0.3], [0.2, 0.1], [0.02, 0.04], [-0.01, 0.5]]
    down = np.array([True, False, True, True])
    assert floating(points, 0.0, down) == pytest.approx((0.01 + 0.02 + 0.0) / 3)
    assert floating(points, 0.0, np.zeros(4, bool)) == 0.0


def test_ground_support_weighs_each_push_by_its_height():
    """Two frames, three points: 300 N on the floor, 100 N at 8 mm, 100 N at 20 mm (above both
    limits), a point pulling (-50 N, ignored), and a point in the air with no force."""
    forces, positions = np.zeros((2, 3, 3)), np.zeros((2, 3, 3))
    forces[0, :, 2], positions[0, :, 2] = [300.0, 100.0, 0.0], [0.0, 0.008, 0.2]
    forces[1, :, 2], positions[1, :, 2] = [100.0, -50.0, 0.0], [0.020, 0.0, 0.3]
    forces[..., 0] = 40.0  # horizontal forces do not count
    got = ground_support(forces, positions + np.array([0.0, 0.0, 0.1]), 0.1, 0.005, 0.01, 30.0)
    assert got["support_height_mm"] == pytest.approx((100 * 8 + 100 * 20) / 500)
    assert got["above_touch_pct"] == pytest.approx(100 * 200 / 500)
    assert got["above_full_pct"] == pytest.approx(100 * 100 / 500)
    assert set(ground_support(np.zeros((2, 3, 3)), positions, 0.0, 0.005, 0.01, 30.0).values()) == {0.0}


def test_ground_support_weighs_each_slide_by_its_push():
    """Three frames at 10 fps. Frame 0: 300 N on the floor at a point that stays, 100 N at 8 mm
    from a point that moves 3 cm to frame 1 (0.3 m/s); frame 1: 200 N at that point, which moves 4
    cm more, into a re-sync at frame 2 (no slide); frame 2 pushes, but has no next frame."""
    forces, positions = np.zeros((3, 2, 3)), np.zeros((3, 2, 3))
    forces[0, :, 2], forces[1, 1, 2], forces[2, :, 2] = [300.0, 100.0], 200.0, 500.0
    positions[:, 1] = [[0.0, 0.0, 0.008], [0.03, 0.0, 0.008], [0.03, 0.04, 0.008]]
    got = ground_support(forces, positions, 0.0, 0.005, 0.01, 10.0)
    assert got["slide_mm_s"] == pytest.approx((100 * 300 + 200 * 400) / 600)
    assert got["slide_above_touch_mm_s"] == pytest.approx((100 * 300 + 200 * 400) / 300)
    cut = ground_support(forces, positions, 0.0, 0.005, 0.01, 10.0, jumps=[2])
    assert cut["slide_mm_s"] == pytest.approx(100 * 300 / 400)
    assert cut["slide_above_touch_mm_s"] == pytest.approx(300.0)


def test_touchdown_delays_count_frames_to_the_landing():
    """Four touchdowns (frames 3, 10, 17, 25): the first foot lands 2 frames late, the second 1
    frame early, the third not within the 3-frame window (missed), and the fourth 1 frame late
    although the foot still touched 2 frames before it (the end of its last stance, not a landing)."""
    down = np.zeros(30, bool)
    down[3:7] = down[10:14] = down[17:21] = down[25:29] = True
    height = np.full(30, 0.05)
    height[5:7] = 0.004  # 2 after the first
    height[9:14] = 0.0  # from 1 before the second
    height[21:24] = 0.0  # 4 after the third: outside its window; then 2 before the fourth
    height[26:29] = 0.0  # 1 after the fourth
    delays, missed = touchdown_delays(height, down, 0.005, 3)
    assert delays == [2, -1, 1] and missed == 1
    assert touchdown_delays(np.zeros(30), down, 0.005, 3) == ([-3, -3, -3, -3], 0)  # never in the air


# -- balance on plain arrays ------------------------------------------------------------------------


def test_hull_distance_inside_outside_and_degenerate():
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.5, 0.5]])
    assert hull_distance(np.array([0.3, 0.6]), square) == 0.0
    assert hull_distance(np.array([1.5, 0.5]), square) == pytest.approx(0.5)
    assert hull_distance(np.array([2.0, 2.0]), square) == pytest.approx(np.sqrt(2.0))
    line = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 0.0]])
    assert hull_distance(np.array([0.5, 0.2]), line) == pytest.approx(0.2)
    assert hull_distance(np.array([3.0, 0.0]), np.array([[0.0, 4.0]])) == pytest.approx(5.0)
    assert hull_distance(np.zeros(2), np.zeros((0, 2))) == np.inf


def test_plate_corners_span_the_foot():
    ankle = np.array([1.0, 2.0])
    foot = np.array([ankle, [1.0, 2.15], [1.0, 2.2]])
    corners = plate_corners(ankle, foot, width=0.09, behind=0.06)
    assert np.ptp(corners[:, 0]) == pytest.approx(0.09)
    assert corners[:, 1].min() == pytest.approx(1.94) and corners[:, 1].max() == pytest.approx(2.2)


def test_point_mass_zmp_is_the_inverted_pendulum_formula():
    com = np.array([[0.1, -0.2, 0.9]])
    acc = np.array([1.5, -0.5, 2.0])
    force = 70.0 * (acc + np.array([0.0, 0.0, G]))[None]
    zmp = zero_moment_point(com, force, np.zeros((1, 3)), ground=0.05)
    expected = com[0, :2] - (0.9 - 0.05) * acc[:2] / (acc[2] + G)
    assert np.allclose(zmp[0], expected)
    assert np.isnan(zero_moment_point(com, -force, np.zeros((1, 3)), 0.0)).all()


# -- balance of the character -----------------------------------------------------------------------


def test_standing_still_is_balanced_and_clean(clean):
    character, q, fps = clean
    m = motion_metrics(character, standing(character, q), fps)
    for key in ("skate_mm", "zmp_out_pct", "pull_pct", "fric_pct", "jitter_m_s3", "ghost_p95_pct"):
        assert m[key] == pytest.approx(0.0, abs=1e-6), key
    assert m["support_frames"] == 30


def test_zmp_of_a_translating_body_leans_against_its_acceleration(clean):
    character, q, fps = clean
    still = standing(character, q)
    ax = 2.0
    t = np.arange(len(still)) / fps
    moving = still.copy()
    moving[:, 0] += 0.5 * ax * t**2
    model, data = character.model, character.model.createData()
    v, a = lowpassed_derivatives(model, moving, fps, 1000.0)  # no filter: a quadratic is exact
    wrench = ground_wrench(model, moving, v, a)
    zmp = zero_moment_point(wrench.com, wrench.force, wrench.torque, character.ground_height)
    com = np.array([pin.centerOfMass(model, data, x) for x in moving])
    expected = com[:, 0] - (com[:, 2] - character.ground_height) * ax / G
    assert np.allclose(zmp[:, 0], expected, atol=1e-9)
    assert np.allclose(zmp[:, 1], com[:, 1], atol=1e-9)


def test_zmp_is_the_centre_of_pressure_of_the_inverse_dynamics_wrench(clean):
    """The centroidal ZMP equals the point about which RNEA's root wrench (the total ground
    wrench, rotational inertia included) has no horizontal moment."""
    character, q, fps = clean
    model, data = character.model, character.model.createData()
    v, a = lowpassed_derivatives(model, q, fps, 6.0)
    wrench = ground_wrench(model, q, v, a)
    zmp = zero_moment_point(wrench.com, wrench.force, wrench.torque, character.ground_height)
    for f in range(0, len(q), 7):
        root = pin.rnea(model, data, q[f], v[f], a[f])[:6]
        pin.forwardKinematics(model, data, q[f])  # RNEA leaves the world placements stale
        rot, origin = data.oMi[1].rotation, data.oMi[1].translation
        force, moment = rot @ root[:3], rot @ root[3:]
        p = np.array([*zmp[f], character.ground_height])
        about_p = moment + np.cross(origin - p, force)
        assert np.allclose(about_p[:2], 0.0, atol=1e-6 * np.linalg.norm(force))
        assert np.allclose(force, wrench.force[f], atol=1e-6)


# -- foot contact of the character ------------------------------------------------------------------


def test_skate_grows_with_the_injected_slide(clean):
    """The planted foot slides at skate * 1 m/s: the metric grows by that per frame on the planted
    points' share of the (weighted) low point-frames, linearly in the skate."""
    skates = [motion_metrics(*clean)["skate_mm"]]
    for skate in (0.1, 0.2, 0.4):
        skates.append(motion_metrics(*walk(skate=skate))["skate_mm"])
    assert np.allclose(
        np.diff(skates) / np.diff([0.0, 0.1, 0.2, 0.4]), (skates[-1] - skates[0]) / 0.4, rtol=0.05
    )
    character, q, fps = clean
    points = frame_trajectories(character.model, q, foot_points(character)[0])
    z = points[..., 2] - character.ground_height
    both_low = (z[1:] < LOW) & (z[:-1] < LOW)
    weight = np.clip(2.0 - 2.0 ** (np.minimum(z[1:], z[:-1]) / LOW), 0.0, 1.0)
    still = np.linalg.norm(np.diff(points[..., :2], axis=0), axis=2) < 1e-9  # planted in the clean walk
    share = (weight * (both_low & still)).sum() / both_low.sum()
    planted = 1000.0 * 0.4 * 1.0 / fps  # mm per frame at skate 0.4
    assert share > 0.5
    assert skates[-1] - skates[0] == pytest.approx(share * planted, rel=0.2)


def test_sinking_and_lifting_add_exactly_their_depth(clean):
    character, q, fps = clean
    base = motion_metrics(character, q, fps)
    assert base["penetrate_mm"] == pytest.approx(0.0, abs=1e-6)
    deep = [motion_metrics(character, _lift(q, -d), fps)["penetrate_mm"] for d in (0.2, 0.3)]
    assert deep[1] - deep[0] == pytest.approx(100.0, rel=1e-9)
    lifted = [motion_metrics(character, _lift(q, d), fps, q_ref=q)["float_mm"] for d in (0.1, 0.15)]
    assert lifted[1] - lifted[0] == pytest.approx(50.0, rel=1e-9)


def _lift(q, d):
    out = q.copy()
    out[:, 2] += d
    return out


# -- tracking --------------------------------------------------------------------------------------


def test_vertical_alignment_undoes_a_turn_and_shift():
    rng = np.random.default_rng(1)
    target = rng.normal(size=(5, 12, 3))
    turn = Rotation.from_rotvec([0.0, 0.0, 0.7]).as_matrix()
    moving = target @ turn.T + [0.4, -1.0, 0.0]
    assert np.allclose(align_vertical(target, moving), target, atol=1e-12)
    pos, local, aligned = position_errors(target, moving)
    assert np.allclose(aligned, 0.0, atol=1e-12) and np.all(pos > 0.1) and np.all(local > 0.1)


def test_tracking_of_a_turned_copy_is_zero_after_alignment(clean):
    character, q, fps = clean
    same = compare_metrics(character, q, q, fps)
    assert same["rms_pos_mm"] == same["rms_angle_deg"] == 0.0
    assert same["contact_agreement_pct"] == {"left": 100.0, "right": 100.0}
    moved = compare_metrics(character, q, turned(q, 0.5, [0.3, 0.2, 0.0]), fps)
    assert moved["rms_aligned_mm"] == pytest.approx(0.0, abs=1e-6)
    assert moved["rms_angle_deg"] == pytest.approx(0.0, abs=1e-6)
    assert moved["rms_pos_mm"] > 100.0 and moved["rms_local_mm"] > 10.0


def test_joint_angle_error_is_the_injected_bend(clean):
    character, q, fps = clean
    model = character.model
    knee = model.getJointId("left_knee")
    bent = q.copy()
    bent[:, model.idx_qs[knee]] += 0.1
    m = compare_metrics(character, q, bent, fps)
    per_joint = m["rms_angle_per_joint_deg"]
    assert per_joint["left_knee"] == pytest.approx(np.degrees(0.1), rel=1e-9)
    assert max(v for k, v in per_joint.items() if k != "left_knee") == pytest.approx(0.0, abs=1e-9)
    assert m["rms_angle_deg"] == pytest.approx(np.degrees(0.1) / np.sqrt(len(per_joint)), rel=1e-9)
    assert m["rms_local_mm"] > 0.0


def test_jitter_is_the_third_derivative():
    fps, k = 30.0, 5.0
    t = np.arange(40) / fps
    points = np.zeros((40, 3, 3))
    points[:, :, 1] = (k * t**3 / 6)[:, None]
    assert jitter(points, fps) == pytest.approx(k, rel=1e-6)
    points[:, :, 1] = 0.7 * t[:, None]
    assert jitter(points, fps) == pytest.approx(0.0, abs=1e-9)


def test_contact_agreement_counts_equal_frames():
    active = np.zeros((10, 2), bool)
    active[2:8, 0] = True
    a = ContactSchedule(active, ["l", "r"], ["left", "right"], 30.0)
    flipped = active.copy()
    flipped[:3, 0] = ~flipped[:3, 0]
    b = ContactSchedule(flipped, ["l", "r"], ["left", "right"], 30.0)
    assert contact_agreement(a, b) == {"left": 70.0, "right": 100.0}


def test_before_after_measures_both_on_the_reference_frames(clean):
    character, q, fps = clean
    frames, names, feet = foot_points(character)
    positions = frame_trajectories(character.model, q, frames)
    schedule = ContactSchedule(positions[..., 2] - character.ground_height < LOW, names, feet, fps)
    longer = np.vstack([_lift(q, 0.05), _lift(q, 0.05)[-5:]])
    result = before_after(character, q, longer, fps, schedule)
    assert result["before"]["frames"] == result["after"]["frames"] == result["tracking"]["frames"] == len(q)
    shift = result["after"]["float_mm"] - result["before"]["float_mm"]
    assert shift == pytest.approx(50.0, rel=1e-6)
    assert result["tracking"]["rms_local_mm"] == pytest.approx(0.0, abs=1e-6)
    assert result["tracking"]["rms_pos_mm"] == pytest.approx(50.0, rel=1e-6)


def test_summary_metrics_are_the_full_ones_without_the_costly_parts(clean):
    """`full=False` (the sidebar's summary) gives the full metrics' own values for what it keeps."""
    character, q, fps = clean
    frames, names, feet = foot_points(character)
    positions = frame_trajectories(character.model, q, frames)
    schedule = ContactSchedule(positions[..., 2] - character.ground_height < LOW, names, feet, fps)
    moved = _lift(q, 0.02)
    full = before_after(character, q, moved, fps, schedule)
    summary = before_after(character, q, moved, fps, schedule, full=False)
    for part in ("before", "after", "tracking"):
        assert summary[part].items() <= full[part].items()
    assert {"skate_mm", "penetrate_mm", "zmp_out_pct"} <= summary["after"].keys()
    assert "rms_local_mm" in summary["tracking"]
    assert "ghost_median_pct" not in summary["after"] and "judge_compatible" not in summary["after"]


def test_preset_rejects_unknown_keys(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("low_height = 0.03\nzmp_tolerance = 0.03\nmu = 0.8\nghost_sides = 8\nlow_hieght = 1\n")
    with pytest.raises(PresetError, match="low_hieght"):
        metric_settings(bad)
    assert metric_settings()["low_height"] == LOW


# -- agreement with the outside judge on the shared clips --------------------------------------------

# Measured on the raw clips (all seven in bench/bench_quality.py): skate, penetration and float of
# the judge-compatible variant equal the judge's to 0.4% (the judge prints 0.01 mm); zmp_out agrees
# to 10% where the mass models agree. Left out of the ZMP check, with the reason measured: the
# 24-frame run (15 judged frames, one is 7%, and the filters' edge transients cover a third of the
# clip) and the CMU dribble (the judge's point masses on the ~100-bone CC rig put the COM 22 cm
# higher than our model's: 46% against its 72%). Five clips here keep the test under 30 s.
CONTACT_REL, CONTACT_ABS = 0.02, 0.011  # [mm]; the judge rounds to 0.01 mm
ZMP_REL = 0.10
AGREEMENT = {
    "bandai_1_kick_normal_001.bvh": True,  # clip: its zmp_out is checked too
    "bandai_1_run_normal_001.bvh": False,
    "bandai_1_walk_normal_001.bvh": True,
    "bandai_2_walk-turn-right_normal_001.bvh": True,
    "cmu_07_01_walk.bvh": True,
}


@pytest.mark.parametrize("clip", sorted(AGREEMENT))
def test_judge_compatible_metrics_agree_with_the_judge(mocap_dir, clip):
    judge = SHARED / "tools" / "evaluate.py"
    if not judge.is_file():
        pytest.skip(f"the outside judge is not at {judge}")
    from foot_contact_physics.addon.action_io import read_motion
    from foot_contact_physics.addon.scene_import import load_armature
    from foot_contact_physics.core.character import bone_frames
    from foot_contact_physics.core.inspection import inspect_motion
    from foot_contact_physics.core.metrics import mocap_metrics

    path = mocap_dir / clip
    run = subprocess.Popen([sys.executable, str(judge), str(path)], stdout=subprocess.PIPE, text=True)
    motion = read_motion(load_armature(path))
    inspection = inspect_motion(motion)
    ours = mocap_metrics(
        inspection.character, bone_frames(inspection.character, motion), inspection.reference.q, motion.fps
    )
    out, _ = run.communicate(timeout=120)
    theirs = json.loads(out.strip().splitlines()[-1])
    for key in ("skate_mm", "penetrate_mm", "float_mm"):
        assert ours[key] == pytest.approx(theirs[key], rel=CONTACT_REL, abs=CONTACT_ABS), key
    if AGREEMENT[clip]:
        assert ours["zmp_out_pct"] == pytest.approx(theirs["zmp_out_pct"], rel=ZMP_REL)
