"""The UI of the extension installed from its zip: clean, undo, cancel, every panel's draw, presets.

Blender runs in a subprocess with the python of the bare environment of the pytest run's Blender
version (no Pinocchio, OSQP or SciPy; made by `scripts/sync_bare_env.sh`) and a fresh
BLENDER_USER_RESOURCES, so the presets are saved where a user's would be. It imports the shared
Bandai turn with Blender's own importer. This file is also that subprocess's script:
`python test_ui_installed.py ZIP CLIP REPORT`; it writes what it saw as JSON, the tests judge it.
"""

from __future__ import annotations

import functools
import importlib
import json
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

CLIP = Path(__file__).resolve().parents[2] / "shared" / "mocap" / "bandai_2_walk-turn-left_normal_001.bvh"
FRAMES = (40, 59)  # the simulated range, inside the clip (1-102), across the turn
ADDON = "bl_ext.user_default.foot_contact_physics"

if __name__ != "__main__":
    from importlib.metadata import version

    import pytest

    # extension_zip: the module fixture that builds the zip once, shared with the install test.
    from test_extension_install import BARE_ENVS, _bare_python, extension_zip  # noqa: F401

    pytestmark = pytest.mark.blender_api

    @pytest.fixture(scope="module")
    def seen(extension_zip: Path, tmp_path_factory: pytest.TempPathFactory) -> dict:  # noqa: F811
        """The report of one Blender session that installed the zip and drove the UI."""
        if not CLIP.exists():
            pytest.skip(f"shared clip not found at {CLIP}")
        blender = next(v for v in BARE_ENVS if version("bpy").startswith(v))
        tmp = tmp_path_factory.mktemp("ui_installed")
        report = tmp / "report.json"
        command = [str(_bare_python(blender)), "-I", __file__, str(extension_zip), str(CLIP), str(report)]
        env = {**os.environ, "BLENDER_USER_RESOURCES": str(tmp / "blender_user")}
        done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=300)
        output = f"{done.stdout[-4000:]}\n{done.stderr[-4000:]}"
        assert done.returncode == 0, f"Blender {blender} session failed:\n{output}"
        seen = json.loads(report.read_text())
        seen["output"] = output
        seen["user_dir"] = str(tmp / "blender_user")
        return seen

    def test_clean_bakes_every_simulated_bone_on_every_frame(seen: dict) -> None:
        clean = seen["clean"]
        assert clean["result"] == ["FINISHED"], seen["output"]
        assert clean["active"] == f"{clean['source']}.physics" in clean["actions"]
        assert clean["range"] == list(FRAMES)
        assert len(clean["simulated_bones"]) >= 15
        assert clean["unkeyed"] == {}, "simulated bones missing keys on frames of the range"
        assert clean["moved"], "the simulated range equals the source: nothing was simulated"
        assert clean["source_hash_after"] == clean["source_hash_before"]
        assert clean["source_fake_user"]
        print(f"\nfootcontact.clean, installed, frames {FRAMES}: {clean['seconds']:.2f} s")

    def test_one_undo_restores_the_scene(seen: dict) -> None:
        assert seen["undo"]["after"] == seen["undo"]["before"]
        assert seen["clean"]["source"] in seen["undo"]["before"]["active"].values()

    def test_escape_leaves_no_new_action_and_no_change(seen: dict) -> None:
        cancel = seen["cancel"]
        assert cancel["first_tick"] == ["RUNNING_MODAL"] and not cancel["done_at_escape"]
        assert cancel["escape"] == ["CANCELLED"] and "nothing was changed" in cancel["message"]
        assert cancel["after"] == cancel["before"]

    def test_every_panel_draws_with_existing_properties(seen: dict) -> None:
        panels = seen["panels"]
        expected = {
            "FOOTCONTACT_PT_main",
            "FOOTCONTACT_PT_rig_map",
            "FOOTCONTACT_PT_contacts",
            "FOOTCONTACT_PT_overlay",
            "FOOTCONTACT_PT_advanced",
            "FOOTCONTACT_PT_result",
        }
        assert expected <= set(panels["drawn"]), panels["drawn"]
        assert panels["errors"] == [], "\n".join(panels["errors"])
        assert panels["props"] > 30 and panels["operators"] > 5  # drawn, each checked against RNA
        assert len(panels["recorder_self_check"]) == 4, "the recording layout must catch wrong paths"

    def test_presets_round_trip_through_blender_preset_files(seen: dict) -> None:
        presets = seen["presets"]
        user_dir = os.path.realpath(seen["user_dir"])
        for kind in ("character", "rig_map"):
            preset = presets[kind]
            assert os.path.realpath(preset["file"]).startswith(user_dir + os.sep)
            assert preset["listed"], f"{kind}: the preset folder is not among Blender's preset paths"
            assert preset["changed"] != preset["saved"]
            assert preset["loaded"] == preset["saved"], preset
            assert not preset["exists_after_remove"]
        assert presets["shipped_toml"]["total_mass"] == presets["shipped_toml"]["expected_mass"]


