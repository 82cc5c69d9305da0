"""The reference q_ref, v_ref, a_ref: projections onto the joints, their residuals (printed per
joint and clip), derivatives on the configuration manifold, and inverse dynamics on every frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from foot_contact_physics.core.character import bone_frames, build_character, segment_rotations
from foot_contact_physics.core.reference import (
    build_reference,
    project_hinge,
    project_universal,
    tangent_derivatives,
)
from foot_contact_physics.core.rig import detect_rig

MOCAP = Path(__file__).resolve().parents[2] / "shared" / "mocap"
CLIPS = sorted(p.name for p in MOCAP.glob("*.bvh")) if MOCAP.is_dir() else []
GRAVITY = 9.81


@pytest.fixture(scope="module")
def clips():
    """Per clip: motion, character, reference and bone frames in the model world."""
    if not CLIPS:
        pytest.skip(f"mocap clips not found at {MOCAP}")
    bpy = pytest.importorskip("bpy")
    from foot_contact_physics.addon.action_io import read_motion

    out = {}
    for name in CLIPS:
        bpy.ops.wm.read_factory_settings(use_empty=True)
        bpy.ops.import_anim.bvh(
            filepath=str(MOCAP / name),
            rotate_mode="NATIVE",
            update_scene_fps=True,
            update_scene_duration=True,
        )
        motion = read_motion(next(o for o in bpy.context.scene.objects if o.type == "ARMATURE"))
        character = build_character(motion, detect_rig(motion.skeleton))
        out[name] = (motion, character, build_reference(character, motion), bone_frames(character, motion))
    return out


def test_projection_residuals_per_joint(clips):
    """Prints, per clip and joint, the projection residual [deg] and the distance [mm] from each
    joint of the model at q_ref to the mocap's. Spherical joints and the free flyer follow exactly;
    knees are near-perfect hinges; the ankles' axial turn is what a 2-DOF ankle gives up; the arms
    inherit the trunk's (2-DOF lower back, folded spine) position error."""
    lines = ["", f"{'joint':22s}" + "".join(f"{n.removesuffix('.bvh')[:21]:>23s}" for n in clips)]
    lines.append(f"{'':22s}" + "".join(f"{'deg mean/max   mm max':>23s}" for _ in clips))
    per_clip = {}
    for name, (motion, character, ref, frames) in clips.items():
        data = character.model.createData()
        error = np.empty((motion.n_frames, len(character.segments)))
        for f in range(motion.n_frames):
            pin.forwardKinematics(character.model, data, ref.q[f])
            for i, s in enumerate(character.segments):
                error[f, i] = np.linalg.norm(data.oMi[s.joint_id].translation - frames[f, s.bone, :3, 3])
        per_clip[name] = error
    for i, joint in enumerate(next(iter(clips.values()))[1].joint_names):
        row = f"{joint:22s}"
        for name, (_, _, ref, _) in clips.items():
            r = np.degrees(ref.residual[:, i])
            row += f"{r.mean():8.2f}/{r.max():6.2f} {per_clip[name][:, i].max() * 1000:7.1f}"
        lines.append(row)
    print("\n".join(lines))

    for name, (_, character, ref, _) in clips.items():
        kinds = [s.kind for s in character.segments]
        summary = ref.residual_summary()
        for i, (joint, kind) in enumerate(zip(ref.joint_names, kinds, strict=True)):
            if kind in ("free", "spherical"):
                assert ref.residual[:, i].max() < 1e-6, f"{name} {joint}"
            if joint.endswith("_knee"):
                assert np.degrees(summary[joint][0]) < 1.0 and np.degrees(summary[joint][1]) < 3.0
            if joint.endswith("_ankle"):
                assert np.degrees(summary[joint][0]) < 15.0, f"{name} {joint}"
        legs = [i for i, j in enumerate(ref.joint_names) if j.endswith(("_hip", "_knee", "_ankle"))]
        assert per_clip[name][:, legs].max() < 0.005, name  # hips exact, knees near-exact hinges


