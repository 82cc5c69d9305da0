"""OSQP behind one small interface, for a QP solved again and again with a fixed sparsity pattern.

    minimise 1/2 x^T P x + q^T x   subject to   l <= A x <= u

`P` is given by its upper triangle. After `setup`, only values change (`update`), so OSQP keeps its
symbolic factorisation and warm-starts from the previous solution. `FixedPattern` turns a dense
buffer into the CSC values of a fixed pattern, keeping structural zeros as explicit entries.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

INFINITY = 1e30  # OSQP's infinity: bounds beyond it are clipped to it


@dataclass(frozen=True)
class SolverSettings:
    """OSQP settings that matter here; see presets/qp/default.toml."""

    eps_abs: float = 1e-4
    eps_rel: float = 1e-4
    max_iter: int = 4000
    polish: bool = False
    check_termination: int = 5  # iterations between convergence checks (warm starts converge fast)
    rho: float = 0.1
    adaptive_rho: bool = True
    # Iterations between rho updates. OSQP's default (0) times the setup to choose, which makes the
    # iterates, and so the simulation, depend on the machine's load: a fixed count keeps runs identical.
    adaptive_rho_interval: int = 25
    scaling: int = 3  # Ruiz equilibration passes, redone at every matrix update (10: ~30 us more)


@dataclass
class QPResult:
    """x (n,), OSQP's status string, iterations, whether it is `solved` and whether polish succeeded."""

    x: np.ndarray
    status: str
    iterations: int
    solved: bool
    polished: bool


class FixedPattern:
    """The nonzero pattern of a matrix, as a boolean mask (upper triangle only when `upper`)."""

    def __init__(self, mask: np.ndarray, upper: bool = False) -> None:
        mask = np.asarray(mask, dtype=bool)
        if upper:
            mask = np.triu(mask)
        self.shape = mask.shape
        cols, rows = np.nonzero(mask.T)  # column-major order: CSC
        self.indices = rows.astype(np.int64)
        self.indptr = np.concatenate([[0], np.cumsum(np.bincount(cols, minlength=self.shape[1]))])
        self.flat = rows * self.shape[1] + cols
        self.nnz = len(rows)

    def values(self, dense: np.ndarray) -> np.ndarray:
        """The pattern's entries of `dense` (rows x cols, C order) in CSC order."""
        return dense.take(self.flat)

    def matrix(self, dense: np.ndarray) -> sp.csc_matrix:
        """A CSC matrix with exactly this pattern (explicit zeros kept) holding `dense`'s values."""
        return sp.csc_matrix((self.values(dense), self.indices, self.indptr), shape=self.shape)


class QPSolver:
    """One OSQP instance: `setup` once, then `update` values and `solve` every step."""

    def __init__(self, settings: SolverSettings | None = None) -> None:
        self.settings = settings or SolverSettings()
        self._osqp: osqp.OSQP | None = None

    def setup(self, P: sp.csc_matrix, q: np.ndarray, A: sp.csc_matrix, l: np.ndarray, u: np.ndarray) -> None:
        """Fix the problem's pattern (P upper triangle) and first values."""
        s = self.settings
        self._osqp = osqp.OSQP()
        self._osqp.setup(
            P,
            q,
            A,
            np.maximum(l, -INFINITY),
            np.minimum(u, INFINITY),
            eps_abs=s.eps_abs,
            eps_rel=s.eps_rel,
            max_iter=s.max_iter,
            polishing=s.polish,
            check_termination=s.check_termination,
            rho=s.rho,
            adaptive_rho=s.adaptive_rho,
            adaptive_rho_interval=s.adaptive_rho_interval,
            scaling=s.scaling,
            warm_starting=True,
            verbose=False,
        )

    # The calls below go to OSQP's extension object (`_solver`) directly: the Python wrappers of
    # osqp 1.1 spend ~15 us per step on bookkeeping (derivative caches, a result namespace).

    def update(
        self,
        *,
        Px: np.ndarray | None = None,
        Ax: np.ndarray | None = None,
        q: np.ndarray | None = None,
        l: np.ndarray | None = None,
        u: np.ndarray | None = None,
    ) -> None:
        """New values in the fixed pattern (Px, Ax in CSC order) and new vectors; None keeps."""
        solver = self._osqp._solver
        if Px is not None or Ax is not None:
            solver.update_data_mat(P_x=Px, P_i=None, A_x=Ax, A_i=None)
        if q is not None or l is not None or u is not None:
            solver.update_data_vec(
                q=q,
                l=None if l is None else np.maximum(l, -INFINITY),
                u=None if u is None else np.minimum(u, INFINITY),
            )

    def solve(self) -> QPResult:
        """Solve from the previous solution; never raises on a failed solve (see `solved`)."""
        solver = self._osqp._solver
        solver.solve()
        info = solver.info
        status = info.status
        return QPResult(
            x=solver.solution.x,
            status=status,
            iterations=int(info.iter),
            solved=status == "solved",
            polished=info.status_polish == 1,
        )
