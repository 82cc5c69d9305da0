"""Bad input and faults in the sidebar's operators: one error line that says what is wrong and what
to do, no traceback on stdout or stderr, and the scene (objects, actions, keys, active actions)
exactly as it was; or, for a schedule the physics cannot follow, a finished bake whose report names
the frames the simulation recovered on.

Every clip is generated here: the project's procedural walk, cut, broken or keyed on a rig that is
not a humanoid.
"""

from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from test_input_checks import lying  # noqa: E402
from test_rig import quadruped, skeleton_of, without  # noqa: E402
from test_ui_operator import ESC, TIMER, data_state, registered  # noqa: E402, F401 -- registered: a fixture

from foot_contact_physics.addon import operators  # noqa: E402
from foot_contact_physics.addon.action_io import action_fcurves, keys_digest, write_action  # noqa: E402
from foot_contact_physics.addon.armature_build import build_armature  # noqa: E402
from foot_contact_physics.addon.operators import CleanRun, user_message  # noqa: E402
from foot_contact_physics.addon.presets_menu import CharacterPresets, RigMapPresets  # noqa: E402
from foot_contact_physics.core.motion import Motion, Skeleton  # noqa: E402
from foot_contact_physics.core.pipeline import Cleaner  # noqa: E402
from foot_contact_physics.core.presets import PRESETS_DIR  # noqa: E402
from foot_contact_physics.core.procedural_walk import procedural_walk  # noqa: E402

pytestmark = pytest.mark.blender_api

SECONDS = 1.5  # of walk: long enough for a stride of each foot, short enough to clean in about a second


@pytest.fixture
def scene(empty_scene) -> bpy.types.Scene:
    empty_scene.render.fps, empty_scene.render.fps_base = 30, 1.0
    return empty_scene


@pytest.fixture
def walk_motion() -> Motion:
    return procedural_walk(fps=30.0, seconds=SECONDS)


@pytest.fixture
def walk(scene, walk_motion) -> bpy.types.Object:
    """The generated walk keyed on a new armature, active."""
    return keyed(walk_motion.skeleton, walk_motion, "Walker")


def keyed(skeleton: Skeleton, motion: Motion, name: str) -> bpy.types.Object:
    obj = build_armature(skeleton, name)
    write_action(obj, motion, motion.name or "clip")
    return obj


def still(skeleton: Skeleton, frames: int = 10, name: str = "still") -> Motion:
    """`frames` frames of the rest pose."""
    n = len(skeleton.names)
    rotations = np.zeros((frames, n, 4))
    rotations[..., 0] = 1.0
    return Motion(skeleton, np.zeros((frames, n, 3)), rotations, np.ones((frames, n, 3)), 30.0, name=name)


def bones_of(motion: Motion, skeleton: Skeleton) -> Motion:
    """`motion`'s keys of the bones `skeleton` keeps (same names), on `skeleton`."""
    k = [motion.skeleton.index(name) for name in skeleton.names]
    return Motion(
        skeleton, motion.locations[:, k], motion.rotations[:, k], motion.scales[:, k], motion.fps, name="cut"
    )


def error_line(capfd, operator=None) -> str:
    """Run `operator` (the clean by default), expecting it to refuse: returns the one line the user
    sees, having checked it is one line, that no traceback was printed and that nothing changed."""
    operator = operator or bpy.ops.footcontact.clean
    before = data_state()
    capfd.readouterr()
    with pytest.raises(RuntimeError) as err:
        operator()
    out, errors = capfd.readouterr()
    message = str(err.value).strip()
    assert message.startswith("Error: ") and "\n" not in message
    assert "Traceback" not in out + errors and "Traceback" not in message
    assert data_state() == before
    return message.removeprefix("Error: ")


def info_line(capfd, operator=None) -> str:
    """Run `operator` (the clean by default) to the end: its one INFO line, with no traceback."""
    capfd.readouterr()
    assert (operator or bpy.ops.footcontact.clean)() == {"FINISHED"}
    out, errors = capfd.readouterr()
    assert "Traceback" not in out + errors
    (line,) = [line for line in out.splitlines() if line.startswith("Info: ")]
    return line.removeprefix("Info: ")