def test_spherical_joints_keep_the_mocap_world_rotation(clips):
    """Joints are projected relative to their projected parent: below a 2-DOF lower back, the
    clavicles and arms still turn exactly as in the mocap, in the world."""
    motion, character, ref, frames = clips["bandai_2_walk-turn-left_normal_001.bvh"]
    targets = segment_rotations(character.segments, frames)
    data = character.model.createData()
    worst = 0.0
    for f in range(0, motion.n_frames, 5):
        pin.forwardKinematics(character.model, data, ref.q[f])
        for i, s in enumerate(character.segments):
            if s.kind == "spherical":
                diff = data.oMi[s.joint_id].rotation.T @ targets[f, i]
                worst = max(worst, float(Rotation.from_matrix(diff).magnitude()))
    assert worst < 1e-6


def test_hinge_projection_is_the_closest_twist():
    rng = np.random.default_rng(1)
    axis = np.array([0.6, 0.0, 0.8])
    angles = rng.uniform(-2.5, 2.5, 200)
    swing_axis = np.cross(axis, rng.normal(size=(200, 3)))
    swing_axis /= np.linalg.norm(swing_axis, axis=1, keepdims=True)
    swing = rng.uniform(0.0, 0.4, 200)
    rot = Rotation.from_rotvec(swing_axis * swing[:, None]) * Rotation.from_rotvec(np.outer(angles, axis))
    got, residual = project_hinge(rot.as_quat(), axis)
    assert np.allclose(np.angle(np.exp(1j * (got - angles))), 0.0, atol=1e-9)
    assert np.allclose(residual, swing, atol=1e-9)
    # no other angle about the axis comes closer (geodesic distance)
    grid = np.linspace(-np.pi, np.pi, 2001)
    for k in range(0, 200, 40):
        candidates = Rotation.from_rotvec(np.outer(grid, axis))
        assert (candidates.inv() * rot[k]).magnitude().min() >= residual[k] - 1e-6


def test_universal_projection_recovers_its_angles_and_is_closest():
    rng = np.random.default_rng(2)
    a1, a2 = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.6, 0.8])
    t = rng.uniform(-0.8, 0.8, (100, 2))
    exact = Rotation.from_rotvec(np.outer(t[:, 0], a1)) * Rotation.from_rotvec(np.outer(t[:, 1], a2))
    got, residual = project_universal(exact.as_quat(), a1, a2)
    assert np.allclose(got, t, atol=1e-8) and residual.max() < 1e-8
    off = exact * Rotation.from_rotvec(np.outer(rng.uniform(-0.3, 0.3, 100), np.cross(a1, a2)))
    got, residual = project_universal(off.as_quat(), a1, a2)
    g1, g2 = np.meshgrid(np.linspace(-1.5, 1.5, 121), np.linspace(-1.5, 1.5, 121))
    grid = Rotation.from_rotvec(np.outer(g1.ravel(), a1)) * Rotation.from_rotvec(np.outer(g2.ravel(), a2))
    for k in range(0, 100, 25):
        assert (grid.inv() * off[k]).magnitude().min() >= residual[k] - 1e-6


def test_derivatives_of_a_smooth_path_match_fine_finite_differences(clips):
    """On a smooth path on the configuration manifold sampled at 30 fps, v and a from the filter
    match central differences of the same path sampled 40 times finer."""
    model = next(iter(clips.values()))[1].model
    rng = np.random.default_rng(3)
    amplitude, omega, phase = (
        rng.uniform(0.1, 0.6, model.nv),
        rng.uniform(2.0, 8.0, model.nv),
        rng.uniform(0, 6, model.nv),
    )
    q0 = pin.neutral(model)

    def path(t):
        return np.array([pin.integrate(model, q0, amplitude * np.sin(omega * s + phase)) for s in t])

    fps, fine = 30.0, 1200.0
    t = np.arange(60) / fps
    v, a = tangent_derivatives(model, path(t), fps, window=0.2, order=3)
    h = 1.0 / fine
    for k in range(10, 50, 7):
        q_minus, q_mid, q_plus = path([t[k] - h, t[k], t[k] + h])
        v_true = pin.difference(model, q_minus, q_plus) / (2 * h)
        a_true = (pin.difference(model, q_mid, q_plus) - pin.difference(model, q_minus, q_mid)) / h**2
        assert np.linalg.norm(v[k] - v_true) < 0.02 * np.linalg.norm(v_true)
        assert np.linalg.norm(a[k] - a_true) < 0.1 * np.linalg.norm(a_true)


