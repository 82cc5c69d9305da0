"""`footcontact clean` on a corpus of bad inputs the tests write themselves, mixed with good clips:
every bad file is named in the JSON report with a one-line reason that says what is wrong and what
to do, every good one is cleaned, no traceback reaches the terminal and no input changes."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import bpy
import numpy as np
import pytest
from test_input_checks import lying

from foot_contact_physics.addon.action_io import write_action
from foot_contact_physics.addon.armature_build import build_armature
from foot_contact_physics.addon.bvh_export import export_bvh
from foot_contact_physics.addon.cli import main
from foot_contact_physics.addon.pose_sampling import world_heads
from foot_contact_physics.addon.scene_import import load_armature
from foot_contact_physics.core.motion import Motion, Skeleton
from foot_contact_physics.core.presets import PRESETS_DIR
from foot_contact_physics.core.procedural_walk import procedural_walk
from foot_contact_physics.core.simulate import load_simulation_settings, substeps_per_frame

pytestmark = pytest.mark.blender_api
TRACEBACK = "Traceback (most recent call last)"
GOOD_WALKS = 40  # 45-frame walks: about a second each to clean
LIE = range(20, 31)  # frame indices laid on the floor in lying.bvh (frames 21-31 in Blender)
# file -> words of its one-line reason in the report
BAD = {
    "corrupt.bvh": "corrupt.bvh: Blender's importer could not read the file",
    "corrupt.fbx": "corrupt.fbx: Blender's importer could not read the file",
    "corrupt.blend": "corrupt.blend: Blender's importer could not read the file",
    "empty.bvh": "empty.bvh: the file is empty (0 bytes); export it again",
    "nan_keys.bvh": "nan_keys.bvh: joint 'LeftLeg' has a nan value (Yrotation) on frame 11",
    "nan_keys.blend": "bone 'LeftLeg' has NaN keys (rotation w) from frame 11 (3 frames in all)",
    "one_frame.bvh": "the clip has 1 frame; cleaning needs at least 5",
    "two_frames.bvh": "the clip has 2 frames; cleaning needs at least 5",
    "snake.bvh": "missing role 'left_thigh': no bone name matches it and a humanoid has two pairs of "
    "mirror-image limbs, this skeleton has 0",
    "one_leg.bvh": "missing role 'right_thigh'",
    "zero_thigh.bvh": "bone 'LeftUpLeg' (left_thigh) has zero length ('LeftLeg' sits on its head)",
}
FIXES = {  # what each reason tells the user to do
    "corrupt.bvh": "it is damaged or cut short: export it again",
    "corrupt.fbx": "it is damaged or cut short: export it again",
    "corrupt.blend": "it is damaged or cut short: export it again",
    "nan_keys.bvh": "fix the file and export it again",
    "nan_keys.blend": "fix or delete those keys in the source and export again",
    "one_frame.bvh": "use a longer clip",
    "two_frames.bvh": "use a longer clip",
    "snake.bvh": "add a rig map in presets/rigs",
    "one_leg.bvh": "add a rig map in presets/rigs",
    "zero_thigh.bvh": "fix the rest pose, or map left_thigh to another bone in a rig map",
}


def subset(m: Motion, keep_bone) -> Motion:
    """`m` without the bones for which `keep_bone(name)` is False, nor their descendants."""
    sk, keep = m.skeleton, []
    for b, name in enumerate(sk.names):
        if keep_bone(name) and (sk.parents[b] < 0 or sk.parents[b] in keep):
            keep.append(b)
    parents = [keep.index(sk.parents[b]) if sk.parents[b] >= 0 else -1 for b in keep]
    skeleton = Skeleton([sk.names[b] for b in keep], parents, sk.rest[keep], sk.lengths[keep])
    k = np.array(keep)
    return Motion(skeleton, m.locations[:, k], m.rotations[:, k], m.scales[:, k], m.fps, m.frame_start)


def resized(m: Motion, factor: float) -> Motion:
    sk = m.skeleton
    rest = sk.rest.copy()
    rest[:, :3, 3] *= factor
    skeleton = Skeleton(sk.names, sk.parents, rest, sk.lengths * factor)
    return Motion(skeleton, m.locations * factor, m.rotations, m.scales, m.fps, m.frame_start)


def collapsed(m: Motion, name: str) -> Motion:
    """`m` whose bone `name` has no length: its children start at its head."""
    sk = m.skeleton
    b = sk.index(name)
    rest = sk.rest.copy()
    for c in sk.children(b):
        rest[c, :3, 3] = rest[b, :3, 3]
    lengths = sk.lengths.copy()
    lengths[b] = 0.0
    return Motion(Skeleton(sk.names, sk.parents, rest, lengths), m.locations, m.rotations, m.scales, m.fps)


def write_bvh(path: Path, offsets: list[tuple[float, float, float]], frames: np.ndarray, fps: float) -> None:
    """A chain of joints b0 > b1 > ... (file axes, Y up), root with 6 channels, the others 3."""
    lines, depth = ["HIERARCHY"], 0
    for i, offset in enumerate(offsets):
        pad = "  " * depth
        lines += [
            f"{pad}{'ROOT' if i == 0 else 'JOINT'} b{i}",
            pad + "{",
            f"{pad}  OFFSET {' '.join(map(str, offset))}",
        ]
        position = "Xposition Yposition Zposition " if i == 0 else ""
        lines.append(f"{pad}  CHANNELS {6 if i == 0 else 3} {position}Zrotation Xrotation Yrotation")
        depth += 1
    pad = "  " * depth
    lines += [f"{pad}End Site", pad + "{", f"{pad}  OFFSET 30.0 0.0 0.0", pad + "}"]
    lines += ["  " * d + "}" for d in range(depth - 1, -1, -1)]
    lines += ["MOTION", f"Frames: {len(frames)}", f"Frame Time: {1.0 / fps:.6f}"]
    lines += [" ".join(f"{v:.5f}" for v in row) for row in frames]
    path.write_text("\n".join(lines) + "\n")


def with_frames(text: str, rows: int) -> str:
    """A BVH's text keeping only its first `rows` frames."""
    header, motion = text.split("MOTION\n", 1)
    lines = motion.splitlines()
    return header + "MOTION\n" + "\n".join([f"Frames: {rows}", lines[1], *lines[2 : 2 + rows]]) + "\n"


