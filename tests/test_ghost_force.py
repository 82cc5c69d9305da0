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