def test_velocity_agrees_with_finite_differences(clips):
    """v_ref integrated over half-second windows gives the motion's own displacement (the filter
    neither lags nor scales), and the pelvis' velocity matches central differences frame by frame;
    what the filter removes elsewhere is the clips' frame-to-frame noise (wrists and toes)."""
    report = {}
    for name, (_, character, ref, _) in clips.items():
        model, q = character.model, ref.q
        steps = np.array([pin.difference(model, q[t], q[t + 1]) for t in range(len(q) - 1)])
        path = np.vstack([np.zeros((1, model.nv)), np.cumsum(steps, axis=0)])
        k = round(0.5 * ref.fps)
        starts = range(0, len(q) - k, k)
        integral = np.array([np.trapz(ref.v[s : s + k + 1], dx=1 / ref.fps, axis=0) for s in starts])
        moved = np.array([path[s + k] - path[s] for s in starts])
        rel_integral = np.linalg.norm(integral - moved) / np.linalg.norm(moved)
        central = (path[2:] - path[:-2]) * ref.fps / 2
        rel_pelvis = np.linalg.norm(ref.v[1:-1, :3] - central[:, :3]) / np.linalg.norm(central[:, :3])
        rel_all = np.linalg.norm(ref.v[1:-1] - central) / np.linalg.norm(central)
        report[name] = tuple(round(float(x), 3) for x in (rel_integral, rel_pelvis, rel_all))
        assert rel_integral < 0.1 and rel_pelvis < 0.12, name
    print("\nrelative rms of v_ref - finite differences (0.5 s integrals, pelvis, all DOF):", report)


def test_rnea_runs_on_every_frame_and_carries_the_body_weight(clips):
    """Inverse dynamics at (q_ref, v_ref, a_ref) is finite at every frame, and over a whole clip
    the root's vertical force averages the body weight (the centre of mass ends about as fast as
    it started)."""
    report = {}
    for name, (_, character, ref, _) in clips.items():
        data = character.model.createData()
        vertical = np.empty(ref.n_frames)
        for f in range(ref.n_frames):
            tau = pin.rnea(character.model, data, ref.q[f], ref.v[f], ref.a[f])
            assert np.isfinite(tau).all(), f"{name} frame {f}"
            root = Rotation.from_quat(ref.q[f, 3:7]).as_matrix()  # free flyer force is in its frame
            vertical[f] = (root @ tau[:3])[2]
        report[name] = round(float(vertical.mean() / (character.total_mass * GRAVITY)), 4)
        assert abs(report[name] - 1.0) < 0.06, name
    print("\nmean root vertical force / body weight:", report)


def test_frame_rate_is_a_parameter(clips):
    motion, character, ref, _ = clips["bandai_1_walk_normal_001.bvh"]
    fast = build_reference(character, motion, fps=2 * motion.fps)
    assert fast.fps == pytest.approx(2 * motion.fps) and np.allclose(fast.q, ref.q)
    speed = np.linalg.norm(ref.v[:, :3], axis=1)
    fast_speed = np.linalg.norm(fast.v[:, :3], axis=1)
    assert np.median(fast_speed / np.maximum(speed, 1e-9)) == pytest.approx(2.0, rel=0.03)
    with pytest.raises(ValueError, match="positive"):
        build_reference(character, motion, fps=0.0)
