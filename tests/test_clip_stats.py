"""Clip statistics and the frame-rate warning on the generated walk."""

import re

import numpy as np

from foot_contact_physics.core.clip_stats import clip_stats
from foot_contact_physics.core.procedural_walk import procedural_walk


def tracks():
    motion = procedural_walk(fps=30.0)
    heads = motion.world_heads()
    names = motion.skeleton.names
    feet = [names.index(n) for n in ("LeftFoot", "LeftToeBase", "RightFoot", "RightToeBase")]
    return heads[:, names.index("Hips")], heads[:, feet]


def test_true_rate_gives_human_speeds_and_no_warning():
    root, feet = tracks()
    stats = clip_stats(root, feet, 30.0)
    assert stats.frame_rate_warning is None
    assert 0.5 < stats.root_speed["p50"] < 2.0
    assert stats.duration_s == (root.shape[0] - 1) / 30.0


def test_a_lying_rate_is_warned_and_the_true_rate_offered():
    root, feet = tracks()
    stats = clip_stats(root, feet, 120.0)
    assert stats.frame_rate_warning is not None
    offered = float(re.search(r"--fps ([0-9.]+) or lower", stats.frame_rate_warning).group(1))
    assert 30.0 <= offered < 120.0
    assert clip_stats(root, feet, offered).frame_rate_warning is None
    assert np.isclose(stats.root_speed["p95"], 4 * clip_stats(root, feet, 30.0).root_speed["p95"])


def test_very_short_clip_does_not_fail():
    root, feet = tracks()
    stats = clip_stats(root[:2], feet[:2], 30.0)
    assert stats.frame_rate_warning is None and stats.frames == 2
