"""`footcontact clean PATH...`: a batch of good and broken BVH, FBX and .blend files, in parallel,
with usage errors and SIGINT. Every file goes through Blender's own importers and exporters."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import tomllib
from importlib import metadata
from pathlib import Path

import bpy
import numpy as np
import pytest

import foot_contact_physics
from foot_contact_physics.addon import batch, cli
from foot_contact_physics.addon.action_io import read_motion, write_action
from foot_contact_physics.addon.armature_build import build_armature
from foot_contact_physics.addon.batch import clean_one
from foot_contact_physics.addon.bvh_export import export_bvh
from foot_contact_physics.addon.cli import main
from foot_contact_physics.addon.contact_strip import SOURCE_KEY, set_overrides
from foot_contact_physics.addon.operators import assign_action
from foot_contact_physics.addon.pose_sampling import world_heads
from foot_contact_physics.addon.scene_import import load_armature
from foot_contact_physics.core.procedural_walk import procedural_walk

pytestmark = pytest.mark.blender_api
FRAMES = (10, 40)  # the simulated range: short, so a file takes about a second past Blender's start
SHARED_CLIP = "bandai_1_walk_normal_001.bvh"
BROKEN = {"bad.bvh", "bad.fbx", "bad.blend"}


@pytest.fixture(scope="module")
def clips(tmp_path_factory) -> Path:
    """A folder with the generated walk as BVH, FBX and .blend (with contact overrides on frames
    20-30), and one broken file of each kind."""
    folder = tmp_path_factory.mktemp("clips")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    motion = procedural_walk(seconds=2.0)
    obj = build_armature(motion.skeleton, "Walker")
    write_action(obj, motion, "walk")
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = motion.frame_start, motion.frame_end
    scene.render.fps = round(motion.fps)
    set_overrides(obj.animation_data.action, 20, 30, (0,), -1)  # the animator lifted the left foot
    bpy.ops.wm.save_as_mainfile(filepath=str(folder / "walk.blend"), copy=True)
    bpy.ops.export_scene.fbx(
        filepath=str(folder / "walk.fbx"), object_types={"ARMATURE"}, bake_anim=True, add_leaf_bones=False
    )
    export_bvh(motion, {}, folder / "walk.bvh", positions=False)
    (folder / "bad.bvh").write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0.0 0.0")  # cut mid-header
    (folder / "bad.fbx").write_bytes(b"Kaydara FBX Binary  \x00\x1a\x00" + bytes(range(256)) * 4)
    blend = (folder / "walk.blend").read_bytes()
    (folder / "bad.blend").write_bytes(blend[: len(blend) // 3])  # a .blend cut short
    return folder


@pytest.fixture(scope="module")
def batches(clips, tmp_path_factory) -> dict[int, tuple[int, dict, Path]]:
    """The folder (plus a shared clip when present) cleaned with --jobs 1, and with --jobs 2 on
    workers replaced every two files: jobs -> (exit code, JSON report, output folder). Checks that
    no input changed."""
    shared = Path(__file__).resolve().parents[2] / "shared" / "mocap" / SHARED_CLIP
    inputs = [clips] + ([shared] if shared.is_file() else [])
    files = [p for path in inputs for p in (sorted(path.iterdir()) if path.is_dir() else [path])]
    before = {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in files}
    out = {}
    for jobs in (1, 2):
        folder = tmp_path_factory.mktemp(f"jobs{jobs}")
        report = folder / "report.json"
        options = ["--frames", "{}:{}".format(*FRAMES), "--preset", "female", "--jobs", str(jobs)]
        with pytest.MonkeyPatch.context() as patch:
            patch.setattr(batch, "FILES_PER_WORKER", 2 if jobs == 2 else batch.FILES_PER_WORKER)
            code = main(
                ["clean", *map(str, inputs), "--out-dir", str(folder), *options, "--json", str(report)]
            )
        out[jobs] = code, json.loads(report.read_text()), folder
    assert {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in files} == before
    return out


def heads(path: Path) -> tuple[dict[str, np.ndarray], range]:
    """World-space bone heads per bone name at every frame of the file's action [m]."""
    obj = load_armature(path)
    first, last = (round(f) for f in obj.animation_data.action.frame_range)
    frames = range(first, last + 1)
    values = world_heads(obj, frames)
    return {bone.name: values[:, b] for b, bone in enumerate(obj.pose.bones)}, frames


