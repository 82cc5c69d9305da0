"""The supported COM path (core/com_path.py): the mocap's COM moved so that its ZMP stays inside the
reference's support, and the simulation's COM term tracking it."""

import numpy as np
import pinocchio as pin
import pytest
from conftest import MOCAP_DIR
from scipy.spatial import ConvexHull

from foot_contact_physics.addon.action_io import read_motion
from foot_contact_physics.addon.scene_import import load_armature
from foot_contact_physics.core.balance_metrics import ground_wrench, hull_distance, zero_moment_point
from foot_contact_physics.core.com_path import GRAVITY, supported_com_path
from foot_contact_physics.core.pipeline import Cleaner, CleanSettings
from foot_contact_physics.core.procedural_walk import procedural_walk
from foot_contact_physics.core.simulate import point_trajectories

FPS, HEIGHT, MARGIN = 30.0, 0.9, 0.02
FOOT = np.array([[0.1, 0.05], [0.1, -0.05], [-0.1, 0.05], [-0.1, -0.05]])  # a 20 x 10 cm plate [m]


def lipm_zmp(path: np.ndarray, com: np.ndarray) -> np.ndarray:
    """(F - 2, 2) the pendulum's ZMP of a horizontal path, the heights and their accelerations
    those of `com` (F, 3), by central differences (frames 1..F-2)."""
    acc = (path[2:] - 2 * path[1:-1] + path[:-2]) * FPS**2
    z_acc = np.gradient(np.gradient(com[:, 2])) * FPS**2
    return path[1:-1] - (com[1:-1, 2:] / (GRAVITY + z_acc[1:-1, None])) * acc


def inside_by(point: np.ndarray, polygon: np.ndarray) -> float:
    """How far [m] `point` lies inside the convex hull of `polygon` (negative: outside)."""
    hull = ConvexHull(polygon)
    return float(-(hull.equations[:, :2] @ point + hull.equations[:, 2]).max())


def standing(com_xy: np.ndarray, frames: int = 60) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A body standing still with its COM at `com_xy` over one foot plate at the origin: COM (F, 3),
    points (F, 4, 3) on the ground, all down."""
    com = np.tile([*com_xy, HEIGHT], (frames, 1))
    points = np.tile(np.column_stack([FOOT, np.zeros(4)]), (frames, 1, 1))
    return com, points, np.ones((frames, 4), bool)


def test_a_supported_reference_keeps_its_path():
    com, points, active = standing([0.03, -0.01])  # still, 2-4 cm inside the plate
    path, status = supported_com_path(com, points, active, FPS, 0.0, MARGIN, 1e-3)
    assert status == "solved"
    assert np.abs(path - com[:, :2]).max() < 1e-5


def test_a_com_standing_off_its_foot_is_moved_into_the_support():
    """Standing still, the ZMP is the COM: 10 cm in front of the plate is impossible, so the path
    comes back to the foot's edge and its ZMP `margin` inside it (the path itself bows out a
    little: a COM that accelerates back may hang over the edge)."""
    com, points, active = standing([0.2, 0.0])
    path, status = supported_com_path(com, points, active, FPS, 0.0, MARGIN, 1e-3)
    assert status == "solved"
    zmp = lipm_zmp(path, com)
    assert min(inside_by(p, FOOT) for p in zmp) >= MARGIN - 1e-4
    middle = path[20:40, 0]  # away from the unconstrained end frames (which it leaves for 0.2)
    assert (middle > 0.1 - MARGIN).all() and (middle < 0.11).all()  # measured 0.096-0.105 m


def test_a_rate_of_angular_momentum_moves_the_path_under_its_zmp():
    """A body at rest over the plate's centre that turns forward (dL_y/dt < 0) has its ZMP shifted
    forward by -dL_y / (m g): 10 cm puts it on the plate's front edge, so the path leans back until
    that ZMP is `margin` inside again: the path 1.5-2 cm behind the centre (it bows forward a little,
    as a COM accelerating back may)."""
    com, points, active = standing([0.0, 0.0])
    moment = np.tile([0.0, -0.1 * GRAVITY], (len(com), 1))  # per unit mass [m^2/s^2]
    path, status = supported_com_path(com, points, active, FPS, 0.0, MARGIN, 1e-3, moment)
    assert status == "solved"
    zmp = lipm_zmp(path, com) + np.array([0.1, 0.0])  # the angular momentum's shift
    assert min(inside_by(p, FOOT) for p in zmp) >= MARGIN - 1e-4
    middle = path[20:40, 0]
    assert (middle < -0.015).all() and (middle > -0.025).all()  # measured -0.0158..-0.0173 m
    assert np.abs(path[20:40, 1]).max() < 1e-4  # nothing moves it sideways


def test_a_single_point_down_supports_a_small_square_about_it():
    com, points, active = standing([0.05, 0.05])
    active[:, 1:] = False  # only the front-left corner (0.1, 0.05) is down
    path, _ = supported_com_path(com, points, active, FPS, 0.0, MARGIN, 1e-3)
    zmp = lipm_zmp(path, com)
    assert np.linalg.norm(zmp - FOOT[0], axis=1).max() <= np.sqrt(2) * 0.01 + 1e-4


def test_flight_frames_are_not_constrained():
    """A leap: the reference's COM moves on in the air where nothing is down; those frames keep it,
    and only the landing's support moves the path."""
    com, points, active = standing([0.0, 0.0], frames=90)
    com[:, 0] = np.linspace(0.0, 0.9, 90)  # 0.9 m in 3 s, at a steady 0.3 m/s: no acceleration
    active[30:60] = False
    points[:, :, 0] += com[:, :1]  # the foot moves with the body, so the ZMP is over it when down
    path, status = supported_com_path(com, points, active, FPS, 0.0, MARGIN, 1e-3)
    assert status == "solved"
    assert np.abs(path - com[:, :2]).max() < 1e-5


