"""Ghost force: zero for motion the ground can carry, the distance to the friction cone otherwise."""

import numpy as np
import pinocchio as pin
import pytest

from foot_contact_physics.core.cones import friction_pyramid
from foot_contact_physics.core.ghost_force import G, ghost_force

MASS = 70.0


def block_on_feet(half_width=0.5, height=1.0):
    """A free-flying block (COM at the root) with four ground points `height` below it."""
    model = pin.Model()
    root = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "root")
    model.appendBodyToJoint(root, pin.Inertia.FromBox(MASS, 0.3, 0.3, 0.3), pin.SE3.Identity())
    frames = []
    for x in (-half_width, half_width):
        for y in (-half_width, half_width):
            placement = pin.SE3(np.eye(3), np.array([x, y, -height]))
            frame = pin.Frame(f"p{len(frames)}", root, 0, placement, pin.FrameType.OP_FRAME)
            frames.append(model.addFrame(frame))
    return model, frames


def states(model, accelerations):
    n = len(accelerations)
    q = np.tile(pin.neutral(model), (n, 1))
    q[:, 2] = 1.0
    a = np.zeros((n, model.nv))
    a[:, :3] = accelerations
    return q, np.zeros((n, model.nv)), a


def test_standing_still_on_both_feet_has_no_ghost():
    model, frames = block_on_feet()
    q, v, a = states(model, [[0.0, 0.0, 0.0]])
    ghost = ghost_force(model, q, v, a, frames, np.ones((1, 4), bool))
    assert ghost.percent[0] < 1e-6 and ghost.moment[0] < 1e-6


def test_a_turned_and_tilted_body_standing_still_has_no_ghost_from_its_first_frame():
    """The root wrench goes into the world with each frame's own root rotation (rnea alone leaves the
    placements of the frame before, identity at the first)."""
    model, frames = block_on_feet()
    q, v, a = states(model, [[0.0, 0.0, 0.0]] * 3)
    turns = [pin.rpy.rpyToMatrix(0.35, 0.0, 1.2), pin.rpy.rpyToMatrix(0.0, -0.3, 2.5), np.eye(3)]
    for f, rotation in enumerate(turns):
        q[f, 3:7] = pin.Quaternion(rotation).coeffs()
    ghost = ghost_force(model, q, v, a, frames, np.array([[True] * 4, [True] * 4, [False] * 4]))
    assert np.all(ghost.percent[:2] < 1e-6) and np.all(ghost.moment[:2] < 1e-6)
    assert ghost.percent[2] == pytest.approx(100.0, rel=1e-9)


def test_no_foot_down_makes_the_whole_weight_a_ghost():
    model, frames = block_on_feet()
    q, v, a = states(model, [[0.0, 0.0, 0.0]])
    ghost = ghost_force(model, q, v, a, frames, np.zeros((1, 4), bool))
    assert ghost.percent[0] == pytest.approx(100.0, rel=1e-9)


@pytest.mark.parametrize("ax", [2.0, 12.0, 20.0])
def test_sliding_acceleration_ghost_is_distance_to_the_cone(ax):
    mu = 0.8
    model, frames = block_on_feet(half_width=2.0)
    q, v, a = states(model, [[ax, 0.0, 0.0]])
    ghost = ghost_force(model, q, v, a, frames, np.ones((1, 4), bool), mu=mu, sides=8)
    expected = MASS * max(ax - mu * G, 0.0) / np.sqrt(1 + mu**2)
    assert ghost.force[0] == pytest.approx(expected, abs=1e-6)


def test_pyramid_edges_lie_on_the_cone():
    cone = friction_pyramid(0.6, 6)
    assert np.allclose(np.hypot(cone[0], cone[1]) / cone[2], 0.6)