def test_good_files_are_cleaned_and_broken_ones_named(batches, clips):
    code, report, out = batches[1]
    assert code == 1
    files = {Path(entry["source"]).name: entry for entry in report["files"]}
    good = {"walk.bvh", "walk.fbx", "walk.blend"} | ({SHARED_CLIP} if SHARED_CLIP in files else set())
    assert set(files) == good | BROKEN
    for name in BROKEN:
        assert files[name]["status"] == "failed" and files[name]["output"] is None
        assert name in files[name]["reason"] and "\n" not in files[name]["reason"]
        assert "Traceback" not in files[name]["reason"]
    for name in good:
        assert files[name]["status"] == "cleaned", files[name]["reason"]
        assert files[name]["report"]["frames"] == FRAMES[1] - FRAMES[0] + 1
        assert files[name]["report"]["total_mass_kg"] == 62.0  # the female preset's
        assert files[name]["report"]["overridden_frames"] == (11 if name == "walk.blend" else 0)
    totals = report["totals"]
    assert (totals["files"], totals["cleaned"], totals["failed"]) == (len(good) + 3, len(good), 3)
    # what produced the results: this extension's version, Blender's (per file), numpy's, the solvers'
    manifest = tomllib.loads(
        (Path(foot_contact_physics.__file__).parent / "blender_manifest.toml").read_text()
    )
    for software in [report["software"]] + [files[name]["report"]["software"] for name in good]:
        assert software["foot_contact_physics"] == manifest["version"]
        assert software["numpy"] == np.__version__ and software["pin"] == metadata.version("pin")
        assert software["daqp"] == metadata.version("daqp") and "CPUs" in software["machine"]
    assert all(files[name]["report"]["software"]["blender"] == bpy.app.version_string for name in good)
    assert sorted(p.name for p in out.iterdir()) == sorted(good | {"report.json"})  # nothing partial

    for name in good:
        before, frames = heads(Path(files[name]["source"]))
        after, frames_after = heads(out / name)
        assert frames_after == frames, name
        inside = np.isin(np.array(frames), np.arange(FRAMES[0], FRAMES[1] + 1))
        moved = np.array([np.abs(after[bone] - before[bone]).max(axis=-1) for bone in before])
        assert moved[:, ~inside].max() < 1e-3, name  # untouched outside the range [m]
        assert moved[:, inside].max() > 1e-3, name  # and simulated inside it


def test_blend_output_adds_the_cleaned_action_beside_the_original(batches, clips, tmp_path):
    _, _, out = batches[1]
    bpy.ops.wm.open_mainfile(filepath=str(clips / "walk.blend"))
    original = read_motion(bpy.data.objects["Walker"])
    bpy.ops.wm.open_mainfile(filepath=str(out / "walk.blend"))
    walker = bpy.data.objects["Walker"]
    assert walker.animation_data.action.name == "walk.physics"
    assert bpy.data.actions["walk"].use_fake_user
    assert walker.animation_data.action[SOURCE_KEY] == bpy.data.actions["walk"]  # the panel's switch
    assign_action(walker, bpy.data.actions["walk"])
    kept = read_motion(walker)
    assert np.array_equal(kept.locations, original.locations)
    assert np.array_equal(kept.rotations, original.rotations)

    # Cleaned again (the result is active in it): the source is cleaned, the result replaced.
    assert (
        main(["clean", str(out / "walk.blend"), "-o", str(tmp_path / "again.blend"), "--frames", "10:40"])
        == 0
    )
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "again.blend"))
    assert sorted(a.name for a in bpy.data.actions) == ["walk", "walk.physics"]
    assert bpy.data.objects["Walker"].animation_data.action.name == "walk.physics"