# ---------------------------------------------------------------- inside Blender (the subprocess)


def _fcurves(action) -> list:
    return importlib.import_module(f"{ADDON}.addon.action_io").action_fcurves(action)


def _keys_hash(action) -> str:
    """The installed extension's own digest of every key of `action`."""
    return importlib.import_module(f"{ADDON}.addon.action_io").keys_digest(action)


def _data_state() -> dict:
    """What undo must restore and a cancelled clean must leave alone."""
    import bpy

    return {
        "actions": {a.name: [_keys_hash(a), sorted(a.keys()), a.use_fake_user] for a in bpy.data.actions},
        "objects": sorted(o.name for o in bpy.data.objects),
        "active": {
            o.name: o.animation_data.action.name
            for o in bpy.data.objects
            if o.animation_data and o.animation_data.action
        },
    }


def _clean(obj) -> dict:
    """Clean FRAMES of the active armature through the operator, with its undo push."""
    import time

    import bpy
    import numpy as np

    operators = importlib.import_module(f"{ADDON}.addon.operators")
    settings = bpy.context.scene.foot_contact
    settings.range_mode, settings.frame_start, settings.frame_end = "CUSTOM", *FRAMES
    source = obj.animation_data.action
    source_name, before = source.name, _keys_hash(source)
    bones = sorted(operators.start_job(bpy.context).cleaner.character.bone_map)
    started = time.perf_counter()
    result = bpy.ops.footcontact.clean("EXEC_DEFAULT", True)  # True: push an undo step, as the UI does
    seconds = time.perf_counter() - started

    physics = obj.animation_data.action
    frames = np.arange(FRAMES[0], FRAMES[1] + 1)
    unkeyed, moved = {}, False
    original = {(fc.data_path, fc.array_index): fc for fc in _fcurves(bpy.data.actions[source_name])}
    for fc in _fcurves(physics):
        bone = fc.data_path.split('"')[1]
        if bone not in bones:
            continue
        co = np.empty(2 * len(fc.keyframe_points), dtype=np.float32)
        fc.keyframe_points.foreach_get("co", co)
        missing = np.setdiff1d(frames, co[0::2])
        # write_action keys a channel that is constant over the whole action on its two ends only
        flat = len(co) == 4 and co[1] == co[3] and tuple(co[0::2]) == tuple(physics.frame_range)
        if missing.size and not flat:
            unkeyed[f"{fc.data_path}[{fc.array_index}]"] = missing.tolist()
        twin = original.get((fc.data_path, fc.array_index))
        moved |= twin is not None and any(abs(fc.evaluate(f) - twin.evaluate(f)) > 1e-4 for f in frames)
    source = bpy.data.actions[source_name]
    return {
        "result": sorted(result),
        "seconds": seconds,
        "source": source_name,
        "active": physics.name,
        "actions": sorted(a.name for a in bpy.data.actions),
        "range": [physics["foot_contact_report"]["first"], physics["foot_contact_report"]["last"]],
        "simulated_bones": bones,
        "unkeyed": unkeyed,
        "moved": moved,
        "source_hash_before": before,
        "source_hash_after": _keys_hash(source),
        "source_fake_user": source.use_fake_user,
    }


def _cancel() -> dict:
    """Start a clean as the modal does, tick it once, press Esc."""
    import bpy

    operators = importlib.import_module(f"{ADDON}.addon.operators")
    before = _data_state()
    run = operators.CleanRun(bpy.context)
    first_tick, _ = run.handle(bpy.context, SimpleNamespace(type="TIMER", value="NOTHING"))
    done = run.job.done
    escape, (_, message) = run.handle(bpy.context, SimpleNamespace(type="ESC", value="PRESS"))
    return {
        "before": before,
        "first_tick": sorted(first_tick),
        "done_at_escape": done,
        "escape": sorted(escape),
        "message": message,
        "after": _data_state(),
    }


