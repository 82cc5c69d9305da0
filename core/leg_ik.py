"""Lower-body inverse kinematics: move the feet of a configuration onto targets (paper 6, step 2).

Damped least squares on Pinocchio frame Jacobians (world-aligned, 6D: position [m] then
orientation [rad]), over the joints of each leg only (hip to toe), so the pelvis and the upper body
keep the configuration they were given. Orientation is weighted below position: a leg has five or
six degrees of freedom and a foot's place matters more than its exact roll.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .point_kinematics import support_columns


class LegIK:
    """IK of the two feet: `feet` maps a side to its Pinocchio frame id, `hips` to its hip joint id."""

    def __init__(
        self,
        model: pin.Model,
        feet: dict[str, int],
        hips: dict[str, int],
        orientation_weight: float,
        damping: float,
        iterations: int,
    ) -> None:
        self.model, self.data = model, model.createData()
        self.feet = feet
        self.columns = {}
        for side, frame in feet.items():
            cols = support_columns(model, model.frames[frame].parentJoint)
            self.columns[side] = cols[cols >= model.idx_vs[hips[side]]]
        self.weights = np.array([1.0] * 3 + [orientation_weight] * 3)
        self.damping, self.iterations = damping, iterations
        self._damping_eye = damping**2 * np.eye(6)

    def solve(self, q: np.ndarray, targets: dict[str, pin.SE3]) -> np.ndarray:
        """q with the legs of the sides in `targets` moved so their feet reach the targets (world)."""
        m, d = self.model, self.data
        q = q.copy()
        for _ in range(self.iterations):
            pin.computeJointJacobians(m, d, q)
            dv = np.zeros(m.nv)
            for side, target in targets.items():
                frame, cols = self.feet[side], self.columns[side]
                now = pin.updateFramePlacement(m, d, frame)
                err = np.concatenate(
                    [target.translation - now.translation, pin.log3(target.rotation @ now.rotation.T)]
                )
                jac = (
                    pin.getFrameJacobian(m, d, frame, pin.LOCAL_WORLD_ALIGNED)[:, cols]
                    * self.weights[:, None]
                )
                e = err * self.weights
                dv[cols] = jac.T @ np.linalg.solve(jac @ jac.T + self._damping_eye, e)
            q = pin.integrate(m, q, dv)
        return q

    def placements(self, q: np.ndarray) -> dict[str, pin.SE3]:
        """World placements of the feet at q."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return {side: self.data.oMf[frame].copy() for side, frame in self.feet.items()}