def test_a_long_clip_far_from_the_origin_gets_the_same_path_in_windows():
    """40 s (three QP windows) of standing off the foot, 500 m from the world's origin: the path is
    the one at the origin moved there, its ZMP on the foot in every frame, across the windows'
    joins too, and it does not jump where one window hands over to the next."""
    com, points, active = standing([0.2, 0.0], frames=1200)
    near, status = supported_com_path(com, points, active, FPS, 0.0, MARGIN, 1e-3)
    far_away = np.array([500.0, -300.0, 0.0])
    far, far_status = supported_com_path(com + far_away, points + far_away, active, FPS, 0.0, MARGIN, 1e-3)
    assert status == far_status == "solved"
    assert np.abs(far - far_away[:2] - near).max() < 1e-4
    depth = np.array([inside_by(p, FOOT) for p in lipm_zmp(near, com)])
    # a window's free end leans its last frames out a little, so a state it hands over may be one
    # the margin cannot hold (its COM past the edge, moving out): there the ZMP stays on the plate
    assert depth.min() >= 0.0  # measured 7 mm inside after the first join
    assert (depth >= MARGIN - 1e-4).mean() > 0.95
    assert np.abs(np.diff(near[50:-50], axis=0)).max() < 1e-3  # [m a frame]: held still, no seam


def test_a_jump_in_the_mocap_starts_a_new_path():
    """A loop's seam: the mocap (body and foot) jumps 1 m back between two frames. The path jumps
    with it (no body could follow a smoothed one) and is the same on both sides as for either part
    alone."""
    com, points, active = standing([0.0, 0.0], frames=120)
    com[:, 0] = np.linspace(0.0, 1.2, 120)  # walking at 0.3 m/s over its moving foot
    points[:, :, 0] += com[:, :1]
    com[60:, 0] -= 1.0
    points[60:, :, 0] -= 1.0
    path, status = supported_com_path(com, points, active, FPS, 0.0, MARGIN, 1e-3)
    assert status == "solved"
    assert path[59, 0] - path[60, 0] > 0.95
    second, _ = supported_com_path(com[60:], points[60:], active[60:], FPS, 0.0, MARGIN, 1e-3)
    assert np.abs(path[60:] - second).max() < 1e-5


