"""The simulation on real clips: at every QP step the physics holds, and failures are recorded."""

from collections import Counter

import numpy as np
import pinocchio as pin
import pytest
from bench_push import direction, push_frame, pushed, walk
from conftest import MOCAP_DIR

from foot_contact_physics.addon.action_io import read_motion
from foot_contact_physics.addon.scene_import import load_armature
from foot_contact_physics.core.footstep_planner import load_planner_settings
from foot_contact_physics.core.metrics import metric_settings
from foot_contact_physics.core.pipeline import Cleaner, CleanSettings, clean_motion
from foot_contact_physics.core.presets import PRESETS_DIR
from foot_contact_physics.core.procedural_walk import procedural_walk
from foot_contact_physics.core.resync_blend import blended_into_resyncs
from foot_contact_physics.core.simulate import (
    STEP_RATE_TOLERANCE,
    load_simulation_settings,
    moved_root,
    substeps_per_frame,
)
from foot_contact_physics.core.tracking_qp import load_qp_settings

CLIPS = ["bandai_2_walk-turn-left_normal_001.bvh", "cmu_07_01_walk.bvh"]


def record_steps(cleaner: Cleaner) -> list:
    """Wrap the QP's step so the test sees every step's result (it changes nothing)."""
    steps, step = [], cleaner.simulation.qp.step

    def recording(q, v, q_ref, v_ref, a_ref, active, dt, touching=False):
        result = step(q, v, q_ref, v_ref, a_ref, active, dt, touching)
        steps.append((result, cleaner.simulation.qp.contacts.force_upper.copy()))
        return result

    cleaner.simulation.qp.step = recording
    return steps


@pytest.fixture(scope="module", params=CLIPS)
def simulated(request):
    path = MOCAP_DIR / request.param
    if not path.is_file():
        pytest.skip(f"mocap clip not found: {path}")
    motion = read_motion(load_armature(path))
    start = motion.frame_start
    cleaner = Cleaner(motion, CleanSettings(frames=(start, start + 59)))
    steps = record_steps(cleaner)
    while not cleaner.done:
        cleaner.advance(10)
    return cleaner, steps


def test_every_step_obeys_the_equations_of_motion(simulated):
    cleaner, steps = simulated
    sim = cleaner.simulation
    assert len(steps) >= 59 * substeps_per_frame(sim.settings["step_rate"], sim.reference.fps)
    assert max(r.eom_residual for r, _ in steps if r.solved) < 1e-6


def test_every_contact_force_is_inside_its_friction_pyramid(simulated):
    cleaner, steps = simulated
    mu = cleaner.simulation.layout.case.mu
    for r, upper in steps:
        assert r.lam.min() >= -1e-8
        assert np.all(r.lam <= upper + 1e-6)
        tangential = np.linalg.norm(r.forces[:, :2], axis=1)
        assert np.all(tangential <= mu * r.forces[:, 2] + 1e-6)  # the pyramid lies inside the cone


def test_every_velocity_cone_row_holds(simulated):
    _, steps = simulated
    assert max(r.cone_violation for r, _ in steps if r.solved and not r.relaxed) <= 1e-6


def test_knee_and_elbow_accelerations_stay_within_bounds(simulated):
    cleaner, steps = simulated
    bounds = cleaner.simulation.qp.bounds
    assert len(bounds.v_index) == 8  # two 1-DOF knees and two 3-DOF elbows
    for r, _ in steps:
        if "joint_bounds" in r.relaxed:
            continue
        qdd = r.qdd[bounds.v_index]
        assert np.all(qdd >= bounds.low - 1e-6) and np.all(qdd <= bounds.high + 1e-6)


