"""The animator's operators, run for real in background Blender: clean, cancel, undo, switch, contacts.

Clips: the project's generated pivot-turn walk (needs no shared data) and a shared Bandai BVH
turn (skipped when /work/shared/mocap is absent), imported with Blender's own importer.
"""

from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import foot_contact_physics  # noqa: E402
from foot_contact_physics.addon.action_io import (  # noqa: E402
    action_api,
    action_fcurves,
    keys_digest,
    write_action,
)
from foot_contact_physics.addon.armature_build import build_armature  # noqa: E402
from foot_contact_physics.addon.contact_strip import (  # noqa: E402
    OVERRIDES_KEY,
    SCHEDULE_KEY,
    SOURCE_KEY,
    read_track,
)
from foot_contact_physics.addon.operators import (  # noqa: E402
    CleanRun,
    held_line,
    report_line,
    start_job,
    touchdown_line,
)
from foot_contact_physics.addon.overlay import RESULTS, frame_lines  # noqa: E402
from foot_contact_physics.core.motion import Motion, Skeleton  # noqa: E402
from foot_contact_physics.core.procedural_walk import procedural_walk, walk_skeleton  # noqa: E402
from foot_contact_physics.core.simulate import load_simulation_settings  # noqa: E402

pytestmark = pytest.mark.blender_api

BANDAI = "bandai_2_walk-turn-left_normal_001.bvh"
TIMER = SimpleNamespace(type="TIMER", value="NOTHING")
ESC = SimpleNamespace(type="ESC", value="PRESS")


@pytest.fixture(scope="module", autouse=True)
def registered():
    foot_contact_physics.register()
    yield
    foot_contact_physics.unregister()


@pytest.fixture
def walk(empty_scene) -> bpy.types.Object:
    """The generated walk (3 s, a pivot turn halfway) keyed on a new armature, active."""
    motion = procedural_walk(fps=30.0, seconds=3.0)
    empty_scene.render.fps, empty_scene.render.fps_base = 30, 1.0
    empty_scene.frame_start, empty_scene.frame_end = motion.frame_start, motion.frame_end
    obj = build_armature(motion.skeleton, "Walker")
    write_action(obj, motion, motion.name)
    return obj


@pytest.fixture
def bandai(empty_scene, mocap_dir) -> bpy.types.Object:
    bpy.ops.import_anim.bvh(
        filepath=str(mocap_dir / BANDAI),
        rotate_mode="NATIVE",
        update_scene_fps=True,
        update_scene_duration=True,
    )
    return bpy.context.active_object


def key_frames(fc: bpy.types.FCurve) -> np.ndarray:
    co = np.empty(2 * len(fc.keyframe_points), dtype=np.float32)
    fc.keyframe_points.foreach_get("co", co)
    return co[0::2]


def data_state() -> dict:
    """What a failed or cancelled clean must leave alone."""
    return {
        "actions": sorted(a.name for a in bpy.data.actions),
        "objects": sorted(o.name for o in bpy.data.objects),
        "props": {a.name: sorted(a.keys()) for a in bpy.data.actions},
        "hashes": {a.name: keys_digest(a) for a in bpy.data.actions},
        "active": {
            o.name: (o.animation_data.action.name if o.animation_data and o.animation_data.action else None)
            for o in bpy.data.objects
        },
        "fps": (bpy.context.scene.render.fps, bpy.context.scene.render.fps_base),
    }


def test_clean_bakes_a_new_action_on_the_shared_clip(bandai, capfd):
    source = bandai.animation_data.action
    source_name, before = source.name, keys_digest(source)
    started = time.perf_counter()
    assert bpy.ops.footcontact.clean() == {"FINISHED"}
    seconds = time.perf_counter() - started

    physics = bandai.animation_data.action
    assert physics.name == f"{source_name}.physics"
    assert physics[SOURCE_KEY] == bpy.data.actions[source_name]
    original = bpy.data.actions[source_name]
    assert original.use_fake_user and keys_digest(original) == before
    if action_api() == "slotted":
        assert bandai.animation_data.action_slot is not None

    first, last = (round(f) for f in original.frame_range)
    frames = np.arange(first, last + 1)
    curves = action_fcurves(physics)
    assert curves
    for fc in curves:  # every frame keyed, or a constant channel keyed at both ends
        keyed = key_frames(fc)
        assert np.array_equal(keyed, frames) or (
            np.array_equal(keyed, frames[[0, -1]]) and fc.evaluate(first) == fc.evaluate(last)
        )
    hips = [
        fc for fc in curves if fc.data_path.startswith('pose.bones["Hips"]') and "scale" not in fc.data_path
    ]
    assert hips and all(len(fc.keyframe_points) == len(frames) for fc in hips)
    moved = {fc.data_path for fc in curves if len(fc.keyframe_points) == len(frames)}
    assert len(moved) > 20  # the simulated bones, not only the root

    report = physics["foot_contact_report"]
    assert (report["first"], report["last"]) == (first, last)
    assert report["settled_frames_pct"] > 0.0  # what the panel's settled-feet line reads
    assert held_line(report.to_dict()) is None  # Case 1 lets planted feet turn: no heading held
    info = capfd.readouterr().out
    assert "re-synced" in info and "skate" in info and "ZMP out" in info
    print(f"\nfootcontact.clean on {BANDAI}: {len(frames)} frames in {seconds:.2f} s")


