"""Balance of a motion: the ground wrench it needs, its zero-moment point and the support polygon.

World frame, metres, z up, the ground the plane z = `ground`. Newton-Euler for the whole body: the
ground must supply the force f = m (c_dd + g e_z) [N] and, about the centre of mass c, the moment
tau = dL/dt [N m] (the rate of the centroidal angular momentum; gravity has no moment about c).
Both come from Pinocchio's centroidal momentum rate, so they are exact for the rigid-body model,
rotational inertia included (a point-mass model drops tau).

Zero-moment point: the point p of the ground about which that wrench has no horizontal moment,
tau + (c - p) x f with zero x and y components:

    p_x = c_x - (tau_y + h f_x) / f_z,    p_y = c_y + (tau_x - h f_y) / f_z,    h = c_z - ground.

It is the centre of pressure of any ground force that could make the motion, so it must lie in the
convex hull of the points in contact; it is undefined (NaN) when f_z <= 0 (the ground would pull).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.signal import butter, filtfilt
from scipy.spatial import ConvexHull, QhullError

G = 9.81


@dataclass
class GroundWrench:
    """Per frame (F): COM `com` (F, 3) [m] and acceleration `com_acc` (F, 3) [m/s^2], the ground
    force `force` (F, 3) [N] and moment `torque` (F, 3) [N m] about the COM, world axes."""

    com: np.ndarray
    com_acc: np.ndarray
    force: np.ndarray
    torque: np.ndarray


def ground_wrench(model: pin.Model, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> GroundWrench:
    """The wrench the ground must supply along configurations q (F, nq) with velocities and
    accelerations v, a (F, nv) (Pinocchio's convention), from the centroidal momentum rate."""
    data = model.createData()
    mass = pin.computeTotalMass(model)
    n = q.shape[0]
    com, force, torque = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
    for f in range(n):
        rate = pin.computeCentroidalMomentumTimeVariation(model, data, q[f], v[f], a[f])
        com[f] = data.com[0]
        force[f] = rate.linear
        torque[f] = rate.angular
    com_acc = force / mass
    force[:, 2] += mass * G
    return GroundWrench(com, com_acc, force, torque)


def lowpassed_derivatives(
    model: pin.Model, q: np.ndarray, fps: float, cutoff: float
) -> tuple[np.ndarray, np.ndarray]:
    """Velocities and accelerations (F, nv) of q (F, nq) at `fps`: the tangent path (summed
    `pin.difference` steps) low-passed by a zero-lag 2nd-order Butterworth filter at `cutoff` [Hz],
    then central differences (the end frames repeat their neighbours' acceleration). Unfiltered
    when the rate is at most twice the cutoff or the clip is shorter than 10 frames."""
    if len(q) < 3:
        return np.zeros((len(q), model.nv)), np.zeros((len(q), model.nv))
    steps = np.array([pin.difference(model, q[t], q[t + 1]) for t in range(len(q) - 1)])
    path = np.vstack([np.zeros((1, model.nv)), np.cumsum(steps, axis=0)])
    if fps > 2 * cutoff and len(q) >= 10:
        b, a = butter(2, cutoff / (fps / 2))
        path = filtfilt(b, a, path, axis=0)
    v = np.gradient(path, axis=0) * fps
    acc = np.empty_like(path)
    acc[1:-1] = (path[2:] - 2 * path[1:-1] + path[:-2]) * fps**2
    acc[0], acc[-1] = acc[1], acc[-2]
    return v, acc


def zero_moment_point(com: np.ndarray, force: np.ndarray, torque: np.ndarray, ground: float) -> np.ndarray:
    """(F, 2) ZMP [m] on the plane z = `ground` of a ground wrench (force (F, 3) [N], moment (F, 3)
    [N m] about the COM `com` (F, 3) [m]); NaN where the vertical force is not positive."""
    h = com[:, 2] - ground
    fz = np.where(force[:, 2] > 0, force[:, 2], np.nan)
    px = com[:, 0] - (torque[:, 1] + h * force[:, 0]) / fz
    py = com[:, 1] + (torque[:, 0] - h * force[:, 1]) / fz
    return np.column_stack([px, py])


def hull_distance(point: np.ndarray, polygon: np.ndarray) -> float:
    """Distance [m] of a 2D point outside the convex hull of `polygon` (K, 2): 0 inside, inf for
    an empty polygon. A degenerate hull (one point, or points on a line) is that point or segment."""
    polygon = np.asarray(polygon, dtype=float).reshape(-1, 2)
    if len(polygon) == 0:
        return float("inf")
    try:
        hull = ConvexHull(polygon)
    except (QhullError, ValueError):
        return _segment_distance(point, *_extremes(polygon))
    if np.all(hull.equations[:, :2] @ point + hull.equations[:, 2] <= 1e-12):
        return 0.0
    a = polygon[hull.vertices]  # each edge a -> b of the hull, all at once
    ab = np.roll(a, -1, axis=0) - a
    t = np.clip(np.sum((point - a) * ab, axis=1) / np.maximum(np.sum(ab * ab, axis=1), 1e-18), 0.0, 1.0)
    return float(np.min(np.linalg.norm(a + t[:, None] * ab - point, axis=1)))


def plate_corners(ankle: np.ndarray, points: np.ndarray, width: float, behind: float) -> np.ndarray:
    """(4, 2) corners [m] of a foot plate seen from above: `width` wide, from `behind` behind the
    ankle (2,) to the farthest of the foot's `points` (K, 2) from it, along that direction."""
    far = points[np.argmax(np.linalg.norm(points - ankle, axis=1))]
    axis = far - ankle
    length = np.linalg.norm(axis)
    axis = axis / length if length > 1e-6 else np.array([1.0, 0.0])
    side = np.array([-axis[1], axis[0]]) * width / 2
    heel = ankle - behind * axis
    return np.array([heel + side, heel - side, far - side, far + side])


@dataclass
class ZmpCheck:
    """Per frame (F): `support` (bool, a foot is down), `pull` (support and f_z <= 0), `slip`
    (support, no pull, horizontal force outside the friction cone), `outside` (support, no pull, ZMP
    farther than the tolerance from the polygon) and `distance` [m] (NaN off support or pulling)."""

    support: np.ndarray
    pull: np.ndarray
    slip: np.ndarray
    outside: np.ndarray
    distance: np.ndarray

    def percentages(self) -> dict[str, float]:
        """% of support frames with the ZMP outside, pulling, slipping."""
        n = max(int(self.support.sum()), 1)
        return {
            "zmp_out_pct": 100.0 * self.outside.sum() / n,
            "pull_pct": 100.0 * self.pull.sum() / n,
            "fric_pct": 100.0 * self.slip.sum() / n,
        }


def check_balance(
    zmp: np.ndarray,
    force: np.ndarray,
    polygons: list[np.ndarray],
    mu: float,
    tolerance: float,
) -> ZmpCheck:
    """Check a motion's ZMP (F, 2) and ground force (F, 3) [N] against per-frame support polygons
    (K_f, 2) (empty: no foot down): pulling when f_z <= 0, slipping when |f_xy| > mu f_z, outside
    when the ZMP is more than `tolerance` [m] outside the polygon's hull."""
    n = len(zmp)
    support = np.array([len(p) > 0 for p in polygons], dtype=bool)
    pull = support & (force[:, 2] <= 0)
    pushing = support & ~pull
    slip = pushing & (np.linalg.norm(force[:, :2], axis=1) > mu * force[:, 2])
    distance = np.full(n, np.nan)
    for f in np.flatnonzero(pushing):
        distance[f] = hull_distance(zmp[f], polygons[f])
    outside = pushing & (np.nan_to_num(distance) > tolerance)
    return ZmpCheck(support, pull, slip, outside, distance)


def _extremes(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two points farthest apart along the points' main direction."""
    centred = points - points.mean(axis=0)
    direction = np.linalg.svd(centred, full_matrices=False)[2][0]
    along = centred @ direction
    return points[np.argmin(along)], points[np.argmax(along)]


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    t = np.clip(np.dot(p - a, ab) / max(float(np.dot(ab, ab)), 1e-18), 0.0, 1.0)
    return float(np.linalg.norm(a + t * ab - p))
