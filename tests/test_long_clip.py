"""Memory and long clips in the sidebar's clean: repeated runs do not leak, and a 10-minute 120 fps
clip is read and prepared in bounded memory, shows its progress in chunks and cancels leaving
nothing behind.

Simulating all 72,000 frames would take about an hour and preparing them about two minutes
(`bench/bench_long_clip.py` measures that, as a table), so the test reads the whole 10-minute action,
prepares its first minute (a custom range: model, reference, schedule, planner) and simulates a few
chunks of it.
"""

from __future__ import annotations

import gc
import time
from pathlib import Path

import pytest

bpy = pytest.importorskip("bpy")

from bench_speed import looped  # noqa: E402
from test_ui_operator import ESC, TIMER, data_state  # noqa: E402

import foot_contact_physics  # noqa: E402
from foot_contact_physics.addon.action_io import write_action  # noqa: E402
from foot_contact_physics.addon.armature_build import build_armature  # noqa: E402
from foot_contact_physics.addon.operators import CleanRun  # noqa: E402
from foot_contact_physics.addon.overlay import RESULTS  # noqa: E402
from foot_contact_physics.core.procedural_walk import procedural_walk  # noqa: E402

pytestmark = pytest.mark.blender_api

RUNS = 20
GROWTH_MB = 50.0  # the bound for twenty runs in one session
LONG_FPS, LOOP_SECONDS, LOOPS = 120.0, 6.0, 100  # a straight 6 s walk looped: 10 minutes, 72,000 frames
PREPARED_FRAMES = 7200  # the first minute
# Bound on the peak RSS [MB] of keying the clip, reading it and preparing its first minute. What it
# holds: Blender (~380 MB), the keys (87 animated curves x 72,000 frames, ~70 bytes a key with its
# handles: ~440 MB), the Motion read back (72,000 x 21 bones x 10 doubles: 120 MB) and the prepared
# minute (~100 MB). 1.5 GB leaves room for the allocator and temporaries, not for a copy per frame.
LONG_PEAK_MB = 1536.0


def reset_peak() -> None:
    """Start this process's peak RSS afresh (Linux: 5 to /proc/self/clear_refs)."""
    Path("/proc/self/clear_refs").write_text("5")


def memory_mb() -> dict[str, float]:
    """This process's resident memory now and at its peak [MB] (/proc/self/status), after a
    garbage collection."""
    gc.collect()
    fields = {}
    for line in Path("/proc/self/status").read_text().splitlines():
        key, _, value = line.partition(":")
        if key in ("VmRSS", "VmHWM"):
            fields[key] = int(value.split()[0]) / 1024
    return {"rss": fields["VmRSS"], "peak": fields["VmHWM"]}


@pytest.fixture(scope="module", autouse=True)
def registered():
    foot_contact_physics.register()
    yield
    foot_contact_physics.unregister()


def keyed_walk(scene: bpy.types.Scene, fps: float, seconds: float) -> bpy.types.Object:
    motion = procedural_walk(fps=fps, seconds=seconds)
    scene.render.fps, scene.render.fps_base = round(fps), 1.0
    obj = build_armature(motion.skeleton, "Walker")
    write_action(obj, motion, motion.name)
    return obj


def test_twenty_cleans_in_one_session_do_not_grow_memory(empty_scene):
    walk = keyed_walk(empty_scene, 30.0, 2.0)
    settings = empty_scene.foot_contact
    settings.range_mode, settings.frame_start, settings.frame_end = "CUSTOM", 20, 35
    assert bpy.ops.footcontact.clean() == {"FINISHED"}  # the first run loads and caches what it needs
    start = memory_mb()["rss"]
    for _ in range(RUNS):
        assert bpy.ops.footcontact.clean() == {"FINISHED"}
    growth = memory_mb()["rss"] - start
    print(f"\n{RUNS} cleans in one session: RSS grew {growth:+.1f} MB")
    assert growth < GROWTH_MB
    assert sorted(a.name for a in bpy.data.actions) == ["walk_pivot_turn", "walk_pivot_turn.physics"]
    assert list(RESULTS) == ["walk_pivot_turn.physics"]

    # A result that is gone (removed, or of a file no longer open) is not kept for the overlay.
    bpy.data.actions.remove(bpy.data.actions["walk_pivot_turn.physics"])
    walk.animation_data.action = bpy.data.actions["walk_pivot_turn"]
    walk.animation_data.action.use_fake_user = False
    bpy.data.actions["walk_pivot_turn"].name = "renamed"
    assert bpy.ops.footcontact.clean() == {"FINISHED"}
    assert list(RESULTS) == ["renamed.physics"]


def test_ten_minutes_at_120_fps_read_and_prepare_in_bounded_memory_show_progress_and_cancel(empty_scene):
    reset_peak()
    motion = looped(procedural_walk(fps=LONG_FPS, seconds=LOOP_SECONDS, turn_deg=0.0), LOOPS)
    assert motion.n_frames == 72_000
    empty_scene.render.fps, empty_scene.render.fps_base = round(LONG_FPS), 1.0
    obj = build_armature(motion.skeleton, "Walker")
    write_action(obj, motion, "ten_minutes")
    del motion
    settings = empty_scene.foot_contact
    settings.range_mode, settings.frame_start, settings.frame_end = "CUSTOM", 1, PREPARED_FRAMES
    before = data_state()
    started = time.perf_counter()
    run = CleanRun(bpy.context)  # reads the whole action and prepares the range for the simulation
    prepared = time.perf_counter() - started
    assert run.job.cleaner.source.n_frames == 72_000
    total = run.job.frames_done()[1]
    assert total == PREPARED_FRAMES

    shown = [run.job.frames_done()[0]]
    deadline = time.perf_counter() + 3.0
    while time.perf_counter() < deadline:
        assert run.handle(bpy.context, TIMER)[0] == {"RUNNING_MODAL"}
        shown.append(run.job.frames_done()[0])
    assert shown == sorted(shown) and shown[-1] > shown[1] > 0  # a chunk per tick, frames advance
    assert run.percent == round(100 * shown[-1] / total)

    result, report = run.handle(bpy.context, ESC)
    assert result == {"CANCELLED"} and "nothing was changed" in report[1]
    assert data_state() == before
    peak = memory_mb()["peak"]
    print(
        f"\n10-minute 120 fps clip: read + first minute prepared in {prepared:.1f} s, peak RSS {peak:.0f} MB"
    )
    assert peak < LONG_PEAK_MB
