"""The contact schedule with the action: stored per foot, edited by the user, drawn over the timeline.

Everything lives in custom properties of the source (original) action, so it is saved with the
file, follows the action between objects and is restored by undo:
- `foot_contact_overrides`: the user's choice per frame and foot, +1 force contact, -1 force no
  contact, 0 auto (the core's `CleanSettings.contact_overrides`);
- `foot_contact_schedule`: per frame and foot, 1 down / 0 up, the schedule the core used on the
  last run (Analyze or Clean), with the overrides of that run.
Both are stored as {"first": frame number, "left": [...], "right": [...]}.

A result action points back at its source through `foot_contact_source` (an ID pointer, which
survives renames), and the source names its latest result in `foot_contact_result`.

The strip (a draw handler of the timeline and dope sheet) is thin: `strip_rects` decides which
frames get which colour, as plain rectangles, and the handler only hands them to `gpu`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import ClassVar

import bpy
import gpu
import numpy as np
from gpu_extras.batch import batch_for_shader

# The feet a contact edit applies to (enum items shared with the panel's foot selector).
FOOT_ITEMS = (
    ("LEFT", "Left", "The left foot"),
    ("RIGHT", "Right", "The right foot"),
    ("BOTH", "Both", "Both feet"),
)

OVERRIDES_KEY = "foot_contact_overrides"
SCHEDULE_KEY = "foot_contact_schedule"
SOURCE_KEY = "foot_contact_source"
RESULT_KEY = "foot_contact_result"
FEET = ("left", "right")
FOOT_COLUMNS = {"LEFT": (0,), "RIGHT": (1,), "BOTH": (0, 1)}
OVERRIDE_VALUES = {"CONTACT": 1, "NO_CONTACT": -1, "AUTO": 0}

# Cascadeur-like: green where both feet carry the body, amber on one foot, red in flight.
STATE_COLOURS = {
    2: (0.30, 0.75, 0.35, 0.85),
    1: (0.95, 0.70, 0.20, 0.85),
    0: (0.85, 0.25, 0.25, 0.85),
}
FORCED_CONTACT_COLOUR = (1.0, 1.0, 1.0, 0.95)
FORCED_NONE_COLOUR = (0.05, 0.05, 0.05, 0.95)

Track = tuple[int, np.ndarray]
"""(first frame number, (n, 2) int values per frame, left and right foot)."""
Rect = tuple[float, float, float, float, tuple[float, float, float, float]]
"""(x0, y0, x1, y1, rgba) in region pixels."""


# -- which action holds the schedule ---------------------------------------------------------------


def is_result(action: bpy.types.Action | None) -> bool:
    """Whether `action` is a physics result made by this add-on."""
    return action is not None and action.get(SOURCE_KEY) is not None


def result_track(obj: bpy.types.Object | None) -> bpy.types.NlaTrack | None:
    """The NLA track holding a physics result of `obj`, when the result went to the NLA."""
    anim = obj.animation_data if obj is not None else None
    for track in anim.nla_tracks if anim else ():
        if any(is_result(strip.action) for strip in track.strips):
            return track
    return None


def _track_result(track: bpy.types.NlaTrack) -> bpy.types.Action:
    return next(strip.action for strip in track.strips if is_result(strip.action))


def source_action(obj: bpy.types.Object | None) -> bpy.types.Action | None:
    """The original action of armature `obj`: its active action, or the source of the active
    result (or of the result in its NLA when no action is active); None when it has none."""
    anim = obj.animation_data if obj is not None and obj.type == "ARMATURE" else None
    if anim is None:
        return None
    if anim.action is not None:
        return anim.action[SOURCE_KEY] if is_result(anim.action) else anim.action
    track = result_track(obj)
    return _track_result(track)[SOURCE_KEY] if track else None


def shown_result(obj: bpy.types.Object | None) -> bpy.types.Action | None:
    """The physics result `obj` plays: its active action, or an unmuted result NLA track's."""
    anim = obj.animation_data if obj is not None else None
    if anim is None:
        return None
    if anim.action is not None:
        return anim.action if is_result(anim.action) else None
    track = result_track(obj)
    return _track_result(track) if track and not track.mute else None


# -- per-frame, per-foot tracks on an action -------------------------------------------------------


def read_track(action: bpy.types.Action | None, key: str) -> Track | None:
    """The track stored under `key` on `action`, or None."""
    stored = action.get(key) if action is not None else None
    if stored is None:
        return None
    values = np.column_stack([np.asarray(stored[foot].to_list(), dtype=np.int64) for foot in FEET])
    return int(stored["first"]), values