def set_key(action: bpy.types.Action, path_part: str, index: int, key: int, value: float) -> None:
    (fc,) = [fc for fc in action_fcurves(action) if path_part in fc.data_path and fc.array_index == index]
    point = fc.keyframe_points[key]
    point.co = (point.co[0], value)


def physics_of(obj: bpy.types.Object) -> bpy.types.Action:
    physics = obj.animation_data.action
    assert physics.name.endswith(".physics")
    return physics


# -- what is selected -------------------------------------------------------------------------------


def test_nothing_or_a_mesh_selected(scene, capfd):
    for operator in (bpy.ops.footcontact.clean, bpy.ops.footcontact.analyze):
        bpy.context.view_layer.objects.active = None
        assert error_line(capfd, operator) == (
            "expected an armature, got nothing; select the armature that carries the motion"
        )
    mesh = bpy.data.objects.new("Box", bpy.data.meshes.new("Box"))
    scene.collection.objects.link(mesh)
    bpy.context.view_layer.objects.active = mesh
    assert error_line(capfd) == (
        "expected an armature, got 'Box', a mesh object; select the armature that carries the motion"
    )


def test_an_armature_without_an_action(scene, walk_motion, capfd):
    build_armature(walk_motion.skeleton, "Unanimated")
    assert error_line(capfd) == "armature 'Unanimated' has no active action; assign one in the Action editor"


# -- rigs that are not (whole) humanoids ------------------------------------------------------------


def test_a_snake_is_refused_naming_the_missing_role(scene, capfd):
    bones = [
        (f"seg{i}", i - 1, np.array([0.0, 0.3 * i, 0.1]), np.array([0.0, 0.3 * i + 0.3, 0.1]))
        for i in range(8)
    ]
    snake = skeleton_of(bones)
    keyed(snake, still(snake, name="slither"), "Snake")
    message = error_line(capfd)
    assert message.startswith("missing role 'left_thigh'") and "this skeleton has 0" in message
    assert message.endswith("add a rig map in presets/rigs (or pass rig_map)")


def test_a_quadruped_is_refused_as_not_a_humanoid(scene, capfd):
    dog = quadruped()
    keyed(dog, still(dog, name="trot"), "Dog")
    message = error_line(capfd)
    assert "cannot tell the left leg from the right" in message and "quadruped" in message


def test_one_leg_names_the_missing_leg(scene, walk_motion, capfd):
    one_leg = without(walk_motion.skeleton, "RightUpLeg")
    keyed(one_leg, bones_of(walk_motion, one_leg), "Pirate")
    message = error_line(capfd)
    assert message.startswith("missing role 'right_thigh'") and "this skeleton has 1" in message


def test_feet_without_toes_are_cleaned(scene, walk_motion, capfd):
    """The core makes the foot plate from the foot bone alone: the clip is cleaned, not refused."""
    toeless = without(walk_motion.skeleton, "ToeBase")
    obj = keyed(toeless, bones_of(walk_motion, toeless), "Toeless")
    source = obj.animation_data.action
    digest = keys_digest(source)
    line = info_line(capfd)
    assert line.startswith("'cut.physics': frames 1-45 in ") and "skate" in line
    assert physics_of(obj).name == "cut.physics" and keys_digest(source) == digest


# -- broken rest pose and keys ----------------------------------------------------------------------


def test_a_zero_length_shin_is_refused_naming_the_bone(scene, walk_motion, capfd):
    sk = walk_motion.skeleton
    rest = sk.rest.copy()
    rest[sk.index("LeftFoot"), :3, 3] = rest[sk.index("LeftLeg"), :3, 3]  # the ankle on the knee
    flat = Skeleton(sk.names, sk.parents, rest, sk.lengths)
    keyed(flat, bones_of(walk_motion, flat), "Flat")
    assert error_line(capfd) == (
        "bone 'LeftLeg' (left_shin) has zero length ('LeftFoot' sits on its head) and the character needs "
        "it: fix the rest pose, or map left_shin to another bone in a rig map"
    )


