"""Time `write_action` and `read_motion` on a 100-bone armature with a 10,000-frame action.

Every frame keyed: quaternion rotations on every bone plus the root's location (other locations
and scales are constant, so they are keyed on the first and last frame). Two extra reads time the
slower paths: keys on every 4th frame, LINEAR (numpy interpolation) and BEZIER (`FCurve.evaluate`).
Prints a markdown table. Run: `uv run python bench/bench_action_io.py`.
"""

from __future__ import annotations

import os
import platform
import time

import bpy
import numpy as np

from foot_contact_physics.addon.action_io import action_api, assigned_fcurves, read_motion, write_action
from foot_contact_physics.addon.armature_build import build_armature
from foot_contact_physics.core.motion import Motion, Skeleton, quaternion_matrices

N_BONES = 100
N_FRAMES = 10_000


def tree_skeleton(rng: np.random.Generator) -> Skeleton:
    """A random tree of short chains, bones 5-30 cm long, random rest orientations [m]."""
    parents = np.array([-1] + [int(rng.integers(max(0, b - 4), b)) for b in range(1, N_BONES)])
    rest = np.tile(np.eye(4), (N_BONES, 1, 1))
    rest[:, :3, :3] = quaternion_matrices(rng.normal(size=(N_BONES, 4)))
    for b in range(1, N_BONES):
        rest[b, :3, 3] = rest[parents[b], :3, 3] + 0.2 * rng.normal(size=3)
    return Skeleton([f"bone_{b:03d}" for b in range(N_BONES)], parents, rest, rng.uniform(0.05, 0.3, N_BONES))


def swinging_motion(skeleton: Skeleton, rng: np.random.Generator, n_frames: int) -> Motion:
    """Each bone swings about its own axis, +-1 rad at its own frequency; the root walks along x."""
    t = np.arange(n_frames)[:, None] / 30.0
    axes = rng.normal(size=(N_BONES, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    half = 0.5 * np.sin(rng.uniform(0.5, 3.0, N_BONES) * t + rng.uniform(0, 6, N_BONES))
    rotations = np.concatenate([np.cos(half)[..., None], np.sin(half)[..., None] * axes], -1)
    locations = np.zeros((n_frames, N_BONES, 3))
    locations[:, 0, 0] = 1.4 * t[:, 0]
    locations[:, 0, 2] = 0.03 * np.sin(2 * np.pi * 2 * t[:, 0])
    return Motion(skeleton, locations, rotations, np.ones_like(locations), fps=30.0)


def spread_keys(obj: bpy.types.Object, step: int, interpolation: str) -> None:
    """Move every key from frame f to 1 + step (f - 1) and set its interpolation."""
    for fc in assigned_fcurves(obj):
        points = fc.keyframe_points
        co = np.empty(2 * len(points), dtype=np.float32)
        points.foreach_get("co", co)
        co[0::2] = 1 + step * (co[0::2] - 1)
        points.foreach_set("co", co)
        for point in points:
            point.interpolation = interpolation
        fc.update()


def timed(call):
    started = time.perf_counter()
    result = call()
    return result, time.perf_counter() - started


def main() -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    rng = np.random.default_rng(0)
    skeleton = tree_skeleton(rng)
    obj = build_armature(skeleton, "bench")
    motion = swinging_motion(skeleton, rng, N_FRAMES)

    rows = []
    _, seconds = timed(lambda: write_action(obj, motion, "every_frame"))
    keys = sum(len(fc.keyframe_points) for fc in assigned_fcurves(obj))
    rows.append(("write_action, every frame", seconds, keys))
    read, seconds = timed(lambda: read_motion(obj))
    assert read.n_frames == N_FRAMES
    rows.append(("read_motion, every frame keyed", seconds, keys))

    step = 4
    frame_range = (1, 1 + step * (N_FRAMES // step - 1))
    sparse = swinging_motion(skeleton, rng, N_FRAMES // step)
    for interpolation in ("LINEAR", "BEZIER"):
        write_action(obj, sparse, f"every_{step}th_{interpolation.lower()}")
        spread_keys(obj, step, interpolation)
        keys = sum(len(fc.keyframe_points) for fc in assigned_fcurves(obj))
        _, seconds = timed(lambda: read_motion(obj, frame_range=frame_range))
        rows.append((f"read_motion, keys every {step}th frame, {interpolation}", seconds, keys))

    print(f"{N_BONES} bones, {N_FRAMES} frames; bpy {bpy.app.version_string} ({action_api()} action API)")
    print(f"{platform.platform()}, {os.cpu_count()} CPUs, Python {platform.python_version()}")
    print()
    print("| operation | time (s) | keys |")
    print("|---|---:|---:|")
    for label, seconds, keys in rows:
        print(f"| {label} | {seconds:.3f} | {keys:,} |")


if __name__ == "__main__":
    main()