def test_two_jobs_give_the_same_results(batches):
    """The same files, statuses, reasons and reports, to round-off: a worker's numpy and BLAS sums
    may round differently in the last bits with how its arrays lie in memory (measured: 1e-15
    relative in a report computed from the source alone), which nothing downstream amplifies over a
    clip of 31 frames."""
    (code_1, report_1, out_1), (code_2, report_2, out_2) = batches[1], batches[2]
    assert code_1 == code_2 == 1

    def outcome(report):
        return [
            (Path(e["source"]).name, e["status"], e["reason"], {**(e["report"] or {}), "seconds": None})
            for e in report["files"]
        ]

    assert_same(outcome(report_1), outcome(report_2))
    bvh_1, bvh_2 = ((out / "walk.bvh").read_text().split("MOTION") for out in (out_1, out_2))
    assert bvh_1[0] == bvh_2[0]  # the hierarchy, byte for byte
    (frames_1, channels_1), (frames_2, channels_2) = (b[1].split("Frame Time:") for b in (bvh_1, bvh_2))
    assert frames_1 == frames_2 and channels_1.split()[0] == channels_2.split()[0]  # frames, frame time
    values_1, values_2 = (np.array(c.split()[1:], float) for c in (channels_1, channels_2))
    assert values_1.size > 31 and values_1.size == values_2.size
    np.testing.assert_allclose(values_1, values_2, rtol=0, atol=1e-4)  # the channels as written


def assert_same(a, b, rel: float = 1e-9) -> None:
    """a == b, but floats to `rel` (and 1e-12 absolute), through lists, tuples and dicts."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), (a, b)
        for key in a:
            assert_same(a[key], b[key], rel)
    elif isinstance(a, (list, tuple)):
        assert isinstance(b, (list, tuple)) and len(a) == len(b), (a, b)
        for x, y in zip(a, b, strict=True):
            assert_same(x, y, rel)
    elif isinstance(a, float) or isinstance(b, float):
        assert a == pytest.approx(b, rel=rel, abs=1e-12)
    else:
        assert a == b


def test_unwritable_output_folder_fails_each_file_with_a_reason(clips, tmp_path, capsys):
    blocked = tmp_path / "a_file"
    blocked.write_text("not a folder")
    report = tmp_path / "report.json"
    code = main(["clean", str(clips / "walk.bvh"), "--out-dir", str(blocked / "out"), "--json", str(report)])
    assert code == 1
    (entry,) = json.loads(report.read_text())["files"]
    assert entry["status"] == "failed" and "cannot write to" in entry["reason"]
    assert "Traceback" not in capsys.readouterr().err


@pytest.mark.parametrize(
    "options, message",
    [
        (["{walk}", "{walk_fbx}", "-o", "{tmp}/x.bvh"], "exactly one input"),
        (["{clips}", "-o", "{tmp}/x.bvh"], "exactly one input"),
        (["{walk}", "-o", "{tmp}/x.fbx"], "like the input"),
        (["{walk}", "-o", "{walk}"], "overwrite the input"),
        (["{walk}", "--out-dir", "{clips}"], "overwrite the input"),
        (["{walk}", "-o", "{tmp}/x.bvh", "--out-dir", "{tmp}"], "not allowed with"),
        (["{walk}", "--frames", "40:10"], "after the first"),
        (["{walk}", "--frames", "ten"], "frame range"),
        (["{walk}", "--jobs", "0"], "at least 1"),
        (["{walk}", "--mass", "-70"], "positive"),
        (["{walk}", "--case", "5"], "invalid choice"),
        (["{walk}", "--preset", "giant"], "no character preset 'giant'"),
        (["{walk}", "--preset", "{tmp}/typo.toml"], "unknown key 'totl_mass'"),
        (["{walk}", "--simulation", "slow"], "no simulation preset 'slow'"),
        (["{walk}", "--simulation", "{tmp}/typo.toml"], "unknown key 'totl_mass'"),
        (["{tmp}/empty"], "no .bvh, .fbx, .blend files"),
        (["{walk}", "--json", "{tmp}/missing/report.json"], "cannot write the report"),
    ],
)
def test_usage_errors_exit_2(options, message, clips, tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    (tmp_path / "typo.toml").write_text("totl_mass = 70.0\n")
    names = {"walk": clips / "walk.bvh", "walk_fbx": clips / "walk.fbx", "clips": clips, "tmp": tmp_path}
    with pytest.raises(SystemExit) as exit_info:
        main(["clean", *(option.format(**names) for option in options)])
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty", "typo.toml"]  # nothing written


def test_blender_command_returns_the_exit_code(clips, capsys):
    """`blender -c footcontact ...` (registered with the extension) gives argparse's exit as a code."""
    cli.register()
    try:
        assert cli._blender_command(["clean", str(clips / "walk.bvh"), "--jobs", "0"]) == 2
        assert cli._blender_command(["clean", "--help"]) == 0
    finally:
        cli.unregister()
    assert "at least 1" in capsys.readouterr().err


