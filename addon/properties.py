"""The animator's settings: one PropertyGroup on the Scene (`scene.foot_contact`).

Every property names its unit and bounds so the sidebar documents itself. The contact cases and
the defaults (step rate, mass, friction) come from the TOML presets, so the UI and the core agree.
"""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty, StringProperty

from ..core.character import character_settings
from ..core.contact_cases import load_case
from ..core.presets import PRESETS_DIR
from ..core.rig import ROLE_KEYS
from ..core.simulate import SIMULATION_SCHEMA, load_simulation_settings
from .contact_strip import FOOT_ITEMS, source_action, tag_redraw


def _case_items() -> list[tuple[str, str, str]]:
    """(identifier, name, description) of every presets/cases/*.toml, in file-name order."""
    items = []
    for path in sorted((PRESETS_DIR / "cases").glob("*.toml")):
        case = load_case(path)
        items.append((path.stem, case.name, case.description))
    return items


def simulation_preset_candidates(_settings, _context, edit_text: str) -> list[tuple[str, str]]:
    """The Simulation Preset field's suggestions: (name, the file's first comment line) of every
    presets/simulation/*.toml whose name contains `edit_text`; any other text (a file) is kept."""
    out = []
    for path in sorted((PRESETS_DIR / "simulation").glob("*.toml")):
        if edit_text.strip().lower() in path.stem.lower():
            first = path.read_text(encoding="utf-8").splitlines()[0]
            out.append((path.stem, first.lstrip("# ").strip() if first.startswith("#") else ""))
    return out


# Read once at import: a static enum's items and the defaults are fixed when the classes register.
CASE_ITEMS = _case_items()
_DEFAULT_CASE = "case1"
_DEFAULT_MU = load_case(_DEFAULT_CASE).mu
_DEFAULT_CHARACTER = character_settings()
_DEFAULT_MASS = _DEFAULT_CHARACTER["total_mass"]
_DEFAULT_SEX = _DEFAULT_CHARACTER["sex"].upper()
_DEFAULT_STEP_RATE = load_simulation_settings()["step_rate"]
_STEP_RATE_FIELD = SIMULATION_SCHEMA["step_rate"]  # the UI's bounds are the preset's
_DEFAULT_SETTLE = load_simulation_settings()["settle"]["enabled"]


def case_description(identifier: str) -> str:
    """The one-line description of contact case `identifier` ("" when unknown)."""
    return next((description for key, _, description in CASE_ITEMS if key == identifier), "")


def _role_label(key: str) -> str:
    return key.replace("_", " ").title()


def _redraw_views(self, context: bpy.types.Context) -> None:
    """Overlay and strip toggles change only drawing: redraw the editors that show them."""
    tag_redraw(context, {"VIEW_3D", "DOPESHEET_EDITOR"})


def _range_mode_changed(self, context: bpy.types.Context) -> None:
    """A custom range starts as the active action's frames, so it is valid until edited."""
    source = source_action(context.active_object)
    if self.range_mode == "CUSTOM" and source is not None:
        self.frame_start, self.frame_end = (round(frame) for frame in source.frame_range)


# One bone-name property per humanoid role; an empty name lets the core find the role itself.
RigMapSettings = type(
    "RigMapSettings",
    (bpy.types.PropertyGroup,),
    {
        "__doc__": "Bone of each humanoid role; empty roles are found by name and topology",
        "__annotations__": {
            key: StringProperty(
                name=_role_label(key),
                description=f"Bone that plays the {_role_label(key).lower()}; empty: found by name and "
                "topology",
                default="",
            )
            for key in ROLE_KEYS
        },
    },
)


