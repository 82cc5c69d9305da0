"""A QP solver behind one small interface, for a QP solved again and again with a fixed sparsity pattern.

    minimise 1/2 x^T P x + q^T x   subject to   l <= A x <= u

`P` is given by its upper triangle. After `setup`, only values change (`update`), and the next
`solve` warm-starts from the previous one. Two backends (`make_solver`, by `SolverSettings.backend`):
- OSQP (`QPSolver`, the default): ADMM on the sparse matrices; keeps its symbolic factorisation.
  Rows hold to about its tolerances, so a caller that needs them exact polishes the solution.
- DAQP (`DAQPSolver`): a dual active-set method on dense matrices (P positive definite). The QP is
  turned into a least-distance problem with LAPACK (P = R^T R, v = R x + R^-T q, rows A R^-1 v),
  which DAQP solves exactly on its active set; it keeps that set from one solve to the next. Where
  P's pattern ends in a diagonal block (the tracking QP's forces and balance variables), only the
  leading block is factored.
`FixedPattern` turns a dense buffer into the CSC values of a fixed pattern, keeping structural zeros
as explicit entries.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp
from scipy.linalg import lapack

INFINITY = 1e30  # OSQP's infinity: bounds beyond it are clipped to it


@dataclass(frozen=True)
class SolverSettings:
    """The backend ("osqp" or "daqp") and its settings that matter here; see presets/qp/default.toml."""

    backend: str = "osqp"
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
    # DAQP: primal feasibility tolerance of its rows and its iteration limit
    primal_tol: float = 1e-9
    iter_limit: int = 1000


@dataclass
class QPResult:
    """x (n,), the solver's status string, iterations, whether it is `solved` and whether OSQP's polish
    succeeded; `exact`: the rows a solution touches hold to round-off (an active-set solution)."""

    x: np.ndarray
    status: str
    iterations: int
    solved: bool
    polished: bool
    exact: bool = False
    fallback: bool = False  # solved by the fallback solver (OSQP) after the first one failed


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

    dense = False  # `update` takes the values of the fixed patterns (Px, Ax)

    def __init__(self, settings: SolverSettings | None = None) -> None:
        self.settings = settings or SolverSettings()
        self._osqp: osqp.OSQP | None = None

    @property
    def is_set_up(self) -> bool:
        return self._osqp is not None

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


# DAQP's exit flags (daqp.h) as status strings; 1 is the only one taken as solved
_DAQP_STATUS = {
    1: "solved",
    2: "solved soft",
    -1: "primal infeasible",
    -2: "cycling",
    -3: "unbounded",
    -4: "iteration limit",
    -5: "non-convex",
    -6: "initial point infeasible",
}
_EQUALITY = np.int32(5)  # DAQP's sense flags: an equality row is active and immutable


class DAQPSolver:
    """DAQP with the interface of `QPSolver` (dense buffers behind the fixed patterns)."""

    dense = True  # `update` also takes the dense matrices themselves (P, A), read where they are

    def __init__(self, settings: SolverSettings | None = None) -> None:
        import daqp  # an optional dependency (the `daqp` group): imported only when chosen

        self._daqp = daqp
        self.settings = settings or SolverSettings(backend="daqp")
        self._model = None

    def setup(self, P: sp.csc_matrix, q: np.ndarray, A: sp.csc_matrix, l: np.ndarray, u: np.ndarray) -> None:
        """Fix the patterns (P upper triangle) and first values."""
        n = P.shape[0]
        self._P = np.zeros((n, n))  # upper triangle only: dpotrf reads no more
        self._A = np.zeros(A.shape)
        self._p_flat = _csc_flat(P)
        self._a_flat = _csc_flat(A)
        self._P.put(self._p_flat, P.data)
        self._A.put(self._a_flat, A.data)
        # columns from `_k` on hold only their diagonal entry: R is diagonal there
        counts = np.diff(P.indptr)
        first_row = P.indices[np.minimum(P.indptr[:-1], len(P.indices) - 1)]
        only_diagonal = (counts == 1) & (first_row == np.arange(n))
        self._k = int(n - np.argmin(only_diagonal[::-1])) if not only_diagonal.all() else 0
        self._q = np.array(q, dtype=float)
        self._l, self._u = np.maximum(l, -INFINITY), np.minimum(u, INFINITY)
        self._model = None

    def update(
        self,
        *,
        Px: np.ndarray | None = None,
        Ax: np.ndarray | None = None,
        q: np.ndarray | None = None,
        l: np.ndarray | None = None,
        u: np.ndarray | None = None,
        P: np.ndarray | None = None,
        A: np.ndarray | None = None,
    ) -> None:
        """New values in the fixed patterns (Px, Ax in CSC order), or whole dense matrices P (its
        upper triangle is read) and A, held by reference until the next update; new vectors; None
        keeps."""
        if P is not None:
            self._P = P
        if A is not None:
            self._A = A
        if Px is not None:
            self._P.put(self._p_flat, Px)
        if Ax is not None:
            self._A.put(self._a_flat, Ax)
        if q is not None:
            self._q[:] = q
        if l is not None:
            self._l = np.maximum(l, -INFINITY)
        if u is not None:
            self._u = np.minimum(u, INFINITY)

    def solve(self) -> QPResult:
        """Solve as a least-distance problem, from the last active set; never raises on a failure."""
        n, k = len(self._q), self._k
        r, info = lapack.dpotrf(self._P[:k, :k], lower=0, clean=1)
        diagonal = self._P.diagonal()[k:]
        if info != 0 or not np.all(diagonal > 0):  # P not positive definite: the transform needs it
            return QPResult(np.full(n, np.nan), "non-convex", 0, False, False)
        inverse = lapack.dtrtri(r, lower=0)[0]  # R^-1 of the leading block (small: products are cheap)
        scale = 1.0 / np.sqrt(diagonal)  # R^-1 of the diagonal rest
        m = np.empty_like(self._A)  # A R^-1
        np.matmul(self._A[:, :k], inverse, out=m[:, :k])
        np.multiply(self._A[:, k:], scale, out=m[:, k:])
        w = np.empty(n)  # R^-T q
        np.matmul(self._q[:k], inverse, out=w[:k])
        np.multiply(self._q[k:], scale, out=w[k:])
        shift = m @ w
        upper, lower = self._u + shift, self._l + shift
        equal = self._l == self._u
        if self._model is None:
            model = self._daqp.Model()
            sense = np.where(equal, _EQUALITY, np.int32(0)).astype(np.int32)
            flag = model.setup(np.eye(n), np.zeros(n), m, upper, lower, sense)[0]
            if flag < 0:  # e.g. a row whose lower bound exceeds its upper one
                return QPResult(np.full(n, np.nan), _status(flag), 0, False, False)
            s = self.settings
            model.settings = {"primal_tol": s.primal_tol, "iter_limit": s.iter_limit}
            self._model, self._equal = model, equal
        else:
            # the sense flags only when the equalities change: without them DAQP starts from the
            # last solve's active set
            changed = not np.array_equal(equal, self._equal)
            sense = np.where(equal, _EQUALITY, np.int32(0)).astype(np.int32) if changed else None
            flag = self._model.update(A=m, bupper=upper, blower=lower, sense=sense)
            self._equal = equal
            if flag < 0:
                self._model = None  # set up afresh next time
                return QPResult(np.full(n, np.nan), _status(flag), 0, False, False)
        v, _, flag, info = self._model.solve()
        v -= w
        x = np.empty(n)
        np.matmul(inverse, v[:k], out=x[:k])
        np.multiply(v[k:], scale, out=x[k:])
        solved = int(flag) == 1
        return QPResult(x, _status(flag), int(info["iterations"]), solved, False, exact=solved)


def _status(flag: int) -> str:
    return _DAQP_STATUS.get(int(flag), f"daqp exit flag {int(flag)}")


def make_solver(settings: SolverSettings) -> QPSolver | DAQPSolver:
    """The backend `settings.backend` names."""
    if settings.backend == "daqp":
        return DAQPSolver(settings)
    return QPSolver(settings)


def _csc_flat(matrix: sp.csc_matrix) -> np.ndarray:
    """Flat C-order indices into the dense matrix of a CSC matrix's stored entries, in their order."""
    rows = matrix.indices
    cols = np.repeat(np.arange(matrix.shape[1]), np.diff(matrix.indptr))
    return rows.astype(np.int64) * matrix.shape[1] + cols
