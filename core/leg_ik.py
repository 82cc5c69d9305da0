"""Lower-body inverse kinematics: move the feet of a configuration onto targets (paper 6, step 2).

Damped least squares on Pinocchio frame Jacobians (world-aligned, 6D: position [m] then
orientation [rad]), over the joints of each leg only (hip to toe), so the pelvis and the upper body
keep the configuration they were given. Orientation is weighted below position: a leg has five or
six degrees of freedom and a foot's place matters more than its exact roll; height above the
horizontal place (a planted foot must stay on the floor). A straight leg is singular along its
length: a target it cannot reach there made plain damped least squares swing the hip and ankle by
30-50 degrees from one frame to the next (the kick's stance leg), so the damping rises as the
smallest singular value falls below `singular_value` (Maciejewski and Klein's adaptive damping).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from scipy.linalg import lapack

from .character import Character
from .point_kinematics import support_columns


class LegIK:
    """IK of the two feet: `feet` maps a side to its Pinocchio frame id, `hips` to its hip joint id."""

    def __init__(
        self,
        model: pin.Model,
        feet: dict[str, int],
        hips: dict[str, int],
        *,
        orientation_weight: float,
        height_weight: float,
        damping: float,
        singular_value: float,
        singular_damping: float,
        iterations: int,
    ) -> None:
        """Weights of the height row [1] and orientation rows [m/rad] against the horizontal ones;
        damping [m] of every step, and up to `singular_damping` [m] more (quadratically) as the
        smallest singular value of a leg's weighted Jacobian falls from `singular_value` [m] to 0."""
        self.model, self.data = model, model.createData()
        self.feet = feet
        self.columns = {}
        for side, frame in feet.items():
            cols = support_columns(model, model.frames[frame].parentJoint)
            self.columns[side] = cols[cols >= model.idx_vs[hips[side]]]
        self.weights = np.array([1.0, 1.0, height_weight] + [orientation_weight] * 3)
        self.damping, self.iterations = damping, iterations
        self.singular_value, self.singular_damping = singular_value, singular_damping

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
                u, sv, vt, _ = lapack.dgesdd(jac, full_matrices=0)  # numpy's svd, a third less overhead
                near = max(0.0, 1.0 - (sv[-1] / self.singular_value) ** 2) if self.singular_value > 0 else 0.0
                lam2 = self.damping**2 + self.singular_damping**2 * near
                dv[cols] = vt.T @ (sv / (sv * sv + lam2) * (u.T @ (err * self.weights)))
            q = pin.integrate(m, q, dv)
        return q

    @classmethod
    def of(cls, character: Character, sides: tuple[str, ...], settings: dict) -> LegIK:
        """The IK of `character`'s feet on `sides` ("left", "right"), with the planner preset's
        `[ik]` settings."""
        model = character.model
        return cls(
            model,
            {side: character.segment(f"{side}_foot").frame_id for side in sides},
            {side: model.getJointId(f"{side}_hip") for side in sides},
            **settings,
        )

    def placements(self, q: np.ndarray) -> dict[str, pin.SE3]:
        """World placements of the feet at q."""
        m, d = self.model, self.data
        pin.forwardKinematics(m, d, q)  # then the two foot frames only
        return {side: pin.updateFramePlacement(m, d, frame).copy() for side, frame in self.feet.items()}
