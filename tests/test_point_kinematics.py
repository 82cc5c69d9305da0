"""Point kinematics (core/point_kinematics.py) against Pinocchio's own frame quantities."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from foot_contact_physics.core.point_kinematics import PointKinematics, skew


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