def test_recoveries_are_recorded_in_the_report(simulated):
    cleaner, _ = simulated
    result = cleaner.result()
    report = result.report()
    sim = result.simulation
    assert report["resynced_frames"] == [f + result.motion.frame_start for f in sim.resynced]
    # a re-sync is caused by a fall, a drift undone at the end or a failed step at most one frame
    # before it (a fall rewinds to the frame where the drift began, which may be many frames before it)
    causes = sorted(sim.falls + sim.end_drifts + sim.failed)
    assert len(sim.resynced) <= len(causes)
    assert all(any(f <= c + 1 for c in causes) for f in sim.resynced)
    assert report["frames"] == 60
    assert report["substeps_per_frame"] == {30: 4, 60: 2}[round(report["fps"])]  # 120 Hz
    assert report["com_path"] == "solved"  # the COM term's supported path (core/com_path.py)


def test_no_point_pushes_from_above_the_force_gate_and_the_report_says_from_where(simulated):
    """Every force acts from below `gap_zero` (the gate is zero there); the report's ground support
    is that of the recorded forces: the shares ordered, the mean height within the gate."""
    cleaner, _ = simulated
    result = cleaner.result()
    sim, limits = result.simulation, cleaner.simulation.qp.settings.limits
    height = sim.force_positions[..., 2] - result.character.ground_height
    pushing = sim.forces[..., 2] > 1e-6
    assert pushing.any() and height[pushing].max() < limits.gap_zero + 1e-9
    support = result.report(metrics=False)["ground_support"]
    assert 0.0 <= support["above_full_pct"] <= support["above_touch_pct"] <= 100.0
    assert 0.0 < support["support_height_mm"] < 1000 * limits.gap_zero
    assert support == result.support


def test_the_report_times_every_scheduled_touchdown(simulated):
    """Each touchdown of the schedule is either timed (within the window) or counted as missed."""
    cleaner, _ = simulated
    result = cleaner.result()
    landed = result.report(metrics=False)["touchdowns"]
    scheduled = sum(
        int((result.schedule.foot(side).active[1:] & ~result.schedule.foot(side).active[:-1]).sum())
        for side in ("left", "right")
    )
    assert landed["count"] == scheduled > 0 and 0 <= landed["missed"] <= scheduled
    window = round(metric_settings()["touchdown_window"] * result.reference.fps)
    assert -window <= landed["mean_delay_frames"] <= landed["max_delay_frames"] <= window


@pytest.mark.parametrize(("fps", "substeps"), [(30, 8), (60, 4), (120, 2), (24, 10), (25, 10), (240, 1)])
def test_the_substeps_a_frame_meet_the_step_rate(fps, substeps):
    assert substeps_per_frame(240.0, fps) == substeps
    assert 1.0 / (fps * substeps) <= 1.0 / 240.0 * (1 + 1e-12)  # dt: at least the step rate
    assert substeps == 1 or 1.0 / (fps * (substeps - 1)) > 1.0 / 240.0  # and no more steps than that


@pytest.mark.parametrize(
    ("fps", "substeps"), [(1 / 0.016667, 4), (1 / 0.0333333, 8), (30000 / 1001, 8), (24000 / 1001, 10)]
)
def test_a_rounded_frame_rate_takes_the_whole_rates_substeps(fps, substeps):
    """BVH's rounded frame times and NTSC's 1000/1001 rates miss 240 Hz by at most 0.1 %: no extra step."""
    assert substeps_per_frame(240.0, fps) == substeps
    assert fps * substeps >= 240.0 * (1 - STEP_RATE_TOLERANCE) and fps * (substeps - 1) < 240.0


def test_a_frame_rate_further_off_takes_one_step_more():
    assert substeps_per_frame(240.0, 29.5) == 9  # 8 would step at 236 Hz, 1.7 % short
    assert substeps_per_frame(240.0, 30.3) == 8  # over: 242 Hz


def test_the_step_rate_is_at_least_one_step_a_frame():
    assert substeps_per_frame(30.0, 120.0) == 1
    assert substeps_per_frame(2000.0, 30.0) == 67


