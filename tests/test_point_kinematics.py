"""Point kinematics (core/point_kinematics.py) against Pinocchio's own frame quantities."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from foot_contact_physics.core.point_kinematics import PointKinematics, point_tracks, skew, transform_points


def test_points_match_pinocchio_frames():
    model = pin.buildSampleModelHumanoid()
    rng = np.random.default_rng(0)
    joints = np.array([7, 7, 13, 17, 1, 13])
    local = rng.normal(scale=0.2, size=(len(joints), 3))
    frames = [
        model.addFrame(pin.Frame(f"p{i}", int(j), 0, pin.SE3(np.eye(3), loc), pin.FrameType.OP_FRAME))
        for i, (j, loc) in enumerate(zip(joints, local, strict=True))
    ]
    data = model.createData()
    q = pin.randomConfiguration(model, -np.ones(model.nq), np.ones(model.nq))
    v = rng.normal(size=model.nv)
    kin = PointKinematics(model, joints, local)
    pin.computeJointJacobiansTimeVariation(model, data, q, v)
    kin.update(data, v)
    directions = rng.normal(size=(len(joints), 3))
    rows, drift = kin.projector(np.arange(len(joints))).project(directions)
    jac = kin.jacobians()
    pin.forwardKinematics(model, data, q, v, np.zeros(model.nv))
    pin.updateFramePlacements(model, data)
    lwa = pin.LOCAL_WORLD_ALIGNED
    for i, f in enumerate(frames):
        J = pin.getFrameJacobian(model, data, f, lwa)[:3]
        acc0 = pin.getFrameClassicalAcceleration(model, data, f, lwa).linear
        np.testing.assert_allclose(kin.position[i], data.oMf[f].translation, atol=1e-12)
        np.testing.assert_allclose(kin.velocity[i], J @ v, atol=1e-12)
        np.testing.assert_allclose(jac[i], J, atol=1e-12)
        np.testing.assert_allclose(rows[i], directions[i] @ J, atol=1e-12)
        np.testing.assert_allclose(drift[i], directions[i] @ acc0, atol=1e-10)


def test_skew_is_the_cross_product():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    np.testing.assert_allclose((skew(a) @ b[:, :, None])[:, :, 0], np.cross(a, b), atol=1e-14)


def test_transformed_points_are_pinocchios_to_the_last_bit():
    """Contact detection thresholds these positions: they must be SE3.act's, not just close to it."""
    rng = np.random.default_rng(1)
    placements = [pin.SE3.Random() for _ in range(500)]
    local = rng.normal(scale=0.3, size=(500, 3))
    moved = transform_points(np.array([m.homogeneous for m in placements]), local)
    assert np.array_equal(moved, np.array([m.act(p) for m, p in zip(placements, local, strict=True)]))


def test_point_tracks_are_the_points_along_the_configurations():
    model = pin.buildSampleModelHumanoid()
    data = model.createData()
    rng = np.random.default_rng(2)
    joints, local = np.array([7, 13, 13, 1]), rng.normal(scale=0.2, size=(4, 3))
    q = np.array([pin.randomConfiguration(model, -np.ones(model.nq), np.ones(model.nq)) for _ in range(5)])
    tracks = point_tracks(model, q, joints, local)
    for f in range(len(q)):
        pin.forwardKinematics(model, data, q[f])
        expected = [data.oMi[int(j)].act(p) for j, p in zip(joints, local, strict=True)]
        assert np.array_equal(tracks[f], np.array(expected))