class _RecordingLayout:
    """Stands in for `UILayout` (not constructible headless): every call and attribute must exist in
    UILayout's RNA, with known keywords and icons, and every property path drawn must exist on its
    data; what is wrong is appended to `errors`."""

    def __init__(self, log: dict) -> None:
        object.__setattr__(self, "_log", log)

    def __setattr__(self, name: str, value) -> None:
        import bpy

        if name not in bpy.types.UILayout.bl_rna.properties:
            self._log["errors"].append(f"{self._log['panel']}: layout has no attribute {name!r}")

    def __getattr__(self, name: str):
        import bpy

        function = bpy.types.UILayout.bl_rna.functions.get(name)
        if function is None:
            self._log["errors"].append(f"{self._log['panel']}: layout has no function {name!r}")
            return lambda *args, **kwargs: _RecordingLayout(self._log)
        return lambda *args, **kwargs: self._call(function, args, kwargs)

    def _call(self, function, args: tuple, kwargs: dict):
        import bpy

        log, where = self._log, f"{self._log['panel']}: {function.identifier}"
        inputs = [p for p in function.parameters if not p.is_output]
        named = dict(zip((p.identifier for p in inputs), args, strict=False)) | kwargs
        for key, value in named.items():
            parameter = function.parameters.get(key)
            if parameter is None or parameter.is_output:
                log["errors"].append(f"{where}: unknown keyword {key!r}")
            elif parameter.type == "ENUM" and value not in parameter.enum_items:
                log["errors"].append(f"{where}: {key}={value!r} is not one of its items")
        if function.identifier in ("prop", "prop_search", "prop_enum", "prop_menu_enum"):
            log["props"] += 1
            if (
                not hasattr(named["data"], "bl_rna")
                or named["property"] not in named["data"].bl_rna.properties
            ):
                log["errors"].append(f"{where}: {named['data']!r} has no property {named['property']!r}")
            if function.identifier == "prop_search":
                search = named["search_data"].bl_rna.properties.get(named["search_property"])
                if search is None or search.type != "COLLECTION":
                    log["errors"].append(f"{where}: no collection {named['search_property']!r} to search")
        if function.identifier in ("menu", "popover") and not hasattr(bpy.types, named["menu"]):
            log["errors"].append(f"{where}: no registered menu {named['menu']!r}")
        if function.identifier == "operator":
            log["operators"] += 1
            return _RecordingProperties(log, named["operator"])
        outputs = [p for p in function.parameters if p.is_output]
        if outputs and getattr(outputs[0], "fixed_type", None) == bpy.types.UILayout.bl_rna:
            return _RecordingLayout(log)
        return None


class _RecordingProperties:
    """The properties an operator button sets: each must be one of the operator's, with a valid value."""

    def __init__(self, log: dict, idname: str) -> None:
        import bpy

        module, name = idname.split(".")
        try:
            rna = getattr(getattr(bpy.ops, module), name).get_rna_type()
        except KeyError:
            rna = None
            log["errors"].append(f"{log['panel']}: no operator {idname!r}")
        object.__setattr__(self, "_log", log)
        object.__setattr__(self, "_rna", rna)
        object.__setattr__(self, "_idname", idname)

    def __setattr__(self, name: str, value) -> None:
        if self._rna is None:
            return
        prop = self._rna.properties.get(name)
        if prop is None:
            self._log["errors"].append(f"{self._log['panel']}: {self._idname} has no property {name!r}")
        elif prop.type == "ENUM" and value not in prop.enum_items:
            self._log["errors"].append(f"{self._log['panel']}: {self._idname}.{name}={value!r} not an item")


def _recorder_self_check() -> list[str]:
    """What the recording layout reports for four wrong calls (it must report each)."""
    import bpy

    log = {"panel": "self-check", "errors": [], "props": 0, "operators": 0}
    layout = _RecordingLayout(log)
    layout.prop(bpy.context.scene.foot_contact, "no_such_setting")
    layout.row().label(text="x", icon="NO_SUCH_ICON")
    layout.operator("footcontact.set_contact").state = "NO_SUCH_STATE"
    layout.operator("footcontact.no_such_operator")
    return log["errors"]


def _draw_panels(log: dict) -> None:
    """Every panel the extension registered: its poll, header and body, in the current state."""
    import bpy

    context = bpy.context
    for cls in bpy.types.Panel.__subclasses__():
        if not cls.__module__.startswith(ADDON):
            continue
        log["panel"] = cls.bl_idname
        if hasattr(cls, "poll") and not cls.poll(context):
            continue
        panel = SimpleNamespace(layout=_RecordingLayout(log))
        try:
            if hasattr(cls, "draw_header"):
                cls.draw_header(panel, context)
            cls.draw(panel, context)
        except Exception as err:
            log["errors"].append(f"{cls.bl_idname}: {type(err).__name__}: {err}")
        if cls.bl_idname not in log["drawn"]:
            log["drawn"].append(cls.bl_idname)