def write_track(action: bpy.types.Action, key: str, first: int, values: np.ndarray) -> None:
    """Store (n, 2) int `values` for frames first.. under `key` (lists: an ID property array
    assigned from numpy keeps its old length)."""
    values = np.asarray(values, dtype=np.int64)
    action[key] = {"first": int(first), **{foot: values[:, i].tolist() for i, foot in enumerate(FEET)}}


def set_overrides(
    action: bpy.types.Action, first: int, last: int, columns: tuple[int, ...], value: int
) -> None:
    """Set the override of feet `columns` (0 left, 1 right) to `value` on frames first..last."""
    stored = read_track(action, OVERRIDES_KEY)
    if stored is None:
        stored = (first, np.zeros((0, 2), dtype=np.int64))
    start = min(stored[0], first)
    end = max(stored[0] + len(stored[1]) - 1, last)
    values = np.zeros((end - start + 1, 2), dtype=np.int64)
    values[stored[0] - start : stored[0] - start + len(stored[1])] = stored[1]
    values[first - start : last - start + 1, list(columns)] = value
    write_track(action, OVERRIDES_KEY, start, values)


def overrides_for(action: bpy.types.Action, frame_start: int, n_frames: int) -> np.ndarray | None:
    """(n_frames, 2) overrides for frames frame_start.. (zero where none is stored), or None when
    the action has no override at all."""
    stored = read_track(action, OVERRIDES_KEY)
    if stored is None or not stored[1].any():
        return None
    return aligned(stored, frame_start, n_frames)


def aligned(track: Track, frame_start: int, n_frames: int) -> np.ndarray:
    """The values of `track` on frames frame_start.. (n_frames of them), zero outside it."""
    first, values = track
    out = np.zeros((n_frames, 2), dtype=np.int64)
    lo, hi = max(first, frame_start), min(first + len(values), frame_start + n_frames)
    if lo < hi:
        out[lo - frame_start : hi - frame_start] = values[lo - first : hi - first]
    return out


# -- the strip's geometry (pure) -------------------------------------------------------------------


def runs(values: np.ndarray) -> list[tuple[int, int, int]]:
    """Runs of equal values in a (n,) int array as (start, end exclusive, value)."""
    values = np.asarray(values)
    if len(values) == 0:
        return []
    cuts = np.flatnonzero(np.diff(values)) + 1
    starts = np.concatenate([[0], cuts])
    ends = np.concatenate([cuts, [len(values)]])
    return [(int(s), int(e), int(values[s])) for s, e in zip(starts, ends, strict=True)]


def shown_schedule(schedule: Track, overrides: Track | None) -> np.ndarray:
    """(n, 2) bool: feet down on the schedule's frames, where the overrides made since win."""
    first, down = schedule
    down = down.astype(bool)
    if overrides is not None:
        forced = aligned(overrides, first, len(down))
        down = np.where(forced > 0, True, np.where(forced < 0, False, down))
    return down


def strip_rects(
    schedule: Track | None,
    overrides: Track | None,
    frame_x: Callable[[float], float],
    bottom: float,
    height: float,
) -> list[Rect]:
    """Rectangles of the contact strip: a band `height` px high from `bottom` coloured by how many
    feet are down (both / one / none, `STATE_COLOURS`), over it a thin row per foot (left on top)
    marking forced contact (white) and forced no contact (black). Frame f covers f - 0.5..f + 0.5,
    placed by `frame_x` (frame number -> region x)."""
    rects: list[Rect] = []

    def span(first: int, start: int, end: int) -> tuple[float, float]:
        return frame_x(first + start - 0.5), frame_x(first + end - 0.5)

    if schedule is not None:
        feet_down = shown_schedule(schedule, overrides).sum(axis=1)
        for start, end, count in runs(feet_down):
            x0, x1 = span(schedule[0], start, end)
            rects.append((x0, bottom, x1, bottom + height, STATE_COLOURS[count]))
    if overrides is not None:
        row = max(2.0, height / 3)
        for column in (0, 1):
            y0 = bottom + height + (1 - column) * row
            for start, end, value in runs(overrides[1][:, column]):
                if value:
                    x0, x1 = span(overrides[0], start, end)
                    colour = FORCED_CONTACT_COLOUR if value > 0 else FORCED_NONE_COLOUR
                    rects.append((x0, y0, x1, y0 + row, colour))
    return rects


def rect_triangles(rects: list[Rect]) -> dict[tuple[float, ...], np.ndarray]:
    """Triangle vertices (6 per rectangle, (k, 2)) of `rects`, grouped by colour."""
    out: dict[tuple[float, ...], list] = {}
    for x0, y0, x1, y1, colour in rects:
        out.setdefault(colour, []).extend([(x0, y0), (x1, y0), (x1, y1), (x0, y0), (x1, y1), (x0, y1)])
    return {colour: np.asarray(vertices, dtype=np.float32) for colour, vertices in out.items()}


