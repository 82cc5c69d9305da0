"""The sidebar's settings, presets and panels, and the pure geometry of the strip and the overlay.

Panels and menus cannot draw headless (there is no UILayout without a window), so their draw()
runs against a recording layout that checks every call against UILayout's own RNA: the function
exists, its keywords are real parameters, properties and icons exist, operators and their
properties exist.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from test_ui_operator import registered  # noqa: E402, F401 -- registered: the add-on, a fixture

from foot_contact_physics.addon import panels, properties  # noqa: E402
from foot_contact_physics.addon.action_io import write_action  # noqa: E402
from foot_contact_physics.addon.armature_build import build_armature  # noqa: E402
from foot_contact_physics.addon.contact_strip import (  # noqa: E402
    FORCED_CONTACT_COLOUR,
    FORCED_NONE_COLOUR,
    OVERRIDES_KEY,
    STATE_COLOURS,
    overrides_for,
    read_track,
    rect_triangles,
    runs,
    set_overrides,
    strip_rects,
)
from foot_contact_physics.addon.operators import FPS_WARNING_KEY  # noqa: E402
from foot_contact_physics.addon.overlay import (  # noqa: E402
    arrow_segments,
    convex_hull,
    cross_segments,
    frame_lines,
    polygon_segments,
)
from foot_contact_physics.addon.presets_menu import CharacterPresets, RigMapPresets  # noqa: E402
from foot_contact_physics.addon.properties import (  # noqa: E402
    FootContactSettings,
    RigMapSettings,
    simulation_preset_candidates,
)
from foot_contact_physics.core.contact_cases import load_case  # noqa: E402
from foot_contact_physics.core.presets import PRESETS_DIR  # noqa: E402
from foot_contact_physics.core.procedural_walk import procedural_walk  # noqa: E402
from foot_contact_physics.core.rig import ROLE_KEYS  # noqa: E402

pytestmark = pytest.mark.blender_api

UI_FUNCTIONS = bpy.types.UILayout.bl_rna.functions
UI_PROPERTIES = bpy.types.UILayout.bl_rna.properties
ICONS = set(UI_FUNCTIONS["label"].parameters["icon"].enum_items.keys())


@pytest.fixture
def settings(empty_scene):
    return empty_scene.foot_contact


# -- the property group ----------------------------------------------------------------------------


def _own_properties(group: type):
    return [p for p in group.bl_rna.properties if p.identifier not in {"rna_type", "name"}]


@pytest.mark.parametrize("group", [FootContactSettings, RigMapSettings])
def test_every_property_has_a_name_description_and_bounds(group):
    for prop in _own_properties(group):
        assert prop.name and len(prop.description) > 10, prop.identifier
        if prop.type == "ENUM":
            assert all(item.description for item in prop.enum_items), prop.identifier
        if prop.type in {"INT", "FLOAT"}:
            assert -1e7 < prop.hard_min <= prop.default <= prop.hard_max < 1e7, prop.identifier
        if prop.type == "FLOAT":  # a unit Blender shows, or one named in the description
            assert prop.unit != "NONE" or "[" in prop.description or "dimensionless" in prop.description


def test_rig_map_has_one_role_per_core_role(settings):
    assert [p.identifier for p in _own_properties(RigMapSettings)] == list(ROLE_KEYS)
    assert settings.rig_map() is None
    settings.rig.left_foot = "Foot_L"
    assert settings.rig_map() == {"left_foot": "Foot_L"}


def test_contact_cases_come_from_the_presets_with_their_descriptions(settings):
    items = FootContactSettings.bl_rna.properties["case"].enum_items
    files = sorted((PRESETS_DIR / "cases").glob("*.toml"))
    assert [i.identifier for i in items] == [p.stem for p in files] == ["case1", "case2", "case3", "case4"]
    for item, path in zip(items, files, strict=True):
        case = load_case(path)
        assert (item.name, item.description) == (case.name, case.description)
    assert settings.case == "case1" and settings.mu == pytest.approx(load_case("case1").mu)


def test_the_simulation_preset_field_suggests_the_shipped_presets(settings):
    """Typing in the field lists the shipped simulation presets that match, each with its file's first
    line; the field is the property's own search, and any other text (a file path) is still kept."""
    prop = FootContactSettings.bl_rna.properties["simulation_preset"]
    assert prop.default == "default"
    declared = FootContactSettings.__annotations__["simulation_preset"]  # a string: postponed annotations
    field = eval(declared, vars(properties)) if isinstance(declared, str) else declared
    assert field.keywords["search"] is simulation_preset_candidates
    assert "SUGGESTION" in field.keywords["search_options"]
    names = [name for name, _ in simulation_preset_candidates(settings, bpy.context, "")]
    assert names == sorted(p.stem for p in (PRESETS_DIR / "simulation").glob("*.toml"))
    assert {"default", "paper"} <= set(names)
    (paper,) = simulation_preset_candidates(settings, bpy.context, "PAP")
    assert paper[0] == "paper" and "The paper's method" in paper[1]
    assert simulation_preset_candidates(settings, bpy.context, "/no/such/preset.toml") == []
    settings.simulation_preset = "/my/presets/sim.toml"
    assert settings.simulation_preset == "/my/presets/sim.toml"