@pytest.fixture(scope="module")
def kick():
    path = MOCAP_DIR / "bandai_1_kick_normal_001.bvh"
    if not path.is_file():
        pytest.skip(f"mocap clip not found: {path}")
    cleaner = Cleaner(read_motion(load_armature(path)))
    sim = cleaner.simulation
    force = sim.layout.force_points
    points = point_trajectories(
        cleaner.character.model, cleaner.reference.q, tuple(sim.layout.points[i] for i in force)
    )
    return cleaner, points, sim.active[:, force]


def test_the_kicks_path_has_its_zmp_in_the_support_where_the_mocaps_is_not(kick):
    cleaner, points, active = kick
    sim = cleaner.simulation
    com, path = sim.planner.com, sim.result.com_path
    assert sim.result.com_path_status == "solved"
    frames = [k for k in range(1, len(com) - 1) if active[k].any()]

    def outside(xy):
        zmp = lipm_zmp(xy, com)
        return np.array([hull_distance(zmp[k - 1], points[k, active[k], :2]) for k in frames])

    assert (outside(com[:, :2]) > 0.03).mean() > 0.2  # measured 31 % of the support frames
    # the path's ZMP is inside (a lone point or a line of points stands for a 2 cm square about each)
    assert outside(path).max() < 0.015  # measured 7 mm
    shift = np.linalg.norm(path - com[:, :2], axis=1)
    assert np.median(shift) < 0.01 and shift.max() < 0.15  # measured 4 and 89 mm: as little as it takes


def test_with_support_angular_the_kicks_path_has_its_whole_zmp_in_the_support(kick):
    """The `angular_path` preset (`support_angular = 1`): the path's ZMP with the mocap's rate of
    angular momentum about the COM (balance_metrics' Newton-Euler ZMP, computed apart from the
    path's own rows) is inside the support, where the linear pendulum's path (the default) leaves
    that ZMP centimetres out."""
    cleaner, points, active = kick
    angular = Cleaner(cleaner.source, CleanSettings(simulation="angular_path")).simulation.result
    assert angular.com_path_status == "solved"
    ref, model = cleaner.reference, cleaner.character.model
    wrench = ground_wrench(model, ref.q, ref.v, ref.a)
    mass, ground = pin.computeTotalMass(model), cleaner.character.ground_height
    com = cleaner.simulation.planner.com
    z_acc = np.gradient(np.gradient(com[:, 2])) * ref.fps**2
    frames = [k for k in range(1, len(com) - 1) if active[k].any()]

    def outside(path):
        acc = np.zeros((len(com), 3))
        acc[1:-1, :2] = (path[2:] - 2 * path[1:-1] + path[:-2]) * ref.fps**2
        acc[:, 2] = z_acc + GRAVITY
        force = mass * acc
        zmp = zero_moment_point(np.column_stack([path, com[:, 2]]), force, wrench.torque, ground)
        return np.array([hull_distance(zmp[k], points[k, active[k], :2]) for k in frames])

    assert outside(angular.com_path).max() < 0.015  # measured 7 mm (a lone point's square)
    assert outside(cleaner.simulation.result.com_path).max() > 0.05  # measured 0.44 m


def test_the_simulated_com_follows_the_path_rather_than_the_mocaps(kick):
    """Over the kick's first 70 frames (before its first re-sync), the simulated COM stays nearer
    the supported path than the mocap's COM."""
    cleaner, _, _ = kick
    sim = cleaner.simulation
    sim.advance(70)
    assert not sim.result.resynced
    model, data = cleaner.character.model, cleaner.character.model.createData()
    com = np.array([pin.centerOfMass(model, data, q)[:2] for q in sim.result.q[:70]])
    to_path = np.linalg.norm(com - sim.result.com_path[:70], axis=1).mean()
    to_mocap = np.linalg.norm(com - sim.planner.com[:70, :2], axis=1).mean()
    assert to_path < to_mocap


def test_the_paper_preset_tracks_no_path():
    cleaner = Cleaner(procedural_walk(fps=FPS), CleanSettings(simulation="paper"))
    assert cleaner.simulation.result.com_path is None
    assert cleaner.simulation.result.com_path_status == "off"
