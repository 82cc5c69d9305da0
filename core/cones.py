"""Cone geometry of the foot contact model (paper section 5): friction pyramids and velocity cones.

All vectors are in the world frame, ground normal +z. A foot's pyramids turn with the foot's heading
(its yaw about +z, [rad]), so a 4-sided pyramid keeps its faces along the foot's forward and side axes.

- Friction pyramid (eq. 2): f = L(mu) lambda, lambda >= 0. The columns of L are the k unit generators
  g_i = (z + mu t_i) / sqrt(1 + mu^2), each at angle atan(mu) to the normal; the pyramid is inscribed
  in the Coulomb cone, so every force it allows obeys |f_t| <= mu f_n.
- Velocity cone (eq. 4): the rows of V^T are inward facet normals; a point velocity v is inside the
  cone when V^T v >= 0. A cone of opening angle theta (full apex angle) has half-angle a = theta / 2
  and facet normals n_i = sin(a) z - cos(a) t_i: an upward velocity (lift-off) is always allowed, a
  horizontal one (sliding) only while lifting, by at most tan(a) times the lift speed. At theta = 180
  deg every facet becomes z: one half-space row, v_z >= 0 (no penetration, free sliding).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, QhullError

HALF_SPACE_DEG = 180.0


def tangent_angles(sides: int) -> np.ndarray:
    """(sides,) angles [rad] of the pyramid's tangent directions, measured from the foot's heading."""
    if sides < 3:
        raise ValueError(f"a pyramid needs at least 3 sides, got {sides}")
    return 2.0 * np.pi * np.arange(sides) / sides


def friction_pyramid(mu: float, sides: int, yaw: float = 0.0) -> np.ndarray:
    """L(mu): (3, sides) unit generators of the friction pyramid, world frame, turned by `yaw` [rad]."""
    if mu < 0:
        raise ValueError(f"friction coefficient must be >= 0, got {mu}")
    ang = yaw + tangent_angles(sides)
    gen = np.stack([mu * np.cos(ang), mu * np.sin(ang), np.ones(sides)])
    return gen / np.sqrt(1.0 + mu * mu)


def velocity_cone_normals(opening_deg: float, sides: int, yaw: float = 0.0) -> np.ndarray:
    """V^T: (rows, 3) inward facet normals of a velocity cone, world frame; one row at 180 deg."""
    if not 0.0 < opening_deg <= HALF_SPACE_DEG:
        raise ValueError(f"velocity cone opening must be in (0, 180] deg, got {opening_deg}")
    if opening_deg == HALF_SPACE_DEG:
        return np.array([[0.0, 0.0, 1.0]])
    half = np.radians(opening_deg) / 2.0
    ang = yaw + tangent_angles(sides)
    return np.stack(
        [-np.cos(half) * np.cos(ang), -np.cos(half) * np.sin(ang), np.full(sides, np.sin(half))], axis=1
    )


def pivot_location(boundary: np.ndarray, near: np.ndarray, radius: float) -> np.ndarray:
    """Centroid of the convex hull of the boundary points within `radius` [m] of `near` (paper 5.2).

    `boundary` (B, 3) and `near` (3,) are in one body frame [m]; the hull is taken in the best-fit
    plane of the selected points (the sole), and its area centroid is returned in the same frame.
    Fewer than three points, or collinear ones, give their mean (or `near` when none is close).
    """
    boundary = np.asarray(boundary, dtype=float).reshape(-1, 3)
    near = np.asarray(near, dtype=float)
    close = boundary[np.linalg.norm(boundary - near, axis=1) <= radius]
    if len(close) == 0:
        return near.copy()
    centre = close.mean(axis=0)
    if len(close) < 3:
        return centre
    _, sv, vt = np.linalg.svd(close - centre)
    if sv[1] < 1e-9 * max(sv[0], 1e-12):
        return centre
    uv = (close - centre) @ vt[:2].T
    try:
        hull = uv[ConvexHull(uv).vertices]
    except QhullError:
        return centre
    x, y = hull[:, 0], hull[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = cross.sum() / 2.0
    cx = ((x + xn) * cross).sum() / (6.0 * area)
    cy = ((y + yn) * cross).sum() / (6.0 * area)
    return centre + cx * vt[0] + cy * vt[1]