# -- presets ---------------------------------------------------------------------------------------


@pytest.fixture
def user_scripts(tmp_path, monkeypatch) -> Path:
    """Blender's user scripts folder moved to a temporary one, where user presets are saved."""
    monkeypatch.setenv("BLENDER_USER_SCRIPTS", str(tmp_path))
    assert Path(bpy.utils.script_path_user()) == tmp_path
    return tmp_path


def test_rig_map_presets_round_trip_through_blender_preset_files(settings, user_scripts):
    settings.rig.pelvis, settings.rig.left_foot = "hip", "lFoot"
    assert bpy.ops.footcontact.rig_map_preset_add(name="Studio Rig") == {"FINISHED"}
    saved = user_scripts / "presets" / "foot_contact_physics" / "rig_map" / "Studio_Rig.py"
    assert saved.is_file()
    settings.rig.pelvis, settings.rig.left_foot = "", "other"

    menu = RigMapPresets.bl_idname
    assert bpy.ops.footcontact.load_preset(filepath=str(saved), menu_idname=menu) == {"FINISHED"}
    assert (settings.rig.pelvis, settings.rig.left_foot, settings.rig.head) == ("hip", "lFoot", "")

    bandai = PRESETS_DIR / "rigs" / "bandai.toml"
    assert bpy.ops.footcontact.load_preset(filepath=str(bandai), menu_idname=menu) == {"FINISHED"}
    assert (settings.rig.pelvis, settings.rig.left_foot, settings.rig.head) == ("Hips", "Foot_L", "Head")
    assert RigMapPresets.bl_label == "bandai"

    assert bpy.ops.footcontact.rig_map_preset_add(name="Studio Rig", remove_name=True) == {"FINISHED"}
    assert not saved.exists()


def test_character_presets_round_trip_and_the_shipped_default(settings, user_scripts):
    settings.total_mass, settings.sex, settings.mu, settings.case = 82.5, "FEMALE", 0.6, "case3"
    assert bpy.ops.footcontact.character_preset_add(name="Heavy") == {"FINISHED"}
    saved = user_scripts / "presets" / "foot_contact_physics" / "character" / "Heavy.py"
    menu = CharacterPresets.bl_idname

    shipped = PRESETS_DIR / "character" / "default.toml"
    assert bpy.ops.footcontact.load_preset(filepath=str(shipped), menu_idname=menu) == {"FINISHED"}
    assert (settings.total_mass, settings.sex, settings.case) == (70.0, "MALE", "case1")
    assert settings.mu == pytest.approx(0.8)

    assert bpy.ops.footcontact.load_preset(filepath=str(saved), menu_idname=menu) == {"FINISHED"}
    assert (settings.total_mass, settings.sex, settings.case) == (82.5, "FEMALE", "case3")
    assert settings.mu == pytest.approx(0.6)