def test_a_zero_length_leaf_bone_is_cleaned(scene, walk_motion, capfd):
    """A toe of no length (Blender keeps 0.1 mm) is not measured by the model: cleaned as it is."""
    sk = walk_motion.skeleton
    lengths = sk.lengths.copy()
    lengths[sk.index("LeftToeBase")] = 0.0
    stub = Skeleton(sk.names, sk.parents, sk.rest, lengths)
    obj = keyed(stub, bones_of(walk_motion, stub), "Stub")
    assert obj.data.bones["LeftToeBase"].length < 1e-3
    assert info_line(capfd).startswith("'cut.physics': frames 1-45")


@pytest.mark.parametrize(
    "path, index, value, expected",
    [
        (
            "LeftLeg",
            1,
            float("nan"),
            "bone 'LeftLeg' has NaN keys (rotation x) from frame 6 (1 frame in all)",
        ),
        (
            "LeftLeg",
            1,
            float("inf"),
            "bone 'LeftLeg' has infinite keys (rotation_quaternion 1) from frame 6 (1 frame in all)",
        ),
        (
            "Hips",
            2,
            float("-inf"),
            "bone 'Hips' has infinite keys (location 2) from frame 6 (1 frame in all)",
        ),
    ],
)
def test_keys_that_are_not_numbers_name_the_bone_and_frame(walk, capfd, path, index, value, expected):
    channel = "rotation_quaternion" if "Leg" in path else "location"
    set_key(walk.animation_data.action, f'"{path}"].{channel}', index, 5, value)
    message = error_line(capfd)
    assert message == f"{expected}: fix or delete those keys in the source and export again"


@pytest.mark.parametrize("frames", [1, 2])
def test_one_or_two_frames_are_too_few(scene, walk_motion, capfd, frames):
    short = Motion(
        walk_motion.skeleton,
        walk_motion.locations[:frames],
        walk_motion.rotations[:frames],
        walk_motion.scales[:frames],
        30.0,
        name="blink",
    )
    keyed(short.skeleton, short, "Blink")
    counted = "1 frame" if frames == 1 else "2 frames"
    assert error_line(capfd) == (
        f"the clip has {counted}; cleaning needs at least 5 (the reference's velocities are fitted over 5 "
        "frames): use a longer clip"
    )


# -- cancel and faults ------------------------------------------------------------------------------


def test_escape_halfway_leaves_the_scene_exactly_as_it_was(walk, monkeypatch):
    # a tick simulates at least one frame: with no time budget, one each, however fast the machine
    # (with the 50 ms budget one tick cleaned more than half of this short walk)
    monkeypatch.setattr(operators, "TICK_SECONDS", 0.0)
    before = data_state()
    run = CleanRun(bpy.context)
    shown = [run.percent]
    while run.job.cleaner.progress < 0.5:
        assert run.handle(bpy.context, TIMER)[0] == {"RUNNING_MODAL"}
        shown.append(run.percent)
    assert 50 <= shown[-1] < 100 and shown == sorted(shown) and len(set(shown)) > 2
    result, report = run.handle(bpy.context, ESC)
    assert result == {"CANCELLED"} and report == (
        "WARNING",
        "Foot contact clean cancelled; nothing was changed",
    )
    assert run.timer is None
    assert data_state() == before


def test_a_fault_in_the_simulation_is_one_line_and_changes_nothing(walk, capfd, monkeypatch):
    def broken(self, frames=10):
        raise RuntimeError("OSQP workspace\nis corrupt")

    monkeypatch.setattr(Cleaner, "advance", broken)
    assert error_line(capfd) == (
        "internal error (RuntimeError: OSQP workspace is corrupt); nothing was changed, please report it"
    )
    before = data_state()
    run = CleanRun(bpy.context)
    result, report = run.handle(bpy.context, TIMER)
    assert (
        result == {"CANCELLED"} and report[0] == "ERROR" and report[1].startswith("internal error (Runtime")
    )
    assert run.timer is None and data_state() == before