def test_switch_action_toggles_original_and_physics(walk):
    source = walk.animation_data.action.name
    assert bpy.ops.footcontact.clean() == {"FINISHED"}
    physics = walk.animation_data.action.name
    assert bpy.ops.footcontact.switch_action() == {"FINISHED"}
    assert walk.animation_data.action.name == source
    if action_api() == "slotted":
        assert walk.animation_data.action_slot is not None
    assert bpy.ops.footcontact.switch_action() == {"FINISHED"}
    assert walk.animation_data.action.name == physics


def test_clean_again_replaces_the_earlier_result(walk):
    source = walk.animation_data.action.name
    assert bpy.ops.footcontact.clean() == {"FINISHED"}
    # From the result, it cleans the source again; invoked in background, it runs to the end.
    assert bpy.ops.footcontact.clean("INVOKE_DEFAULT") == {"FINISHED"}
    assert sorted(a.name for a in bpy.data.actions) == sorted([source, f"{source}.physics"])


def test_one_undo_step_restores_the_scene(walk):
    name, source = walk.name, walk.animation_data.action.name
    before = data_state()
    bpy.ops.ed.undo_push(message="before clean")
    assert bpy.ops.footcontact.clean("EXEC_DEFAULT", True) == {"FINISHED"}  # True: push undo, as the UI
    assert f"{source}.physics" in bpy.data.actions
    bpy.ops.ed.undo()
    assert data_state() == before
    assert bpy.data.objects[name].animation_data.action.name == source


def test_modal_run_simulates_in_chunks_and_bakes(walk):
    run = CleanRun(bpy.context)
    ticks = 0
    while True:
        result, report = run.handle(bpy.context, TIMER)
        ticks += 1
        if result != {"RUNNING_MODAL"}:
            break
    assert result == {"FINISHED"} and report[0] == "INFO"
    assert ticks > 1  # chunks of ~50 ms, not one blocking call
    assert run.timer is None
    assert walk.animation_data.action.name.endswith(".physics")


def test_escape_cancels_and_leaves_everything_as_it_was(walk):
    before = data_state()
    run = CleanRun(bpy.context)
    assert run.handle(bpy.context, TIMER)[0] == {"RUNNING_MODAL"}
    assert not run.job.done
    assert run.handle(bpy.context, SimpleNamespace(type="MOUSEMOVE", value="NOTHING"))[0] == {"PASS_THROUGH"}
    result, report = run.handle(bpy.context, ESC)
    assert result == {"CANCELLED"} and "nothing was changed" in report[1]
    assert run.timer is None
    assert data_state() == before


def test_overridden_contacts_change_the_schedule_the_core_uses(walk):
    scene, source = bpy.context.scene, walk.animation_data.action
    assert bpy.ops.footcontact.analyze() == {"FINISHED"}
    first, detected = read_track(source, SCHEDULE_KEY)
    left = detected[:, 0].astype(bool)
    down = np.flatnonzero(left)[:5] + first  # frames where the left foot is detected down
    up = int(np.flatnonzero(~left)[0] + first)

    scene.frame_preview_start, scene.frame_preview_end = int(down[0]), int(down[-1])
    scene.use_preview_range = True
    assert bpy.ops.footcontact.set_contact(state="NO_CONTACT", foot="LEFT", span="PREVIEW") == {"FINISHED"}
    scene.frame_current = up
    assert bpy.ops.footcontact.set_contact(state="CONTACT", foot="LEFT", span="CURRENT") == {"FINISHED"}
    stored_first, stored = read_track(source, OVERRIDES_KEY)
    assert stored[down - stored_first, 0].tolist() == [-1] * len(down)
    assert stored[up - stored_first].tolist() == [1, 0]

    job = start_job(bpy.context)
    used = job.cleaner.schedule
    offset = job.cleaner.source.frame_start + job.cleaner.first_frame
    assert not used.foot("left").active[down - offset].any()
    assert used.foot("left").active[up - offset]
    assert np.array_equal(used.foot("right").active, detected[:, 1].astype(bool))

    assert bpy.ops.footcontact.analyze() == {"FINISHED"}  # the strip now shows what the core uses
    _, shown = read_track(source, SCHEDULE_KEY)
    assert not shown[down - first, 0].any() and shown[up - first, 0]

    scene.frame_current = int(down[0])
    assert bpy.ops.footcontact.set_contact(state="AUTO", foot="BOTH", span="PREVIEW") == {"FINISHED"}
    job = start_job(bpy.context)
    assert np.array_equal(job.cleaner.schedule.foot("left").active[down - offset], left[down - first])


