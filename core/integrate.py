"""Semi-implicit (symplectic) Euler on the configuration manifold, and a frame of substeps.

v+ = v + dt qdd,   q+ = q (+) dt v+   (pin.integrate: the Lie-group exponential of the root)
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pinocchio as pin


def semi_implicit_euler(
    model: pin.Model, q: np.ndarray, v: np.ndarray, qdd: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """One step of `dt` [s]: the new velocity first, then the configuration moved along it."""
    v_next = v + dt * qdd
    return pin.integrate(model, q, dt * v_next), v_next


def substep_frame(
    model: pin.Model,
    q: np.ndarray,
    v: np.ndarray,
    accelerations: Callable[[np.ndarray, np.ndarray, int], np.ndarray],
    frame_dt: float,
    substeps: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Advance one frame of `frame_dt` [s] in `substeps` steps; `accelerations(q, v, i)` gives qdd."""
    dt = frame_dt / substeps
    for i in range(substeps):
        q, v = semi_implicit_euler(model, q, v, accelerations(q, v, i), dt)
    return q, v
