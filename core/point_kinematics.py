"""Kinematics of points fixed to bodies, in the world frame, vectorised over points.

Each point sits at a local offset [m] in the frame of a Pinocchio joint (its body). `update` reads
what `pin.computeJointJacobiansTimeVariation(model, data, q, v)` leaves in `data`: placements oMi,
the world joint Jacobian J and its time derivative dJ (6 x nv, linear rows first).

Everything is written with world spatial vectors: a body moves with the twist (v_O, w) = J_b v, J_b
being J on the body's support columns and v_O the velocity of the body point at the world origin;
its spatial acceleration is (a_O, alpha) = J_b qdd + dJ_b v. A point p moves with p_dot = v_O + w x p
and accelerates with a_O + alpha x p + w x p_dot. A direction n at p reads the body's motion through
the unit wrench [n, p x n]: n . p_dot = [n, p x n] . (v_O, w). So a constraint or cost row on point
accelerations is `[n, p x n] @ J_b` plus a drift, and a force f at p adds J_b^T [f, p x f].
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin


def point_tracks(model: pin.Model, q: np.ndarray, joints, local) -> np.ndarray:
    """(F, P, 3) world positions [m] along configurations q (F, nq) of points at offsets `local`
    (P, 3) [m] in the frames of Pinocchio joints `joints` (P,)."""
    data = model.createData()
    local = np.asarray(local, dtype=float).reshape(-1, 3)
    bodies, body_of = np.unique(np.asarray(joints, dtype=int), return_inverse=True)
    bodies = [int(j) for j in bodies]
    placements = np.empty((q.shape[0], len(bodies), 4, 4))
    for f in range(q.shape[0]):
        pin.forwardKinematics(model, data, q[f])
        body_placements(data, bodies, placements[f])
    return transform_points(placements[:, body_of], local)


def body_placements(data: pin.Data, bodies: list[int], out: np.ndarray) -> np.ndarray:
    """`out` (G, 4, 4) filled with the world placements (homogeneous, world from body) of the joints
    `bodies` (G,) after forward kinematics in `data`."""
    placements = data.oMi
    for g, j in enumerate(bodies):
        out[g] = placements[j].homogeneous
    return out


def transform_points(placements: np.ndarray, local: np.ndarray) -> np.ndarray:
    """(..., 3) world positions [m] of points `local` (..., 3) [m] in bodies at `placements`
    (..., 4, 4) (homogeneous, world from body), R p + t.

    Summed in the order of Pinocchio's `SE3.act` (its Eigen product: x and y left to right, z as
    r0 p0 + (r1 p1 + r2 p2)), so that the positions agree with it to the last bit."""
    terms = placements[..., :3, :3] * local[..., None, :]  # r_ik p_k
    out = terms[..., 0] + terms[..., 1] + terms[..., 2]
    out[..., 2] = terms[..., 2, 0] + (terms[..., 2, 1] + terms[..., 2, 2])
    out += placements[..., :3, 3]
    return out


def support_columns(model: pin.Model, joint: int) -> np.ndarray:
    """Velocity indices of the joints from the root to `joint` (the nonzero Jacobian columns)."""
    cols = [
        np.arange(model.idx_vs[j], model.idx_vs[j] + model.nvs[j]) for j in model.supports[joint] if j > 0
    ]
    return np.concatenate(cols).astype(int) if cols else np.zeros(0, dtype=int)


class PointKinematics:
    """P points on joints (P,) at local offsets (P, 3) [m].

    After `update`, per point in the world frame: `motion` (P, 10) = (p, 1) [m], p_dot [m/s] and
    the bias acceleration [m/s^2] (at qdd = 0: a_O + alpha x p + w x p_dot), with the views
    `position` and `velocity`; per body (G = distinct joints): `twist` (G, 6) and `bias` (G, 6) (the
    spatial acceleration at qdd = 0).
    """

    def __init__(self, model: pin.Model, joints: np.ndarray, local: np.ndarray) -> None:
        joints = np.asarray(joints, dtype=int).reshape(-1)
        bodies, self.body_of = np.unique(joints, return_inverse=True)
        self.bodies = [int(j) for j in bodies]
        n, g = len(joints), len(self.bodies)
        self.mask = np.zeros((g, model.nv))
        for i, j in enumerate(self.bodies):
            self.mask[i, support_columns(model, j)] = 1.0
        self.point_mask = self.mask[self.body_of]
        self._mask_t = self.mask.T.copy()
        local_h = np.concatenate([np.asarray(local, float).reshape(-1, 3), np.ones((n, 1))], axis=1)
        self._local_h_t = local_h.T.copy()  # (4, P)
        # per body the rows (10, 4) that map a point's local (p, 1) to its world (p, 1), p_dot and
        # its bias acceleration; all points at once are one product, of which each point takes
        # its body's column: entry (b 10 + i) P + p of the flattened (G 10, P) product
        self._motion_maps = np.zeros((g, 10, 4))
        self._take = (self.body_of[:, None] * 10 + np.arange(10)) * n + np.arange(n)[:, None]
        self.J = np.zeros((6, model.nv))
        self.twist = np.zeros((g, 6))
        self.bias = np.zeros((g, 6))
        self.motion = np.zeros((n, 10))  # per point: (p, 1), p_dot, bias acceleration
        # (12, nv + G): outer(p_h, n) (12,) @ this is [n, p x n] @ J, then per body n . its bias
        # acceleration at p (right only in the column of p's own body)
        self.wrench_map = np.zeros((12, model.nv + g))

    @property
    def position(self) -> np.ndarray:
        return self.motion[:, :3]

    @property
    def velocity(self) -> np.ndarray:
        return self.motion[:, 4:7]

    def update(self, data: pin.Data, v: np.ndarray) -> None:
        """Refresh from `data` (after pin.computeJointJacobiansTimeVariation at q, v).

        A body with placement H = (R, t), twist (v_O, w) and bias (a_O, alpha) moves its points
        p = H (l, 1) with p_dot = [w]x p + v_O and bias acceleration ([alpha]x + [w]x [w]x) p +
        [w]x v_O + a_O: both are K H (l, 1) with K (6, 4) linear in (v_O, w, a_O, alpha) but for
        the [w]x ([w]x, v_O) it adds."""
        maps, nv = self._motion_maps, self.J.shape[1]
        body_placements(data, self.bodies, maps[:, :4])
        self.J = data.J
        tb = (np.concatenate([self.J, data.dJ]) * v) @ self._mask_t  # (12, G)
        self.twist, self.bias = tb[:6].T, tb[6:].T
        k = (tb.T @ _MOTION_MAP).reshape(-1, 6, 4)
        k[:, 3:] += k[:, :3, :3] @ k[:, :3]
        np.matmul(k, maps[:, :4], out=maps[:, 4:])
        self.motion = (maps.reshape(-1, 4) @ self._local_h_t).take(self._take)
        np.matmul(_WRENCH, self.J, out=self.wrench_map[:, :nv])
        self.wrench_map[:, nv:] = k[:, 3:].transpose(0, 2, 1).reshape(-1, 12).T  # acting on world p

    def projector(self, points: np.ndarray) -> Projector:
        """A `Projector` for rows at these points (indices), with its index work done once."""
        return Projector(self, points)

    def jacobians(self) -> np.ndarray:
        """(P, 3, nv) point Jacobians J_p = J_lin - [p]x J_ang on each support (for checks)."""
        jac = self.J[:3] - skew(self.position) @ self.J[3:]
        return jac * self.point_mask[:, None, :]


class Projector:
    """Rows of point motion along world directions at fixed points of a `PointKinematics`.

    `project(directions)` with directions (R, 3) returns rows (R, nv) and drift (R,) [m/s^2] with
    n . p_ddot = rows @ qdd + drift; rows^T f maps forces f along the directions to joint space.
    """

    def __init__(self, kin: PointKinematics, points: np.ndarray) -> None:
        self.kin = kin
        self.points = np.asarray(points, dtype=int)
        nv, g, r = kin.point_mask.shape[1], len(kin.bodies), np.arange(len(self.points))
        # the support columns of each row's point, and of the extra columns its own body's
        self._mask = np.concatenate([kin.point_mask[self.points], np.zeros((len(r), g))], axis=1)
        self._mask[r, nv + kin.body_of[self.points]] = 1.0
        self._nv, self._drift_at = nv, r * (nv + g) + nv + kin.body_of[self.points]
        self.motion = kin.motion[self.points]

    def project(self, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Also keeps the points' rows of `kin.motion` in `motion` (R, 10)."""
        self.motion = self.kin.motion.take(self.points, axis=0)
        outer = (self.motion[:, :4, None] @ directions[:, None, :]).reshape(-1, 12)
        both = outer @ self.kin.wrench_map
        both *= self._mask
        return both[:, : self._nv], both.take(self._drift_at)