def _round_trip(add_operator: str, menu: str, values: dict, changed: dict) -> dict:
    """Save `values` as a user preset, change them to `changed`, load the preset, then remove it."""
    import bpy

    settings = bpy.context.scene.foot_contact

    def owner(path: str) -> tuple[object, str]:
        """("settings.rig.pelvis") -> (settings.rig, "pelvis"): the paths the presets write."""
        *parents, attr = path.split(".")[1:]
        return functools.reduce(getattr, parents, settings), attr

    def current() -> dict:
        return {path: getattr(*owner(path)) for path in values}

    def assign(state: dict) -> None:
        for path, value in state.items():
            setattr(*owner(path), value)

    assign(values)
    subdir = getattr(bpy.types, menu).preset_subdir
    folder = bpy.utils.user_resource("SCRIPTS", path=os.path.join("presets", subdir))
    getattr(bpy.ops.footcontact, add_operator)(name="My Test Preset")
    (path,) = (str(p) for p in Path(folder).glob("*.py"))  # the one preset the fresh folder holds
    saved = current()
    assign(changed)
    after_change = current()
    bpy.ops.footcontact.load_preset(filepath=path, menu_idname=menu)
    loaded = current()
    getattr(bpy.ops.footcontact, add_operator)(remove_active=True)
    return {
        "file": path,
        "listed": os.path.realpath(folder) in map(os.path.realpath, bpy.utils.preset_paths(subdir)),
        "saved": saved,
        "changed": after_change,
        "loaded": loaded,
        "exists_after_remove": os.path.exists(path),
    }


def _presets() -> dict:
    import bpy

    settings = bpy.context.scene.foot_contact
    character = _round_trip(
        "character_preset_add",
        "FOOTCONTACT_MT_character_presets",
        {
            "settings.total_mass": 61.5,
            "settings.sex": "FEMALE",
            "settings.mu": 0.45,
            "settings.case": "case3",
        },
        {"settings.total_mass": 90.0, "settings.sex": "MALE", "settings.mu": 1.2, "settings.case": "case1"},
    )
    rig_map = _round_trip(
        "rig_map_preset_add",
        "FOOTCONTACT_MT_rig_map_presets",
        {"settings.rig.pelvis": "Hips", "settings.rig.left_foot": "LeftFoot"},
        {"settings.rig.pelvis": "", "settings.rig.left_foot": "Spine"},
    )
    shipped = sorted(Path(importlib.import_module(ADDON).__file__).parent.glob("presets/character/*.toml"))[0]
    settings.total_mass = 123.0
    bpy.ops.footcontact.load_preset(filepath=str(shipped), menu_idname="FOOTCONTACT_MT_character_presets")
    expected = importlib.import_module(f"{ADDON}.core.character").character_settings(path=shipped)
    toml = {"total_mass": settings.total_mass, "expected_mass": expected["total_mass"], "file": shipped.name}
    return {"character": character, "rig_map": rig_map, "shipped_toml": toml}


def _inside_blender(extension_zip: str, clip: str) -> dict:
    import bpy

    bpy.ops.extensions.package_install_files(
        filepath=extension_zip, repo="user_default", enable_on_install=True
    )
    assert ADDON in bpy.context.preferences.addons, f"{ADDON} is not enabled after the install"
    bpy.ops.import_anim.bvh(
        filepath=clip, rotate_mode="NATIVE", update_scene_fps=True, update_scene_duration=True
    )
    obj = bpy.context.active_object
    log = {"panel": "", "drawn": [], "errors": [], "props": 0, "operators": 0}

    _draw_panels(log)  # an armature with its source action, not cleaned yet
    before = _data_state()
    bpy.ops.ed.undo_push(message="before clean")
    report = {"clean": _clean(obj)}
    _draw_panels(log)  # a physics result playing: the Result panel polls true
    bpy.ops.ed.undo()
    report["undo"] = {"before": before, "after": _data_state()}
    report["cancel"] = _cancel()
    bpy.context.view_layer.objects.active = None
    _draw_panels(log)  # nothing selected
    report["panels"] = {k: log[k] for k in ("drawn", "errors", "props", "operators")}
    report["panels"]["recorder_self_check"] = _recorder_self_check()
    report["presets"] = _presets()
    return report


if __name__ == "__main__":
    zip_path, clip_path, report_path = sys.argv[1:]
    Path(report_path).write_text(json.dumps(_inside_blender(zip_path, clip_path)))
