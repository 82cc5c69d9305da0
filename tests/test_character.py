"""The simulated character: DOF budget, units, masses, folding, foot plates, and an exact
kinematic model, checked on every shared clip against what Blender itself evaluates."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from foot_contact_physics.core.anthropometry import load_anthropometry
from foot_contact_physics.core.character import bone_frames, build_character, segment_rotations
from foot_contact_physics.core.presets import PresetError
from foot_contact_physics.core.procedural_walk import SOLE, procedural_walk
from foot_contact_physics.core.reference import build_reference, kinematic_configuration
from foot_contact_physics.core.rig import RigError, detect_rig

MOCAP = Path(__file__).resolve().parents[2] / "shared" / "mocap"
CLIPS = sorted(p.name for p in MOCAP.glob("*.bvh")) if MOCAP.is_dir() else []


def _import_clip(path: Path):
    """The clip's armature object and its Motion, read by the add-on's reader."""
    bpy = pytest.importorskip("bpy")
    from foot_contact_physics.addon.action_io import read_motion

    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_anim.bvh(
        filepath=str(path), rotate_mode="NATIVE", update_scene_fps=True, update_scene_duration=True
    )
    obj = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    return bpy, obj, read_motion(obj)


@pytest.fixture(scope="module")
def clips():
    """Per clip: motion, character and the world heads of the simulated joint bones as Blender
    evaluates them frame by frame (F, S, 3) [Blender units]."""
    if not CLIPS:
        pytest.skip(f"mocap clips not found at {MOCAP}")
    out = {}
    for name in CLIPS:
        bpy, obj, motion = _import_clip(MOCAP / name)
        character = build_character(motion, detect_rig(motion.skeleton))
        names = [motion.skeleton.names[s.bone] for s in character.segments]
        heads = np.empty((motion.n_frames, len(names), 3))
        for f in range(motion.n_frames):
            bpy.context.scene.frame_set(motion.frame_start + f)
            heads[f] = [obj.matrix_world @ obj.pose.bones[n].head for n in names]
        out[name] = (motion, character, heads)
    return out


def test_dof_is_within_budget_for_every_rig(clips):
    for name, (_, character, _) in clips.items():
        assert 40 <= character.dof <= 50, f"{name}: {character.dof} DOF"
        kinds = {s.joint: s.kind for s in character.segments}
        assert kinds["root"] == "free" and kinds["lower_back"] == kinds["neck"] == "universal"
        assert {kinds[f"{side}_knee"] for side in ("left", "right")} == {"hinge"}
        assert {kinds[f"{side}_ankle"] for side in ("left", "right")} == {"universal"}


def test_units_are_detected_from_the_skeleton_size(clips):
    for name, (_, character, _) in clips.items():
        assert character.scale == pytest.approx(0.01), name  # both rigs are in centimetres
        assert 1.3 < character.stature < 2.1, f"{name}: stature {character.stature:.2f} m"


def test_total_mass_is_exact(clips):
    for name, (_, character, _) in clips.items():
        total = sum(inertia.mass for inertia in character.model.inertias)
        assert abs(total - 70.0) < 1e-9, name
        assert abs(sum(character.masses.values()) - 70.0) < 1e-9
    motion, character, _ = next(iter(clips.values()))
    heavier = build_character(motion, detect_rig(motion.skeleton), total_mass=83.5)
    assert abs(sum(i.mass for i in heavier.model.inertias) - 83.5) < 1e-9


def test_segment_masses_follow_the_table(clips):
    character = clips[CLIPS[0]][1]
    table = load_anthropometry("male")
    m = character.masses
    share = table.rows["thigh"].mass_fraction / sum(table.mass_fractions().values())
    assert m["left_thigh"] == pytest.approx(70.0 * share)
    assert m["left_foot"] + m["left_toe"] == pytest.approx(70.0 * table.rows["foot"].mass_fraction, rel=1e-3)
    assert m["head"] == pytest.approx(70.0 * table.rows["head"].mass_fraction, rel=1e-3)
    # the centre of mass of a standing walk sits between the hips and the navel, over the feet
    data = character.model.createData()
    com = pin.centerOfMass(character.model, data, pin.neutral(character.model))
    hips = [data.oMi[character.segment(f"{side}_hip").joint_id].translation for side in ("left", "right")]
    assert 0.0 < com[2] - np.mean(hips, axis=0)[2] < 0.2


def test_kinematic_model_reproduces_blender_within_a_millimetre(clips):
    """The joint placements, units and world transform, at the unprojected pose (every bone's own
    rotation), give the joint positions Blender shows, at every frame of every clip."""
    worst = {}
    for name, (motion, character, heads) in clips.items():
        model, bones, q = kinematic_configuration(character, motion)
        data = model.createData()
        joints = [bones.index(s.bone) + 1 for s in character.segments]
        truth = heads * character.world_to_model[0, 0]
        error = 0.0
        for f in range(motion.n_frames):
            pin.forwardKinematics(model, data, q[f])
            fk = np.array([data.oMi[j].translation for j in joints])
            error = max(error, float(np.linalg.norm(fk - truth[f], axis=1).max()))
        worst[name] = error * 1000
    print("\nkinematic model vs Blender, max joint error [mm]:", {k: round(v, 4) for k, v in worst.items()})
    assert max(worst.values()) < 1.0


def test_bones_are_folded_into_segments_with_frames(clips):
    motion, character, _ = clips["cmu_07_01_walk.bvh"]
    links = character.bone_map
    assert set(links) == set(motion.skeleton.names)
    assert links["CC_Base_L_Calf"].kind == "joint" and links["CC_Base_L_Calf"].segment == "left_shin"
    for bone, body in (
        ("CC_Base_L_CalfTwist01", "left_shin"),
        ("CC_Base_L_Index2", "left_hand"),
        ("CC_Base_L_BigToe1", "left_toe"),
        ("CC_Base_JawRoot", "head"),
        ("CC_Base_Spine01", "torso"),
        ("CC_Base_Pelvis", "pelvis"),
    ):
        assert links[bone].kind == "member" and links[bone].segment == body, bone
    assert links["RL_BoneRoot"].kind == "outside" and links["RL_BoneRoot"].frame == -1
    # a folded bone rigid in its body: a calf twist bone (it barely turns) sits where Blender has it
    frames = bone_frames(character, motion)
    data = character.model.createData()
    ref = build_reference(character, motion)
    twist = motion.skeleton.index("CC_Base_L_CalfTwist02")
    errors = []
    for f in range(0, motion.n_frames, 10):
        pin.framesForwardKinematics(character.model, data, ref.q[f])
        errors.append(
            np.linalg.norm(
                data.oMf[links["CC_Base_L_CalfTwist02"].frame].translation - frames[f, twist, :3, 3]
            )
        )
    assert max(errors) < 0.002


def test_knee_axis_is_normal_to_the_bend_plane(clips):
    """Wherever a knee bends by more than 20 degrees, its hinge axis (carried by the thigh) is
    normal to the plane of hip, knee and ankle, and points to the character's left (flexion +)."""
    worst = {}
    for name, (motion, character, _) in clips.items():
        frames = bone_frames(character, motion)
        errors = []
        for side in ("left", "right"):
            hip, knee, ankle = (character.segment(f"{side}_{j}") for j in ("hip", "knee", "ankle"))
            p = [frames[:, s.bone, :3, 3] for s in (hip, knee, ankle)]
            thigh, shin = p[1] - p[0], p[2] - p[1]
            normal = np.cross(thigh, shin)
            bend = np.arctan2(np.linalg.norm(normal, axis=1), np.sum(thigh * shin, axis=1))
            axis = frames[:, hip.bone, :3, :3] @ knee.placement[:3, :3] @ knee.axes[0]
            bent = bend > np.radians(20)
            cos = np.sum(axis[bent] * normal[bent], axis=1) / np.linalg.norm(normal[bent], axis=1)
            errors.append(np.degrees(np.arccos(np.clip(cos, -1, 1))))
        worst[name] = round(float(np.concatenate(errors).max()), 2)
    print("\nknee axis vs bend-plane normal, max angle [deg]:", worst)
    assert max(worst.values()) < 10.0