def test_a_fault_while_baking_rolls_back_and_keeps_the_earlier_result(walk, capfd, monkeypatch):
    assert bpy.ops.footcontact.clean() == {"FINISHED"}
    earlier = keys_digest(physics_of(walk))
    real = operators.write_action

    def half_written(obj, motion, name):
        real(obj, motion, name)  # the new action exists and plays
        raise MemoryError("out of memory")

    monkeypatch.setattr(operators, "write_action", half_written)
    assert (
        error_line(capfd)
        == "internal error (MemoryError: out of memory); nothing was changed, please report it"
    )
    assert keys_digest(physics_of(walk)) == earlier


def test_the_armature_removed_while_cleaning(walk):
    run = CleanRun(bpy.context)
    bpy.data.objects.remove(walk)
    before = data_state()
    while (outcome := run.handle(bpy.context, TIMER))[0] == {"RUNNING_MODAL"}:
        pass
    assert outcome == (
        {"CANCELLED"},
        ("ERROR", "the armature or its action was removed while cleaning; nothing was written"),
    )
    assert data_state() == before


def test_user_message_is_one_line_for_any_error():
    assert user_message(ValueError("bad\n  input")) == "bad input"
    assert user_message(np.linalg.LinAlgError("SVD did not converge")).startswith(
        "internal error (LinAlgError"
    )
    assert (
        user_message(KeyError())
        == "internal error (KeyError: no message); nothing was changed, please report it"
    )


# -- presets ----------------------------------------------------------------------------------------


def settings_state() -> dict:
    settings = bpy.context.scene.foot_contact
    return {"mass": settings.total_mass, "case": settings.case, "rig": settings.rig_map()}


@pytest.mark.parametrize(
    "menu, name, text, expected",
    [
        (
            CharacterPresets,
            "typo.py",
            "settings.total_mass = 55.0\nsettings.totl_mass = 60.0\n",
            "line 5: unknown key 'totl_mass'; fix or delete that line",
        ),
        (
            CharacterPresets,
            "wrong.py",
            "settings.total_mass = 55.0\nsettings.case = 'case9'\n",
            "line 5: 'case' = 'case9' is refused (enum \"case9\" not found in ('case1', 'case2', 'case3', "
            "'case4')); fix that line",
        ),
        (
            RigMapPresets,
            "rig.py",
            "settings.rig.left_foot = 'LeftFoot'\nsettings.rig.left_hoof = 'Hoof'\n",
            "line 5: unknown key 'rig.left_hoof'; fix or delete that line",
        ),
        (
            CharacterPresets,
            "typo.toml",
            'total_mass = 60.0\nsexx = "female"\n',
            "unknown key 'sexx' (known keys: foot, reference, segments, sex, total_mass, units)",
        ),
    ],
)
def test_a_malformed_user_preset_names_the_key_and_changes_nothing(
    walk, capfd, tmp_path, menu, name, text, expected
):
    """User presets reach the clean through `footcontact.load_preset` into the sidebar's settings."""
    header = "import bpy\nsettings = bpy.context.scene.foot_contact\n\n" if name.endswith(".py") else ""
    preset = tmp_path / name
    preset.write_text(header + text)
    settings = settings_state()

    def load():
        return bpy.ops.footcontact.load_preset(filepath=str(preset), menu_idname=menu.bl_idname)

    assert error_line(capfd, load) == f"{preset}: {expected}"
    assert settings_state() == settings


def test_a_malformed_simulation_preset_names_the_key(walk, capfd, tmp_path):
    preset = tmp_path / "typo.toml"
    preset.write_text(
        (PRESETS_DIR / "simulation" / "default.toml").read_text().replace("step_rate =", "steprate =")
    )
    bpy.context.scene.foot_contact.simulation_preset = str(preset)
    message = error_line(capfd)
    assert message.startswith(f"{preset}: unknown key 'steprate' (known keys: ")


