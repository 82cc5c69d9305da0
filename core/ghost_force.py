"""The ghost force of a reference motion: how much of its root wrench the ground cannot supply.

Inverse dynamics (RNEA) at (q_ref, v_ref, a_ref) gives, in its six root rows, the wrench that must act
on the free-flying root for the motion to happen. Only ground forces at the foot points that are down
can act there, each inside its friction pyramid. Per frame we find the non-negative pyramid weights
that best supply the root wrench (non-negative least squares) and call what is left over the ghost:
a force no physical contact could have made. Physically valid motion has a ghost of ~0; mocap with
impossible balance, skating feet or wrong timing has more.

Units: the ghost force is the residual's force part [N] (world frame); the residual moment [N m]
about the root is kept separately. Both are weighed in the fit with moments divided by the leg length,
so that one newton-metre counts like the force that makes it at the hip.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.optimize import nnls

from .cones import friction_pyramid

G = 9.81


@dataclass
class GhostForce:
    """Per-frame residuals; `percent` is the force part as % of body weight."""

    force: np.ndarray  # (F,) N
    moment: np.ndarray  # (F,) N m, about the root joint
    percent: np.ndarray  # (F,) % of m g

    def summary(self) -> dict[str, float]:
        """Median, 95th percentile and maximum of `percent` [% body weight]."""
        return {
            "median_pct": float(np.median(self.percent)),
            "p95_pct": float(np.percentile(self.percent, 95)),
            "max_pct": float(np.max(self.percent)),
        }


def ghost_force(
    model: pin.Model,
    q: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    contact_frames: list[int],
    down: np.ndarray,
    mu: float = 0.8,
    sides: int = 8,
    lever: float = 0.9,
) -> GhostForce:
    """Ghost wrench per frame of q, v, a (F, nq/nv/nv) with contacts at Pinocchio frames.

    `down` (F, P) says which of the P `contact_frames` touch the ground in each frame; `lever` [m] is
    the length that turns moments into comparable forces in the fit.
    """
    data = model.createData()
    cone = friction_pyramid(mu, sides)
    weight = float(sum(inertia.mass for inertia in model.inertias)) * G
    n = q.shape[0]
    force, moment = np.zeros(n), np.zeros(n)
    scale = np.array([1.0, 1.0, 1.0, 1 / lever, 1 / lever, 1 / lever])
    down = np.asarray(down, dtype=bool)
    for f in range(n):
        root = pin.rnea(model, data, q[f], v[f], a[f])[:6]
        pin.forwardKinematics(model, data, q[f])  # rnea leaves oMi as it was
        placement = data.oMi[1]
        rot = placement.rotation
        wrench = np.concatenate([rot @ root[:3], rot @ root[3:]])  # world axes, about the root joint
        active = [frame for frame, on in zip(contact_frames, down[f], strict=True) if on]
        if active:
            # a world force g at point p makes the root wrench (g, (p - root) x g)
            arms = np.array([pin.updateFramePlacement(model, data, frame).translation for frame in active])
            arms -= placement.translation
            (ax, ay, az), (gx, gy, gz) = arms.T[:, :, None], cone[:, None, :]  # (K, 1), (1, sides)
            torques = [ay * gz - az * gy, az * gx - ax * gz, ax * gy - ay * gx]  # (p - root) x g
            basis = np.vstack([np.tile(cone, len(active)), np.reshape(torques, (3, -1))])  # (6, K sides)
            weights, _ = nnls(scale[:, None] * basis, scale * wrench)
            wrench = wrench - basis @ weights
        force[f] = np.linalg.norm(wrench[:3])
        moment[f] = np.linalg.norm(wrench[3:])
    return GhostForce(force, moment, 100.0 * force / weight)
