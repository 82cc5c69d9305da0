"""`footcontact demo` runs the pipeline on a fresh scene and writes what it promises."""

import json

import bpy
import numpy as np
import pytest

from foot_contact_physics.addon.cli import main
from foot_contact_physics.addon.pose_sampling import world_heads
from foot_contact_physics.addon.scene_import import load_armature
from foot_contact_physics.core.pipeline import Cleaner, CleanSettings
from foot_contact_physics.core.procedural_walk import procedural_walk

pytestmark = pytest.mark.blender_api


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    assert main(["demo", "--out", str(out)]) == 0
    return out, json.loads((out / "report.json").read_text())


def test_demo_writes_source_cleaned_blend_plots_and_report(demo):
    out, report = demo
    for name in ("source.bvh", "cleaned.bvh", "demo.blend", "feet.png", "zmp.png", "report.json"):
        assert (out / name).stat().st_size > 0
    assert report["frames"] == 180
    assert not list(out.glob(".*partial"))


def test_demo_cleaning_fixes_skate_penetration_and_balance(demo):
    """The skate the demo injects (its planted feet slide at 0.2 m/s) is removed: against the same
    walk without it, the cleaned skate keeps under a third of what the source gains (measured
    3.3 -> 0.8 mm; the rest of the metric is the swinging feet passing low, in both)."""
    _, report = demo
    before, after = report["metrics"]["before"], report["metrics"]["after"]
    plain = Cleaner(procedural_walk(skate=0.0), CleanSettings())
    plain.advance(plain.reference.n_frames)
    plain_metrics = plain.result().metrics()
    injected = before["skate_mm"] - plain_metrics["before"]["skate_mm"]
    kept = after["skate_mm"] - plain_metrics["after"]["skate_mm"]
    assert injected > 2.0 and kept < injected / 3
    assert after["zmp_out_pct"] < 0.5 * before["zmp_out_pct"]
    assert after["penetrate_mm"] < 1.0
    assert report["max_eom_residual"] < 1e-6


def test_the_blend_keeps_both_actions_and_the_bvh_is_the_cleaned_action(demo):
    out, report = demo
    bpy.ops.wm.open_mainfile(filepath=str(out / "demo.blend"))
    assert {report["source_action"], report["cleaned_action"]} <= {a.name for a in bpy.data.actions}
    armature = next(ob for ob in bpy.data.objects if ob.type == "ARMATURE")
    assert armature.animation_data.action.name == report["cleaned_action"]
    frames = range(1, report["frames"] + 1)
    names = [b.name for b in armature.pose.bones]
    baked = world_heads(armature, frames)
    cleaned = load_armature(out / "cleaned.bvh")
    order = [names.index(b.name) for b in cleaned.pose.bones]
    from_bvh = world_heads(cleaned, frames)
    assert np.abs(from_bvh - baked[:, order]).max() < 1e-4  # metres
    source = load_armature(out / "source.bvh")
    assert np.abs(world_heads(source, frames) - from_bvh).max() > 0.01  # the cleaning changed it


def test_demo_reports_an_unwritable_folder(tmp_path, capsys):
    blocked = tmp_path / "file"
    blocked.write_text("not a folder")
    assert main(["demo", "--out", str(blocked / "out")]) == 1
    err = capsys.readouterr().err
    assert "footcontact demo:" in err and "Traceback" not in err