def test_a_60_fps_clip_steps_at_the_step_rate_read_afresh_every_frame():
    """120 Hz (the preset's) at 60 fps: 2 QP steps of 1/120 s a frame; the setting changed after
    construction (as the operator does) takes effect from the next frame: 240 Hz, 4 of 1/240 s."""
    cleaner = Cleaner(procedural_walk(fps=60, seconds=0.5))
    sim = cleaner.simulation
    assert sim.settings["step_rate"] == 120.0
    calls, step = [], sim.qp.step

    def counting(q, v, q_ref, v_ref, a_ref, active, dt, touching=False):
        calls.append((sim.frame, dt))
        return step(q, v, q_ref, v_ref, a_ref, active, dt, touching)

    sim.qp.step = counting
    cleaner.advance(2)
    sim.settings["step_rate"] = 240.0
    cleaner.advance(1)
    assert not sim.result.resynced
    assert Counter(f for f, _ in calls) == {0: 2, 1: 2, 2: 4}
    assert [dt for _, dt in calls] == pytest.approx([1 / 120] * 4 + [1 / 240] * 4)
    assert sim.result.substeps == 4


def test_an_unsolvable_step_is_relaxed_and_reported():
    cleaner = Cleaner(procedural_walk(seconds=1.0))
    qp = cleaner.simulation.qp
    assemble = qp.assemble

    def impossible(*args):
        # no contact force may act, yet every cone row asks its point to accelerate up at 1000 m/s^2
        assemble(*args)
        qp.u[qp.r_force] = 0.0
        qp.l[qp.r_cone] = np.where(np.isfinite(qp.l[qp.r_cone]), 1e3, qp.l[qp.r_cone])

    qp.assemble = impossible
    cleaner.advance(2)
    cleaner.simulation.advance(cleaner.reference.n_frames)
    report = cleaner.result().report()
    assert report["relaxed_frames"]
    assert all("velocity_cones" in groups for groups in report["relaxed_frames"].values())


def test_cancel_through_progress_leaves_no_result():
    from foot_contact_physics.core.pipeline import Cancelled

    seen = []

    def progress(fraction, message):
        seen.append(fraction)
        return fraction < 0.3

    with pytest.raises(Cancelled):
        clean_motion(procedural_walk(seconds=2.0), progress=progress, chunk=5)
    assert 0.3 <= seen[-1] < 1.0


def test_a_fall_is_undone_from_where_the_drift_began():
    """The generated walk falls at its pivot turn without the planner and the default's balance
    terms (`paper`): the state re-syncs where the body began to drift (before the fall was seen)
    and no stored frame is as far off as a fall."""
    cleaner = Cleaner(procedural_walk(seconds=6.0), CleanSettings(planner=False, simulation="paper"))
    sim, fall = cleaner.simulation, cleaner.simulation.settings["fall"]
    progress = []
    while not cleaner.done:
        cleaner.advance(5)
        progress.append(cleaner.progress)
    result = sim.result
    assert result.falls  # the test needs a fall
    assert np.all(np.diff(progress) > 0)  # a rewind does not move the progress bar back
    assert len(result.resynced) == len(result.falls) + len(result.end_drifts) + len(result.failed)
    assert all(any(r < f for r in result.resynced) for f in result.falls)  # rewound before it
    away = np.linalg.norm(result.q[:, :3] - cleaner.reference.q[:, :3], axis=1)
    assert away.max() < fall["distance"]  # the pose that fell is not in the result


def pushed_at_the_end(impulse: float, simulation: str = "default") -> tuple[Cleaner, int, list[int]]:
    """The straight generated walk pushed sideways by `impulse` [N s] 6 frames before its end, run
    to the end: the cleaner, its frame count and the frames re-synced after the push."""
    cleaner = Cleaner(
        procedural_walk(seconds=3.0, turn_deg=0.0, skate=0.0, sink=0.0), CleanSettings(simulation=simulation)
    )
    n = cleaner.reference.n_frames
    cleaner.advance(n - 6)
    before = len(cleaner.simulation.result.resynced)
    cleaner.simulation.push(np.array([0.0, impulse, 0.0]))
    cleaner.advance(n)
    return cleaner, n, cleaner.simulation.result.resynced[before:]