def test_foot_plates_lie_on_the_ground_in_stance(clips):
    """The plate is 9 cm wide, starts behind the ankle and ends ahead of the toe joint; in the
    frames where a foot is slowest its plate points are level with the estimated ground."""
    report = {}
    for name, (motion, character, _) in clips.items():
        frames = bone_frames(character, motion)
        rotations = segment_rotations(character.segments, frames)
        heights = []
        for side, plate in character.feet.items():
            assert plate.shape == (7, 3) and plate.width == pytest.approx(0.09)
            foot, toe = character.segment(f"{side}_foot"), character.segment(f"{side}_toe")
            forward = plate.axes[:, 0]
            assert plate.heel.local @ forward < -0.03  # the heel is behind the ankle
            assert plate.sole.local @ plate.axes[:, 2] < 0  # and the sole below it
            assert plate.heel.joint == foot.joint_id and plate.toe.joint == toe.joint_id
            assert plate.on_toe.any() and not plate.on_toe[: plate.shape[1]].any()
            i_foot, i_toe = character.segments.index(foot), character.segments.index(toe)
            points = np.empty((motion.n_frames, len(plate.local), 3))
            for k, (joint, local) in enumerate(zip(plate.joints, plate.local, strict=True)):
                i = i_toe if joint == toe.joint_id else i_foot
                points[:, k] = rotations[:, i] @ local + frames[:, character.segments[i].bone, :3, 3]
            speed = np.linalg.norm(np.gradient(points.mean(axis=1), axis=0), axis=1) * motion.fps
            still = speed < np.percentile(speed, 20)
            heights.append(points[still, :, 2] - character.ground_height)
        spread = np.concatenate([h.ravel() for h in heights])
        report[name] = (round(character.ground_height, 4), round(float(np.median(np.abs(spread))) * 1000, 1))
        assert np.median(np.abs(spread)) < 0.02, name
    print("\nground height [m], median |plate point - ground| in stance [mm]:", report)
    assert abs(report["bandai_1_walk_normal_001.bvh"][0]) < 0.02  # Bandai stands on z = 0
    assert report["cmu_06_10_dribble_left_turns.bvh"][0] < -0.9  # this clip's floor is ~1 m down


