"""The "Foot Contact" tab of the 3D viewport's sidebar: settings, clean, contacts, overlay, result."""

from __future__ import annotations

import textwrap
from typing import ClassVar

import bpy

from ..core.foot_settle import settled_line
from ..core.rig import ROLE_KEYS
from .contact_strip import OVERRIDES_KEY, SCHEDULE_KEY, read_track, shown_result, source_action
from .operators import FPS_WARNING_KEY, REPORT_KEY, SETTLED, held_line, touchdown_line
from .overlay import RESULTS
from .presets_menu import (
    AddCharacterPreset,
    AddRigMapPreset,
    CharacterPresets,
    RigMapPresets,
    draw_preset_row,
)
from .properties import case_description

_CHAR_PX = 6.5  # average width of a sidebar character at UI scale 1, to wrap long labels


def _wrapped(layout: bpy.types.UILayout, context: bpy.types.Context, text: str, icon: str = "NONE") -> None:
    """`text` as labels that fit the region's width, the icon on the first."""
    region = context.region
    width = region.width if region is not None else 300
    chars = max(20, int(width / (_CHAR_PX * context.preferences.view.ui_scale)) - 4)
    column = layout.column(align=True)
    for i, line in enumerate(textwrap.wrap(text, chars)):
        column.label(text=line, icon=icon if i == 0 else "BLANK1")


def _fps_warning(source: bpy.types.Action | None, settings, scene: bpy.types.Scene) -> bool:
    """Whether the last frame-rate check of `source` warned, at the rate that would be used now."""
    check = source.get(FPS_WARNING_KEY) if source is not None else None
    if not check or not check["text"]:
        return False
    fps = settings.fps if settings.use_fps_override else scene.render.fps / scene.render.fps_base
    return abs(check["fps"] - fps) < 1e-3


class _Sidebar:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Foot Contact"


class MainPanel(_Sidebar, bpy.types.Panel):
    bl_idname = "FOOTCONTACT_PT_main"
    bl_label = "Foot Contact Physics"

    def draw(self, context: bpy.types.Context) -> None:
        layout, settings = self.layout, context.scene.foot_contact
        layout.use_property_split, layout.use_property_decorate = True, False
        obj = context.active_object
        source = source_action(obj)
        box = layout.box().column(align=True)
        if source is None:
            box.label(text="Select an armature with an action", icon="INFO")
        else:
            playing = shown_result(obj)
            box.label(text=obj.name, icon="ARMATURE_DATA")
            first, last = source.frame_range
            box.label(text=f"{source.name}  ({first:g}-{last:g})", icon="ACTION")
            if playing is not None:
                box.label(text=f"Playing {playing.name}", icon="PHYSICS")

        draw_preset_row(layout, CharacterPresets, AddCharacterPreset)
        column = layout.column()
        column.prop(settings, "range_mode")
        if settings.range_mode == "CUSTOM":
            frames = column.column(align=True)
            frames.prop(settings, "frame_start")
            frames.prop(settings, "frame_end", text="End")
        row = column.row(heading="Frame Rate")
        row.prop(settings, "use_fps_override", text="")
        sub = row.row()
        sub.active = settings.use_fps_override
        sub.prop(settings, "fps", text="")
        if _fps_warning(source, settings, context.scene):
            _wrapped(column, context, source[FPS_WARNING_KEY]["text"], icon="ERROR")
        column.prop(settings, "total_mass")
        column.prop(settings, "sex")
        column.prop(settings, "mu")
        column.prop(settings, "case")
        _wrapped(column, context, case_description(settings.case), icon="INFO")

        column = layout.column(align=True)
        column.scale_y = 1.4
        column.operator("footcontact.clean", icon="PHYSICS")
        row = layout.row(align=True)
        row.operator("footcontact.analyze", icon="VIEWZOOM")
        row.operator("footcontact.switch_action", text="Switch", icon="ARROW_LEFTRIGHT")


class _SubPanel(_Sidebar):
    bl_parent_id = MainPanel.bl_idname


class RigMapPanel(_SubPanel, bpy.types.Panel):
    bl_idname = "FOOTCONTACT_PT_rig_map"
    bl_label = "Rig Map"
    bl_options: ClassVar[set[str]] = {"DEFAULT_CLOSED"}

    def draw(self, context: bpy.types.Context) -> None:
        layout, rig = self.layout, context.scene.foot_contact.rig
        layout.use_property_split, layout.use_property_decorate = True, False
        draw_preset_row(layout, RigMapPresets, AddRigMapPreset)
        layout.label(text="Empty roles are found by name and topology")
        obj = context.active_object
        column = layout.column(align=True)
        for key in ROLE_KEYS:
            if obj is not None and obj.type == "ARMATURE":
                column.prop_search(rig, key, obj.data, "bones")
            else:
                column.prop(rig, key)


