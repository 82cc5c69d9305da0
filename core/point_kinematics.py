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
    placements = np.empty((q.shape[0], len(bodies), 4, 4))
    for f in range(q.shape[0]):
        pin.forwardKinematics(model, data, q[f])
        for g, joint in enumerate(bodies):
            placements[f, g] = data.oMi[int(joint)].homogeneous
    return transform_points(placements[:, body_of], local)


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

    After `update`, per point: `position` [m], `velocity` [m/s], `coriolis` w x p_dot [m/s^2];
    per body (G = distinct joints): `twist` (G, 6) and `bias` (G, 6) (the
    spatial acceleration at qdd = 0).
    """

    def __init__(self, model: pin.Model, joints: np.ndarray, local: np.ndarray) -> None:
        joints = np.asarray(joints, dtype=int).reshape(-1)
        bodies, self.body_of = np.unique(joints, return_inverse=True)
        self.bodies = [int(j) for j in bodies]
        self.mask = np.zeros((len(self.bodies), model.nv))
        for g, j in enumerate(self.bodies):
            self.mask[g, support_columns(model, j)] = 1.0
        self.point_mask = self.mask[self.body_of]
        self._mask_t = self.mask.T.copy()
        n = len(joints)
        self._local_h = np.concatenate([np.asarray(local, float).reshape(-1, 3), np.ones((n, 1))], axis=1)
        self._local_h = self._local_h[:, :, None]
        self._placement = np.zeros((len(self.bodies), 4, 4))
        self.J = np.zeros((6, model.nv))
        self.twist = np.zeros((len(self.bodies), 6))
        self.bias = np.zeros((len(self.bodies), 6))
        self.position = np.zeros((n, 3))
        self.position_h = np.zeros((n, 4))
        self.wrench_J = np.zeros((12, model.nv))
        self.wrench_bias = np.zeros((len(self.bodies), 12))
        self.velocity = np.zeros((n, 3))
        self.coriolis = np.zeros((n, 3))

    def update(self, data: pin.Data, v: np.ndarray) -> None:
        """Refresh from `data` (after pin.computeJointJacobiansTimeVariation at q, v)."""
        for g, j in enumerate(self.bodies):
            self._placement[g] = data.oMi[j].homogeneous
        self.J = data.J
        tb = (np.concatenate([self.J, data.dJ]) * v) @ self._mask_t  # (12, G)
        self.twist = tb[:6].T
        self.bias = tb[6:].T
        b = self.body_of
        self.position_h = (self._placement[b] @ self._local_h)[:, :, 0]  # (P, 4): x, y, z, 1
        self.position = self.position_h[:, :3]
        self.wrench_J = _WRENCH @ self.J  # (12, nv): outer(p_h, n) @ this = [n, p x n] @ J
        self.wrench_bias = self.bias @ _WRENCH.T
        w_x = skew(self.twist[b, 3:])
        self.velocity = self.twist[b, :3] + (w_x @ self.position[:, :, None])[:, :, 0]
        self.coriolis = (w_x @ self.velocity[:, :, None])[:, :, 0]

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
        self._body = kin.body_of[self.points]
        self._mask = kin.point_mask[self.points]

    def project(self, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        kin = self.kin
        outer = (kin.position_h[self.points][:, :, None] * directions[:, None, :]).reshape(-1, 12)
        rows = (outer @ kin.wrench_J) * self._mask
        drift = np.einsum("ij,ij->i", outer, kin.wrench_bias[self._body])
        drift += np.einsum("ij,ij->i", directions, kin.coriolis[self.points])
        return rows, drift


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
