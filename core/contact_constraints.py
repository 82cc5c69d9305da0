"""The foot contacts as QP blocks: friction-pyramid force columns, velocity-cone rows, force bounds.

Reads a `ContactLayout` and, every step, the points' kinematics; keeps two pieces of state:
- per force point an activation in [0, 1] that ramps towards the schedule (TSID-style smooth
  contact switching): the generators' upper bound is activation * gate * max force, where the gate
  fades from 1 to 0 as the simulated point rises from `gap_full` to `gap_zero` above the ground, so a
  point that is scheduled down but is not near the ground cannot push;
- per cone site an anchor: where it touched down, on the ground. The velocity-cone rows are
  (paper eq. 4) V^T J qdd + V^T dJ v + dV^T J v >= l_c with the Baumgarte-style lower bound
  l_c = -stiffness * V^T (p - anchor) - damping * V^T v: a point that slid or sank out of its cone
  is pushed back, a point inside it may move as the cone allows. A site higher than the case's
  touch tolerance (or switched off) has no rows and drags its anchor along, so it comes down freely
  and lands where it comes down.

Pyramids turn with their foot's heading (heel -> toe, projected on the ground), so every direction
is linear in the per-foot heading (cos, sin) and is one product with a constant matrix.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .cones import friction_pyramid
from .contact_cases import ContactLayout
from .point_kinematics import PointKinematics, Projector

_MINUS_ONES = -np.ones(3)  # rate @ this = -rate.sum(1)
_GATE = np.array([1.0, 0.0])  # the force gate at its two heights, linear between, flat outside


@dataclass(frozen=True)
class ForceLimits:
    """Bounds of the friction-pyramid coefficients lambda [N] and how they switch."""

    max_body_weights: float  # upper bound of one coefficient, in body weights
    ramp_on: float  # [s] activation 0 -> 1 when the schedule switches a point on (0: at once)
    ramp_off: float  # [s] activation 1 -> 0 when it switches off
    gap_full: float  # [m] height above ground up to which the full bound holds
    gap_zero: float  # [m] height from which the bound is zero


def heading_matrix(local: np.ndarray, foot: np.ndarray, n_feet: int) -> np.ndarray:
    """K (3R, 2F + 1): world directions = K @ [cos_0, sin_0, ..., cos_F-1, sin_F-1, 1].

    `local` (R, 3) are directions in a foot's heading frame (forward, left, up), `foot` (R,) theirs.
    """
    k = np.zeros((len(local), 3, 2 * n_feet + 1))
    r = np.arange(len(local))
    fwd, left, up = local.T
    k[r, 0, 2 * foot], k[r, 0, 2 * foot + 1] = fwd, -left
    k[r, 1, 2 * foot], k[r, 1, 2 * foot + 1] = left, fwd
    k[r, 2, -1] = up
    return k.reshape(-1, 2 * n_feet + 1)


class FootContacts:
    """Contact blocks of a layout; its points (`joints`, `local`) come first in the shared kinematics.

    Point order: force points, cone sites, toes, heels. After `update`: `gen_rows` (n_lambda, nv)
    with J_c^T L = gen_rows^T (unit generators), `gen_dirs` (n_lambda, 3), `force_upper`
    (n_lambda,) [N], `cone_rows` (R, nv) and `cone_lower` (R,) [m/s^2] (-inf on rows switched off).
    """

    def __init__(self, layout: ContactLayout, limits: ForceLimits, body_weight: float, ground: float = 0.0):
        self.layout, self.limits, self.ground = layout, limits, ground
        self.max_force = limits.max_body_weights * body_weight
        top = ground + limits.gap_zero
        # world heights [m] of a force point where its gate is 1 and where it is 0
        self._gate_heights = np.array([top - max(limits.gap_zero - limits.gap_full, 1e-9), top])
        case, pts = layout.case, layout.points
        force = [pts[i] for i in layout.force_points]
        ends = [pts[i] for i in layout.toe] + [pts[i] for i in layout.heel]
        kinematic = [*force, *layout.sites, *ends]
        touch, index = _touch_points(layout, kinematic)  # appends the points not listed yet
        n_f, n_s, n_feet = len(force), len(layout.sites), len(layout.feet)
        for k, p in enumerate([*layout.toe, *layout.heel]):
            index.setdefault(int(p), n_f + n_s + k)
        for p in range(len(pts)):  # every layout point, for `touching`
            if p not in index:
                index[p] = len(kinematic)
                kinematic.append(pts[p])
        self._layout_point = np.array([index[p] for p in range(len(pts))])
        touch = np.pad(touch, ((0, 0), (0, len(kinematic) - touch.shape[1])))
        self.touch_height = ground + case.touch_tolerance  # [m, world] a point at or below it touches
        self.joints = np.array([p.joint for p in kinematic])
        self.local = np.array([p.local for p in kinematic])
        self._site = n_f + np.arange(n_s)
        self.toe_point = n_f + n_s + np.arange(n_feet)
        self.heel_point = self.toe_point + n_feet
        self.sides = k = case.friction_sides
        self.n_lambda = n_f * k
        self.n_rows = layout.n_rows
        self.gen_point = np.repeat(np.arange(n_f), k)
        self.row_point = self._site[layout.row_site]
        # per cone row, its site's touch points: a boolean product with the low points is "any low"
        self._row_touch = touch[layout.row_site]
        gen_local = np.tile(friction_pyramid(case.mu, k).T, (n_f, 1))
        row_foot = np.array([layout.sites[s].foot for s in layout.row_site], dtype=int)
        feet = np.concatenate([np.repeat(layout.force_foot, k), row_foot]).astype(int)
        self._heading_t = heading_matrix(
            np.concatenate([gen_local, layout.row_normal]), feet, n_feet
        ).T.copy()
        self._ends = np.concatenate([self.toe_point, self.heel_point])
        self._force_idx = layout.force_points
        self._row_source = np.array([layout.sites[s].source for s in layout.row_site], dtype=int)
        self._dir_basis = np.zeros((2, 2 * n_feet + 1))  # rows: heading (cos, sin, ..., 1), its rate
        self._dir_basis[0, -1] = 1.0
        self._projector: Projector | None = None
        self.activation = np.zeros(n_f)
        self.anchor = np.zeros((self.n_rows, 3))  # per cone row, its site's anchor
        self.gen_rows = self.cone_rows = np.zeros((0, 0))
        self.gen_dirs = np.zeros((self.n_lambda, 3))
        self.force_upper = np.zeros(self.n_lambda)
        self.cone_lower = np.zeros(self.n_rows)

    def reset(self, kin: PointKinematics, active: np.ndarray) -> None:
        """Start from the schedule `active` (n_points,) bool: activations at once, anchors below."""
        self._projector = kin.projector(np.concatenate([self.gen_point, self.row_point]))
        self.activation = np.asarray(active, dtype=float)[self._force_idx]
        self.anchor = kin.position[self.row_point].copy()
        self.anchor[:, 2] = self.ground

    def update(self, kin: PointKinematics, active: np.ndarray, dt: float) -> None:
        """Advance ramps and anchors by `dt` [s], then build the blocks from `kin` (updated)."""
        lim, case, nl = self.limits, self.layout.case, self.n_lambda
        up = dt / lim.ramp_on if lim.ramp_on > 0 else 1.0
        down = dt / lim.ramp_off if lim.ramp_off > 0 else 1.0
        step = np.where(active.take(self._force_idx), up, -down)
        self.activation = np.minimum(np.maximum(self.activation + step, 0.0), 1.0)
        self._dir_basis[:, :-1] = _headings(kin.motion.take(self._ends, axis=0).tolist())
        both = self._dir_basis @ self._heading_t  # (2, 3R): directions, their rates
        dirs = both[0].reshape(-1, 3)
        rows, drift = self._projector.project(dirs)
        at = self._projector.motion  # per row (p, 1), p_dot, bias acceleration of its point
        self.gen_dirs, self.gen_rows = dirs[:nl], rows[:nl]
        height = kin.motion[: len(self.activation), 2]  # force points come first
        gate = np.interp(height, self._gate_heights, _GATE)
        self.force_upper = (self.activation * gate * self.max_force).repeat(self.sides)
        # velocity cones; anchors follow points that are off or not touching
        pos, vel = at[nl:, :3], at[nl:, 4:7]
        low = kin.motion[:, 2] <= self.touch_height
        lifted = ~((self._row_touch @ low) & active.take(self._row_source))
        np.copyto(self.anchor[:, :2], pos[:, :2], where=lifted[:, None])
        n, dn = dirs[nl:], both[1].reshape(-1, 3)[nl:]
        rate = pos - self.anchor  # in place from here: fewer numpy calls on small arrays
        rate *= case.stiffness
        rate += case.damping * vel
        rate *= n
        rate += dn * vel
        lower = rate @ _MINUS_ONES - drift[nl:]
        self.cone_rows = rows[nl:]
        # a site above the touch tolerance is free: its rows would only brake its way down
        self.cone_lower = np.where(lifted, -np.inf, lower)

    def touching(self, kin: PointKinematics) -> np.ndarray:
        """(P,) the layout's points strictly below `touch_height` (the cones' test, `<=`, differs
        only at equality), from `kin` (updated): a point the schedule has in the air still cannot
        pass through the floor."""
        return kin.motion[self._layout_point, 2] < self.touch_height

    def forces(self, lam: np.ndarray) -> np.ndarray:
        """(Pf, 3) world contact forces [N] of the coefficients lam (n_lambda,) [N]."""
        return (lam.reshape(-1, 1, self.sides) @ self.gen_dirs.reshape(-1, self.sides, 3))[:, 0]


def _touch_points(layout: ContactLayout, kinematic: list) -> tuple[np.ndarray, dict[int, int]]:
    """(S, K) bool: per cone site, the kinematic points whose touching makes it touch (itself and its
    `touch` points), and the kinematic index of each layout point placed so far. `kinematic` lists
    force points, then sites, then toes and heels; a touch point that is neither a force point nor a
    site at the same place is appended to it (K grows)."""
    force = list(layout.force_points)
    n_f, n_s = len(force), len(layout.sites)
    index: dict[int, int] = {}
    for k, s in enumerate(layout.sites):  # a boundary or point cone sits on its point
        if np.array_equal(s.local, layout.points[s.source].local):
            index.setdefault(s.source, n_f + k)
    index.update({p: k for k, p in enumerate(force)})
    pairs = []
    for k, s in enumerate(layout.sites):
        pairs.append((k, n_f + k))
        for p in s.touch:
            if p not in index:
                index[p] = len(kinematic)
                kinematic.append(layout.points[p])
            pairs.append((k, index[p]))
    touch = np.zeros((n_s, len(kinematic)), dtype=bool)
    touch[tuple(np.array(pairs).T)] = True
    return touch, index


def _headings(ends: list[list[float]]) -> list[list[float]]:
    """From the `PointKinematics.motion` rows of the toes, then of the heels: per foot, the
    rows [cos, sin, ...] and [-sin, cos, ...] * yaw rate [1/s] of its heading (heel -> toe) on the
    ground. A foot is two numbers: Python floats cost less than numpy calls here."""
    cs, rate = [], []
    n = len(ends) // 2
    for toe, heel in zip(ends[:n], ends[n:], strict=True):
        fx, fy = toe[0] - heel[0], toe[1] - heel[1]  # world x, y [m]
        dx, dy = toe[4] - heel[4], toe[5] - heel[5]  # their rates [m/s]
        norm2 = max(fx * fx + fy * fy, 1e-12)
        root = math.sqrt(norm2)
        c, s = fx / root, fy / root
        yaw_rate = (-s * dx + c * dy) * math.sqrt(1.0 / norm2)
        cs += (c, s)
        rate += (-s * yaw_rate, c * yaw_rate)
    return [cs, rate]