def root_distances(cleaner: Cleaner) -> np.ndarray:
    """(F,) [m] of the simulated root from the reference's."""
    return np.linalg.norm(cleaner.simulation.result.q[:, :3] - cleaner.reference.q[:, :3], axis=1)


def test_a_drift_still_going_at_the_end_is_undone():
    """60 N s sideways 6 frames before the end: the body drifts past the onset limit but not yet as
    far as a fall. By default (`at_end = "drift"`) the end is undone: re-synced at the drift's onset
    and simulated again, so the clip does not end on the drift; it is listed as an end drift, not a fall."""
    cleaner, n, after = pushed_at_the_end(60.0)
    result, fall = cleaner.simulation.result, cleaner.simulation.settings["fall"]
    assert result.end_drifts == [n - 1] and not [f for f in result.falls if f >= n - 6]
    assert after and n - 6 < after[0] < n - 1  # undone from the drift's onset
    assert root_distances(cleaner)[n - 6 :].max() < fall["onset_distance"]
    report = cleaner.result().report(metrics=False)  # frame numbers of the scene: an offset
    offset = report["resynced_frames"][-1] - result.resynced[-1]
    assert report["end_drift_frames"] == [n - 1 + offset]
    assert report["fall_frames"] == [f + offset for f in result.falls]


def test_a_resync_starts_on_the_supported_paths_velocity(tmp_path):
    """The 60 N s drift's re-sync starts in the mocap's configuration with the centre of mass moving
    as the supported path does there (the COM term's target): the mocap's COM velocity plus the
    path's velocity offset, from the root's horizontal velocity alone. With `resync_on_path = false`
    it starts at the mocap's own velocity."""
    off = tmp_path / "off.toml"
    off.write_text('based_on = "default"\nresync_on_path = false\n')
    for simulation, on in (("default", True), (str(off), False)):
        cleaner, _, after = pushed_at_the_end(60.0, simulation)
        sim, ref, r = cleaner.simulation, cleaner.reference, after[0]
        model, data = sim.model, sim.model.createData()
        com_ref = np.array([pin.centerOfMass(model, data, q)[:2] for q in ref.q])
        path_rate = np.gradient(sim.result.com_path - com_ref, axis=0)[r] * ref.fps
        assert np.linalg.norm(path_rate) > 0.01  # [m/s]: the test needs a path that moves off the mocap's
        np.testing.assert_array_equal(sim.result.q[r], ref.q[r])
        # only the root's linear velocity differs
        np.testing.assert_allclose(sim.result.v[r][3:], ref.v[r][3:], atol=1e-12)
        pin.centerOfMass(model, data, ref.q[r], sim.result.v[r])
        moved = data.vcom[0].copy()
        pin.centerOfMass(model, data, ref.q[r], ref.v[r])
        expected = np.append(path_rate, 0.0) if on else np.zeros(3)
        np.testing.assert_allclose(moved - data.vcom[0], expected, atol=1e-9)


def test_the_simulated_end_preset_keeps_a_drift_and_undoes_a_fall():
    """With `at_end = "fall"` (the shipped `simulated_end` preset) the same 60 N s drift stays in the
    result (no re-sync after the push, the root ends past the onset limit), while 135 N s, which
    carries the body past the fall distance before the end but for fewer frames than a fall takes,
    is still undone."""
    cleaner, n, after = pushed_at_the_end(60.0, "simulated_end")
    fall = cleaner.simulation.settings["fall"]
    assert fall["at_end"] == "fall" and after == [] and cleaner.simulation.result.end_drifts == []
    assert fall["onset_distance"] < root_distances(cleaner)[-1] < fall["distance"]
    cleaner, n, after = pushed_at_the_end(135.0, "simulated_end")
    assert cleaner.simulation.result.end_drifts == [n - 1] and after
    assert root_distances(cleaner)[n - 6 :].max() < fall["distance"]


