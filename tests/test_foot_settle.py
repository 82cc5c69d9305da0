"""The settled feet (core/foot_settle.py): standing feet go onto the floor and stop sliding, by their
legs alone, within the preset's limits, and the pass can be turned off."""

import numpy as np
import pinocchio as pin
import pytest
from bench_push import direction, push_frame, pushed, walk
from test_planner import shared_clip_cleaner

from foot_contact_physics.core.foot_settle import settled_line
from foot_contact_physics.core.footstep_planner import load_planner_settings
from foot_contact_physics.core.leg_ik import LegIK
from foot_contact_physics.core.pipeline import FOOT_SIDES, Cleaner, CleanSettings, clean_motion
from foot_contact_physics.core.procedural_walk import procedural_walk
from foot_contact_physics.core.simulate import point_trajectories


@pytest.fixture(scope="module")
def settled():
    """The project's walk with a pivot turn and deliberate skate, cleaned with the default presets."""
    cleaner = Cleaner(procedural_walk(seconds=4.0), CleanSettings())
    while not cleaner.done:
        cleaner.advance(50)
    return cleaner, cleaner.result()


def force_point_tracks(cleaner: Cleaner, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(F, Pf, 3) the force points along q, the floor at z = 0; and each one's side index."""
    layout = cleaner.simulation.layout
    points = tuple(layout.points[i] for i in layout.force_points)
    tracks = point_trajectories(cleaner.character.model, q, points)
    tracks[..., 2] -= cleaner.character.ground_height
    return tracks, np.array([FOOT_SIDES.index(p.foot) for p in points])


def standing(cleaner: Cleaner, side: np.ndarray) -> np.ndarray:
    """(F, 2) the frames each foot is scheduled down and pushes over the preset's `min_load`."""
    sim = cleaner.simulation
    load = sim.result.forces[..., 2] / (cleaner.character.total_mass * 9.81)
    min_load = sim.settings["settle"]["min_load"]
    points = np.array([FOOT_SIDES.index(p.foot) for p in sim.layout.points])
    down = np.stack([sim.active[:, points == k].any(axis=1) for k in range(2)], axis=1)
    pushes = np.stack([np.maximum(load[:, side == k], 0).sum(axis=1) > min_load for k in range(2)], axis=1)
    return down & pushes


def test_only_the_legs_move_and_within_the_presets_limits(settled):
    cleaner, result = settled
    model, sim = cleaner.character.model, cleaner.simulation
    ik = LegIK.of(cleaner.character, FOOT_SIDES, load_planner_settings(sim.settings["planner"])["ik"])
    legs = set(np.concatenate([ik.columns[s] for s in FOOT_SIDES]).tolist())
    changed = 0
    for f in range(len(result.q)):
        if f in result.blended:
            continue
        moved = set(
            np.flatnonzero(np.abs(pin.difference(model, sim.result.q[f], result.q[f])) > 1e-12).tolist()
        )
        assert moved <= legs, f  # pelvis, spine and arms as simulated
        changed += bool(moved)
    assert changed > len(result.q) / 2
    record, limits = result.settled, sim.settings["settle"]
    assert np.linalg.norm(record.shift[..., :2], axis=2).max() <= limits["max_hold"] + 1e-9
    summary = result.report(metrics=False)["settled_feet"]
    assert summary["horizontal_max_mm"] > 5.0 and summary["vertical_max_mm"] > 5.0  # it did something
    assert summary["shortfall_max_mm"] < 5.0  # the legs reach what was asked on this walk


def test_standing_feet_are_lowered_not_below_the_floor_and_slide_less(settled):
    cleaner, result = settled
    before, side = force_point_tracks(cleaner, cleaner.simulation.result.q)
    after, _ = force_point_tracks(cleaner, result.q)
    mocap, _ = force_point_tracks(cleaner, cleaner.reference.q)
    stand = standing(cleaner, side)
    for k in range(2):
        mine = side == k
        low_before, low_after = before[:, mine, 2].min(axis=1), after[:, mine, 2].min(axis=1)
        assert low_after.min() > -1e-3  # never pressed into the floor
        frames = stand[:, k]
        # lowered (never raised: nothing is below the floor) at most to the mocap's contact height,
        # and there on most standing frames (the others are moving: lowered by a share)
        target = np.minimum(np.maximum(mocap[:, mine, 2].min(axis=1), 0.0), low_before)[frames]
        assert np.all(low_after[frames] <= low_before[frames] + 1e-4)
        assert np.all(low_after[frames] >= target - 1e-3)
        assert np.mean(np.abs(low_after[frames] - target) < 1e-3) > 0.5
        assert np.mean(low_before[frames] - target > 1e-3) > 0.2  # the foot hovered above it
        # the slide of the foot (its stillest point) from one standing frame to the next
        both = frames[1:] & frames[:-1]
        slides = [
            np.linalg.norm(np.diff(t[:, mine, :2], axis=0), axis=2).min(axis=1)[both].sum()
            for t in (after, before)
        ]
        assert slides[0] < 0.6 * slides[1], FOOT_SIDES[k]


def test_the_hold_starts_again_at_a_resync():
    """At a re-sync the simulated feet jump onto the mocap's: that jump is no slide to undo, so a
    standing foot's hold starts again from nothing there (the straight generated walk pushed 60 N s
    sideways with `paper`'s objective falls and is re-synced, as in test_simulate.py)."""
    motion = walk(None)
    frame = push_frame(motion)
    cleaner = pushed(motion, True, frame, 60.0 * direction(motion, frame, sideways=True), simulation="paper")
    while not cleaner.done:
        cleaner.advance(50)
    result = cleaner.result()
    resynced = sorted(set(result.simulation.resynced))
    assert resynced  # the test needs a re-sync
    _, side = force_point_tracks(cleaner, result.simulation.q)
    stand = standing(cleaner, side)
    checked = 0
    for r in resynced:
        for k in range(2):
            if stand[r, k]:
                assert np.all(result.settled.shift[r, k, :2] == 0.0), (r, k)
                checked += 1
    assert checked  # a foot stood at a re-sync


@pytest.fixture(scope="module")
def kick():
    """Bandai's kick: its stance legs are straight (98-100 % of their length) where its feet hover."""
    cleaner = shared_clip_cleaner("bandai_1_kick_normal_001.bvh")
    while not cleaner.done:
        cleaner.advance(50)
    return cleaner, cleaner.result()


def test_a_straight_leg_is_not_swung_sideways(kick):
    """Where a leg cannot lower its foot, the foot is moved by at most what was asked, in its
    direction: never sideways off it (by more than `max_miss`), never further down or up."""
    cleaner, result = kick
    limits = cleaner.simulation.settings["settle"]
    asked, made = result.settled.shift, result.settled.reached
    tolerance = limits["max_miss"] + 1e-3
    across = np.stack([-asked[..., 1], asked[..., 0]], axis=-1)
    length = np.linalg.norm(across, axis=-1, keepdims=True)
    sideways = np.abs((made[..., :2] * np.divide(across, length, where=length > 0)).sum(axis=-1))
    assert sideways[length[..., 0] > 1e-4].max() < tolerance
    assert np.all(made[..., 2] >= np.minimum(asked[..., 2], 0.0) - tolerance)  # not further down
    assert np.all(made[..., 2] <= np.maximum(asked[..., 2], 0.0) + tolerance)  # nor up
    assert (np.linalg.norm(asked - made, axis=-1) > 0.01).any()  # the clip has feet it cannot reach


def test_settling_can_be_turned_off(tmp_path):
    simulation = tmp_path / "unsettled.toml"
    simulation.write_text('based_on = "default"\n[settle]\nenabled = false\n')
    result = clean_motion(procedural_walk(seconds=1.5), CleanSettings(simulation=str(simulation)))
    simulated = [f for f in range(len(result.q)) if f not in result.blended]
    np.testing.assert_array_equal(result.q[simulated], result.simulation.q[simulated])
    assert result.settled is None and result.report(metrics=False)["settled_feet"] is None


def test_the_settled_line_gives_the_mean_and_largest_moves():
    summary = {"horizontal_mean_mm": 8.08, "vertical_mean_mm": 1.38, "horizontal_max_mm": 15.0}
    line = settled_line(summary | {"vertical_max_mm": 16.6, "frames_pct": 99.0, "shortfall_max_mm": 1.2})
    assert line == "Feet settled 8.1 mm back, 1.4 mm down (max 15 / 17 mm)"