def test_the_step_rate_reaches_the_simulation(walk):
    """The sidebar's step rate (default the preset's) sets the substeps of every frame: 240 Hz at
    30 fps is 8."""
    settings = bpy.context.scene.foot_contact
    assert settings.step_rate == load_simulation_settings()["step_rate"]
    settings.step_rate = 240.0
    job = start_job(bpy.context)
    assert job.cleaner.simulation.settings["step_rate"] == 240.0
    job.cleaner.advance(1)
    assert job.cleaner.simulation.result.substeps == 8


def test_the_settle_switch_reaches_the_result(walk):
    """The sidebar's Settle Feet (default the preset's: on) decides whether the result's feet are
    settled; off, the baked motion is the simulation's and the stored report has no settled feet."""
    settings = bpy.context.scene.foot_contact
    assert settings.settle_feet is load_simulation_settings()["settle"]["enabled"] is True
    settings.settle_feet = False
    job = start_job(bpy.context)
    job.cleaner.advance(job.cleaner.reference.n_frames)
    result = job.cleaner.result()
    assert result.settled is None
    simulated = [f for f in range(len(result.q)) if f not in result.blended]
    np.testing.assert_array_equal(result.q[simulated], result.simulation.q[simulated])


def test_custom_range_to_an_nla_strip(walk):
    settings = bpy.context.scene.foot_contact
    settings.range_mode, settings.frame_start, settings.frame_end = "CUSTOM", 20, 60
    settings.use_nla, settings.blend_frames = True, 4
    source = walk.animation_data.action
    assert bpy.ops.footcontact.clean() == {"FINISHED"}

    anim = walk.animation_data
    assert anim.action is None
    (track,) = anim.nla_tracks
    (strip,) = track.strips
    physics = strip.action
    assert physics.name == f"{source.name}.physics" and not track.mute
    if action_api() == "slotted":
        assert strip.action_slot is not None
    report = physics["foot_contact_report"]
    assert (report["first"], report["last"]) == (20, 60)
    by_path = {(fc.data_path, fc.array_index): fc for fc in action_fcurves(source)}
    outside = inside = 0.0
    for fc in action_fcurves(physics):
        original = by_path[(fc.data_path, fc.array_index)]
        outside = max(outside, *(abs(fc.evaluate(f) - original.evaluate(f)) for f in (1, 10, 19, 62, 90)))
        inside = max(inside, *(abs(fc.evaluate(f) - original.evaluate(f)) for f in range(25, 56)))
    assert outside < 1e-5 < inside  # frames outside the range are the source's
    cached = RESULTS[physics.name]
    loaded = int(np.argmax(np.linalg.norm(cached.forces, axis=2).sum(axis=1)))
    pushing = int((np.linalg.norm(cached.forces[loaded], axis=1) > 1e-9).sum())
    assert cached.first_frame == 20 and pushing > 0
    lines = frame_lines(cached, 20 + loaded, 1.0)
    drawn = len(lines["forces"]) + len(lines["forces_above"])
    assert drawn == 6 * pushing  # shaft + head, on the floor or from above it
    assert len(lines["forces_above"]) == 6 * int(
        (np.linalg.norm(cached.forces[loaded], axis=1)[cached.above[loaded]] > 1e-9).sum()
    )

    assert bpy.ops.footcontact.switch_action() == {"FINISHED"}
    assert track.mute and anim.action == source
    assert bpy.ops.footcontact.switch_action() == {"FINISHED"}
    assert not track.mute and anim.action is None


