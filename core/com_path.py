"""A centre-of-mass path that the reference's support can carry: the mocap's, moved as little as it
takes for its zero-moment point to stay inside the feet that are down.

Mocap is not physically consistent: over the shared clips the reference's ZMP lies more than 3 cm
outside the polygon of its contact points in 30-60 % of the frames, so a COM term that tracks the
mocap's centre of mass asks the contacts for a moment they cannot make, and the body leans off its
feet. This is the target the QP's COM term tracks instead (preprocessing, once per clip).

World frame, metres, z up. Per frame k the linear inverted pendulum's ZMP of a horizontal COM path
c (F, 2), with the reference's height h_k above the ground and vertical acceleration z''_k:

    p_k = c_k - beta_k c''_k + s_k,    beta_k = h_k / (g + z''_k),    c''_k = (c_k+1 - 2 c_k + c_k-1) fps^2

where s_k = (-Ldot_y, Ldot_x)_k / (m (g + z''_k)) is the shift of the ZMP by the rate of the angular
momentum about the COM that the path is given (the QP's angular term tracks the reference's; zero by
default, the linear pendulum's ZMP). The path minimises

    sum_k |c_k - r_k|^2 + accel_weight |c''_k - r''_k|^2      (r: the reference's COM)

subject to, in every frame with a point down and its two neighbours, p_k inside the convex hull of
the reference's active contact points shrunk by `margin` (each edge moves inward by the margin, or
by half the room to the hull's centre where it is narrower). Sparse QPs (OSQP) over overlapping
windows of the clip: 2 variables a frame, one row per hull edge and frame.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.spatial import ConvexHull, QhullError

from .qp_solver import QPSolver, SolverSettings

GRAVITY = 9.81  # [m/s^2]
_PAD = 0.01  # [m] a lone point or a line of points stands for a square this big around each point
_MIN_SUPPORT = 0.2  # g + z'' is at least this much of g: a frame in free fall has no ZMP to speak of
# One QP per window of this many seconds, each starting on the last two frames kept from the one
# before it, this much before its end: OSQP's iterations grow with the problem (a 31 200-frame
# clip in one QP ran out of them after 84 s), and a pendulum forgets in about a second.
_WINDOW, _OVERLAP = 20.0, 2.0  # [s]
# Weight of the two handed-over frames against a frame's position error: held to about a micrometre,
# but a hard hold can be infeasible (a state whose COM is past the support's edge moving out can
# never come back: the previous window's free end may lean so).
_HOLD = 1e4
_CUT_SPEED = 15.0  # [m/s] a centre of mass faster than this from one frame to the next has jumped
_SOLVER = SolverSettings(eps_abs=1e-6, eps_rel=1e-6, max_iter=20000, polish=True, check_termination=25)


def support_edges(points: np.ndarray, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """(normals (E, 2), offsets (E,)): the hull of `points` (K, 2) [m] as {p: normals p <= offsets},
    each edge moved inward by `margin` [m] (at most half the way to the hull's centre)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    try:
        hull = ConvexHull(pts)
    except (QhullError, ValueError):  # one point, or points on a line
        square = _PAD * np.array([[1.0, 1.0], [1.0, -1.0], [-1.0, 1.0], [-1.0, -1.0]])
        pts = (pts[:, None, :] + square).reshape(-1, 2)
        hull = ConvexHull(pts)
    normals, offsets = hull.equations[:, :2], -hull.equations[:, 2]
    room = offsets - normals @ pts[hull.vertices].mean(axis=0)
    return normals, offsets - np.minimum(margin, 0.5 * room)


def supported_com_path(
    com: np.ndarray,
    points: np.ndarray,
    active: np.ndarray,
    fps: float,
    ground: float,
    margin: float,
    accel_weight: float,
    moment: np.ndarray | None = None,
) -> tuple[np.ndarray, str]:
    """(F, 2) horizontal COM path [m, world] near the reference COM `com` (F, 3) whose ZMP stays in
    the support: `points` (F, P, 3) the reference's contact points, `active` (F, P) which are down,
    `margin` [m] inside the hull, `accel_weight` [s^4] of the acceleration error against the
    position error, `moment` (F, 2) the x, y rate of the angular momentum about the COM per unit mass
    [m^2/s^2] that shifts each frame's ZMP (None: zero). Frames without a point down (flight) and the
    two end frames are unconstrained, and so are the two frames either side of a jump in the mocap.
    Also OSQP's status ("solved", or the first window's that was not: that window keeps the mocap's
    path, so the caller can report it)."""
    com = np.asarray(com, dtype=float)
    n = len(com)
    edges = [support_edges(points[k, active[k], :2], margin) if active[k].any() else None for k in range(n)]
    path, status = com[:, :2].copy(), "solved"
    # a jump in the mocap (a cut, a loop's seam) starts a new path: no body makes it anyway
    cuts = np.flatnonzero(np.linalg.norm(np.diff(com, axis=0), axis=1) * fps > _CUT_SPEED) + 1
    moment = np.zeros((n, 2)) if moment is None else np.asarray(moment, dtype=float)
    for first, last in zip(np.r_[0, cuts], np.r_[cuts, n], strict=True):
        if last - first < 3:
            continue
        path[first:last], piece = _piece_path(
            com[first:last], edges[first:last], fps, ground, accel_weight, moment[first:last]
        )
        if piece != "solved" and status == "solved":
            status = piece
    return path, status


def _piece_path(
    com: np.ndarray, edges: list, fps: float, ground: float, accel_weight: float, moment: np.ndarray
) -> tuple[np.ndarray, str]:
    """The path (F, 2) of a piece of the clip without jumps (F >= 3), window by window."""
    n = len(com)
    z_acc = np.gradient(np.gradient(com[:, 2])) * fps**2
    support = np.maximum(GRAVITY + z_acc, _MIN_SUPPORT * GRAVITY)
    beta = (com[:, 2] - ground) / support
    shift = np.column_stack([-moment[:, 1], moment[:, 0]]) / support[:, None]
    path, status = com[:, :2].copy(), "solved"
    size = max(3, round(_WINDOW * fps))
    keep = max(3, size - max(2, round(_OVERLAP * fps)))
    first = 0
    while True:
        last = min(n, first + size)
        fixed = path[first : first + 2] if first > 0 else None
        # in coordinates about the window's start: far from the world's origin (a long walk), OSQP's
        # iterations grew with the distance
        origin = com[first, :2]
        local = [
            None if e is None else (e[0], e[1] - e[0] @ (origin + shift[first + k]))
            for k, e in enumerate(edges[first:last])
        ]
        window, window_status = _window_path(
            com[first:last, :2] - origin,
            beta[first:last],
            local,
            fps,
            accel_weight,
            None if fixed is None else fixed - origin,
        )
        window += origin
        if window_status != "solved" and status == "solved":
            status = window_status
        if last == n:
            path[first:] = window
            return path, status
        path[first : first + keep] = window[:keep]
        first += keep - 2  # the next window starts on two frames of this one, held


def _window_path(
    target: np.ndarray,
    beta: np.ndarray,
    edges: list,
    fps: float,
    accel_weight: float,
    fixed: np.ndarray | None,
) -> tuple[np.ndarray, str]:
    """The path (W, 2) of one window of `target` (W, 2); `fixed` (2, 2): its first two frames,
    held by a heavy cost (None: free). The mocap's path where OSQP does not solve."""
    n, dt2 = len(target), fps**2
    second = sp.diags([1.0, -2.0, 1.0], [0, 1, 2], shape=(n - 2, n)) * dt2  # c'' of frames 1..n-2
    kept = [k for k in range(1, n - 1) if edges[k] is not None]
    normals = np.concatenate([edges[k][0] for k in kept]) if kept else np.zeros((0, 2))
    upper = [edges[k][1] for k in kept]
    frame = np.repeat(kept, [len(edges[k][1]) for k in kept]).astype(int)  # each row's frame k
    count = len(frame)
    # p_k along a normal: sum over axes of normal_x (c_k - beta (c_k+1 - 2 c_k + c_k-1) fps^2),
    # on the frames k - 1, k, k + 1
    b = beta[frame] * dt2
    weights = np.column_stack([-b, 1.0 + 2.0 * b, -b])
    rows = np.repeat(np.arange(count), 3)
    cols = (frame[:, None] + np.array([-1, 0, 1])).ravel()
    values = [(normals[:, axis, None] * weights).ravel() for axis in (0, 1)]
    a = sp.csc_matrix(
        (np.concatenate(values), (np.concatenate([rows, rows]), np.concatenate([cols, n + cols]))),
        shape=(count, 2 * n),
    )
    h = (sp.eye(n) + accel_weight * (second.T @ second)).tocsc()
    q = -np.concatenate([h @ target[:, 0], h @ target[:, 1]])
    if fixed is not None:  # a cost, not a hard hold: a state handed over may be past saving
        hold = np.zeros(n)
        hold[:2] = _HOLD
        pull = np.zeros((n, 2))
        pull[:2] = _HOLD * fixed
        q -= pull.T.ravel()
        h = (h + sp.diags(hold)).tocsc()
    solver = QPSolver(_SOLVER)
    solver.setup(
        sp.triu(sp.block_diag([h, h]), format="csc"),
        q,
        a,
        np.full(count, -np.inf),
        np.concatenate(upper or [[]]),
    )
    result = solver.solve()
    if not result.solved:
        return target.copy(), result.status
    return np.column_stack([result.x[:n], result.x[n:]]), result.status