class FootContactSettings(bpy.types.PropertyGroup):
    """What the animator chose for the next clean of the active armature"""

    range_mode: EnumProperty(
        name="Frame Range",
        description="Which frames to simulate; the rest of the action is copied unchanged",
        items=(
            ("ACTION", "Action", "The whole frame range of the active action"),
            ("SCENE", "Scene", "The scene's frame range (or preview range when on), within the action"),
            ("CUSTOM", "Custom", "The frames given below"),
        ),
        default="ACTION",
        update=_range_mode_changed,
    )
    frame_start: IntProperty(
        name="Start",
        description="First simulated frame (inclusive) of a custom range",
        default=1,
        min=-1048574,
        max=1048574,
    )
    frame_end: IntProperty(
        name="End",
        description="Last simulated frame (inclusive) of a custom range",
        default=250,
        min=-1048574,
        max=1048574,
    )
    use_fps_override: BoolProperty(
        name="Override Frame Rate",
        description="Simulate at another frame rate than the scene's, for clips whose file states a wrong "
        "one; the scene's frame rate is set to it so playback matches",
        default=False,
    )
    fps: FloatProperty(
        name="Frame Rate",
        description="Frames per second the clip was captured at [frames/s]",
        default=30.0,
        min=1.0,
        max=1000.0,
        soft_max=240.0,
        precision=3,
    )
    total_mass: FloatProperty(
        name="Total Mass",
        description="Mass of the whole body [kg]; segments share it by the anthropometric table, or by "
        "volume when the armature deforms a mesh",
        default=_DEFAULT_MASS,
        min=1.0,
        max=500.0,
        soft_min=20.0,
        soft_max=200.0,
        unit="MASS",
    )
    sex: EnumProperty(
        name="Body Table",
        description="Which anthropometric table (de Leva 1996) shares the mass among the segments",
        items=(
            ("MALE", "Male", "de Leva 1996, male sample"),
            ("FEMALE", "Female", "de Leva 1996, female sample"),
        ),
        default=_DEFAULT_SEX,
    )
    mu: FloatProperty(
        name="Friction",
        description="Coulomb friction coefficient between the feet and the floor (dimensionless)",
        default=_DEFAULT_MU,
        min=0.0,
        max=5.0,
        soft_max=2.0,
        step=5,
    )
    case: EnumProperty(
        name="Contact Case",
        description="Which velocity cones hold the feet (the cases of Kim et al. 2015, Fig. 3)",
        items=CASE_ITEMS,
        default=_DEFAULT_CASE,
    )
    rig: PointerProperty(type=RigMapSettings, name="Rig Map", description="Bone of each humanoid role")
    step_rate: FloatProperty(
        name="Step Rate",
        description="Physics steps per second [Hz] (at least; a whole number per mocap frame): more is "
        "steadier and slower",
        default=_DEFAULT_STEP_RATE,
        min=_STEP_RATE_FIELD.low,
        max=_STEP_RATE_FIELD.high,
        soft_max=960.0,
        step=100,
        precision=0,
    )
    simulation_preset: StringProperty(
        name="Simulation Preset",
        description="The simulation's preset (step rate aside, which is set above): a name in "
        "presets/simulation (default: the QP's balance terms and capture steps on; paper: the paper's "
        "objective and IPC steps; simulated_end: simulated to the clip's last frame; osqp: the QP solved "
        "by OSQP, not DAQP), or a "
        '.toml file of the same keys, or of only those that differ under based_on = "default", whose '
        "`qp` and `planner` name the solver and planner presets likewise (a file relative to the "
        "preset's folder); empty: default",
        default="default",
        search=simulation_preset_candidates,
        search_options={"SUGGESTION", "SORT"},
    )
    use_planner: BoolProperty(
        name="Footstep Planner",
        description="Balance with the inverted pendulum and LQR: planted feet held where they land, "
        "swinging feet placed where balance needs them (off: pure tracking of the mocap)",
        default=True,
    )
    settle_feet: BoolProperty(
        name="Settle Feet",
        description="After the simulation, move the standing feet by their legs onto the floor (down "
        "to the mocap's contact height where still) and back by what they slid, up to 1.5 cm (off: "
        "the simulated feet as they are, which may carry the body from a little above the floor)",
        default=_DEFAULT_SETTLE,
    )
    blend_frames: IntProperty(
        name="Blend Frames",
        description="Frames over which the result fades in from and back out to the original at the edges "
        "of a range that lies inside the action [frames]",
        default=4,
        min=0,
        max=1000,
        soft_max=60,
    )
    use_nla: BoolProperty(
        name="Output as NLA Strip",
        description="Put the result in a strip on a new NLA track instead of making it the active action",
        default=False,
    )
    contact_foot: EnumProperty(
        name="Foot",
        description="Which foot the contact buttons edit",
        items=FOOT_ITEMS,
        default="BOTH",
    )
    show_contact_strip: BoolProperty(
        name="Contact Strip",
        description="Draw the contact schedule along the bottom of the timeline and dope sheet",
        default=True,
        update=_redraw_views,
    )
    show_overlay: BoolProperty(
        name="Physics Overlay",
        description="Draw the ground reaction forces, centre of mass, ZMP and support polygon of the "
        "cleaned action in the 3D viewport",
        default=False,
        update=_redraw_views,
    )
    force_scale: FloatProperty(
        name="Arrow Length",
        description="Drawn length of a ground force equal to the body weight [m]",
        default=1.0,
        min=0.01,
        max=10.0,
        unit="LENGTH",
        update=_redraw_views,
    )

    def rig_map(self) -> dict[str, str] | None:
        """The roles the user named, role -> bone name, or None when none is."""
        named = {key: getattr(self.rig, key) for key in ROLE_KEYS if getattr(self.rig, key)}
        return named or None


CLASSES = (RigMapSettings, FootContactSettings)
_register, _unregister = bpy.utils.register_classes_factory(CLASSES)


def register() -> None:
    _register()
    bpy.types.Scene.foot_contact = PointerProperty(type=FootContactSettings, name="Foot Contact")


def unregister() -> None:
    del bpy.types.Scene.foot_contact
    _unregister()
