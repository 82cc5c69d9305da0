"""Foot points, the four contact cases of the paper's Fig. 3 (TOML presets), and the contact layout.

A `ContactPoint` is a point fixed to a body of the Pinocchio model. Its `kind` says its role:
"contact" points carry friction forces; "toe" and "heel" mark the pivots and the foot's heading;
"boundary" points are samples of the foot-plate outline (paper 5.2). A `ContactCase` says which
velocity cones are placed where; `build_layout` applies it to a character's points, once.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from .cones import HALF_SPACE_DEG, pivot_location, velocity_cone_normals
from .presets import Field, PresetError, load_preset, preset_path

POINT_KINDS = ("contact", "toe", "heel", "boundary")

CASE_SCHEMA = {
    "name": Field(str),
    "description": Field(str, required=False, default=""),
    "friction": {"mu": Field(float, low=0.0, high=5.0), "sides": Field(int, low=3, high=16)},
    # k-sided velocity pyramids at the toe and heel pivots (hull centroid of nearby boundary points)
    "pivot_cones": {
        "enabled": Field(bool),
        "sides": Field(int, low=3, high=16),
        "opening_deg": Field(float, low=1.0, high=179.0),
        "radius": Field(float, low=0.0, high=1.0),
    },
    # 180-degree cones (no-penetration half-spaces) on boundary samples: all, or those near the pivots
    "boundary_cones": {
        "enabled": Field(bool),
        "where": Field(str, choices=("boundary", "near_pivots")),
        "radius": Field(float, low=0.0, high=1.0),
    },
    # classic velocity cones at every contact point, aligned with the friction pyramids; opening_deg
    # omitted = the friction pyramid's own opening 2 atan(mu)
    "point_cones": {
        "enabled": Field(bool),
        "opening_deg": Field(float, low=1.0, high=180.0, required=False),
    },
    # l_c = -stiffness * V^T (p - anchor) - damping * V^T v; a point higher than touch_tolerance
    # above the ground drags its anchor along (it is not touching, so it has nothing to slip from)
    "lower_bound": {
        "stiffness": Field(float, low=0.0),
        "damping": Field(float, low=0.0),
        "touch_tolerance": Field(float, low=0.0, high=0.5),
    },
    # what the balance planner asks of a planted foot: true, turn with the mocap's about its held
    # pivot; false, keep the heading it landed with (a case whose cones let no loaded foot turn)
    "planted_foot": {"turns": Field(bool)},
}


@dataclass(frozen=True)
class ContactPoint:
    """A foot point: `local` (3,) [m] in the frame of Pinocchio joint `joint`; `foot` e.g. "left"."""

    joint: int
    local: np.ndarray
    name: str
    foot: str
    kind: str

    def __post_init__(self) -> None:
        if self.kind not in POINT_KINDS:
            raise ValueError(f"point {self.name!r}: kind must be one of {POINT_KINDS}, got {self.kind!r}")
        object.__setattr__(self, "local", np.asarray(self.local, dtype=float).reshape(3))

    @classmethod
    def on_frame(
        cls, model: pin.Model, frame: int, local: np.ndarray, name: str, foot: str, kind: str
    ) -> ContactPoint:
        """A point given in a Pinocchio frame, re-expressed in that frame's parent joint."""
        placement = model.frames[frame].placement
        return cls(model.frames[frame].parentJoint, placement.act(np.asarray(local, float)), name, foot, kind)


@dataclass(frozen=True)
class ContactCase:
    """One contact case (a preset of presets/cases); `opening` angles are full apex angles [deg]."""

    name: str
    description: str
    mu: float
    friction_sides: int
    pivot_sides: int | None  # None: no pivot pyramids
    pivot_opening: float
    pivot_radius: float  # [m]
    boundary_where: str | None  # None: no 180-degree cones
    boundary_radius: float  # [m], for "near_pivots"
    point_opening: float | None  # None: no cones at the contact points
    stiffness: float  # [1/s^2]
    damping: float  # [1/s]
    touch_tolerance: float  # [m]
    planted_turns: bool = True  # the planner turns a planted foot with the mocap's (else holds its heading)


def load_case(name_or_path: str | Path = "case1") -> ContactCase:
    """Load presets/cases/<name>.toml (or a path to a TOML file) and check it against the schema."""
    path = preset_path("cases", name_or_path)
    d = load_preset(path, CASE_SCHEMA, "cases")
    fr, pv, bd, pt, lb = (
        d[k] for k in ("friction", "pivot_cones", "boundary_cones", "point_cones", "lower_bound")
    )
    point_opening = None
    if pt["enabled"]:
        point_opening = pt["opening_deg"]
        if point_opening is None:
            point_opening = float(2.0 * np.degrees(np.arctan(fr["mu"])))
    if not (pv["enabled"] or bd["enabled"] or pt["enabled"]):
        raise PresetError(f"{path}: a contact case needs at least one kind of velocity cone")
    return ContactCase(
        name=d["name"],
        description=d["description"],
        mu=fr["mu"],
        friction_sides=fr["sides"],
        pivot_sides=pv["sides"] if pv["enabled"] else None,
        pivot_opening=pv["opening_deg"],
        pivot_radius=pv["radius"],
        boundary_where=bd["where"] if bd["enabled"] else None,
        boundary_radius=bd["radius"],
        point_opening=point_opening,
        stiffness=lb["stiffness"],
        damping=lb["damping"],
        touch_tolerance=lb["touch_tolerance"],
        planted_turns=d["planted_foot"]["turns"],
    )