def test_loading_a_broken_preset_is_one_error_line(settings, tmp_path):
    broken = tmp_path / "broken.toml"
    broken.write_text("[bones]\nleft_hoof = 'x'\n")
    with pytest.raises(RuntimeError, match=r"unknown key 'bones\.left_hoof'") as err:
        bpy.ops.footcontact.load_preset(filepath=str(broken), menu_idname=RigMapPresets.bl_idname)
    assert "\n" not in str(err.value).strip()


# -- panels and menus draw -------------------------------------------------------------------------


class OperatorProperties:
    """What `layout.operator()` returns: accepts only the operator's own properties."""

    def __init__(self, idname: str) -> None:
        module, name = idname.split(".")
        rna = getattr(getattr(bpy.ops, module), name).get_rna_type()  # raises for an unknown operator
        object.__setattr__(self, "_names", set(rna.properties.keys()))
        object.__setattr__(self, "idname", idname)
        object.__setattr__(self, "values", {})

    def __setattr__(self, name, value) -> None:
        assert name in self._names, f"{self.idname} has no property {name!r}"
        self.values[name] = value


class RecordingLayout:
    """A stand-in UILayout that checks each call against UILayout's RNA and records it."""

    def __init__(self, log: list) -> None:
        object.__setattr__(self, "log", log)

    def __setattr__(self, name, value) -> None:
        assert name in UI_PROPERTIES, f"UILayout has no attribute {name!r}"

    def __getattr__(self, name):
        assert name in UI_FUNCTIONS, f"UILayout has no function {name!r}"
        parameters = UI_FUNCTIONS[name].parameters

        def call(*args, **kwargs):
            assert set(kwargs) <= set(parameters.keys()), (name, kwargs)
            assert kwargs.get("icon", "NONE") in ICONS, kwargs["icon"]
            self.log.append((name, args, kwargs))
            if name in {"prop", "prop_search"}:
                data, prop = args[:2]
                assert prop in data.bl_rna.properties, f"{data} has no property {prop!r}"
                if name == "prop_search":
                    assert args[3] in args[2].bl_rna.properties
            elif name == "operator":
                props = OperatorProperties(args[0])
                self.log.append(("props", props, {}))
                return props
            elif name == "menu":
                assert hasattr(bpy.types, args[0]), args[0]
            return RecordingLayout(self.log) if name in {"row", "column", "box", "split"} else None

        return call


def draw_all(context) -> list:
    """Run every panel's draw (and header) of the tab against a recording layout; the log."""
    log: list = []
    for panel in panels.CLASSES:
        if hasattr(panel, "poll") and not panel.poll(context):
            continue
        for method in ("draw_header", "draw"):
            if hasattr(panel, method):
                getattr(panel, method)(SimpleNamespace(layout=RecordingLayout(log)), context)
    return log


def labels(log: list) -> str:
    return "\n".join(kwargs.get("text", "") for name, _, kwargs in log if name == "label")


def test_every_panel_draws_without_an_armature(settings):
    log = draw_all(bpy.context)
    assert "Select an armature with an action" in labels(log)
    assert any(name == "prop" and args[1:] == ("use_planner",) for name, args, _ in log)