def _one_line_error(match: str) -> None:
    with pytest.raises(RuntimeError, match=match) as err:
        bpy.ops.footcontact.clean()
    message = str(err.value).strip()
    assert message.startswith("Error:") and "\n" not in message and "Traceback" not in message


def test_bad_input_is_one_error_line_and_changes_nothing(walk):
    scene = bpy.context.scene
    settings = scene.foot_contact
    settings.range_mode, settings.frame_start, settings.frame_end = "CUSTOM", 500, 600
    before = data_state()
    _one_line_error("outside the clip")
    assert data_state() == before

    settings.range_mode = "ACTION"
    bpy.context.view_layer.objects.active = None
    _one_line_error("expected an armature, got nothing")

    mesh = bpy.data.objects.new("Box", bpy.data.meshes.new("Box"))
    scene.collection.objects.link(mesh)
    bpy.context.view_layer.objects.active = mesh
    before = data_state()
    _one_line_error("a mesh object")

    bare = build_armature(walk_skeleton(), "Unanimated")
    before = data_state()
    _one_line_error("has no active action")
    assert data_state() == before

    rest = np.repeat(np.eye(4)[None], 3, axis=0)
    rest[1:, 1, 3] = (1.0, 2.0)
    chain = Skeleton(["a", "b", "c"], [-1, 0, 1], rest, [1.0, 1.0, 1.0])
    rotations = np.zeros((10, 3, 4))
    rotations[..., 0] = 1.0
    obj = build_armature(chain, "Chain")
    write_action(obj, Motion(chain, np.zeros((10, 3, 3)), rotations, np.ones((10, 3, 3)), 30.0), "wiggle")
    before = data_state()
    _one_line_error("missing role")
    assert data_state() == before
    assert bare.animation_data is None


def test_the_touchdown_line_says_late_early_or_on_time_and_the_missed():
    r = {"touchdowns_count": 12, "touchdowns_mean_delay_frames": 1.42, "touchdowns_max_delay_frames": 3.0}
    late = touchdown_line(r | {"touchdowns_missed": 0})
    assert late == "12 touchdowns 1.4 frames late on average (latest +3)"
    early = touchdown_line(r | {"touchdowns_mean_delay_frames": -0.6, "touchdowns_missed": 2})
    assert early == "12 touchdowns 0.6 frames early on average (latest +3), 2 never down"
    assert "on time" in touchdown_line(r | {"touchdowns_mean_delay_frames": 0.2, "touchdowns_missed": 0})


def test_a_case2_clean_tells_the_panel_how_far_it_held_the_planted_feet(walk):
    """Case 2's cones let no loaded foot turn, so its plan holds the generated walk's pivoting foot
    at its landing heading; the stored report gives each foot's largest held turn and the panel's
    line reads them. Case 1 (the default) holds none and shows no such line."""
    bpy.context.scene.foot_contact.case = "case2"
    assert bpy.ops.footcontact.clean() == {"FINISHED"}
    report = walk.animation_data.action["foot_contact_report"]
    held = {side: report[f"held_heading_{side}_deg"] for side in ("left", "right")}
    assert held["left"] > 60.0  # the pivot turn (81.5 degrees about the left ball) is held back
    assert 0.0 <= held["right"] < held["left"]
    turns = f"left {held['left']:.0f}\N{DEGREE SIGN}, right {held['right']:.0f}\N{DEGREE SIGN}"
    assert held_line(report) == f"Planted feet held off the mocap's heading by up to {turns}"
    assert held_line({"case": "Case 1", "skate_before": 3.0}) is None


def test_the_report_line_names_end_drifts_and_solver_fallbacks():
    """The line a user reads tells the drifts undone at the clip's end and the steps OSQP solved
    after DAQP failed apart from the falls, with their frames; a clean without them says neither."""
    summary = dict(
        first=1, last=40, seconds=1.0, resynced=1, falls=0, failed=0, relaxed=0, end_drifts=1,
        resynced_frames=[33], fallback_frames=[5, 6, 7, 12],
        skate_before=3.0, skate_after=1.0, penetrate_before=1.0, penetrate_after=0.0,
        zmp_out_before=40.0, zmp_out_after=10.0,
    )  # fmt: skip
    line = report_line("walk", summary)
    assert "1 re-synced at 33 (0 falls, 1 end drift undone, 0 failed solves)" in line
    assert "4 solved by OSQP after DAQP failed at 5-7, 12" in line
    plain = report_line(
        "walk", summary | {"resynced": 0, "resynced_frames": [], "end_drifts": 0, "fallback_frames": []}
    )
    assert "end drift" not in plain and "OSQP" not in plain