@dataclass(frozen=True)
class ConeSite:
    """Where velocity-cone rows act: `local` (3,) [m] on joint `joint`; switched by point `source`.
    The site touches the ground when it, or one of the points `touch` (layout indices), does."""

    joint: int
    local: np.ndarray
    foot: int
    source: int
    opening_deg: float
    sides: int
    name: str
    touch: tuple[int, ...] = ()


@dataclass(frozen=True)
class ContactLayout:
    """A case applied to a character's foot points; built once, read by the QP every step.

    Cone rows (all sites stacked): `row_site` (R,) their site, `row_normal` (R, 3) the facet normal
    in the foot's heading frame (x forward, y left, z up); a row is switched on with point
    `sites[row_site[r]].source`.
    """

    case: ContactCase
    points: tuple[ContactPoint, ...]
    feet: tuple[str, ...]
    force_points: np.ndarray  # (Pf,) indices into points, kind "contact"
    force_foot: np.ndarray  # (Pf,) foot index of each force point
    toe: np.ndarray  # (n_feet,) index of each foot's toe point
    heel: np.ndarray  # (n_feet,) index of each foot's heel point
    sites: tuple[ConeSite, ...]
    row_site: np.ndarray
    row_normal: np.ndarray

    @property
    def n_rows(self) -> int:
        return len(self.row_site)


def build_layout(points: list[ContactPoint] | tuple[ContactPoint, ...], case: ContactCase) -> ContactLayout:
    """Place the case's cones on the points: per foot one toe, one heel, >= 1 contact point."""
    points = tuple(points)
    feet = tuple(dict.fromkeys(p.foot for p in points))
    toe, heel, sites = [], [], []
    for f, foot in enumerate(feet):
        mine = [i for i, p in enumerate(points) if p.foot == foot]
        by_kind = {k: [i for i in mine if points[i].kind == k] for k in POINT_KINDS}
        for kind in ("toe", "heel"):
            if len(by_kind[kind]) != 1:
                raise ValueError(f"foot {foot!r} needs exactly one {kind} point, has {len(by_kind[kind])}")
        if not by_kind["contact"]:
            raise ValueError(f"foot {foot!r} has no contact point")
        toe.append(by_kind["toe"][0])
        heel.append(by_kind["heel"][0])
        sites += _foot_sites(points, f, by_kind, case)
    force = np.array([i for i, p in enumerate(points) if p.kind == "contact"])
    normals = [velocity_cone_normals(site.opening_deg, site.sides) for site in sites]
    return ContactLayout(
        case=case,
        points=points,
        feet=feet,
        force_points=force,
        force_foot=np.array([feet.index(points[i].foot) for i in force]),
        toe=np.array(toe),
        heel=np.array(heel),
        sites=tuple(sites),
        row_site=np.concatenate([np.full(len(n), s) for s, n in enumerate(normals)]).astype(int),
        row_normal=np.concatenate(normals).reshape(-1, 3),
    )


def _foot_sites(
    points: tuple[ContactPoint, ...], foot: int, by_kind: dict[str, list[int]], case: ContactCase
) -> list[ConeSite]:
    sites = []
    pivots = [by_kind["toe"][0], by_kind["heel"][0]]
    if case.pivot_sides is not None:
        for i in pivots:
            p = points[i]
            outline = [points[b].local for b in by_kind["boundary"] if points[b].joint == p.joint]
            local = pivot_location(np.array(outline).reshape(-1, 3), p.local, case.pivot_radius)
            # the hull's centroid rises when the foot rolls onto an edge that still stands: the
            # site touches while any sole point around it does, so its cone keeps the pivot
            sole = [
                b
                for b in by_kind["boundary"] + by_kind["contact"]
                if points[b].joint == p.joint
                and np.linalg.norm(points[b].local - p.local) <= case.pivot_radius
            ]
            sites.append(
                ConeSite(p.joint, local, foot, i, case.pivot_opening, case.pivot_sides, p.name, tuple(sole))
            )
    if case.boundary_where is not None:
        for b in by_kind["boundary"]:
            p = points[b]
            if case.boundary_where == "near_pivots" and not any(
                points[i].joint == p.joint
                and np.linalg.norm(points[i].local - p.local) <= case.boundary_radius
                for i in pivots
            ):
                continue
            sites.append(ConeSite(p.joint, p.local, foot, b, HALF_SPACE_DEG, 1, p.name))
    if case.point_opening is not None:
        for c in by_kind["contact"]:
            p = points[c]
            sites.append(ConeSite(p.joint, p.local, foot, c, case.point_opening, case.friction_sides, p.name))
    return sites
