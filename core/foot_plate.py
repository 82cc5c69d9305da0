"""Foot plates: a flat grid of contact points under each foot, fixed to the foot and toe bodies.

Geometry is laid out in the foot body's frame (origin at the ankle joint, metres): the sole plane
lies `sole_below_ball` under the toe joint (the ball) along the sole normal `up`; `forward` is the
ankle-to-ball direction in that plane and `left` = up x forward. The grid runs from
`heel_behind_ankle` behind the ankle to the toe tip and spans `width` across, centred on the
ankle-ball line. Points ahead of the ball belong to the toe body when the toe is simulated.

The heel and toe points are the centroids of the grid's back and front rows (boundary points),
where the paper's pivoting velocity cones sit; the boundary ring carries the 180-degree cones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin


@dataclass(frozen=True)
class PlateGrid:
    """A plate in the foot frame [m]: points (N, 3) row-major, heel row first, `shape` (rows, cols)."""

    points: np.ndarray
    shape: tuple[int, int]
    boundary: np.ndarray  # (N,) bool, on the outer ring
    on_toe: np.ndarray  # (N,) bool, ahead of the ball (x > ball)
    heel: np.ndarray  # (3,) centroid of the back row
    toe: np.ndarray  # (3,) centroid of the front row
    sole: np.ndarray  # (4, 4) sole frame: x forward, y left, z up, origin mid heel-to-toe on the sole
    length: float  # heel to toe tip [m]


@dataclass(frozen=True)
class FramePoint:
    """A point fixed to a body: Pinocchio frame id, its joint id and its offset in that joint's frame [m]."""

    frame: int
    joint: int
    local: np.ndarray


@dataclass(frozen=True)
class FootPlate:
    """One foot's contact points as Pinocchio frames and as (joint, local offset) arrays.

    `joints` (N,), `local` (N, 3) [m, joint frame] and `frames` (N,) follow the grid's row-major
    order (heel row first, then towards the toe; columns from right to left); `boundary` and
    `on_toe` are (N,) masks. `sole` is a frame on the foot body at the middle of the plate whose
    axes are `axes` (3, 3), columns forward, left and the sole normal in the foot body's frame.
    """

    side: str
    shape: tuple[int, int]
    joints: np.ndarray
    local: np.ndarray
    frames: np.ndarray
    boundary: np.ndarray
    on_toe: np.ndarray
    heel: FramePoint
    toe: FramePoint
    sole: FramePoint
    axes: np.ndarray
    length: float
    width: float


def plate_grid(
    ball: np.ndarray, up: np.ndarray, settings: dict, toe_tip: np.ndarray | None = None
) -> PlateGrid:
    """Lay out the plate in the foot frame from the ball (toe joint) position and the sole normal.

    `toe_tip` (foot frame, [m]) sets how far the plate reaches when the toe bone is long enough to
    mark it; otherwise the plate ends `settings["toe_length"]` ahead of the ball.
    """
    up = np.asarray(up, dtype=float) / np.linalg.norm(up)
    ball = np.asarray(ball, dtype=float)
    forward = ball - up * (ball @ up)
    if np.linalg.norm(forward) < 1e-6:
        raise ValueError("the toe joint is straight below the ankle: cannot tell the foot's direction")
    forward /= np.linalg.norm(forward)
    left = np.cross(up, forward)
    height = ball @ up - settings["sole_below_ball"]
    ball_x = ball @ forward
    tip_x = ball_x + settings["toe_length"] if toe_tip is None else float(np.asarray(toe_tip) @ forward)
    rows, cols = settings["grid_length"], settings["grid_width"]
    xs = np.linspace(-settings["heel_behind_ankle"], tip_x, rows)
    ys = np.linspace(-settings["width"] / 2, settings["width"] / 2, cols)
    x, y = (a.ravel() for a in np.meshgrid(xs, ys, indexing="ij"))
    points = height * up + x[:, None] * forward + y[:, None] * left
    i, j = np.divmod(np.arange(rows * cols), cols)
    boundary = (i == 0) | (i == rows - 1) | (j == 0) | (j == cols - 1)
    sole = np.eye(4)
    sole[:3, :3] = np.column_stack([forward, left, up])
    sole[:3, 3] = height * up + 0.5 * (xs[0] + xs[-1]) * forward
    return PlateGrid(
        points=points,
        shape=(rows, cols),
        boundary=boundary,
        on_toe=x > ball_x + 1e-9,
        heel=points[i == 0].mean(axis=0),
        toe=points[i == rows - 1].mean(axis=0),
        sole=sole,
        length=float(xs[-1] - xs[0]),
    )


def attach_plate(
    model: pin.Model,
    side: str,
    grid: PlateGrid,
    foot: tuple[int, int],
    toe: tuple[int, int] | None = None,
    toe_in_foot: np.ndarray | None = None,
) -> FootPlate:
    """Add the plate's points to `model` as frames named `{side}_plate_{row}_{col}`, `{side}_heel`,
    `{side}_toe_tip` and `{side}_sole`.

    `foot` and `toe` are (joint id, body frame id); `toe_in_foot` (4, 4) is the toe body's frame in
    the foot body's frame, in the pose the grid was laid out in (stance). Without a toe body every
    point stays on the foot.
    """
    foot_to_toe = None if toe is None else np.linalg.inv(toe_in_foot)

    def place(name: str, p: np.ndarray, on_toe: bool, rotation: np.ndarray | None = None) -> FramePoint:
        joint, parent = foot if not on_toe or toe is None else toe
        local = p if not on_toe or toe is None else foot_to_toe[:3, :3] @ p + foot_to_toe[:3, 3]
        frame = model.addFrame(
            pin.Frame(
                name,
                joint,
                parent,
                pin.SE3(np.eye(3) if rotation is None else rotation, local),
                pin.FrameType.OP_FRAME,
            )
        )
        return FramePoint(frame, joint, local)

    _, cols = grid.shape
    placed = [
        place(f"{side}_plate_{k // cols}_{k % cols}", p, bool(t))
        for k, (p, t) in enumerate(zip(grid.points, grid.on_toe, strict=True))
    ]
    return FootPlate(
        side=side,
        shape=grid.shape,
        joints=np.array([fp.joint for fp in placed]),
        local=np.array([fp.local for fp in placed]),
        frames=np.array([fp.frame for fp in placed]),
        boundary=grid.boundary,
        on_toe=grid.on_toe & (toe is not None),
        heel=place(f"{side}_heel", grid.heel, False),
        toe=place(f"{side}_toe_tip", grid.toe, True),
        sole=place(f"{side}_sole", grid.sole[:3, 3], False, grid.sole[:3, :3]),
        axes=grid.sole[:3, :3],
        length=grid.length,
        width=float(np.ptp(grid.points @ grid.sole[:3, 1])),
    )