# -- a schedule or a solver the physics cannot follow: recovered, baked and reported per frame -------


def recovered(obj: bpy.types.Object) -> dict:
    report = physics_of(obj)["foot_contact_report"]
    keys = ("resynced", "fall", "end_drift", "failed", "relaxed")
    return {key: list(report[f"{key}_frames"]) for key in keys}


def test_both_feet_forced_off_the_ground_falls_and_is_recovered(walk, capfd):
    scene = bpy.context.scene
    scene.frame_preview_start, scene.frame_preview_end, scene.use_preview_range = 1, 45, True
    assert bpy.ops.footcontact.set_contact(state="NO_CONTACT", foot="BOTH", span="PREVIEW") == {"FINISHED"}
    source = walk.animation_data.action
    digest = keys_digest(source)
    line = info_line(capfd)
    frames = recovered(walk)
    # it fell and was put back: each fall re-synced where the drift began, before the fall was seen
    causes = len(frames["fall"]) + len(frames["end_drift"]) + len(frames["failed"])
    assert frames["fall"] and len(frames["resynced"]) == causes
    assert all(any(r <= f + 1 for r in frames["resynced"]) for f in frames["fall"])
    listed = ", ".join(str(f) for f in frames["resynced"])
    assert f"{len(frames['resynced'])} re-synced at {listed} ({len(frames['fall'])} falls" in line
    assert keys_digest(source) == digest


def test_feet_forced_down_while_they_swing_cannot_push_from_the_air(walk, capfd):
    """A swinging foot the user forces down is not pulled to the floor: a point above the touch
    tolerance carries no force and no cone rows, so every step is solved and the clean bakes."""
    scene = bpy.context.scene
    scene.frame_preview_start, scene.frame_preview_end, scene.use_preview_range = 1, 45, True
    assert bpy.ops.footcontact.set_contact(state="CONTACT", foot="BOTH", span="PREVIEW") == {"FINISHED"}
    line = info_line(capfd)
    assert line.startswith(f"'{walk.animation_data.action.name}': frames 1-45")
    frames = recovered(walk)
    assert frames["failed"] == []  # every step was solved


def test_solver_iteration_limit_is_recovered_and_reported_per_frame(walk, capfd, tmp_path):
    qp = tmp_path / "three_iterations.toml"
    qp.write_text(
        (PRESETS_DIR / "qp" / "default.toml")
        .read_text()
        .replace("max_iter = 4000", "max_iter = 3")
        .replace('backend = "daqp"', 'backend = "osqp"')  # OSQP's iteration limit
    )
    simulation = tmp_path / "simulation.toml"
    simulation.write_text(
        (PRESETS_DIR / "simulation" / "default.toml").read_text().replace('qp = "default"', f'qp = "{qp}"')
    )
    bpy.context.scene.foot_contact.simulation_preset = str(simulation)
    line = info_line(capfd)
    frames = recovered(walk)
    # every frame fails and the next one starts again from the mocap (the last has no next one)
    assert frames["failed"] == list(range(1, 46)) and frames["resynced"] == list(range(2, 46))
    assert "44 re-synced at 2-45 (0 falls, 45 failed solves at 1-45)" in line
    assert physics_of(walk)["foot_contact_report"]["last"] == 45  # baked all the same


def test_frames_lying_on_the_floor_keep_the_source_and_are_named(scene, walk_motion, capfd):
    """Contacts other than the feet are not modelled: those frames are not simulated (the core keeps
    the source's keys there, see test_input_checks) and the report line and stored report name them."""
    down = lying(walk_motion, range(20, 31))
    obj = keyed(down.skeleton, down, "Lying")
    line = info_line(capfd)
    assert "11 on the floor kept as they were at 21-31" in line
    report = physics_of(obj)["foot_contact_report"]
    assert list(report["floor_frames"]) == list(range(21, 32))
