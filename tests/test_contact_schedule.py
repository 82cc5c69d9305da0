"""Contact schedule of reference foot points (core/contact_schedule.py)."""

from __future__ import annotations

import numpy as np
import pytest

from foot_contact_physics.core.contact_schedule import (
    ScheduleThresholds,
    detect_contacts,
    frame_runs,
    load_thresholds,
    spans,
)
from foot_contact_physics.core.presets import PresetError

FPS = 60.0
TH = ScheduleThresholds(0.03, 0.05, 0.4, 0.8, min_contact_frames=4, min_gap_frames=3)


def _walk(
    frames: int = 240, period: int = 60, noise: float = 0.002, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Two points (left, right) alternating 60 % stance, 40 % swing; returns positions and truth."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames)
    pos = np.zeros((frames, 2, 3))
    truth = np.zeros((frames, 2), dtype=bool)
    for p, shift in enumerate((0, period // 2)):
        phase = ((t + shift) % period) / period
        swing = phase >= 0.6
        s = np.where(swing, (phase - 0.6) / 0.4, 0.0)
        pos[:, p, 2] = 0.15 * np.sin(np.pi * s)
        step = np.floor((t + shift) / period) + s  # forward progress only during swing
        pos[:, p, 0] = 0.6 * step
        pos[:, p, 1] = 0.1 * (1 - 2 * p)
        truth[:, p] = ~swing
    return pos + rng.normal(scale=noise, size=pos.shape), truth


def test_stance_and_swing_are_found():
    pos, truth = _walk()
    sched = detect_contacts(pos, FPS, ["l", "r"], ["left", "right"], thresholds=TH)
    # apart from a few frames at each touch-down and lift-off, the schedule is the truth
    assert (sched.active == truth).mean() > 0.93
    core = truth & np.roll(truth, 3, axis=0) & np.roll(truth, -3, axis=0)
    assert sched.active[core].all()
    swing_core = ~truth & np.roll(~truth, 3, axis=0) & np.roll(~truth, -3, axis=0)
    assert not sched.active[swing_core].any()


def test_no_span_is_shorter_than_the_minimum():
    pos, _ = _walk(noise=0.01, seed=3)  # noisy enough to flicker without the span rules
    sched = detect_contacts(pos, FPS, ["l", "r"], ["left", "right"], thresholds=TH)
    for p in range(2):
        for start, end in spans(sched.active[:, p]):
            assert end - start >= TH.min_contact_frames
        inner_gaps = [(s, e) for s, e in spans(~sched.active[:, p]) if s > 0 and e < len(pos)]
        assert all(e - s >= TH.min_gap_frames for s, e in inner_gaps)


def test_hysteresis_keeps_the_state_between_thresholds():
    # slow (0.06 m/s) rise to 0.04 m, on to 0.06 m, back to 0.04 m: only crossing 0.05 m lifts it
    z = np.concatenate([np.linspace(0, 0.04, 40), np.linspace(0.04, 0.06, 20), np.linspace(0.06, 0.04, 20)])
    pos = np.zeros((len(z), 1, 3))
    pos[:, 0, 2] = z
    sched = detect_contacts(pos, FPS, ["p"], ["left"], thresholds=TH)
    lift = np.argmax(z > TH.height_off)
    np.testing.assert_array_equal(sched.active[:, 0], np.arange(len(z)) < lift)
    assert not sched.active[-1, 0]  # back between the thresholds, still up


def test_fast_points_are_not_down_even_when_low():
    pos = np.zeros((30, 1, 3))
    pos[:, 0, 0] = np.arange(30) * 2.0 / FPS  # sliding at 2 m/s on the floor
    sched = detect_contacts(pos, FPS, ["p"], ["left"], thresholds=TH)
    assert not sched.active.any()


def test_flight_and_foot_summaries():
    z = np.concatenate([np.zeros(20), 0.3 * np.sin(np.linspace(0, np.pi, 20)), np.zeros(20)])
    pos = np.zeros((60, 2, 3))
    pos[:, :, 2] = z[:, None]
    sched = detect_contacts(pos, FPS, ["l", "r"], ["left", "right"], ground=0.0, thresholds=TH)
    assert len(sched.flight_spans()) == 1
    start, end = sched.flight_spans()[0]
    assert 18 <= start <= 24 and 36 <= end <= 42
    left = sched.foot("left")
    assert left.spans == [(0, start), (end, 60)]
    np.testing.assert_array_equal(left.active, ~sched.flight)
    sched.active[:, 1] = True  # an edit (as a UI would make) shows in the summaries
    assert not sched.flight.any()


def test_ground_height_shifts_the_thresholds():
    pos = np.zeros((20, 1, 3))
    pos[:, 0, 2] = 1.0
    assert detect_contacts(pos, FPS, ["p"], ["left"], ground=0.99, thresholds=TH).active.all()
    assert not detect_contacts(pos, FPS, ["p"], ["left"], ground=0.0, thresholds=TH).active.any()


def test_preset_loads_and_rejects_reversed_hysteresis(tmp_path):
    th = load_thresholds()
    assert th.height_off >= th.height_on and th.speed_off >= th.speed_on
    bad = tmp_path / "bad.toml"
    bad.write_text(
        "[height]\non = 0.05\noff = 0.03\n[speed]\non = 0.4\noff = 0.8\n"
        "[span]\nmin_contact_frames = 3\nmin_gap_frames = 3\n"
    )
    with pytest.raises(PresetError, match="hysteresis"):
        load_thresholds(bad)


def test_spans_are_runs_of_true():
    mask = np.array([1, 1, 0, 1, 0, 0, 1], dtype=bool)
    assert spans(mask) == [(0, 2), (3, 4), (6, 7)]
    assert spans(np.zeros(3, dtype=bool)) == []


def test_frame_runs_group_consecutive_frame_numbers():
    assert frame_runs([9, 3, 5, 4, 1, 4]) == [(1, 1), (3, 5), (9, 9)]
    assert frame_runs([]) == []