def test_the_result_runs_into_each_resync_keeping_its_own_motion():
    """Before each re-sync the result keeps its frames' motion and takes up the state's jump: the
    joints outside the legs by w of their error at r - 1 (w rising to 1 there), a swinging leg by
    w^2, a planted foot held where it was, moved horizontally by w of its own error at r - 1 and
    kept at its height; never back past the previous re-sync, the other frames untouched."""
    cleaner = Cleaner(procedural_walk(seconds=1.0), CleanSettings())
    model, ik = cleaner.character.model, cleaner.simulation.planner.ik
    q = cleaner.reference.q[:12].copy()
    rng = np.random.default_rng(4)
    target = np.array([pin.integrate(model, x, 0.05 * rng.normal(size=model.nv)) for x in q])
    down = np.zeros((12, 2), bool)
    down[:, 0] = True  # the left foot planted throughout, the right one swinging
    sides = ("left", "right")
    out, changed = blended_into_resyncs(model, q, target, [6, 9], 3, ik, down, sides)
    assert changed == [3, 4, 5, 6, 7, 8]  # 3 frames before 6; before 9 back to the re-sync at 6
    for f in (0, 1, 2, 9, 10, 11):
        np.testing.assert_array_equal(out[f], q[f])
    legs = np.zeros(model.nv, bool)
    for side in sides:
        legs[ik.columns[side]] = True
    right = np.zeros(model.nv, bool)
    right[ik.columns["right"]] = True
    data, foot = model.createData(), ik.feet["left"]

    def left_foot(x: np.ndarray) -> np.ndarray:
        pin.framesForwardKinematics(model, data, x)
        return data.oMf[foot].translation.copy()

    for r, frames in ((6, (3, 4, 5)), (9, (6, 7, 8))):
        error = pin.difference(model, q[r - 1], target[r - 1])
        slide = left_foot(target[r - 1]) - left_foot(q[r - 1])
        for k, f in enumerate(frames):
            w = (k + 1) / len(frames)
            moved = pin.difference(model, q[f], out[f])
            np.testing.assert_allclose(moved[~legs], w * error[~legs], atol=1e-9)
            np.testing.assert_allclose(moved[right], w * w * error[right], atol=1e-9)
            held = left_foot(out[f]) - left_foot(q[f])
            np.testing.assert_allclose(held[:2], w * slide[:2], atol=2e-3)
            assert abs(held[2]) < 2e-3
        np.testing.assert_allclose(out[r - 1][:3], target[r - 1][:3], atol=1e-9)  # the root is there


def test_a_resync_does_not_jump_in_the_result():
    """The straight generated walk pushed 60 N s sideways falls (`paper`: the default's balance
    terms and capture steps off, so that the body is far from the mocap when it is re-synced) and is
    re-synced: the stored simulation jumps onto the mocap there, the result's motion runs into it
    over `resync_blend`."""
    motion = walk(None)
    frame = push_frame(motion)
    impulse = 60.0 * direction(motion, frame, sideways=True)
    cleaner = pushed(motion, "default", frame, impulse, simulation="paper")
    while not cleaner.done:
        cleaner.advance(50)
    result, raw = cleaner.result(), cleaner.simulation.result.q
    assert result.simulation.resynced  # the test needs a re-sync
    for r in result.simulation.resynced:
        jump, blended = (
            np.linalg.norm(raw[r, :3] - raw[r - 1, :3]),
            np.linalg.norm(result.q[r, :3] - result.q[r - 1, :3]),
        )
        assert jump > 0.03  # the simulation's state jumps at the re-sync ...
        assert blended < 0.5 * jump  # ... the result much less
        assert r - 1 in result.blended
    assert result.report()["blended_frames"]


