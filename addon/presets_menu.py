"""Blender preset menus for the rig map and the character (mass, friction, contact case).

Each menu lists the TOML presets shipped in `presets/` (read-only: an installed extension's
folder) and the user's own, which Blender's `AddPresetBase` saves as Python presets under
`scripts/presets/foot_contact_physics/`. `footcontact.load_preset` loads either kind, all or
nothing: a key it does not know or a value it cannot take is one error line naming the key.
"""

from __future__ import annotations

import ast
from pathlib import Path
from typing import ClassVar

import bpy
from bl_operators.presets import AddPresetBase

from ..core.character import character_settings
from ..core.presets import PRESETS_DIR, PresetError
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


def _load_python(settings, path: Path) -> None:
    """A preset saved by `AddPresetBase`: its header, then `settings.<key> = <value>` lines. Every
    line is checked before the first is applied, and a value Blender refuses undoes the others;
    PresetError names the file, line and key (Blender's own preset loader skips unknown keys)."""
    try:
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    except (OSError, SyntaxError, ValueError) as err:
        raise PresetError(f"{path}: cannot be read as a preset ({' '.join(str(err).split())})") from None
    lines = []
    for node in tree.body:
        if isinstance(node, ast.Import | ast.ImportFrom) or _is_define(node):
            continue
        keys = _settings_keys(node.targets[0]) if isinstance(node, ast.Assign) else None
        if keys is None or len(node.targets) != 1:
            raise PresetError(f"{path}: line {node.lineno} is not a 'settings.<key> = <value>' line")
        owner, key = settings, ".".join(keys)
        for part in keys[:-1]:
            owner = getattr(owner, part) if part in owner.bl_rna.properties else None
            if owner is None:
                break
        if owner is None or keys[-1] not in owner.bl_rna.properties:
            raise PresetError(f"{path}: line {node.lineno}: unknown key '{key}'; fix or delete that line")
        try:
            value = ast.literal_eval(node.value)
        except ValueError:
            where = f"{path}: line {node.lineno}"
            raise PresetError(f"{where}: '{key}' is not a plain value; fix that line") from None
        lines.append((node.lineno, owner, keys[-1], key, value))
    saved = [(owner, name, getattr(owner, name)) for _, owner, name, _, _ in lines]
    for lineno, owner, name, key, value in lines:
        try:
            setattr(owner, name, value)
        except (TypeError, ValueError) as err:
            for before in saved:
                setattr(*before)
            reason = " ".join(str(err).split()).removeprefix("bpy_struct: item.attr = val: ")
            where = f"{path}: line {lineno}"
            raise PresetError(f"{where}: '{key}' = {value!r} is refused ({reason}); fix that line") from None


def _is_define(node: ast.stmt) -> bool:
    """The `settings = bpy.context.scene.foot_contact` line of the header (`_DEFINES`)."""
    return (
        isinstance(node, ast.Assign)
        and [ast.unparse(t) for t in node.targets] == ["settings"]
        and ast.unparse(node.value) in (d.split(" = ", 1)[1] for d in _DEFINES)
    )


def _settings_keys(target: ast.expr) -> list[str] | None:
    """['rig', 'left_foot'] for the target `settings.rig.left_foot`; None for any other target."""
    keys = []
    while isinstance(target, ast.Attribute):
        keys.insert(0, target.attr)
        target = target.value
    return keys if isinstance(target, ast.Name) and target.id == "settings" and keys else None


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
        load = _load_python if path.suffix.lower() == ".py" else menu.load_toml
        try:
            load(context.scene.foot_contact, path)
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
