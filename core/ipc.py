"""The inverted pendulum on a cart (IPC) and its LQR velocity controllers (paper 4.2; Kwon & Hodgins 2010).

World horizontal plane (x, y) [m], z up. The cart (the centre of pressure) translates in the plane
with acceleration u [m/s^2] (the input); on it stands a pendulum of length l [m] (the centre of
mass height above the ground) whose lean theta (2,) [rad] is small, so that the centre of mass is
c = x + l theta and, linearised, theta'' = (g theta - u) / l. The state of one frame is
z = [x (2), theta (2), x' (2), theta' (2)].

Two LQR controllers, one along the character's facing direction and one lateral to it, track a
desired cart velocity: u = -K (theta, x' - x'_d, theta') in the facing frame, the gains K (1 x 3)
from the discrete Riccati equation (scipy) of the frame-rate (zero-order-hold) model, per length.
`desired_velocities` finds the x'_d per frame that makes the controlled pendulum's centre of mass
follow a reference trajectory (a sparse least-squares problem over the whole clip, in overlapping
windows so memory stays bounded on long clips).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.linalg
import scipy.sparse
import scipy.sparse.linalg

GRAVITY = 9.81  # [m/s^2]
_LENGTH_STEP = 0.005  # [m] gains are computed per length rounded to this (a cache key)


@dataclass(frozen=True)
class LQRWeights:
    """Costs of the error (theta [rad], cart velocity error [m/s], theta' [rad/s]) and of u [m/s^2]."""

    theta: float
    velocity: float
    theta_rate: float
    control: float


@lru_cache(maxsize=512)
def _gain(length: float, dt: float, weights: LQRWeights) -> np.ndarray:
    a, b = error_model(length)
    ad, bd = zero_order_hold(a, b, dt)
    q = np.diag([weights.theta, weights.velocity, weights.theta_rate])
    r = np.array([[weights.control]])
    p = scipy.linalg.solve_discrete_are(ad, bd, q, r)
    return np.linalg.solve(r + bd.T @ p @ bd, bd.T @ p @ ad)  # (1, 3)


def error_model(length: float) -> tuple[np.ndarray, np.ndarray]:
    """Continuous (A, B) of one axis' error state (theta, x' - x'_d, theta') with input u: the
    axis model without the cart position, which the dynamics do not depend on."""
    a, b = _axis_model(length)
    return a[1:, 1:], b[1:]


def zero_order_hold(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretisation of x' = A x + B u with u held for `dt` [s]."""
    n, m = b.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n], block[:n, n:] = a, b
    e = scipy.linalg.expm(block * dt)
    return e[:n, :n], e[:n, n:]


def lqr_gain(length: float, dt: float, weights: LQRWeights) -> np.ndarray:
    """(1, 3) gain of one axis for a pendulum of `length` [m] at time step `dt` [s]."""
    return _gain(float(_length_key(length)), float(dt), weights)


def _length_key(length: float | np.ndarray) -> np.ndarray:
    """Lengths [m] rounded to the cache step (at least one step)."""
    return np.maximum(_LENGTH_STEP, np.round(np.asarray(length, dtype=float) / _LENGTH_STEP) * _LENGTH_STEP)


@lru_cache(maxsize=512)
def _open_loop(length: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Frame-rate model of both axes: (8, 8), (8, 2) over z = [x, theta, x', theta'] in pairs."""
    a1, b1 = _axis_model(length)
    ad, bd = zero_order_hold(a1, b1, dt)
    return np.kron(ad, np.eye(2)), np.kron(bd, np.eye(2))


class IPC:
    """The planar IPC under its two LQR controllers, stepped at `dt` [s] (one mocap frame)."""

    def __init__(self, dt: float, facing: LQRWeights, lateral: LQRWeights) -> None:
        self.dt, self.facing, self.lateral = float(dt), facing, lateral

    def transitions(
        self, lengths: np.ndarray, headings: np.ndarray, flight: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Closed-loop steps z+ = M z + N x'_d per frame: M (F, 8, 8), N (F, 8, 2), for pendulum
        lengths (F,) [m], facing directions (F, 2) (world) and flight flags (F,) (a ballistic step:
        cart and pendulum move on at constant velocity, lean unchanged)."""
        keys = _length_key(lengths)
        unique, index = np.unique(keys, return_inverse=True)
        ad = np.stack([_open_loop(float(k), self.dt)[0] for k in unique])[index]
        bd = np.stack([_open_loop(float(k), self.dt)[1] for k in unique])[index]
        gains = [
            np.stack([lqr_gain(k, self.dt, w)[0] for k in unique])[index] for w in (self.facing, self.lateral)
        ]
        f = np.asarray(headings, dtype=float)[:, :2]
        f = f / np.linalg.norm(f, axis=1, keepdims=True)
        rot = np.stack(
            [np.stack([f[:, 0], -f[:, 1]], 1), np.stack([f[:, 1], f[:, 0]], 1)], 1
        )  # columns: facing, lateral
        g = np.zeros((len(keys), 2, 6))
        for i in range(3):  # u = -R diag(k_facing, k_lateral) R^T e_i, summed over the error pairs
            diag = np.zeros((len(keys), 2, 2))
            diag[:, 0, 0], diag[:, 1, 1] = gains[0][:, i], gains[1][:, i]
            g[:, :, 2 * i : 2 * i + 2] = rot @ diag @ rot.transpose(0, 2, 1)
        bg = bd @ g  # (F, 8, 6); error = [theta, x', theta'] - [0, x'_d, 0] = z[2:] - T x'_d
        m = ad.copy()
        m[:, :, 2:] -= bg
        n = bg[:, :, 2:4].copy()
        ballistic = np.eye(8)
        ballistic[0:2, 4:6] = ballistic[2:4, 6:8] = self.dt * np.eye(2)
        flight = np.asarray(flight, dtype=bool)
        m[flight], n[flight] = ballistic, 0.0
        return m, n

    def transition(self, length: float, heading: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One closed-loop step z+ = M z + N x'_d: M (8, 8), N (8, 2)."""
        m, n = self.transitions(np.array([length]), np.asarray(heading, float)[None, :2], np.zeros(1, bool))
        return m[0], n[0]

    @staticmethod
    def rollout(z: np.ndarray, desired: np.ndarray, m: np.ndarray, n: np.ndarray) -> np.ndarray:
        """(H + 1, 8) states from z over H frames of desired velocities (H, 2) with the steps
        M (H, 8, 8), N (H, 8, 2) of `transitions`."""
        out = np.empty((len(desired) + 1, 8))
        out[0] = z
        drive = (n @ np.asarray(desired)[:, :, None])[:, :, 0]  # N x'_d of every step at once
        for k in range(len(desired)):
            np.add(m[k] @ out[k], drive[k], out=out[k + 1])
        return out


def com_of(z: np.ndarray, length: np.ndarray | float) -> np.ndarray:
    """Centre of mass (..., 2) [m] of states z (..., 8): c = x + l theta."""
    return z[..., 0:2] + np.asarray(length)[..., None] * z[..., 2:4]


def com_velocity_of(z: np.ndarray, length: np.ndarray | float) -> np.ndarray:
    """Centre-of-mass velocity (..., 2) [m/s]: c' = x' + l theta' (l held)."""
    return z[..., 4:6] + np.asarray(length)[..., None] * z[..., 6:8]


def state_from_com(
    com: np.ndarray, com_velocity: np.ndarray, cart: np.ndarray, cart_velocity: np.ndarray, length: float
) -> np.ndarray:
    """(8,) IPC state of a centre of mass (2,) and velocity (2,) over a cart (2,) moving at (2,)."""
    theta = (np.asarray(com) - cart) / length
    theta_rate = (np.asarray(com_velocity) - cart_velocity) / length
    return np.concatenate([cart, theta, cart_velocity, theta_rate])


@dataclass
class IPCTrajectory:
    """The IPC that follows a reference: per frame desired cart velocity (F, 2) [m/s] and states (F, 8)."""

    desired: np.ndarray
    states: np.ndarray


def desired_velocities(
    ipc: IPC,
    com: np.ndarray,
    com_velocity: np.ndarray,
    lengths: np.ndarray,
    headings: np.ndarray,
    flight: np.ndarray,
    smoothness: float,
    window: int = 600,
    overlap: int = 60,
) -> IPCTrajectory:
    """Desired cart velocities per frame that make the controlled pendulum follow `com` (F, 2) [m].

    Minimises sum |c_k - com_k|^2 + smoothness sum |x'_d,k+1 - x'_d,k|^2 dt^-2 (dt^2-scaled, so
    `smoothness` is in s^2) + 1e-3 |x'_d - com'|^2 subject to the closed-loop dynamics, in windows of
    `window` frames chained at their states (each window keeps all but its last `overlap` frames).
    """
    n = len(com)
    states, desired = np.empty((n, 8)), np.empty((n, 2))
    start, z0 = 0, None
    while start < n:
        stop = min(n, start + window)
        keep = stop if stop == n else stop - overlap
        sl = slice(start, stop)
        z, d = _solve_window(
            ipc, com[sl], com_velocity[sl], lengths[sl], headings[sl], flight[sl], smoothness, z0
        )
        states[start:keep], desired[start:keep] = z[: keep - start], d[: keep - start]
        if keep < n:
            z0 = z[keep - start]
        start = keep
    return IPCTrajectory(desired, states)


def _axis_model(length: float) -> tuple[np.ndarray, np.ndarray]:
    """Continuous (A, B) of one axis' full state (x, theta, x', theta')."""
    a = np.zeros((4, 4))
    a[0, 2] = a[1, 3] = 1.0
    a[3, 1] = GRAVITY / length
    return a, np.array([[0.0], [0.0], [1.0], [-1.0 / length]])


def _solve_window(ipc, com, com_velocity, lengths, headings, flight, smoothness, z0):
    """Sparse equality-constrained least squares over one window: variables z (8n) then x'_d (2n)."""
    n = len(com)
    nz, nd = 8 * n, 2 * n
    # equality rows: z_{k+1} - M_k z_k - N_k d_k = 0, and z_0 = z0 when chained
    m, b = ipc.transitions(lengths[:-1], headings[:-1], flight[:-1])
    k = np.arange(n - 1)[:, None, None]
    r8, c8, c2 = np.arange(8)[None, :, None], np.arange(8)[None, None, :], np.arange(2)[None, None, :]
    rows = [8 * k + r8 + 0 * c8, 8 * k + r8 + 0 * c2, 8 * k[:, :, 0] + np.arange(8)[None]]
    cols = [8 * k + c8 + 0 * r8, nz + 2 * k + c2 + 0 * r8, 8 * (k[:, :, 0] + 1) + np.arange(8)[None]]
    vals = [-m, -b, np.ones((n - 1, 8))]
    n_eq = 8 * (n - 1)
    rhs_eq = [np.zeros(n_eq)]
    if z0 is not None:
        rows.append(n_eq + np.arange(8))
        cols.append(np.arange(8))
        vals.append(np.ones(8))
        rhs_eq.append(np.asarray(z0, dtype=float))
        n_eq += 8
    aeq = scipy.sparse.csr_matrix(
        (
            np.concatenate([v.ravel() for v in vals]),
            (np.concatenate([r.ravel() for r in rows]), np.concatenate([c.ravel() for c in cols])),
        ),
        shape=(n_eq, nz + nd),
    )
    # least-squares rows: C z_k - com_k (C = [I, l_k I, 0, 0]) ; sqrt(smoothness)/dt (d_{k+1} - d_k) ;
    # 1e-3 (d_k - com'_k)
    k2 = np.arange(2 * n)
    c_rows = scipy.sparse.csr_matrix(
        (
            np.concatenate([np.ones(2 * n), np.repeat(lengths, 2)]),
            (np.concatenate([k2, k2]), np.concatenate([8 * (k2 // 2) + k2 % 2, 8 * (k2 // 2) + 2 + k2 % 2])),
        ),
        shape=(2 * n, nz + nd),
    )
    diff = scipy.sparse.diags([-np.ones(n - 1), np.ones(n - 1)], [0, 1], shape=(n - 1, n))
    d_rows = scipy.sparse.hstack(
        [
            scipy.sparse.csr_matrix((2 * (n - 1), nz)),
            scipy.sparse.kron(diff, np.eye(2)) * (np.sqrt(smoothness) / ipc.dt),
        ]
    )
    r_rows = scipy.sparse.hstack([scipy.sparse.csr_matrix((nd, nz)), 1e-3 * scipy.sparse.eye(nd)])
    lsq = scipy.sparse.vstack([c_rows, d_rows, r_rows]).tocsr()
    target = np.concatenate([com.ravel(), np.zeros(2 * (n - 1)), 1e-3 * com_velocity.ravel()])
    # small regularisation on z keeps the KKT matrix regular where the cost does not see a state
    h = (lsq.T @ lsq + 1e-9 * scipy.sparse.eye(nz + nd)).tocsc()
    kkt = scipy.sparse.bmat([[h, aeq.T], [aeq, None]], format="csc")
    rhs = np.concatenate([lsq.T @ target, np.concatenate(rhs_eq)])
    sol = scipy.sparse.linalg.spsolve(kkt, rhs)
    return sol[:nz].reshape(n, 8), sol[nz : nz + nd].reshape(n, 2)
