"""Blender preset menus for the rig map and the character (mass, friction, contact case).

Each menu lists the TOML presets shipped in `presets/` (read-only: an installed extension's
folder) and the user's own, which Blender's `AddPresetBase` saves as Python presets under
`scripts/presets/foot_contact_physics/`. `footcontact.load_preset` loads either kind.
"""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

import bpy
from bl_operators.presets import AddPresetBase

from ..core.character import character_settings
from ..core.presets import PRESETS_DIR
from ..core.rig import ROLE_KEYS, load_rig_map

_DEFINES = ["settings = bpy.context.scene.foot_contact"]
_EXTENSIONS = {".py", ".toml"}


def _draw_presets(self, context: bpy.types.Context) -> None:
    """Menu.draw of a preset menu: the user's presets and the shipped ones, by name."""
    self.path_menu(
        [*bpy.utils.preset_paths(self.preset_subdir), str(self.shipped)],
        self.preset_operator,
        props_default={"menu_idname": self.bl_idname},
        filter_ext=lambda ext: ext.lower() in _EXTENSIONS,
        display_name=lambda path: bpy.path.display_name(path, title_case=False),
    )


def _load_rig_map(settings, path: Path) -> None:
    """A shipped rig map: its roles, the others cleared (left to detection)."""
    bones = load_rig_map(str(path))
    for key in ROLE_KEYS:
        setattr(settings.rig, key, bones.get(key, ""))


def _load_character(settings, path: Path) -> None:
    """A character TOML sets the total mass and body table; friction and case go back to their
    defaults."""
    character = character_settings(path=path)
    settings.total_mass, settings.sex = character["total_mass"], character["sex"].upper()
    settings.property_unset("mu")
    settings.property_unset("case")


class RigMapPresets(bpy.types.Menu):
    bl_idname = "FOOTCONTACT_MT_rig_map_presets"
    bl_label = "Rig Map Presets"
    preset_subdir = "foot_contact_physics/rig_map"
    preset_operator = "footcontact.load_preset"
    shipped = PRESETS_DIR / "rigs"
    load_toml = staticmethod(_load_rig_map)
    draw = _draw_presets


class CharacterPresets(bpy.types.Menu):
    bl_idname = "FOOTCONTACT_MT_character_presets"
    bl_label = "Character Presets"
    preset_subdir = "foot_contact_physics/character"
    preset_operator = "footcontact.load_preset"
    shipped = PRESETS_DIR / "character"
    load_toml = staticmethod(_load_character)
    draw = _draw_presets


class AddRigMapPreset(AddPresetBase, bpy.types.Operator):
    """Save the rig map as a preset, or remove the active one"""

    bl_idname = "footcontact.rig_map_preset_add"
    bl_label = "Add Rig Map Preset"
    preset_menu = RigMapPresets.bl_idname
    preset_subdir = RigMapPresets.preset_subdir
    preset_defines: ClassVar[list[str]] = _DEFINES
    preset_values: ClassVar[list[str]] = [f"settings.rig.{key}" for key in ROLE_KEYS]


class AddCharacterPreset(AddPresetBase, bpy.types.Operator):
    """Save the total mass, body table, friction and contact case as a preset, or remove the active one"""

    bl_idname = "footcontact.character_preset_add"
    bl_label = "Add Character Preset"
    preset_menu = CharacterPresets.bl_idname
    preset_subdir = CharacterPresets.preset_subdir
    preset_defines: ClassVar[list[str]] = _DEFINES
    preset_values: ClassVar[list[str]] = [
        "settings.total_mass",
        "settings.sex",
        "settings.mu",
        "settings.case",
    ]


class LoadPreset(bpy.types.Operator):
    """Load a preset into the Foot Contact settings"""

    bl_idname = "footcontact.load_preset"
    bl_label = "Load Preset"
    bl_options: ClassVar[set[str]] = {"REGISTER", "UNDO", "INTERNAL"}

    filepath: bpy.props.StringProperty(
        name="File", description="The preset file (.py or .toml)", subtype="FILE_PATH", options={"SKIP_SAVE"}
    )
    menu_idname: bpy.props.StringProperty(
        name="Menu", description="ID name of the preset menu it was chosen in", options={"SKIP_SAVE"}
    )

    def execute(self, context: bpy.types.Context) -> set[str]:
        path = Path(self.filepath)
        menu = getattr(bpy.types, self.menu_idname, None)
        if menu not in (RigMapPresets, CharacterPresets):
            self.report({"ERROR"}, f"'{self.menu_idname}' is not a Foot Contact preset menu")
            return {"CANCELLED"}
        if path.suffix.lower() == ".py":
            return bpy.ops.script.execute_preset(filepath=str(path), menu_idname=self.menu_idname)
        try:
            menu.load_toml(context.scene.foot_contact, path)
        except ValueError as err:
            self.report({"ERROR"}, str(err))
            return {"CANCELLED"}
        menu.bl_label = bpy.path.display_name(path.name, title_case=False)
        return {"FINISHED"}


def draw_preset_row(layout: bpy.types.UILayout, menu: type, add_operator: type) -> None:
    """The usual preset widget: the menu, then buttons to save and remove a preset."""
    row = layout.row(align=True)
    row.menu(menu.bl_idname, text=menu.bl_label)
    row.operator(add_operator.bl_idname, text="", icon="ADD")
    row.operator(add_operator.bl_idname, text="", icon="REMOVE").remove_active = True


CLASSES = (RigMapPresets, CharacterPresets, AddRigMapPreset, AddCharacterPreset, LoadPreset)
register, unregister = bpy.utils.register_classes_factory(CLASSES)
