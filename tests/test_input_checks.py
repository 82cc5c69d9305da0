"""Bad input to the core pipeline, generated here: every case gives one line that says what is wrong
and what to do, or is cleaned with a note, and the source Motion is never changed."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from foot_contact_physics.core.input_checks import (
    InputError,
    check_motion,
    floor_frames,
    input_report,
    min_frames,
)
from foot_contact_physics.core.motion import Motion, Skeleton, quaternions_from_matrices
from foot_contact_physics.core.pipeline import Cleaner, CleanSettings, clean_motion
from foot_contact_physics.core.procedural_walk import procedural_walk
from foot_contact_physics.core.reference import tangent_derivatives
from foot_contact_physics.core.rig import RigError

SECONDS = 1.5  # 45 frames at 30 fps: enough for a stride, about a second to clean


@pytest.fixture(scope="module")
def walk() -> Motion:
    return procedural_walk(seconds=SECONDS)


@pytest.fixture(scope="module")
def cleaned_walk(walk):
    return clean_motion(walk)


def copy(m: Motion, **changes) -> Motion:
    """A deep copy of `m`, with any of skeleton, locations, rotations, scales, world replaced."""
    fields = {
        "skeleton": m.skeleton,
        "locations": m.locations.copy(),
        "rotations": m.rotations.copy(),
        "scales": m.scales.copy(),
        "world": m.world.copy(),
    } | changes
    return Motion(fps=m.fps, frame_start=m.frame_start, name=m.name, **fields)


def same(a: Motion, b: Motion) -> bool:
    return all(
        np.array_equal(getattr(a, k), getattr(b, k), equal_nan=True)
        for k in ("locations", "rotations", "scales", "world")
    ) and np.array_equal(a.skeleton.rest, b.skeleton.rest)


def rejected(motion: Motion, error=InputError) -> str:
    """The one-line message the pipeline gives for `motion`, which it leaves unchanged."""
    before = copy(motion)
    with pytest.raises(error) as info:
        clean_motion(motion)
    assert same(motion, before)
    message = str(info.value)
    assert "\n" not in message and len(message) < 300
    return message


def subset(m: Motion, keep_bone) -> Motion:
    """`m` without the bones for which `keep_bone(name)` is False, nor their descendants."""
    sk, keep = m.skeleton, []
    for b, name in enumerate(sk.names):
        p = sk.parents[b]
        if keep_bone(name) and (p < 0 or p in keep):
            keep.append(b)
    parents = [keep.index(sk.parents[b]) if sk.parents[b] >= 0 else -1 for b in keep]
    skeleton = Skeleton([sk.names[b] for b in keep], parents, sk.rest[keep], sk.lengths[keep])
    return copy(
        m,
        skeleton=skeleton,
        locations=m.locations[:, keep],
        rotations=m.rotations[:, keep],
        scales=m.scales[:, keep],
    )


def still(skeleton: Skeleton, frames: int = 20) -> Motion:
    """`skeleton` held in its rest pose for `frames` frames at 30 fps."""
    n = len(skeleton.names)
    rotations = np.tile([1.0, 0.0, 0.0, 0.0], (frames, n, 1))
    return Motion(skeleton, np.zeros((frames, n, 3)), rotations, np.ones((frames, n, 3)), 30.0)


def chain_skeleton(points: dict[str, tuple], bones: list[tuple[str, str, int]]) -> Skeleton:
    """A Skeleton from (head point, tail point, parent index) triples; rest y axis head to tail."""
    rest = np.tile(np.eye(4), (len(bones), 1, 1))
    lengths = []
    for b, (head, tail, _) in enumerate(bones):
        h, t = np.array(points[head], float), np.array(points[tail], float)
        y = (t - h) / np.linalg.norm(t - h)
        ref = np.array([0.0, 0.0, 1.0]) if abs(y[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        x = np.cross(y, ref) / np.linalg.norm(np.cross(y, ref))
        rest[b, :3, :3] = np.column_stack([x, y, np.cross(x, y)])
        rest[b, :3, 3] = h
        lengths.append(np.linalg.norm(t - h))
    return Skeleton([f"b{i}" for i in range(len(bones))], [p for *_, p in bones], rest, lengths)


def moved(m: Motion, frames, transform) -> Motion:
    """`m` with the whole body moved by the world transform `transform(index)` (4, 4) on the frame
    indices `frames` (the root's pose basis changes, the rest follows)."""
    out = copy(m)
    root, basis = 0, m.basis_matrices()
    rest = m.skeleton.rest[root]
    for f in frames:
        b = np.linalg.inv(rest) @ transform(f) @ rest @ basis[f, root]
        out.locations[f, root] = b[:3, 3]
        out.rotations[f, root] = quaternions_from_matrices(b[:3, :3])
    return out


def scaled(m: Motion, factor: float, world: float = 1.0) -> Motion:
    """`m` with its armature `factor` times bigger and its object scaled by `world`."""
    sk = m.skeleton
    rest = sk.rest.copy()
    rest[:, :3, 3] *= factor
    skeleton = Skeleton(sk.names, sk.parents, rest, sk.lengths * factor)
    return copy(m, skeleton=skeleton, locations=m.locations * factor, world=np.diag([world] * 3 + [1.0]))


# --- keys that are not numbers ---------------------------------------------------------------------


@pytest.mark.parametrize(
    "channel, axis, value, words",
    [
        ("rotations", 1, np.nan, "has NaN keys (rotation x) from frame 11 (3 frames in all)"),
        ("locations", 2, np.inf, "has infinite keys (location z) from frame 11 (3 frames in all)"),
        ("scales", 0, -np.inf, "has infinite keys (scale x) from frame 11 (3 frames in all)"),
    ],
)
def test_non_finite_keys_name_bone_channel_and_first_frame(walk, channel, axis, value, words):
    motion = copy(walk)
    getattr(motion, channel)[10:13, walk.skeleton.index("LeftLeg"), axis] = value
    getattr(motion, channel)[30, walk.skeleton.index("Head"), axis] = value  # later: not the first
    message = rejected(motion)
    assert message.startswith(f"bone 'LeftLeg' {words}")
    assert "export again" in message


def test_zero_quaternion_is_not_a_rotation(walk):
    motion = copy(walk)
    motion.rotations[5, walk.skeleton.index("Spine")] = 0.0
    assert rejected(motion).startswith("bone 'Spine' has zero-quaternion keys (rotation w) from frame 6")


def test_the_pipeline_checks_before_it_builds_anything(walk):
    motion = copy(walk)
    motion.rotations[0, 0, 0] = np.nan  # frame 1 is also the one rig detection reads
    with pytest.raises(InputError, match="bone 'Hips' has NaN keys"):
        Cleaner(motion, CleanSettings(frames=(20, 40)))


# --- clips too short ------------------------------------------------------------------------------


@pytest.mark.parametrize("frames", [1, 2, 4])
def test_short_clips_say_the_minimum(walk, frames):
    short = first_frames(walk, frames)
    word = "1 frame;" if frames == 1 else f"{frames} frames;"
    message = rejected(short)
    assert message == (
        f"the clip has {word} cleaning needs at least 5 (the reference's velocities are fitted over 5 "
        "frames): use a longer clip"
    )


def test_the_minimum_is_the_shortest_window_the_reference_filter_fits():
    """From `min_frames` frames on, the reference's accelerations come from the Savitzky-Golay fit
    (exact on a cubic path); one frame fewer, from central differences (not exact)."""
    model = pin.Model()
    model.addJoint(0, pin.JointModelRX(), pin.SE3.Identity(), "hinge")
    fps = 30.0
    for order, need in ((3, 5), (4, 7)):
        assert min_frames({"reference": {"order": order}}) == need
        for frames, exact in ((need, True), (need - 1, False)):
            t = np.arange(frames) / fps
            _, a = tangent_derivatives(model, (t**3)[:, None], fps, window=0.0, order=order)
            assert np.allclose(a[:, 0], 6 * t, atol=1e-6) == exact, (order, frames)


def test_a_clip_of_the_minimum_length_is_cleaned(walk):
    n = min_frames()
    assert clean_motion(first_frames(walk, n)).motion.n_frames == n


def first_frames(m: Motion, n: int) -> Motion:
    return copy(m, locations=m.locations[:n], rotations=m.rotations[:n], scales=m.scales[:n])


# --- zero-length bones ------------------------------------------------------------------------------


def collapsed(m: Motion, name: str) -> Motion:
    """`m` with bone `name` of zero length: its children start at its head."""
    sk = m.skeleton
    b = sk.index(name)
    rest, lengths = sk.rest.copy(), sk.lengths.copy()
    for c in sk.children(b):
        rest[c, :3, 3] = rest[b, :3, 3]
    lengths[b] = 0.0
    return copy(m, skeleton=Skeleton(sk.names, sk.parents, rest, lengths))


@pytest.mark.parametrize(
    "bone, role, child",
    [("LeftUpLeg", "left_thigh", "LeftLeg"), ("RightLeg", "right_shin", "RightFoot")],
)
def test_zero_length_bone_the_model_needs_is_named(walk, bone, role, child):
    assert rejected(collapsed(walk, bone)) == (
        f"bone '{bone}' ({role}) has zero length ('{child}' sits on its head) and the character needs "
        f"it: fix the rest pose, or map {role} to another bone in a rig map"
    )


def test_zero_length_bone_the_model_does_not_need_is_noted(walk):
    motion = collapsed(walk, "LeftToeBase")  # a leaf: the plate then takes the preset's toe length
    result = clean_motion(motion)
    notes = input_report(motion, result)["notes"]
    assert any("zero-length bones" in n and "LeftToeBase" in n for n in notes)
    assert np.isfinite(result.motion.rotations).all()


# --- not a humanoid, or missing parts -------------------------------------------------------------


def test_snake_is_not_a_humanoid():
    points = {f"p{i}": (0.0, 0.3 * i, 0.1) for i in range(11)}
    snake = chain_skeleton(points, [(f"p{i}", f"p{i + 1}", i - 1) for i in range(10)])
    message = rejected(still(snake), RigError)
    assert message.startswith(
        "missing role 'left_thigh': no bone name matches it and a humanoid has two pairs"
    )
    assert message.endswith("add a rig map in presets/rigs (or pass rig_map)")


def test_quadruped_is_not_a_humanoid():
    p = {"pelvis": (0, 0.5, 1.0), "spine": (0, 0, 1.0), "chest": (0, -0.5, 1.0), "neck": (0, -0.8, 1.3)}
    p |= {"head": (0, -0.9, 1.5), "nose": (0, -1.2, 1.4)}
    bones = [("pelvis", "spine", -1), ("spine", "chest", 0), ("chest", "neck", 1), ("neck", "head", 2)]
    bones += [("head", "nose", 3)]
    for x in (0.2, -0.2):
        for y, parent in ((0.5, 0), (-0.5, 2)):
            keys = [f"{k}{x}{y}" for k in ("hip", "knee", "hock", "hoof")]
            p |= dict(
                zip(keys, [(x, y, 1.0), (x, y - 0.05, 0.5), (x, y, 0.1), (x, y - 0.1, 0.0)], strict=True)
            )
            top = len(bones)
            bones += [(keys[0], keys[1], parent), (keys[1], keys[2], top), (keys[2], keys[3], top + 1)]
    message = rejected(still(chain_skeleton(p, bones)), RigError)
    assert message.startswith("cannot tell the left leg from the right") and "quadruped" in message


def test_one_legged_biped_names_the_missing_leg(walk):
    message = rejected(subset(walk, lambda name: not name.startswith("RightUpLeg")), RigError)
    assert message.startswith("missing role 'right_thigh': no bone name matches it")
    assert "two pairs of mirror-image limbs, this skeleton has 1" in message


def test_feet_without_toe_bones_are_cleaned(walk):
    toeless = subset(walk, lambda name: "Toe" not in name)
    before = copy(toeless)
    result = clean_motion(toeless)
    assert same(toeless, before)
    assert "left_toe" not in result.character.joint_names and "left_ankle" in result.character.joint_names
    assert result.simulation.failed == []
    assert result.metrics()["after"]["penetrate_mm"] < 5.0


# --- units ----------------------------------------------------------------------------------------


def test_a_character_170_units_tall_in_metres_is_read_in_centimetres(walk, cleaned_walk):
    big = scaled(walk, 100.0)
    result = clean_motion(big)
    assert result.character.scale == pytest.approx(0.01)
    assert result.character.stature == pytest.approx(cleaned_walk.character.stature)
    (note,) = input_report(big, result)["notes"]
    assert note == "the skeleton is 159.9 units tall: read as 1 unit = 0.01 m, stature 1.60 m"
    # the same clean, in the file's units (the QP's tolerance allows a fraction of a millimetre)
    assert np.abs(result.motion.locations / 100.0 - cleaned_walk.motion.locations).max() < 2e-3
    assert np.abs(result.motion.rotations - cleaned_walk.motion.rotations).max() < 1e-2


def test_a_character_1_7_units_tall_declared_in_centimetres_is_read_in_metres(walk, cleaned_walk):
    small = scaled(walk, 1.0, world=0.01)  # what an importer gives for metres in a file that says cm
    result = clean_motion(small)
    assert result.character.scale == pytest.approx(1.0)
    (note,) = input_report(small, result)["notes"]
    assert "0.01599 units tall: read as 1 unit = 100 m (the file's declared unit looks 100 times" in note
    assert np.abs(result.motion.locations - cleaned_walk.motion.locations).max() < 2e-3


def test_a_size_no_unit_explains_is_rescaled_with_a_note(walk):
    odd = scaled(walk, 1.0, world=0.05)  # 8 cm tall, 1.6 m at 20x: no unit in the preset gives that
    result = clean_motion(odd)
    assert result.character.stature == pytest.approx(1.7)
    (note,) = input_report(odd, result)["notes"]
    assert note.startswith("the skeleton is 0.07995 units tall, which fits no unit tried: rescaled to 1.70 m")
    assert "set [units] scale in the character preset" in note


# --- lying on the floor, jumping ------------------------------------------------------------------


def lying(walk: Motion, frames: range) -> Motion:
    """`walk` with the body laid flat (pitched 90 degrees, hips 12 cm above the floor) on `frames`."""
    heads = walk.world_heads()

    def lay(f: int) -> np.ndarray:
        t = np.eye(4)
        t[:3, :3] = Rotation.from_rotvec([np.pi / 2, 0.0, 0.0]).as_matrix()
        t[:3, 3] = np.array([heads[f, 0, 0], heads[f, 0, 1], 0.12]) - t[:3, :3] @ heads[f, 0]
        return t

    return moved(walk, frames, lay)


def test_frames_on_the_floor_are_found(walk, cleaned_walk):
    down = lying(walk, range(20, 31))
    assert floor_frames(cleaned_walk.character, down) == list(range(21, 32))  # frame numbers
    assert floor_frames(cleaned_walk.character, walk) == []


def test_frames_on_the_floor_pass_through_unchanged_and_are_reported(walk):
    down = lying(walk, range(20, 31))
    before = copy(down)
    result = clean_motion(down)
    report = input_report(down, result)
    assert report["floor_frames"] == list(range(21, 32))
    assert any(n.startswith("the body lies or sits on the floor on frames 21-31:") for n in report["notes"])
    assert result.report(metrics=False)["floor_frames"] == list(range(21, 32))  # not simulated
    out = result.motion  # the pipeline puts the source back there
    assert same(down, before)
    k = slice(20, 31)
    assert np.array_equal(out.locations[k], down.locations[k])
    assert np.array_equal(out.rotations[k], down.rotations[k])
    others = np.r_[0:20, 31 : down.n_frames]
    assert np.array_equal(out.rotations[others], result.motion.rotations[others])
    assert np.abs(out.rotations[others] - down.rotations[others]).max() > 1e-3  # cleaned elsewhere


def test_a_jump_with_a_long_flight_is_cleaned_and_reported(walk):
    def lift(f: int) -> np.ndarray:  # 0.5 s in the air, 30 cm at the top
        t, s = np.eye(4), (f - 15) / 15
        t[2, 3] = 4 * 0.3 * s * (1 - s)
        return t

    jump = moved(walk, range(15, 31), lift)
    result = clean_motion(jump)
    report = input_report(jump, result)
    assert set(range(18, 30)) <= set(report["flight_frames"])
    (note,) = [n for n in report["notes"] if n.startswith("no foot touches the ground")]
    first, last = (int(x) for x in note.split("frames ")[1].split(" ")[0].split("-"))
    assert first <= 18 and last >= 29 and (last - first + 1) / 30 >= 0.25
    assert np.isfinite(result.motion.locations).all() and result.motion.n_frames == jump.n_frames


def test_a_good_clip_has_no_notes(walk, cleaned_walk):
    assert input_report(walk, cleaned_walk) == {"notes": [], "floor_frames": [], "flight_frames": []}
    rig = check_motion(walk)
    assert walk.skeleton.names[rig.pelvis] == "Hips" and walk.skeleton.names[rig.left["toe"]] == "LeftToeBase"