def test_mesh_inertias_replace_the_table(clips):
    motion, character, _ = clips["bandai_1_walk_normal_001.bvh"]
    sk = motion.skeleton
    rig = detect_rig(sk)
    pieces = {}
    for s in character.segments:
        name = sk.names[s.bone]
        head = sk.rest_heads[s.bone]
        pieces[name] = (1.0 + len(pieces), head, np.eye(3) * 100.0)  # weights 1, 2, 3, ...
    meshy = build_character(motion, rig, total_mass=60.0, segment_inertias=pieces)
    total_weight = sum(w for w, _, _ in pieces.values())
    for s in meshy.segments:
        weight = pieces[sk.names[s.bone]][0]
        assert s.mass == pytest.approx(60.0 * weight / total_weight)
        # the piece's centre of mass was put at the joint bone's head: the joint centre
        assert np.allclose(meshy.model.inertias[s.joint_id].lever, 0.0, atol=1e-9)
    assert abs(sum(i.mass for i in meshy.model.inertias) - 60.0) < 1e-9
    del pieces[sk.names[meshy.segment("head").bone]]
    with pytest.raises(ValueError, match="head"):
        build_character(motion, rig, segment_inertias=pieces)


def test_procedural_walk_builds_without_mocap():
    motion = procedural_walk(seconds=3.0)
    # this rig's toe joints sit SOLE above its soles, which stand on z = 0 (up to its sinking)
    character = build_character(
        motion, detect_rig(motion.skeleton), settings={"foot": {"sole_below_ball": SOLE}}
    )
    assert character.dof == 48 and character.scale == 1.0
    assert abs(sum(i.mass for i in character.model.inertias) - 70.0) < 1e-9
    assert abs(character.ground_height) < 0.01


def test_settings_are_checked():
    motion = procedural_walk(seconds=2.0)
    rig = detect_rig(motion.skeleton)
    wide = build_character(motion, rig, settings={"foot": {"width": 0.12}})
    assert wide.feet["left"].width == pytest.approx(0.12)
    with pytest.raises(PresetError, match=r"foot\.widht"):
        build_character(motion, rig, settings={"foot": {"widht": 0.12}})


def test_a_rig_without_toes_or_clavicles_folds_them_in():
    motion = procedural_walk(seconds=2.0)
    rig = detect_rig(motion.skeleton)
    for roles in (rig.left, rig.right):
        del roles["toe"], roles["clavicle"]
    character = build_character(motion, rig)
    assert character.dof == 48 - 2 - 6
    assert character.bone_map["LeftToeBase"].segment == "left_foot"
    assert character.bone_map["LeftShoulder"].segment == "torso"
    plate = character.feet["left"]
    foot = character.segment("left_foot")
    assert not plate.on_toe.any() and set(plate.joints) == {foot.joint_id}
    assert abs(sum(i.mass for i in character.model.inertias) - 70.0) < 1e-9


def test_a_rig_map_that_breaks_the_chain_is_refused():
    motion = procedural_walk(seconds=2.0)
    rig = detect_rig(motion.skeleton)
    rig.left["shin"], rig.right["shin"] = rig.right["shin"], rig.left["shin"]
    with pytest.raises(RigError, match="left_shin"):
        build_character(motion, rig)
