"""The per-step tracking QP (paper section 6, eqs 6-11), solved with OSQP on a fixed pattern.

Variables (condensed form): x = [qdd (nv), lambda / scale (n_lambda)]; the full form appends
tau / torque_scale (nv - 6). Objective (halved):

    w_t |qdd - qdd_d|^2 + w_c |lambda|^2 + sum_k w_k |J_k qdd + dJ_k v - pdd_k,d|^2,
    qdd_d = kp (q_r - q) + kd (v_r - v) + a_r   (q_r - q = pin.difference(q, q_r)),

k over the end effectors (left foot, right foot, head; 6D, world-aligned). Constraints:
root rows of M qdd + h = J_c^T L lambda (all rows with S^T tau in the full form), divided by the
total mass so that they read in m/s^2 like the others; 0 <= lambda <= upper (ramped, see
contact_constraints); velocity-cone rows >= l_c; joint acceleration bounds. OSQP stops at eps ~1e-4,
so a row holds to about 1e-3 m/s^2: the cone rows and joint bounds are tightened by `margin` in the
QP and hold exactly. Torques are recovered after the solve as tau = (RNEA(q, v, qdd) - J_c^T f)[6:],
with the root accelerations first corrected so that the root rows hold exactly.

A step whose QP is not solved is retried without the velocity cones, then without the joint bounds;
`StepResult.relaxed` names what was dropped and `solved` says whether any attempt succeeded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.linalg import lapack

from .contact_cases import ContactLayout
from .contact_constraints import FootContacts, ForceLimits
from .point_kinematics import PointKinematics, Projector, support_columns
from .presets import Field, load_named
from .qp_solver import INFINITY, FixedPattern, QPResult, QPSolver, SolverSettings, make_solver

END_EFFECTOR_ROLES = ("left_foot", "right_foot", "head")
_EPS = float(np.finfo(float).eps)
_POLISH_GAIN = 1e4  # see TrackingQP._onto_active_set
_ONE = np.int32(1)  # geqp3 pivots are 1-based int32: an int32 1 keeps numpy off its slow mixed-type path
# [m] a swinging foot's height row weighs its own weight at its target and `lift_weight` from this far
# below it, linearly between: a switch at the target itself was decided by round-off where a foot is
# exactly there (every re-sync starts so), and sent the re-simulated frames one way or the other
_LIFT_RAMP = 1e-3

QP_SCHEMA = {
    "form": Field(str, choices=("condensed", "full")),
    "tracking": {"weight": Field(float, low=0.0), "kp": Field(float, low=0.0), "kd": Field(float, low=0.0)},
    "end_effectors": {
        **{role: Field(float, low=0.0) for role in END_EFFECTOR_ROLES},
        "kp": Field(float, low=0.0),
        "kd": Field(float, low=0.0),
        "ground_feet": Field(bool),
        "ground_weight": Field(float, low=0.0),
        "lift_weight": Field(float, low=0.0),
        "slip_weight": Field(float, low=0.0),
        "slip_kd": Field(float, low=0.0),
        "spin_from": Field(float, low=0.0),
        "spin_to": Field(float, low=0.0),
        "spin_yaw_share": Field(float, low=0.0, high=1.0),
    },
    "forces": {
        "weight": Field(float, low=0.0),
        "scale": Field(float, low=1e-6),
        "torque_scale": Field(float, low=1e-6),
        "max_body_weights": Field(float, low=0.0),
        "ramp_on": Field(float, low=0.0),
        "ramp_off": Field(float, low=0.0),
        "gap_full": Field(float, low=0.0),
        "gap_zero": Field(float, low=0.0),
    },
    "centroidal": {
        "com_weight": Field(float, low=0.0),
        "com_kp": Field(float, low=0.0),
        "com_kd": Field(float, low=0.0),
        "angular_weight": Field(float, low=0.0),
        "angular_kd": Field(float, low=0.0),
        "supported_com": Field(bool),
        "support_margin": Field(float, low=0.0, high=0.2),
        "com_accel_weight": Field(float, low=0.0),
        "support_angular": Field(float, low=0.0, high=1.0),
        "root_on_path": Field(float, low=0.0, high=1.0),
    },
    "solver": {
        "backend": Field(str, choices=("osqp", "daqp")),
        "primal_tol": Field(float, low=1e-14, high=1e-2),
        "iter_limit": Field(int, low=1),
        "eps_abs": Field(float, low=1e-12, high=1.0),
        "eps_rel": Field(float, low=0.0, high=1.0),
        "max_iter": Field(int, low=1),
        "polish": Field(bool),
        "check_termination": Field(int, low=1),
        "rho": Field(float, low=1e-9),
        "adaptive_rho": Field(bool),
        "adaptive_rho_interval": Field(int, low=1),
        "scaling": Field(int, low=0, high=100),
        "margin": Field(float, low=0.0),
    },
}


@dataclass(frozen=True)
class QPSettings:
    """Weights and gains of the QP (presets/qp/*.toml)."""

    form: str
    weight: float  # w_t
    kp: float  # w_p [1/s^2]
    kd: float  # w_d [1/s]
    ee_weights: dict[str, float]  # role -> w_k
    ee_kp: float  # [1/s^2]
    ee_kd: float  # [1/s]
    ground_feet: bool  # a foot that is down aims its lowest down point at the ground, not at the reference
    ground_weight: float  # weight of that height row (instead of the foot's own weight)
    lift_weight: float  # weight of a swinging foot's height row while it is below its target (0: its own)
    # a force point above the touch tolerance that pushed f (body weights) in the last step costs
    # slip_weight * f * |p_t'' + slip_kd p_t'|^2 (its horizontal motion, world): it may not slide
    slip_weight: float
    slip_kd: float  # [1/s]
    # a foot with points down whose reference spins about the vertical faster than spin_from [rad/s]
    # keeps less of its yaw row's weight, only spin_yaw_share of it from spin_to on: its contacts turn it
    spin_from: float
    spin_to: float
    spin_yaw_share: float
    force_weight: float  # w_c [1/N^2]
    force_scale: float
    torque_scale: float
    margin: float  # [m/s^2, rad/s^2] cone rows and joint bounds are tightened by this in the QP
    limits: ForceLimits
    solver: SolverSettings
    # com_weight, com_kp [1/s^2], com_kd [1/s], angular_weight, angular_kd [1/s], and the COM target's
    # path: supported_com, support_margin [m], com_accel_weight [s^4], support_angular (the share of the
    # reference's angular momentum rate in the path's ZMP; see core/com_path.py), and
    # root_on_path: the share of the path's offset that the pelvis's reference moves with (core/simulate.py)
    centroidal: dict


def load_qp_settings(name_or_path: str | Path = "default") -> QPSettings:
    """Load presets/qp/<name>.toml (or a TOML path) and check it against the schema."""
    d = load_named("qp", name_or_path, QP_SCHEMA)
    tr, ee, fo = d["tracking"], d["end_effectors"], d["forces"]
    if ee["spin_to"] <= ee["spin_from"]:
        raise ValueError(
            f"qp preset {name_or_path!r}: [end_effectors] spin_to ({ee['spin_to']}) must be above "
            f"spin_from ({ee['spin_from']})"
        )
    return QPSettings(
        form=d["form"],
        weight=tr["weight"],
        kp=tr["kp"],
        kd=tr["kd"],
        ee_weights={role: ee[role] for role in END_EFFECTOR_ROLES},
        ee_kp=ee["kp"],
        ee_kd=ee["kd"],
        ground_feet=ee["ground_feet"],
        ground_weight=ee["ground_weight"],
        lift_weight=ee["lift_weight"],
        slip_weight=ee["slip_weight"],
        slip_kd=ee["slip_kd"],
        spin_from=ee["spin_from"],
        spin_to=ee["spin_to"],
        spin_yaw_share=ee["spin_yaw_share"],
        force_weight=fo["weight"],
        force_scale=fo["scale"],
        torque_scale=fo["torque_scale"],
        margin=d["solver"].pop("margin"),
        limits=ForceLimits(
            **{k: fo[k] for k in ("max_body_weights", "ramp_on", "ramp_off", "gap_full", "gap_zero")}
        ),
        solver=SolverSettings(**d["solver"]),
        centroidal=d["centroidal"],
    )


@dataclass(frozen=True)
class JointAccelBounds:
    """low <= qdd[v_index] <= high [rad/s^2], e.g. for knees and elbows (paper 5.2)."""

    v_index: np.ndarray
    low: np.ndarray
    high: np.ndarray


@dataclass
class StepResult:
    """One solved step. Forces and torques are in the world frame / joint space, [N] and [N m]."""

    qdd: np.ndarray  # (nv,)
    tau: np.ndarray  # (nv - 6,) actuated joint torques
    forces: np.ndarray  # (Pf, 3) contact forces at the layout's force points
    lam: np.ndarray  # (n_lambda,) friction-pyramid coefficients [N]
    status: str  # the solver's status of the last attempt
    iterations: int  # solver iterations over all attempts
    solved: bool
    polished: bool  # OSQP's polish succeeded
    fallback: bool  # DAQP failed and OSQP solved the same problem
    relaxed: tuple[str, ...]  # constraint groups dropped to get a solution ("velocity_cones", ...)
    eom_residual: float  # |M qdd + h - S^T tau - J_c^T f| / max(|h|, |J_c^T f|, 1)
    cone_violation: float  # max over active cone rows of l_c - row . qdd [m/s^2] (<= 0 when met)


class TrackingQP:
    """The QP of one character with one contact layout; `reset` once, then `step` every time step."""

    def __init__(
        self,
        model: pin.Model,
        layout: ContactLayout,
        settings: QPSettings,
        end_effectors: dict[str, int],
        accel_bounds: JointAccelBounds | None = None,
        ground: float = 0.0,
    ) -> None:
        if settings.form == "full" and settings.solver.backend == "daqp":
            raise ValueError(
                "the full form leaves the torques without a cost, and DAQP needs a positive definite one: "
                'set [solver] backend = "osqp" with form = "full" (presets/qp/osqp.toml is based on it)'
            )
        unknown = set(end_effectors) - set(END_EFFECTOR_ROLES)
        if unknown:
            raise ValueError(f"unknown end-effector roles {sorted(unknown)}; known: {END_EFFECTOR_ROLES}")
        self.model, self.settings = model, settings
        self.data, self.data_ref = model.createData(), model.createData()
        self._mass = pin.computeTotalMass(model)
        self._eom_scale = 1.0 / self._mass
        self._weight = self._mass * 9.81  # [N]
        self.contacts = c = FootContacts(layout, settings.limits, self._weight, ground)
        roles = [r for r in END_EFFECTOR_ROLES if r in end_effectors]
        self._ee_frames = [end_effectors[r] for r in roles]
        self._ee_sqrt_w = np.sqrt(np.repeat([settings.ee_weights[r] for r in roles], 6))
        n_ee = 6 * len(roles)
        self._ee_jac = np.zeros((2 * n_ee, model.nv))  # J_k, then dJ_k
        self._ee_rows = self._ee_jac[:n_ee]
        self._ee_err, self._ee_ref = np.zeros(n_ee), np.zeros(2 * n_ee)  # ref: velocities, accelerations
        self._ee_vel_ref, self._ee_acc_ref = self._ee_ref[:n_ee], self._ee_ref[n_ee:]
        # per foot end effector: its index and its force points as (index in PointKinematics, where
        # they come first; index among the schedule's points)
        feet = {i: r.removesuffix("_foot") for i, r in enumerate(roles) if r.endswith("_foot")}
        self._ee_feet = [
            (i, [(p, int(j)) for p, j in enumerate(layout.force_points) if layout.points[j].foot == foot])
            for i, foot in feet.items()
        ]
        self._ground_sqrt_w = np.sqrt(settings.ground_weight)
        self._lift_weight = settings.lift_weight
        self.kin = PointKinematics(model, c.joints, c.local)
        self.bounds = accel_bounds or JointAccelBounds(np.zeros(0, int), np.zeros(0), np.zeros(0))
        # the slip rows: each force point (they come first in the kinematics) along world x and y
        n_force = len(layout.force_points)
        self._slip_points = np.repeat(np.arange(n_force), 2)
        self._slip_dirs = np.tile(np.eye(3)[:2], (n_force, 1))
        self._slip: Projector | None = None  # made at `reset`, once the kinematics are there
        self._pushed = np.zeros(n_force)  # [body weights] each force point's push in the last step
        self._layout_problem()
        self.solver = make_solver(settings.solver)
        # DAQP may fail where OSQP does not (cycling on degenerate rows, its iteration limit): the
        # same problem goes to OSQP before any constraint is relaxed
        self._fallback = QPSolver(settings.solver) if settings.solver.backend == "daqp" else None
        # (3, 3) world offsets [m, m/s, m/s^2] of the COM term's target from the reference's COM
        # position, velocity and acceleration (rows); the simulation sets them every step
        self.com_offset = np.zeros((3, 3))

    def _layout_problem(self) -> None:
        """Sizes, row and column blocks, fixed patterns, constant entries."""
        nv, c, s, full = self.model.nv, self.contacts, self.settings, self.settings.form == "full"
        nb = len(self.bounds.v_index)
        self.n_eom = nv if full else 6
        ce, n_tau = s.centroidal, nv - 6 if full else 0
        # the whole-body balance terms cost on 3 variables each, which equal sums over the forces
        # (rows of A): P stays sparse where a cost on the forces themselves made its lambda block dense
        self._momenta = [name for name in ("com", "angular") if ce[f"{name}_weight"] > 0]
        n_y = 3 * len(self._momenta)
        self.n = nv + c.n_lambda + n_tau + n_y
        self.m = self.n_eom + c.n_rows + c.n_lambda + nb + n_y
        self.r_cone = self.n_eom + np.arange(c.n_rows)
        self.r_force = self.n_eom + c.n_rows + np.arange(c.n_lambda)
        self.r_bound = self.n_eom + c.n_rows + c.n_lambda + np.arange(nb)
        self.r_y = self.n_eom + c.n_rows + c.n_lambda + nb + np.arange(n_y)
        self.c_lam = nv + np.arange(c.n_lambda)
        self.c_tau = nv + c.n_lambda + np.arange(n_tau)
        self.c_y = nv + c.n_lambda + n_tau + np.arange(n_y)
        kin = self.kin
        # P: tracking is diagonal, each end effector couples its support; lambda is diagonal
        p_mask = np.zeros((self.n, self.n), dtype=bool)
        p_mask[np.arange(nv), np.arange(nv)] = True
        for f in self._ee_frames:
            cols = support_columns(self.model, self.model.frames[f].parentJoint)
            p_mask[np.ix_(cols, cols)] = True
        p_mask[self.c_lam, self.c_lam] = True
        p_mask[self.c_y, self.c_y] = True
        if s.slip_weight > 0:  # each force point's slip rows couple its body's support
            for j in np.unique(c.joints[: len(self.contacts.layout.force_points)]):
                cols = support_columns(self.model, int(j))
                p_mask[np.ix_(cols, cols)] = True
        self.P_pattern = FixedPattern(p_mask, upper=True)
        self.P = np.zeros((self.n, self.n))
        self.P[self.c_lam, self.c_lam] = s.force_weight * s.force_scale**2
        self.P[self.c_y, self.c_y] = np.repeat([ce[f"{name}_weight"] for name in self._momenta], 3)
        a_mask = np.zeros((self.m, self.n), dtype=bool)
        if full:
            for j in range(1, self.model.njoints):  # M_ij != 0 only when i, j are on one branch
                cols = support_columns(self.model, j)
                a_mask[np.ix_(cols, cols)] = True
            a_mask[:nv, self.c_lam] = (kin.point_mask[c.gen_point] > 0).T
            a_mask[6 + np.arange(nv - 6), self.c_tau] = True
        else:
            a_mask[:6, : nv + c.n_lambda] = True
        a_mask[self.r_cone, :nv] = kin.point_mask[c.row_point] > 0
        a_mask[self.r_force, self.c_lam] = True
        a_mask[self.r_bound, self.bounds.v_index] = True
        a_mask[np.ix_(self.r_y, self.c_lam)] = True
        a_mask[self.r_y, self.c_y] = True
        self.A_pattern = FixedPattern(a_mask)
        self.A = np.zeros((self.m, self.n))
        self.A[self.r_y, self.c_y] = -1.0  # y = (rows of the forces) lambda: l = u = 0
        self.A[self.r_force, self.c_lam] = 1.0
        self.A[self.r_bound, self.bounds.v_index] = 1.0
        self._bound_col = np.full(self.m, -1)  # per row of one variable's bounds that variable, else -1
        self._bound_col[self.r_force] = self.c_lam
        self._bound_col[self.r_bound] = self.bounds.v_index
        self._one_var_row, self._other_row = self._bound_col >= 0, self._bound_col < 0
        self._all_columns = np.ones(self.n, dtype=bool)
        if full:
            self.A[6 + np.arange(nv - 6), self.c_tau] = -s.torque_scale / self._mass
        self.q, self.l, self.u = np.zeros(self.n), np.zeros(self.m), np.zeros(self.m)
        low, high = np.asarray(self.bounds.low, float), np.asarray(self.bounds.high, float)
        mid = (low + high) / 2  # a bound narrower than twice the margin becomes its middle
        self.l[self.r_bound], self.u[self.r_bound] = (
            np.minimum(low + s.margin, mid),
            np.maximum(high - s.margin, mid),
        )
        self.u[self.r_cone] = np.inf
        self._relax_groups = [  # constraint groups relaxed in turn when a solve fails
            (name, rows)
            for name, rows in (("velocity_cones", self.r_cone), ("joint_bounds", self.r_bound))
            if len(rows)
        ]
        self._upper = np.triu(np.ones((nv, nv), dtype=bool))
        self._qdd_diag = self.P.reshape(-1)[: nv * (self.n + 1) : self.n + 1]  # a view: P_ii, i < nv
        # flat indices into A of the root block's lower triangle and of its mirror
        low_r, low_c = np.tril_indices(6, -1)
        self._A_flat = self.A.reshape(-1)  # a view
        self._lower6, self._upper6 = low_r * self.n + low_c, low_c * self.n + low_r
        # the contiguous blocks also as slices, which write faster than index arrays
        self._cone = slice(self.n_eom, self.n_eom + c.n_rows)
        self._force = slice(self.n_eom + c.n_rows, self.n_eom + c.n_rows + c.n_lambda)
        self._lam = slice(nv, nv + c.n_lambda)
        # per balance term its 3 rows of A and 3 columns (y)
        self._y_rows = {name: slice(r, r + 3) for name, r in zip(self._momenta, self.r_y[::3], strict=True)}
        self._y_cols = {name: slice(j, j + 3) for name, j in zip(self._momenta, self.c_y[::3], strict=True)}

    # --- a step in stages (public so that the benchmark can time them) -------------------------

    def reset(self, q: np.ndarray, v: np.ndarray, active: np.ndarray) -> None:
        """Start (or re-sync) at state (q, v) with schedule flags `active` (n_points,) bool."""
        self.compute_terms(q, v)
        self.contacts.reset(self.kin, active)
        self._slip = self.kin.projector(self._slip_points)
        self._pushed[:] = 0.0
        self.assemble(q, v, q, v, np.zeros(self.model.nv), active, 0.0)
        self.solver.setup(
            self.P_pattern.matrix(self.P), self.q, self.A_pattern.matrix(self.A), self.l, self.u
        )

    def step(
        self,
        q: np.ndarray,
        v: np.ndarray,
        q_ref: np.ndarray,
        v_ref: np.ndarray,
        a_ref: np.ndarray,
        active: np.ndarray,
        dt: float,
        touching: bool = False,
    ) -> StepResult:
        """Accelerations, forces and torques at (q, v) tracking the reference; `dt` [s] ramps.
        `touching`: the points at or below the ground (within the case's touch tolerance) count as
        active too, wherever the schedule `active` has them (they may push where they touch)."""
        self.compute_terms(q, v)
        if touching:
            active = active | self.contacts.touching(self.kin)
        self.assemble(q, v, q_ref, v_ref, a_ref, active, dt)
        res, relaxed, iterations = self.solve_qp()
        out = self.recover(q, v, res, relaxed, iterations)
        if out.solved and not out.relaxed and out.cone_violation > 0.0:
            # a cone row missed by more than the margin allowed for (e.g. a foot arriving too fast
            # to stop in one step): solved again without the cones, and reported as relaxed
            res, relaxed, more = self.solve_qp(drop=("velocity_cones",))
            out = self.recover(q, v, res, relaxed, iterations + more)
        np.divide(out.forces[:, 2], self._weight, out=self._pushed)
        return out

    def compute_terms(self, q: np.ndarray, v: np.ndarray) -> None:
        """Pinocchio: M (upper triangle), h = C v + g, world Jacobians and their derivatives."""
        m, d = self.model, self.data
        pin.crba(m, d, q)
        pin.nonLinearEffects(m, d, q, v)
        pin.computeJointJacobiansTimeVariation(m, d, q, v)
        self.kin.update(d, v)

    def assemble(self, q, v, q_ref, v_ref, a_ref, active, dt: float) -> None:
        """Fill the dense buffers P, q, A, l, u (fixed patterns) for this step."""
        nv, s, c, d, A = self.model.nv, self.settings, self.contacts, self.data, self.A
        active = np.asarray(active, dtype=bool)
        c.update(self.kin, active, dt)
        qdd_d = s.kp * pin.difference(self.model, q, q_ref) + s.kd * (v_ref - v) + a_ref
        # costs: 1/2 |E qdd - r|^2 of the end effectors (E = sqrt(w_k) J_k) + w_t/2 |qdd - qdd_d|^2
        pin.forwardKinematics(self.model, self.data_ref, q_ref, v_ref, a_ref)
        E, r = self._end_effector_terms(v, active)
        if s.slip_weight > 0:
            E, r = self._with_slip_rows(E, r)
        # E^T E from two buffers: numpy's syrk path for one (then mirrored) costs more at this size
        np.matmul(E.T, E.copy(), out=self.P[:nv, :nv])
        self._qdd_diag += s.weight
        linear = self.q[:nv]
        np.multiply(qdd_d, -s.weight, out=linear)
        linear -= E.T @ r
        # EoM rows divided by the total mass: accelerations, alike in size to the other rows
        inv_m, e, cone, lam = self._eom_scale, self.n_eom, self._cone, self._lam
        if e == 6:
            np.multiply(d.M[:6], inv_m, out=A[:6, :nv])
            # crba fills the upper triangle only
            self._A_flat.put(self._lower6, self._A_flat.take(self._upper6))
            np.multiply(c.gen_rows[:, :6].T, -s.force_scale * inv_m, out=A[:6, lam])
        else:
            A[:nv, :nv] = np.where(self._upper, d.M, d.M.T) * inv_m
            np.multiply(c.gen_rows.T, -s.force_scale * inv_m, out=A[:nv, lam])
        self.l[:e] = self.u[:e] = d.nle[:e] * -inv_m
        A[cone, :nv] = c.cone_rows
        np.add(c.cone_lower, s.margin, out=self.l[cone])
        np.divide(c.force_upper, s.force_scale, out=self.u[self._force])
        if self._momenta:
            self._centroidal_terms()

    def _with_slip_rows(self, E: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """E and r with the slip rows below them: per force point above the touch tolerance that
        pushed in the last step, sqrt(slip_weight * push) times its horizontal acceleration rows
        (world x, y) and their target -slip_kd times its horizontal velocity. The velocity cones
        hold a point at the floor; one that carries the body from the force band above it would
        otherwise slide freely while it pushes."""
        s, c = self.settings, self.contacts
        n_force = len(self._pushed)
        above = self.kin.motion[:n_force, 2] > c.touch_height
        weight = self._pushed * above  # pushes are >= 0 (the pyramids' generators point up)
        if not weight.any():
            return E, r
        rows, drift = self._slip.project(self._slip_dirs)
        velocity = np.einsum("ij,ij->i", self._slip.motion[:, 4:7], self._slip_dirs)
        sw = np.sqrt(np.repeat(s.slip_weight * weight, 2))
        target = -s.slip_kd * velocity
        return np.vstack([E, rows * sw[:, None]]), np.concatenate([r, sw * (target - drift)])

    def _centroidal_terms(self) -> None:
        """Costs on the centre of mass's acceleration and the angular momentum's rate, both linear in
        the contact forces (Newton and Euler for the whole body, world frame, per unit mass):
        com_weight/2 |sum f / m + g - a_d|^2, a_d = a_r + com_kp (c_r - c) + com_kd (cdot_r - cdot),
        the reference's COM moved by `com_offset` (a path its support can carry, set per step);
        angular_weight/2 |sum (p - c) x f / m - r_d|^2, r_d = (Ldot_r + angular_kd (L_r - L)) / m,
        L about the centre of mass. Each is a cost on 3 variables y and 3 rows y = R lambda of A.
        They let the body keep its balance against the joints' tracking (the reference's momentum is
        not always one that its contacts can make)."""
        m, d, dr, s, c = self.model, self.data, self.data_ref, self.settings, self.contacts
        ce, k, A, lam = s.centroidal, s.force_scale / self._mass, self.A, self._lam
        level = pin.KinematicLevel
        pin.centerOfMass(m, d, level.VELOCITY, False)  # compute_terms ran the kinematics at (q, v)
        pin.centerOfMass(m, dr, level.ACCELERATION, False)  # assemble ran them at the reference's
        if "com" in self._y_rows:
            np.multiply(c.gen_dirs.T, k, out=A[self._y_rows["com"], lam])  # sum f / m of x
            off = self.com_offset
            want = dr.acom[0] + off[2]
            want += ce["com_kp"] * (dr.com[0] + off[0] - d.com[0])
            want += ce["com_kd"] * (dr.vcom[0] + off[1] - d.vcom[0])
            want -= m.gravity.linear
            self.q[self._y_cols["com"]] = want * -ce["com_weight"]
        if "angular" in self._y_rows:
            arm = self.kin.position[c.gen_point] - d.com[0]  # (n_lambda, 3)
            u = c.gen_dirs
            out = A[self._y_rows["angular"], lam]  # torque about the COM / m of x: (arm x u)^T k
            np.multiply(arm[:, 1], u[:, 2], out=out[0])
            out[0] -= arm[:, 2] * u[:, 1]
            np.multiply(arm[:, 2], u[:, 0], out=out[1])
            out[1] -= arm[:, 0] * u[:, 2]
            np.multiply(arm[:, 0], u[:, 1], out=out[2])
            out[2] -= arm[:, 1] * u[:, 0]
            out *= k
            pin.computeCentroidalMomentum(m, d)
            pin.computeCentroidalMomentumTimeVariation(m, dr)
            want = (dr.dhg.angular + ce["angular_kd"] * (dr.hg.angular - d.hg.angular)) / self._mass
            self.q[self._y_cols["angular"]] = want * -ce["angular_weight"]

    def _end_effector_terms(self, v, active) -> tuple[np.ndarray, np.ndarray]:
        """Weighted rows sqrt(w) J_k (6K, nv) and targets sqrt(w) (pdd_k,d - dJ_k v) (6K,).

        Per end effector 6 rows, world-aligned at the frame: linear then angular. The error of the
        orientation is log3(R_ref R^T), in the world frame [rad]. With `ground_feet`, a foot with
        points down aims its height so that its lowest down point is on the ground (at rest there):
        mocap feet float and sink, and a foot that hovers cannot push. With `lift_weight`, a foot with
        no point down that is lower than its target rises to it at that weight (a swinging foot that
        the body drags low scuffs the floor), and comes down at its own (a soft landing).
        """
        m, d, dr, s = self.model, self.data, self.data_ref, self.settings
        if not self._ee_frames:
            return self._ee_rows, self._ee_err  # (0, nv), (0,)
        err, vel_ref, acc_ref = self._ee_err, self._ee_vel_ref, self._ee_acc_ref
        lwa = pin.LOCAL_WORLD_ALIGNED
        jacobians, rates, errors, velocities, accelerations = [], [], [], [], []
        for f in self._ee_frames:
            now, target = pin.updateFramePlacement(m, d, f), pin.updateFramePlacement(m, dr, f)
            jacobians.append(pin.getFrameJacobian(m, d, f, lwa))
            rates.append(pin.getFrameJacobianTimeVariation(m, d, f, lwa))
            errors += (target.translation - now.translation, pin.log3(target.rotation @ now.rotation.T))
            velocities.append(pin.getFrameVelocity(m, dr, f, lwa).vector)
            accelerations.append(pin.getFrameClassicalAcceleration(m, dr, f, lwa).vector)
        # one concatenation into each buffer costs less than a slice assignment per frame and term
        np.concatenate(jacobians + rates, out=self._ee_jac)
        np.concatenate(errors, out=err)
        np.concatenate(velocities + accelerations, out=self._ee_ref)
        sw = self._ee_sqrt_w.copy()
        if s.spin_yaw_share < 1.0:
            self._spinning_feet_rows(active, vel_ref, sw)
        if s.ground_feet or s.lift_weight > 0:
            self._foot_height_rows(active, err, vel_ref, acc_ref, sw)
        jv, n = self._ee_jac @ v, len(err)
        vel, drift = jv[:n], jv[n:]  # J_k v, dJ_k v
        a_des = acc_ref + s.ee_kp * err + s.ee_kd * (vel_ref - vel)
        return self._ee_rows * sw[:, None], sw * (a_des - drift)

    def _spinning_feet_rows(self, active, vel_ref, sqrt_w) -> None:
        """The yaw rows of the planted feet: a foot with force points down whose reference turns
        about the world vertical faster than `spin_from` [rad/s] keeps less of its yaw row's weight,
        linearly down to the share `spin_yaw_share` at `spin_to` and above. A kick's stance foot
        spins at up to 19 rad/s; held to its yaw at full weight, the QP lifts it off the floor to turn
        it (a foot blocked from its target costs more in one step than losing its support), and its
        contacts, not the row, should turn it."""
        s = self.settings
        down = active.tolist()
        for i, pairs in self._ee_feet:
            if any(down[source] for _, source in pairs):
                fast = (abs(vel_ref[6 * i + 5]) - s.spin_from) / (s.spin_to - s.spin_from)
                if fast > 0.0:
                    sqrt_w[6 * i + 5] *= math.sqrt(1.0 - min(fast, 1.0) * (1.0 - s.spin_yaw_share))

    def _foot_height_rows(self, active, err, vel_ref, acc_ref, sqrt_w) -> None:
        """The height rows of the foot end effectors: with `ground_feet`, a foot with force points
        down aims its lowest down point at the ground, at rest (weight `ground_weight`); a foot with
        none down that is below its target (err > 0) weighs up to `lift_weight` (when above 0), all of it
        from `_LIFT_RAMP` below."""
        s = self.settings
        height, down = self.kin.motion[:, 2].tolist(), active.tolist()
        for i, pairs in self._ee_feet:
            z = 6 * i + 2
            heights = [height[p] for p, source in pairs if down[source]]
            if heights:
                if s.ground_feet:
                    err[z] = self.contacts.ground - min(heights)
                    vel_ref[z] = acc_ref[z] = 0.0
                    sqrt_w[z] = self._ground_sqrt_w
            elif s.lift_weight > 0 and err[z] > 0:
                own = sqrt_w[z] * sqrt_w[z]
                sqrt_w[z] = math.sqrt(own + min(err[z] / _LIFT_RAMP, 1.0) * (self._lift_weight - own))

    def solve_qp(self, drop: tuple[str, ...] = ()) -> tuple[QPResult, tuple[str, ...], int]:
        """Update OSQP in place and solve; retry relaxed (cones, then joint bounds) on failure. The
        groups named in `drop` are relaxed from the start."""
        groups = self._relax_groups
        l, u = self.l.copy(), self.u.copy()
        self._bounds_used = (l, u)
        relaxed = tuple(name for name, _ in groups if name in drop) if drop else ()
        for name, rows in groups:
            if name in relaxed:
                l[rows], u[rows] = -INFINITY, INFINITY
        if self.solver.dense:  # the buffers as they are: no values to gather and scatter again
            self.solver.update(P=self.P, A=self.A, q=self.q, l=l, u=u)
        else:
            self.solver.update(
                Px=self.P_pattern.values(self.P), Ax=self.A_pattern.values(self.A), q=self.q, l=l, u=u
            )
        res = self._solved_or_fallback(l, u)
        iterations = res.iterations
        for name, rows in groups:
            if res.solved or name in relaxed:
                continue
            l[rows], u[rows] = -INFINITY, INFINITY
            self.solver.update(l=l, u=u)
            res = self._solved_or_fallback(l, u)
            iterations += res.iterations
            relaxed += (name,)
        return res, relaxed, iterations

    def _solved_or_fallback(self, l: np.ndarray, u: np.ndarray) -> QPResult:
        """The solver's result; if it failed and there is a fallback (OSQP behind DAQP), the fallback's
        on the same problem, marked as such (its iterations added)."""
        res = self.solver.solve()
        if res.solved or self._fallback is None:
            return res
        fallback = self._fallback
        if not fallback.is_set_up:  # set up on the first failure: most clips never need it
            fallback.setup(self.P_pattern.matrix(self.P), self.q, self.A_pattern.matrix(self.A), l, u)
        else:
            fallback.update(
                Px=self.P_pattern.values(self.P), Ax=self.A_pattern.values(self.A), q=self.q, l=l, u=u
            )
        backup = fallback.solve()
        if not backup.solved:
            return res
        status = f"{backup.status} by OSQP (DAQP: {res.status})"
        return QPResult(
            backup.x, status, res.iterations + backup.iterations, True, backup.polished, fallback=True
        )

    def _onto_active_set(self, x: np.ndarray, l: np.ndarray, u: np.ndarray, rounds: int = 3) -> np.ndarray:
        """OSQP meets the rows to about eps: move x by the least change that puts it exactly on the
        rows it touches or crosses (equalities, and inequalities within `tol` of a bound), so that
        the equations of motion, the cones and lambda >= 0 hold to round-off. A cheap exact polish.
        x is kept as OSQP gave it (its misses are what the QP's margin is for) when a change is more
        than _POLISH_GAIN times the misses it mends, which comes from nearly dependent rows
        (measured: at most ~400 on the shared clips, 2.6e7 where it threw a standing body up at
        28 000 rad/s^2), or when the rounds end missing the rows by more than OSQP did."""
        A, tol, col = self.A, 1e-6, self._bound_col
        start = x
        near_l, near_u = l + tol, u - tol
        for _ in range(rounds):
            ax = A @ x
            low = ax < near_l
            touched = low | (ax > near_u)
            gap = np.where(low, l, u)
            gap -= ax
            worst = np.abs(gap[touched])
            if not len(worst) or np.maximum.reduce(worst) < 1e-10:
                break
            # a touched bound row fixes its variable's change, which the least change has to make
            # anyway; the other rows (the root's equalities always among them) are met on the rest;
            # `compress` selects rows and columns faster than boolean indexing
            fixed, rows = touched & self._one_var_row, touched & self._other_row
            step, free = np.zeros(self.n), self._all_columns.copy()
            fixed_cols = col[fixed]
            step[fixed_cols] = gap[fixed]
            free[fixed_cols] = False
            a = A.compress(rows, axis=0)
            step[free] = _min_norm_solution(a.compress(free, axis=1), gap[rows] - a @ step)
            if np.maximum.reduce(np.abs(step)) > _POLISH_GAIN * np.maximum.reduce(worst):
                return start
            x = x + step
        else:
            return x if _miss(A @ x, l, u) <= _miss(A @ start, l, u) else start
        return x

    def recover(self, q, v, res: QPResult, relaxed: tuple[str, ...], iterations: int) -> StepResult:
        """Forces from lambda, root accelerations that meet the root rows exactly, torques by RNEA."""
        nv, s, c, d = self.model.nv, self.settings, self.contacts, self.data
        x = res.x if np.isfinite(res.x).all() else np.zeros(self.n)  # OSQP returns nan when infeasible
        if res.solved and not res.exact:
            x = self._onto_active_set(x, *self._bounds_used)
        qdd = x[:nv].copy()
        lam = np.minimum(np.maximum(x[self._lam] * s.force_scale, 0.0), c.force_upper)
        gen_force = lam @ c.gen_rows  # J_c^T f
        # Newton steps on the root rows with RNEA as the truth: crba's M and RNEA can differ by
        # ~1e-5 relative (measured on the CMU rig), which one step with M alone would leave behind.
        # Each step cuts the residual by ~1e-5: stepped (at most 3 times) until below 1e-12 of `scale`.
        scale = max(math.sqrt(d.nle @ d.nle), math.sqrt(gen_force @ gen_force), 1.0)
        root_chol = None  # of M_rr (crba's upper triangle), factored at the first step (most take none)
        for newton in range(4):
            tau_full = pin.rnea(self.model, d, q, v, qdd) - gen_force
            residual = math.sqrt(tau_full[:6] @ tau_full[:6]) / scale
            if residual < 1e-12 or newton == 3:
                break
            if root_chol is None:
                root_chol = lapack.dpotrf(d.M[:6, :6])[0]
            qdd[:6] -= lapack.dpotrs(root_chol, tau_full[:6])[0]
        violation = float(np.maximum.reduce(c.cone_lower - c.cone_rows @ qdd, initial=-np.inf))  # off: -inf
        return StepResult(
            qdd=qdd,
            tau=tau_full[6:],
            forces=c.forces(lam),
            lam=lam,
            status=res.status,
            iterations=iterations,
            solved=res.solved,
            polished=res.polished,
            fallback=res.fallback,
            relaxed=relaxed,
            eom_residual=residual,
            cone_violation=violation,
        )


def _miss(ax: np.ndarray, l: np.ndarray, u: np.ndarray) -> float:
    """How far the row values ax lie outside [l, u] at most (0 inside)."""
    return max(float(np.maximum.reduce(l - ax)), float(np.maximum.reduce(ax - u)), 0.0)


def _min_norm_solution(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The least-norm x with a x = b on a largest independent set of a's rows (a: m x n, any
    rank; the other rows hold when b is consistent). By QR with column pivoting of a^T (LAPACK
    geqp3, n x m): a^T P = Q R, so the first r pivoted rows are a_r = R_r^T Q_r^T and x = Q_r z
    with R_r^T z = b_r. ~15 us on the ~15 x 78 systems of a step, where gelsy took ~55. A C-ordered `a`
    is overwritten (it is factored in place)."""
    m, n = a.shape
    qr, piv, tau, _, info = lapack.dgeqp3(a.T, overwrite_a=1)
    if info < 0:
        raise ValueError(f"illegal value in argument {-info} of geqp3")
    diag = np.abs(qr.diagonal())
    rank = int(np.count_nonzero(diag > abs(qr[0, 0]) * max(m, n) * _EPS))
    x = np.zeros((n, 1))
    if rank == 0:
        return x[:, 0]
    x[:rank, 0] = lapack.dtrtrs(qr[:rank, :rank], b.take(piv[:rank] - _ONE), trans=1)[0]
    return lapack.dormqr("L", "N", qr[:, :rank], tau[:rank], x, 1, overwrite_c=1)[0][:, 0]