@pytest.fixture(scope="module")
def corpus(tmp_path_factory) -> Path:
    """Good generated walks (BVH, one FBX and one .blend, one lying on the floor for a while, one
    170 units tall) and every kind of bad file, in one folder."""
    folder = tmp_path_factory.mktemp("corpus")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    walk = procedural_walk(seconds=1.5)
    for i in range(GOOD_WALKS):
        export_bvh(
            procedural_walk(seconds=1.5, seed=i, turn_deg=30.0 + i), {}, folder / f"walk{i:02}.bvh", False
        )
    export_bvh(lying(walk, LIE), {}, folder / "lying.bvh", positions=False)
    export_bvh(resized(walk, 100.0), {}, folder / "tall_units.bvh", positions=False)
    export_bvh(subset(walk, lambda n: not n.startswith("RightUpLeg")), {}, folder / "one_leg.bvh", False)
    export_bvh(collapsed(walk, "LeftUpLeg"), {}, folder / "zero_thigh.bvh", positions=False)
    export_bvh(subset(walk, lambda n: "Toe" not in n), {}, folder / "no_toes.bvh", positions=False)
    obj = build_armature(walk.skeleton, "Walker")
    write_action(obj, walk, "walk")
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end, scene.render.fps = walk.frame_start, walk.frame_end, 30
    bpy.ops.wm.save_as_mainfile(filepath=str(folder / "walk.blend"), copy=True)
    bpy.ops.export_scene.fbx(
        filepath=str(folder / "walk.fbx"), object_types={"ARMATURE"}, bake_anim=True, add_leaf_bones=False
    )
    broken = Motion(walk.skeleton, walk.locations, walk.rotations.copy(), walk.scales, walk.fps)
    broken.rotations[10:13, walk.skeleton.index("LeftLeg")] = np.nan  # frames 11-13
    write_action(obj, broken, "walk_nan")
    bpy.ops.wm.save_as_mainfile(filepath=str(folder / "nan_keys.blend"), copy=True)

    text = (folder / "walk00.bvh").read_text()
    header, motion = text.split("MOTION\n", 1)
    rows = motion.splitlines()
    (folder / "corrupt.bvh").write_text(header + "MOTION\n" + "\n".join(rows[:2] + ["0.0 0.0 abc"] * 5))
    values = rows[2 + 10].split()
    channel = header.split("JOINT LeftLeg", 1)[0].count("CHANNELS")  # LeftLeg's joint index
    offset = sum(int(n) for n in _channel_counts(header)[:channel]) + 1  # its second rotation channel
    values[offset] = "nan"
    rows[2 + 10] = " ".join(values)
    (folder / "nan_keys.bvh").write_text(header + "MOTION\n" + "\n".join(rows) + "\n")
    (folder / "one_frame.bvh").write_text(with_frames(text, 1))
    (folder / "two_frames.bvh").write_text(with_frames(text, 2))
    (folder / "empty.bvh").write_bytes(b"")
    fbx = (folder / "walk.fbx").read_bytes()
    (folder / "corrupt.fbx").write_bytes(fbx[: len(fbx) // 2])
    blend = (folder / "walk.blend").read_bytes()
    (folder / "corrupt.blend").write_bytes(blend[:12] + bytes(range(256)) * 64)  # a header, then noise
    wave = np.zeros((45, 6 + 3 * 9))
    wave[:, 3 + 3 :: 3] = 20.0 * np.sin(np.linspace(0, 2 * np.pi, 45))[:, None]  # slither
    write_bvh(folder / "snake.bvh", [(0.0, 10.0, 0.0)] + [(30.0, 0.0, 0.0)] * 9, wave, 30.0)
    return folder


def _channel_counts(header: str) -> list[str]:
    return [line.split()[1] for line in header.splitlines() if line.strip().startswith("CHANNELS")]


def digests(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def footcontact(*options) -> subprocess.CompletedProcess:
    """The installed console command, as a farm runs it, stdout and stderr captured."""
    command = [str(Path(sys.executable).with_name("footcontact")), *map(str, options)]
    return subprocess.run(command, capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def batch(corpus, tmp_path_factory) -> tuple[subprocess.CompletedProcess, dict, Path, float]:
    out = tmp_path_factory.mktemp("cleaned")
    report = out.parent / f"{out.name}-report.json"
    before = digests(corpus)
    started = time.perf_counter()
    done = footcontact("clean", corpus, "--out-dir", out, "--jobs", 2, "--json", report)
    seconds = time.perf_counter() - started
    assert digests(corpus) == before  # every input byte-identical
    return done, json.loads(report.read_text()), out, seconds


def test_mixed_batch_cleans_the_good_and_names_the_bad(batch, corpus):
    done, report, out, seconds = batch
    files = {Path(e["source"]).name: e for e in report["files"]}
    assert len(files) >= 50 and set(BAD) <= set(files)
    assert done.returncode == 1  # some failed
    assert TRACEBACK not in done.stdout and TRACEBACK not in done.stderr
    for name, entry in files.items():
        if name in BAD:
            assert entry["status"] == "failed" and entry["output"] is None, name
            reason = entry["reason"]
            assert BAD[name] in reason and "\n" not in reason and TRACEBACK not in reason, (name, reason)
            assert FIXES.get(name, "") in reason, (name, reason)
            assert f"{corpus / name} failed: {reason}" in done.stderr  # the progress line names it too
        else:
            assert entry["status"] == "cleaned", (name, entry["reason"])
            assert (out / name).is_file() and Path(entry["output"]) == out / name
            assert entry["report"]["frames"] == 45
    totals = report["totals"]
    assert (totals["cleaned"], totals["failed"], totals["cancelled"]) == (len(files) - len(BAD), len(BAD), 0)
    assert sorted(p.name for p in out.iterdir()) == sorted(set(files) - set(BAD))  # nothing half-written
    assert f"{len(files) - len(BAD)} of {len(files)} files cleaned, {len(BAD)} failed" in done.stdout
    assert seconds < 150, f"the batch took {seconds:.0f} s"


def test_frames_on_the_floor_keep_the_source_keys(batch, corpus):
    _, report, out, _ = batch
    (entry,) = [e for e in report["files"] if Path(e["source"]).name == "lying.bvh"]
    floor = [f + 1 for f in LIE]
    assert entry["report"]["input"]["floor_frames"] == floor
    assert any(
        n.startswith("the body lies or sits on the floor on frames 21-31")
        for n in entry["report"]["input"]["notes"]
    )
    source, cleaned = (
        world_heads(load_armature(p), range(1, 46)) for p in (corpus / "lying.bvh", out / "lying.bvh")
    )
    inside = np.isin(np.arange(1, 46), floor)
    assert np.abs(cleaned[inside] - source[inside]).max() < 1e-4  # as the source, within BVH's decimals
    assert np.abs(cleaned[~inside] - source[~inside]).max() > 1e-3  # simulated elsewhere


def test_feet_without_toe_bones_are_cleaned_on_a_foot_plate(batch):
    _, report, _, _ = batch
    files = {Path(e["source"]).name: e for e in report["files"]}
    assert files["no_toes.bvh"]["status"] == "cleaned"
    assert files["no_toes.bvh"]["report"]["dof"] == files["walk00.bvh"]["report"]["dof"] - 2  # no toe hinges
    assert files["no_toes.bvh"]["report"]["failed_frames"] == []


def test_a_clip_170_units_tall_is_cleaned_in_centimetres_with_a_note(batch):
    _, report, _, _ = batch
    (entry,) = [e for e in report["files"] if Path(e["source"]).name == "tall_units.bvh"]
    (note,) = entry["report"]["input"]["notes"]
    assert note.startswith("the skeleton is 159.9 units tall: read as 1 unit = 0.01 m")
    walk = next(e for e in report["files"] if Path(e["source"]).name == "walk00.bvh")
    assert entry["report"]["total_mass_kg"] == walk["report"]["total_mass_kg"]


@pytest.mark.parametrize(
    "text, words",
    [
        ("totl_mass = 70.0\n", "unknown key 'totl_mass'"),
        ('total_mass = "heavy"\n', "'total_mass' must be float, got str 'heavy'"),
        ("total_mass = -5.0\n", "'total_mass' = -5.0 is out of range"),
        ("total_mass = nan\n", "'total_mass' = nan is not a finite number"),
        (
            "{default}|width = 0.09|width = 2.0",  # the shipped preset with one value changed
            "'foot.width' = 2.0 is out of range [0.01, 0.3]",
        ),
        ("[foot]\nwidth = 0.09\n", "missing key 'total_mass'"),
        ("total_mass = = 70\n", "not valid TOML (Invalid value (at line 1, column 14): 'total_mass = = 70')"),
    ],
)
def test_malformed_preset_on_the_command_line_names_file_and_key(corpus, tmp_path, capsys, text, words):
    preset = tmp_path / "mine.toml"
    if text.startswith("{default}|"):
        _, old, new = text.split("|")
        text = (PRESETS_DIR / "character" / "default.toml").read_text().replace(old, new)
        assert new in text
    preset.write_text(text)
    before = digests(corpus)
    with pytest.raises(SystemExit) as exit_info:
        main(
            ["clean", str(corpus / "walk00.bvh"), "--out-dir", str(tmp_path / "out"), "--preset", str(preset)]
        )
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith(f"footcontact clean: error: {preset}: ") and words in err
    assert TRACEBACK not in err
    assert not (tmp_path / "out").exists() and digests(corpus) == before


def _simulation_preset(folder: Path, qp_text: str, step_rate: float = 120.0) -> Path:
    """A simulation preset in `folder` that names the QP preset qp.toml beside it (text `qp_text`)."""
    text = (PRESETS_DIR / "simulation" / "default.toml").read_text()
    old_rate, old_qp = "step_rate = 120.0", 'qp = "default"'
    assert old_rate in text and old_qp in text
    (folder / "qp.toml").write_text(qp_text)
    path = folder / "sim.toml"
    path.write_text(text.replace(old_rate, f"step_rate = {step_rate}").replace(old_qp, 'qp = "qp.toml"'))
    return path


def test_a_simulation_preset_naming_a_malformed_qp_preset_is_a_usage_error(corpus, tmp_path, capsys):
    qp_text = (PRESETS_DIR / "qp" / "default.toml").read_text().replace("com_weight =", "com_wieght =")
    preset = _simulation_preset(tmp_path, qp_text)
    before = digests(corpus)
    with pytest.raises(SystemExit) as exit_info:
        main(
            [
                "clean",
                str(corpus / "walk00.bvh"),
                "--out-dir",
                str(tmp_path / "out"),
                "--simulation",
                str(preset),
            ]
        )
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith(f"footcontact clean: error: {tmp_path / 'qp.toml'}: ") and "com_wieght" in err
    assert not (tmp_path / "out").exists() and digests(corpus) == before


def test_a_simulation_preset_from_the_command_line_reaches_the_workers(corpus, tmp_path, monkeypatch):
    """Its step rate and its QP preset (other balance weights, relative to the preset's folder) are
    the ones the clean uses, from a worker started elsewhere."""
    qp_text = (PRESETS_DIR / "qp" / "default.toml").read_text()
    for old, new in (
        ("com_weight = 30.0", "com_weight = 10.0"),
        ("angular_weight = 300.0", "angular_weight = 100.0"),
    ):
        assert old in qp_text
        qp_text = qp_text.replace(old, new)
    preset = _simulation_preset(tmp_path, qp_text, step_rate=240.0)
    monkeypatch.chdir(corpus)  # the preset is given by a relative path
    report = tmp_path / "report.json"
    args = ["walk00.bvh", "--out-dir", str(tmp_path / "out"), "--frames", "1:20", "--json", str(report)]
    assert main(["clean", *args, "--simulation", os.path.relpath(preset, corpus)]) == 0
    entry = json.loads(report.read_text())["files"][0]
    assert entry["status"] == "cleaned", entry["reason"]
    fps = entry["report"]["fps"]
    assert entry["report"]["substeps_per_frame"] == substeps_per_frame(240.0, fps) == 10  # 24 fps
    assert substeps_per_frame(load_simulation_settings()["step_rate"], fps) == 5  # the default's


def test_the_shipped_paper_preset_by_name_turns_the_balance_terms_off(corpus, tmp_path):
    """`--simulation paper` (presets/simulation/paper.toml, based on the default, naming
    presets/qp/paper.toml and presets/planner/paper.toml) cleans the clip, and differently from
    the default: the default's balance terms act."""
    poses = {}
    for name in ("default", "paper"):
        report = tmp_path / f"{name}.json"
        out = tmp_path / name
        args = [str(corpus / "walk00.bvh"), "--out-dir", str(out), "--frames", "1:20", "--json", str(report)]
        assert main(["clean", *args, "--simulation", name]) == 0
        entry = json.loads(report.read_text())["files"][0]
        assert entry["status"] == "cleaned", entry["reason"]
        poses[name] = Path(entry["output"]).read_text().split("MOTION", 1)[1]
    assert poses["paper"] != poses["default"]


def test_friction_out_of_range_on_the_command_line(corpus, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["clean", str(corpus / "walk00.bvh"), "--mu", "9"])
    assert exit_info.value.code == 2
    assert "--mu 9 is out of range for a friction coefficient (0, 5]" in capsys.readouterr().err


def test_unwritable_output_path_fails_with_a_reason(corpus, tmp_path):
    blocked = tmp_path / "a_file"
    blocked.write_text("not a folder")
    report = tmp_path / "report.json"
    before = digests(corpus)
    done = footcontact("clean", corpus / "walk00.bvh", "-o", blocked / "out.bvh", "--json", report)
    assert done.returncode == 1
    (entry,) = json.loads(report.read_text())["files"]
    assert entry["status"] == "failed" and entry["reason"].startswith(f"cannot write to {blocked}")
    assert "choose another --out-dir" in entry["reason"]
    assert TRACEBACK not in done.stdout + done.stderr
    assert digests(corpus) == before and blocked.read_text() == "not a folder"