class ContactsPanel(_SubPanel, bpy.types.Panel):
    bl_idname = "FOOTCONTACT_PT_contacts"
    bl_label = "Contacts"

    def draw(self, context: bpy.types.Context) -> None:
        layout, settings = self.layout, context.scene.foot_contact
        source = source_action(context.active_object)
        layout.prop(settings, "show_contact_strip")
        layout.prop(settings, "contact_foot", expand=True)
        for span, label in (("CURRENT", "Current Frame"), ("PREVIEW", "Preview Range")):
            layout.label(text=label)
            row = layout.row(align=True)
            for state, text, icon in (
                ("CONTACT", "Contact", "PINNED"),
                ("NO_CONTACT", "None", "UNPINNED"),
                ("AUTO", "Auto", "AUTO"),
            ):
                op = row.operator("footcontact.set_contact", text=text, icon=icon)
                op.state, op.span, op.foot = state, span, settings.contact_foot
        overrides = read_track(source, OVERRIDES_KEY)
        if overrides is not None and overrides[1].any():
            forced = (overrides[1] != 0).sum(axis=0)
            layout.label(text=f"Overrides: left {forced[0]}, right {forced[1]} frames")
        if read_track(source, SCHEDULE_KEY) is None:
            layout.label(text="Analyze or clean to see the schedule", icon="INFO")
        else:
            legend = "Strip: green both feet, amber one, red none; white forced, black forced off"
            _wrapped(layout, context, legend)


class OverlayPanel(_SubPanel, bpy.types.Panel):
    bl_idname = "FOOTCONTACT_PT_overlay"
    bl_label = "Overlay"

    def draw_header(self, context: bpy.types.Context) -> None:
        self.layout.prop(context.scene.foot_contact, "show_overlay", text="")

    def draw(self, context: bpy.types.Context) -> None:
        layout, settings = self.layout, context.scene.foot_contact
        layout.use_property_split, layout.use_property_decorate = True, False
        layout.active = settings.show_overlay
        layout.prop(settings, "force_scale")
        result = shown_result(context.active_object)
        if result is None:
            layout.label(text="Shows a physics result that plays", icon="INFO")
        elif result.name not in RESULTS:
            note = "Forces are kept for results cleaned in this session: clean again"
            _wrapped(layout, context, note, icon="INFO")
        else:
            layout.label(text="Cyan forces, white COM, red ZMP, yellow support")


class AdvancedPanel(_SubPanel, bpy.types.Panel):
    bl_idname = "FOOTCONTACT_PT_advanced"
    bl_label = "Advanced"
    bl_options: ClassVar[set[str]] = {"DEFAULT_CLOSED"}

    def draw(self, context: bpy.types.Context) -> None:
        layout, settings = self.layout, context.scene.foot_contact
        layout.use_property_split, layout.use_property_decorate = True, False
        layout.prop(settings, "step_rate")
        layout.prop(settings, "simulation_preset")
        layout.prop(settings, "use_planner")
        layout.prop(settings, "settle_feet")
        layout.prop(settings, "blend_frames")
        layout.prop(settings, "use_nla")


class ResultPanel(_SubPanel, bpy.types.Panel):
    bl_idname = "FOOTCONTACT_PT_result"
    bl_label = "Result"

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        result = shown_result(context.active_object)
        return result is not None and REPORT_KEY in result

    def draw(self, context: bpy.types.Context) -> None:
        r = shown_result(context.active_object)[REPORT_KEY]
        column = self.layout.column(align=True)
        column.label(text=f"Frames {r['first']}-{r['last']}, {r['case']}, {r['seconds']:.1f} s")
        ends = f", at the end {r['end_drifts']}" if r.get("end_drifts") else ""
        column.label(text=f"Re-synced {r['resynced']} (falls {r['falls']}{ends}, failed {r['failed']})")
        if r.get("relaxed"):
            column.label(text=f"Relaxed constraints on {r['relaxed']} frames")
        column.label(text=f"Skate {r['skate_before']:.1f} -> {r['skate_after']:.1f} mm")
        column.label(text=f"Penetration {r['penetrate_before']:.1f} -> {r['penetrate_after']:.1f} mm")
        column.label(text=f"ZMP outside {r['zmp_out_before']:.0f}% -> {r['zmp_out_after']:.0f}%")
        column.label(text=f"Tracking (local) {r['rms_local_mm']:.0f} mm RMS")
        if "above_touch_pct" in r:  # results of earlier versions have no ground support
            column.label(
                text=f"Pushed from above the floor {r['above_touch_pct']:.0f}% "
                f"(mean {r['support_height_mm']:.1f} mm up)"
            )
        if "slide_mm_s" in r:
            column.label(text=f"Pushing points slide {r['slide_mm_s']:.0f} mm/s")
        if r.get("touchdowns_count"):
            column.label(text=touchdown_line(r))
        settled = {key[len(SETTLED) :]: value for key, value in r.items() if key.startswith(SETTLED)}
        if settled:
            column.label(text=settled_line(settled))
        held = held_line(r)
        if held is not None:
            column.label(text=held)


CLASSES = (MainPanel, RigMapPanel, ContactsPanel, OverlayPanel, AdvancedPanel, ResultPanel)
register, unregister = bpy.utils.register_classes_factory(CLASSES)