# the unit wrench [n, p x n] of n at p is linear in outer(p_h, n), p_h = (p, 1): flattened
# outer (12,) @ _WRENCH (12, 6); entry 3 a + k pairs p_h[a] with n[k]
_WRENCH = np.zeros((12, 6))
_WRENCH[9 + np.arange(3), np.arange(3)] = 1.0
for _i, _j, _k, _sign in (
    (0, 1, 2, 1),
    (0, 2, 1, -1),
    (1, 2, 0, 1),
    (1, 0, 2, -1),
    (2, 0, 1, 1),
    (2, 1, 0, -1),
):
    _WRENCH[3 * _j + _k, 3 + _i] = _sign

# row-major entries of [p]x are linear in p: skew(p) is one product with this (3, 9) matrix
_SKEW = np.zeros((3, 9))
_SKEW[2, 1], _SKEW[1, 2], _SKEW[2, 3], _SKEW[0, 5], _SKEW[1, 6], _SKEW[0, 7] = -1, 1, 1, -1, -1, 1


def skew(p: np.ndarray) -> np.ndarray:
    """(n, 3, 3) cross-product matrices [p]x of (n, 3) vectors: [p]x u = p x u."""
    return (p @ _SKEW).reshape(-1, 3, 3)


# (12, 24): per body (v_O, w, a_O, alpha) @ this = K (6, 4) flattened without its quadratic part:
# rows [[w]x, v_O] and [[alpha]x, a_O]
_MOTION_MAP = np.zeros((12, 24))
for _r in range(3):
    _MOTION_MAP[_r, 4 * _r + 3] = _MOTION_MAP[6 + _r, 4 * (3 + _r) + 3] = 1.0
    for _c in range(3):
        _MOTION_MAP[3:6, 4 * _r + _c] = _MOTION_MAP[9:12, 4 * (3 + _r) + _c] = _SKEW[:, 3 * _r + _c]
