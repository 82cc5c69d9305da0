"""`footcontact demo` runs on a fresh scene and writes what it promises."""

import json

import bpy
import numpy as np
import pytest

from foot_contact_physics.addon.cli import main
from foot_contact_physics.addon.pose_sampling import world_heads
from foot_contact_physics.addon.scene_import import load_armature

pytestmark = pytest.mark.blender_api


def test_demo_writes_source_cleaned_blend_and_report(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["round_trip_max_error_mm"] < 0.1
    assert report["frames"] == 180
    printed = capsys.readouterr().out
    for name in ("source.bvh", "cleaned.bvh", "demo.blend", "report.json"):
        assert (tmp_path / name).stat().st_size > 0
        assert str(tmp_path / name) in printed

    source = load_armature(tmp_path / "source.bvh")
    frames = range(1, report["frames"] + 1)
    heads = world_heads(source, frames)
    cleaned = load_armature(tmp_path / "cleaned.bvh")
    assert np.abs(world_heads(cleaned, frames) - heads).max() < 1e-4  # metres

    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "demo.blend"))
    actions = {a.name for a in bpy.data.actions}
    assert {report["source_action"], report["cleaned_action"]} <= actions


def test_demo_reports_an_unwritable_folder(tmp_path, capsys):
    blocked = tmp_path / "file"
    blocked.write_text("not a folder")
    assert main(["demo", "--out", str(blocked / "out")]) == 1
    err = capsys.readouterr().err
    assert "footcontact demo:" in err and "Traceback" not in err