# -- editing ---------------------------------------------------------------------------------------


class SetContact(bpy.types.Operator):
    """Force contact, force no contact, or leave it to detection, for a foot over the current frame or
    the preview range; used by the next clean"""

    bl_idname = "footcontact.set_contact"
    bl_label = "Set Foot Contact"
    bl_options: ClassVar[set[str]] = {"REGISTER", "UNDO"}

    state: bpy.props.EnumProperty(
        name="State",
        description="What the foot does on those frames",
        items=(
            ("CONTACT", "Force Contact", "The foot is on the ground", "PINNED", 0),
            ("NO_CONTACT", "Force No Contact", "The foot is off the ground", "UNPINNED", 1),
            ("AUTO", "Auto", "Detected from the motion (clears the override)", "AUTO", 2),
        ),
        default="CONTACT",
    )
    foot: bpy.props.EnumProperty(
        name="Foot",
        description="Which foot",
        items=FOOT_ITEMS,
        default="BOTH",
    )
    span: bpy.props.EnumProperty(
        name="Frames",
        description="Which frames",
        items=(
            ("CURRENT", "Current Frame", "The current frame"),
            ("PREVIEW", "Preview Range", "Every frame of the scene's preview range"),
        ),
        default="CURRENT",
    )

    def execute(self, context: bpy.types.Context) -> set[str]:
        scene = context.scene
        action = source_action(context.active_object)
        if action is None:
            self.report({"ERROR"}, "Select an armature with an action to edit its foot contacts")
            return {"CANCELLED"}
        if self.span == "CURRENT":
            first = last = scene.frame_current
        elif scene.use_preview_range:
            first, last = scene.frame_preview_start, scene.frame_preview_end
        else:
            self.report({"ERROR"}, "Turn on the preview range (Ctrl+Alt+P) to edit a span of frames")
            return {"CANCELLED"}
        set_overrides(action, first, last, FOOT_COLUMNS[self.foot], OVERRIDE_VALUES[self.state])
        label = self.properties.bl_rna.properties["state"].enum_items[self.state].name
        frames = f"frame {first}" if first == last else f"frames {first}-{last}"
        self.report({"INFO"}, f"{self.foot.title()} foot: {label.lower()} on {frames} of '{action.name}'")
        tag_redraw(context, {"DOPESHEET_EDITOR"})
        return {"FINISHED"}


def tag_redraw(context: bpy.types.Context, kinds: set[str] | None = None) -> None:
    """Redraw the screen's areas of `kinds` (area types; all when None)."""
    for area in context.screen.areas if context.screen else ():
        if kinds is None or area.type in kinds:
            area.tag_redraw()


# -- drawing ---------------------------------------------------------------------------------------

_STRIP_HEIGHT = 6.0  # px at UI scale 1
_SCROLLBAR = 16.0  # px kept free for the editor's horizontal scrollbar


def _draw_strip() -> None:
    context = bpy.context
    settings = getattr(context.scene, "foot_contact", None)
    if settings is None or not settings.show_contact_strip:
        return
    action = source_action(context.active_object)
    schedule, overrides = read_track(action, SCHEDULE_KEY), read_track(action, OVERRIDES_KEY)
    if schedule is None and overrides is None:
        return
    view = context.region.view2d
    scale = context.preferences.view.ui_scale
    rects = strip_rects(
        schedule,
        overrides,
        lambda frame: view.view_to_region(frame, 0.0, clip=False)[0],
        _SCROLLBAR * scale,
        _STRIP_HEIGHT * scale,
    )
    shader = gpu.shader.from_builtin("UNIFORM_COLOR")
    gpu.state.blend_set("ALPHA")
    for colour, vertices in rect_triangles(rects).items():
        batch = batch_for_shader(shader, "TRIS", {"pos": vertices})
        shader.uniform_float("color", colour)
        batch.draw(shader)
    gpu.state.blend_set("NONE")


_handles: list = []


def register() -> None:
    bpy.utils.register_class(SetContact)
    _handles.append(bpy.types.SpaceDopeSheetEditor.draw_handler_add(_draw_strip, (), "WINDOW", "POST_PIXEL"))


def unregister() -> None:
    while _handles:
        bpy.types.SpaceDopeSheetEditor.draw_handler_remove(_handles.pop(), "WINDOW")
    bpy.utils.unregister_class(SetContact)