def test_every_panel_draws_with_a_cleaned_armature(settings):
    motion = procedural_walk(fps=30.0, seconds=2.0)
    obj = build_armature(motion.skeleton, "Walker")
    source = write_action(obj, motion, motion.name)
    settings.range_mode = "CUSTOM"  # starts as the action's frames
    assert (settings.frame_start, settings.frame_end) == (1, 60)
    log = draw_all(bpy.context)
    assert "Analyze or clean to see the schedule" in labels(log)

    assert bpy.ops.footcontact.clean() == {"FINISHED"}
    assert source[FPS_WARNING_KEY]["fps"] == pytest.approx(24.0)  # the scene's
    source[FPS_WARNING_KEY]["text"] = "motion too fast to be human at 24 fps"
    settings.use_fps_override = True  # the warning was about another rate: hidden
    assert "motion too fast" not in labels(draw_all(bpy.context))
    settings.use_fps_override = False
    bpy.context.scene.frame_current = 5
    assert bpy.ops.footcontact.set_contact(state="CONTACT", foot="LEFT") == {"FINISHED"}
    log = draw_all(bpy.context)
    text = labels(log)
    for shown in (
        "motion too fast",
        "Playing walk_pivot_turn.physics",
        "Skate",
        "ZMP outside",
        "Overrides: left 1",
    ):
        assert shown in text
    assert load_case("case1").description.split()[0] in text
    buttons = [entry[1] for entry in log if entry[0] == "props"]
    contact_buttons = [p.values for p in buttons if p.idname == "footcontact.set_contact"]
    assert len(contact_buttons) == 6 and {b["span"] for b in contact_buttons} == {"CURRENT", "PREVIEW"}
    assert {"footcontact.clean", "footcontact.switch_action", "footcontact.analyze"} <= {
        p.idname for p in buttons
    }


@pytest.mark.parametrize(
    ("menu", "shipped"), [(RigMapPresets, "bandai.toml"), (CharacterPresets, "default.toml")]
)
def test_preset_menus_list_the_shipped_presets(menu, shipped, settings):
    log: list = []
    this = SimpleNamespace(
        layout=RecordingLayout(log),
        bl_idname=menu.bl_idname,
        preset_subdir=menu.preset_subdir,
        preset_operator=menu.preset_operator,
        shipped=menu.shipped,
    )
    this.path_menu = lambda *args, **kwargs: bpy.types.Menu.path_menu(this, *args, **kwargs)
    menu.draw(this, bpy.context)
    entries = [entry[1].values for entry in log if entry[0] == "props"]
    assert {Path(e["filepath"]).name for e in entries} >= {shipped}
    assert {e["menu_idname"] for e in entries} == {menu.bl_idname}


# -- contact storage and the strip's geometry ------------------------------------------------------


def test_overrides_are_stored_per_foot_on_the_action(empty_scene):
    action = bpy.data.actions.new("clip")
    assert overrides_for(action, 1, 10) is None
    set_overrides(action, 5, 7, (0,), 1)
    set_overrides(action, 3, 3, (1,), -1)
    first, values = read_track(action, OVERRIDES_KEY)
    assert first == 3 and values.tolist() == [[0, -1], [0, 0], [1, 0], [1, 0], [1, 0]]
    aligned = overrides_for(action, 4, 3)
    assert aligned.tolist() == [[0, 0], [1, 0], [1, 0]]
    set_overrides(action, 1, 10, (0, 1), 0)
    assert overrides_for(action, 1, 10) is None


def test_runs_split_at_every_change():
    assert runs(np.array([2, 2, 1, 1, 1, 0])) == [(0, 2, 2), (2, 5, 1), (5, 6, 0)]
    assert runs(np.array([], dtype=int)) == []


def test_strip_colours_count_the_feet_down_with_overrides_on_top():
    down = np.array([[1, 1]] * 3 + [[1, 0]] * 3 + [[0, 0]] * 2)  # frames 10..17
    overrides = (13, np.array([[0, -1], [0, 0], [0, 0], [1, 0]]))  # right off at 13, left on at 16
    rects = strip_rects((10, down), overrides, lambda frame: 10.0 * frame, bottom=20.0, height=6.0)
    band = [r for r in rects if r[1] == 20.0]
    assert band == [
        (95.0, 20.0, 125.0, 26.0, STATE_COLOURS[2]),
        (125.0, 20.0, 165.0, 26.0, STATE_COLOURS[1]),  # frame 16 is on one foot by the override
        (165.0, 20.0, 175.0, 26.0, STATE_COLOURS[0]),
    ]
    marks = [r for r in rects if r[1] != 20.0]
    assert marks == [
        (155.0, 28.0, 165.0, 30.0, FORCED_CONTACT_COLOUR),  # left row on top
        (125.0, 26.0, 135.0, 28.0, FORCED_NONE_COLOUR),
    ]
    triangles = rect_triangles(rects)
    assert triangles[STATE_COLOURS[1]].shape == (6, 2)
    assert sum(len(v) for v in triangles.values()) == 6 * len(rects)