def test_unexpected_worker_error_is_one_line_with_its_type(tmp_path):
    spec = {"source": "x.bvh", "partial": str(tmp_path / "x.bvh"), "result": str(tmp_path / "result.json")}
    outcome = clean_one({**spec, "settings": {"frames": None, "no_such_setting": 1}})
    assert outcome["status"] == "failed"
    assert outcome["reason"].startswith("internal error (TypeError:") and "\n" not in outcome["reason"]
    assert "Traceback" in outcome["traceback"]  # kept for --debug only


def test_a_linear_algebra_failure_is_an_internal_error(tmp_path, monkeypatch):
    """numpy's LinAlgError is a ValueError, but it is a fault of the tool, not of the file."""
    from foot_contact_physics.addon import clean_command

    def fail(*args, **kwargs):
        raise np.linalg.LinAlgError("SVD did not converge")

    monkeypatch.setattr(clean_command, "clean_file", fail)
    spec = {"source": "x.bvh", "partial": str(tmp_path / "x.bvh"), "result": str(tmp_path / "result.json")}
    outcome = clean_one({**spec, "settings": {"frames": None}})
    assert outcome["status"] == "failed"
    assert outcome["reason"].startswith("internal error (LinAlgError: SVD did not converge)")


def test_sigint_stops_the_batch_and_leaves_only_complete_files(clips, tmp_path):
    inputs = tmp_path / "in"
    inputs.mkdir()
    for i in range(4):
        shutil.copy(clips / "walk.bvh", inputs / f"walk{i}.bvh")
    out, report = tmp_path / "out", tmp_path / "report.json"
    process = footcontact_clean(inputs, "--out-dir", out, "--json", report, "--frames", "1:60")
    lines = []
    for line in process.stderr:  # not a terminal: one plain line per finished file
        lines.append(line)
        if line.startswith("[1/4]"):
            workers = children(process.pid)
            process.send_signal(signal.SIGINT)
            break
    assert process.wait(timeout=60) == 130, "".join(lines) + process.stderr.read()
    assert workers and not [pid for pid in workers if Path(f"/proc/{pid}").exists()], "workers left"
    summary = json.loads(report.read_text())
    assert summary["interrupted"] == "SIGINT"
    statuses = [entry["status"] for entry in summary["files"]]
    assert statuses[0] == "cleaned" and "cancelled" in statuses and "failed" not in statuses
    cleaned = {Path(e["output"]).name for e in summary["files"] if e["status"] == "cleaned"}
    assert sorted(p.name for p in out.iterdir()) == sorted(cleaned)  # no .partial, no half file
    for name in cleaned:
        assert heads(out / name)[1] == range(1, 61)  # complete: every frame reads back


def test_a_crashed_worker_costs_its_own_file_only(clips, tmp_path):
    inputs = tmp_path / "in"
    inputs.mkdir()
    shutil.copy(clips / "walk.bvh", inputs / "a.bvh")
    export_bvh(procedural_walk(seconds=8.0), {}, inputs / "b.bvh", positions=False)  # seconds to clean
    shutil.copy(clips / "walk.bvh", inputs / "c.bvh")
    report = tmp_path / "report.json"
    process = footcontact_clean(inputs, "--out-dir", tmp_path / "out", "--json", report)
    for line in process.stderr:
        if line.startswith("[1/3]"):
            time.sleep(0.5)  # the worker is on b.bvh now
            for pid in children(process.pid):
                os.kill(pid, signal.SIGKILL)
            break
    assert process.wait(timeout=60) == 1, process.stderr.read()
    files = {Path(e["source"]).name: e for e in json.loads(report.read_text())["files"]}
    assert [files[n]["status"] for n in ("a.bvh", "b.bvh", "c.bvh")] == ["cleaned", "failed", "cleaned"]
    assert files["b.bvh"]["reason"] == "Blender crashed (SIGKILL) on this file"
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["a.bvh", "c.bvh"]


def footcontact_clean(*options) -> subprocess.Popen:
    """The installed console command, as a farm runs it, with its stderr (progress) piped."""
    command = [str(Path(sys.executable).with_name("footcontact")), "clean", *map(str, options)]
    return subprocess.Popen(command, stderr=subprocess.PIPE, text=True)


def children(pid: int) -> list[int]:
    return [int(child) for child in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