def test_a_qp_preset_file_is_found_beside_the_simulation_preset(tmp_path, monkeypatch):
    """`qp = "mine.toml"` in a simulation preset file names the file in that preset's folder, from
    any working folder; a preset name or a full path stays as it is."""
    text = (PRESETS_DIR / "simulation" / "default.toml").read_text()
    qp = (PRESETS_DIR / "qp" / "default.toml").read_text().replace("com_weight = 30.0", "com_weight = 7.0")
    (tmp_path / "presets").mkdir()
    (tmp_path / "presets" / "mine.toml").write_text(qp)
    for name, expected in (
        ("mine.toml", str(tmp_path / "presets" / "mine.toml")),
        (str(tmp_path / "presets" / "mine.toml"), str(tmp_path / "presets" / "mine.toml")),
        ("default", "default"),
    ):
        path = tmp_path / "presets" / "sim.toml"
        path.write_text(text.replace('qp = "default"', f'qp = "{name}"'))
        monkeypatch.chdir(tmp_path)
        settings = load_simulation_settings("presets/sim.toml")
        assert settings["qp"] == expected
        weight = load_qp_settings(settings["qp"]).centroidal["com_weight"]
        assert weight == (30.0 if name == "default" else 7.0)


def test_a_qp_file_named_by_a_base_preset_is_found_beside_the_base(tmp_path):
    """A simulation preset based on one in another folder inherits its `qp = "mine.toml"`, which
    still names the file beside the base (not beside the preset that inherits it); a `planner`
    file the derived preset sets itself is found beside it."""
    studio, shot = tmp_path / "studio", tmp_path / "shot"
    studio.mkdir(), shot.mkdir()
    (studio / "mine.toml").write_text('based_on = "default"\n[centroidal]\ncom_weight = 7.0\n')
    (studio / "sim.toml").write_text('based_on = "default"\nqp = "mine.toml"\n')
    (shot / "plan.toml").write_text('based_on = "default"\ncapture_lateral = 0.5\n')
    (shot / "sim.toml").write_text(
        'based_on = "../studio/sim.toml"\nplanner = "plan.toml"\nstep_rate = 240.0\n'
    )
    settings = load_simulation_settings(shot / "sim.toml")
    assert settings["qp"] == str((studio / "mine.toml").resolve())
    assert settings["planner"] == str((shot / "plan.toml").resolve())
    assert settings["step_rate"] == 240.0
    assert load_qp_settings(settings["qp"]).centroidal["com_weight"] == 7.0
    assert load_planner_settings(settings["planner"])["capture_lateral"] == 0.5


def test_moved_root_moves_the_pelvis_in_the_world_and_nothing_else():
    """`moved_root` shifts the free-flyer's world position, velocity and acceleration by the offset's
    rows (the root's v and a are in its own, turned frame) and leaves the joints alone."""
    model = pin.buildSampleModelHumanoid()
    rng = np.random.default_rng(3)
    q = pin.randomConfiguration(model, -np.ones(model.nq), np.ones(model.nq))
    v, a = rng.normal(size=model.nv), rng.normal(size=model.nv)
    offset = np.array([[0.05, -0.02, 0.0], [0.3, 0.1, 0.0], [-1.0, 2.0, 0.0]])
    moved_q, moved_v, moved_a = moved_root(q, v, a, offset)
    rotation = pin.Quaternion(q[3:7]).toRotationMatrix()
    assert np.allclose(moved_q[:3] - q[:3], offset[0]) and np.array_equal(moved_q[3:], q[3:])
    assert np.allclose(rotation @ (moved_v[:3] - v[:3]), offset[1])
    assert np.allclose(rotation @ (moved_a[:3] - a[:3]), offset[2])
    assert np.array_equal(moved_v[3:], v[3:]) and np.array_equal(moved_a[3:], a[3:])