def test_strip_without_a_schedule_shows_only_the_overrides():
    rects = strip_rects(None, (1, np.array([[0, 0], [-1, 1]])), float, bottom=0.0, height=6.0)
    assert [r[4] for r in rects] == [FORCED_NONE_COLOUR, FORCED_CONTACT_COLOUR]


# -- the overlay's geometry ------------------------------------------------------------------------


def test_arrows_start_at_the_point_and_end_at_point_plus_vector():
    segments = arrow_segments(
        np.array([[1.0, 2.0, 0.0], [0.0, 0.0, 0.0]]), np.array([[0.0, 0.0, 2.0], [0.0] * 3])
    )
    assert segments.shape == (6, 3)  # the zero force draws nothing
    tip = np.array([1.0, 2.0, 2.0])
    assert np.allclose(segments[0], [1.0, 2.0, 0.0]) and np.allclose(segments[1], tip)
    heads = segments[[3, 5]] - tip
    assert np.allclose(heads[:, 2], -0.3)  # 15% of the length back along the arrow
    assert np.allclose(np.linalg.norm(heads[:, :2], axis=1), 0.15) and np.allclose(heads.sum(axis=0)[:2], 0)


def test_convex_hull_and_support_outline():
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5], [1, 1]], dtype=float)
    hull = convex_hull(square)
    assert len(hull) == 4
    x, y = hull[:, 0], hull[:, 1]
    assert 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) == pytest.approx(1.0)  # counter-clockwise
    assert len(convex_hull(np.array([[0.0, 0.0], [0.0, 0.0]]))) == 1
    outline = polygon_segments(np.column_stack([square, np.full(len(square), 0.25)]))
    assert outline.shape == (8, 3) and np.all(outline[:, 2] == 0.25)
    assert np.allclose(outline[1::2], np.roll(outline[0::2], -1, axis=0))  # closed loop
    assert cross_segments(np.array([np.nan, 0.0, 0.0]), 1.0).shape == (0, 3)
    assert np.allclose(cross_segments(np.zeros(3), 0.5).reshape(3, 2, 3).sum(axis=1), 0)


def test_frame_lines_are_empty_outside_the_simulated_frames():
    frames = SimpleNamespace(first_frame=10, forces=np.zeros((3, 1, 3)))
    assert frame_lines(frames, 9, 1.0) == {} and frame_lines(frames, 13, 1.0) == {}


def test_a_force_pushed_from_above_the_floor_is_drawn_apart():
    """Two forces of half the body weight: one from a point on the floor, one from a point above the
    touch tolerance; each is one arrow (shaft and head) in its own element, half a metre long."""
    forces = np.array([[[0.0, 0.0, 350.0], [0.0, 0.0, 350.0]]])
    points = np.array([[[0.0, 0.0, 0.0], [0.3, 0.0, 0.02]]])
    frames = SimpleNamespace(
        first_frame=1, forces=forces, points=points, above=np.array([[False, True]]),
        support=[points[0]], com=np.array([[0.0, 0.0, 1.0]]), zmp=np.zeros((1, 3)),
        body_weight=700.0, metre=1.0,
    )  # fmt: skip
    lines = frame_lines(frames, 1, 1.0)
    assert lines["forces"].shape == lines["forces_above"].shape == (6, 3)
    assert np.allclose(lines["forces"][:2], [[0.0, 0.0, 0.0], [0.0, 0.0, 0.5]])
    assert np.allclose(lines["forces_above"][:2], [[0.3, 0.0, 0.02], [0.3, 0.0, 0.52]])
