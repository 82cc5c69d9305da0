"""The per-step tracking QP (core/tracking_qp.py) on Pinocchio's sample humanoid, checked against
quantities computed independently with Pinocchio frames: equations of motion, friction pyramids,
velocity-cone rows, force bounds, joint acceleration bounds."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest
from bench_qp import run

from foot_contact_physics.core.cones import friction_pyramid, velocity_cone_normals
from foot_contact_physics.core.contact_cases import ContactPoint, build_layout, load_case
from foot_contact_physics.core.integrate import semi_implicit_euler, substep_frame
from foot_contact_physics.core.tracking_qp import JointAccelBounds, TrackingQP, load_qp_settings

DT = 1.0 / 240.0
ROOT_Z = 2.2  # the sample humanoid's soles touch z = 0 at this root height
ANKLES = {"right": "rleg_wrist2_joint", "left": "lleg_wrist2_joint"}
KNEES = ("rleg_elbow_joint", "lleg_elbow_joint")
KNEE_BOUND = 40.0  # [rad/s^2]


class Stand:
    """Sample humanoid standing on 10 x 23 cm foot plates given in the world at the start pose."""

    def __init__(self) -> None:
        self.model = pin.buildSampleModelHumanoid()
        self.q0 = pin.neutral(self.model)
        self.q0[2] = ROOT_Z
        data = self.model.createData()
        pin.forwardKinematics(self.model, data, self.q0)
        self.points: list[ContactPoint] = []
        for foot, name in ANKLES.items():
            joint = self.model.getJointId(name)
            o = data.oMi[joint]

            def add(x, y, kind, label, o=o, joint=joint, foot=foot):
                world = np.array([x, o.translation[1] + y, 0.0])
                self.points.append(ContactPoint(joint, o.actInv(world), f"{foot}_{label}", foot, kind))

            for i, (x, y) in enumerate([(-0.08, -0.05), (0.15, -0.05), (0.15, 0.05), (-0.08, 0.05)]):
                add(x, y, "contact", f"c{i}")
            add(0.15, 0.0, "toe", "toe")
            add(-0.08, 0.0, "heel", "heel")
            for i, x in enumerate(np.linspace(-0.08, 0.15, 6)):
                for y in (-0.05, 0.05):
                    add(x, y, "boundary", f"b{i}{'l' if y > 0 else 'r'}")
        self.knee_v = np.array([self.model.idx_vs[self.model.getJointId(k)] for k in KNEES])
        self.end_effectors = {
            "right_foot": self.model.getFrameId(ANKLES["right"]),
            "left_foot": self.model.getFrameId(ANKLES["left"]),
            "head": self.model.getFrameId("head2_joint"),
        }

    def qp(self, case: str = "case1", bounds: JointAccelBounds | None = None, **settings) -> TrackingQP:
        layout = build_layout(self.points, load_case(case))
        s = dataclasses.replace(load_qp_settings(), **settings)
        bounds = bounds or JointAccelBounds(self.knee_v, np.full(2, -KNEE_BOUND), np.full(2, KNEE_BOUND))
        return TrackingQP(self.model, layout, s, self.end_effectors, bounds)

    def reference(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The start pose with chest and right arm swaying sideways at 1 Hz and the pelvis bobbing
        5 mm; each offset is amp (1 - cos wt), so the reference starts at rest in the start pose.
        (The sample humanoid is 3 m tall on 23 cm feet: a forward arm swing tips it over, and
        keeping balance is the planner's job, not the QP's.)"""
        m, q = self.model, self.q0.copy()
        v, a = np.zeros(m.nv), np.zeros(m.nv)
        w = 2 * np.pi
        sway = (("chest1_joint", 0, 0.05), ("rarm_shoulder1_joint", 0, 0.2))
        for name, axis, amp in (*sway, ("root_joint", 2, 0.005)):
            j = m.getJointId(name)
            q[m.idx_qs[j] + axis] += amp * (1 - np.cos(w * t))
            v[m.idx_vs[j] + axis] += amp * w * np.sin(w * t)
            a[m.idx_vs[j] + axis] += amp * w * w * np.cos(w * t)
        return q, v, a


@pytest.fixture(scope="module")
def stand() -> Stand:
    return Stand()


class Checker:
    """Independent Pinocchio computations: frames at every layout point of a model copy."""

    def __init__(self, stand: Stand, qp: TrackingQP) -> None:
        self.model = pin.Model(stand.model)
        c = qp.contacts
        self.frames = [
            self.model.addFrame(
                pin.Frame(f"pt{i}", int(j), 0, pin.SE3(np.eye(3), loc), pin.FrameType.OP_FRAME)
            )
            for i, (j, loc) in enumerate(zip(c.joints, c.local, strict=True))
        ]
        self.data = self.model.createData()
        self.qp = qp

    def jacobians(self, q, v):
        m, d = self.model, self.data
        pin.forwardKinematics(m, d, q, v, np.zeros(m.nv))
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        lwa = pin.LOCAL_WORLD_ALIGNED
        J = np.array([pin.getFrameJacobian(m, d, f, lwa)[:3] for f in self.frames])
        acc0 = np.array([pin.getFrameClassicalAcceleration(m, d, f, lwa).linear for f in self.frames])
        pos = np.array([d.oMf[f].translation for f in self.frames])
        return J, acc0, pos, J @ v

    def eom_residual(self, q, v, out) -> float:
        m, d = self.model, self.data
        M = pin.crba(m, d, q)
        M = np.triu(M) + np.triu(M, 1).T
        h = pin.nonLinearEffects(m, d, q, v)
        J = self.jacobians(q, v)[0][: len(out.forces)]
        jtf = np.einsum("pcv,pc->v", J, out.forces)
        res = M @ out.qdd + h - np.concatenate([np.zeros(6), out.tau]) - jtf
        return np.linalg.norm(res) / max(np.linalg.norm(h), np.linalg.norm(jtf), 1.0)


def _run(stand: Stand, qp: TrackingQP, steps: int, schedule=None, check=None):
    q, v = stand.q0.copy(), np.zeros(stand.model.nv)
    active = np.ones(len(stand.points), dtype=bool)
    qp.reset(q, v, active)
    outs = []
    for k in range(steps):
        if schedule is not None:
            active = schedule(k)
        q_r, v_r, a_r = stand.reference(k * DT)
        out = qp.step(q, v, q_r, v_r, a_r, active, DT)
        if check is not None:
            check(k, q, v, out, active)
        outs.append(out)
        q, v = semi_implicit_euler(stand.model, q, v, out.qdd, DT)
    return outs, q, v


def _physics_check(stand: Stand, qp: TrackingQP, chk: Checker):
    """A per-step check for `_run`: the equations of motion, pyramids, cone rows and bounds hold."""
    mu = qp.contacts.layout.case.mu

    def check(k, q, v, out, active):
        assert out.solved and not out.relaxed, (k, out.status)
        assert chk.eom_residual(q, v, out) < 1e-6
        assert out.eom_residual < 1e-6
        assert (out.lam >= -1e-8).all()
        f = out.forces
        assert (f[:, 2] >= -1e-8).all()
        assert (np.linalg.norm(f[:, :2], axis=1) <= mu * f[:, 2] + 1e-8).all()
        c = qp.contacts
        assert (c.cone_rows @ out.qdd >= c.cone_lower - 1e-6).all()
        knee = out.qdd[stand.knee_v]
        assert (np.abs(knee) <= KNEE_BOUND + 1e-9).all()
        assert (out.lam <= c.force_upper + 1e-9).all()

    return check


def test_every_step_meets_the_physics_and_the_contact_model(stand):
    qp = stand.qp()
    chk = Checker(stand, qp)
    outs, q, v = _run(stand, qp, 240, check=_physics_check(stand, qp, chk))
    # it stands: the soles neither slide nor sink, the ground carries the weight on average
    moved = chk.jacobians(q, v)[2] - chk.jacobians(stand.q0, np.zeros(stand.model.nv))[2]
    assert np.abs(moved[:, :2]).max() < 1e-3 and moved[:, 2].min() > -1e-3
    weight = pin.computeTotalMass(stand.model) * 9.81
    assert abs(np.mean([o.forces[:, 2].sum() for o in outs]) - weight) < 0.05 * weight
    assert np.linalg.norm(q[:2] - stand.q0[:2]) < 0.05


def test_cone_rows_and_bounds_are_the_papers(stand):
    """Rows V^T J qdd >= l_c - V^T dJ v - dV^T J v, l_c = -kp V^T (p - anchor) - kd V^T v (eq. 4)."""
    qp = stand.qp()
    chk = Checker(stand, qp)
    lay, case = qp.contacts.layout, qp.contacts.layout.case
    n_force = len(lay.force_points)

    def check(k, q, v, out, active):
        if k % 20:
            return
        J, acc0, pos, vel = chk.jacobians(q, v)
        c = qp.contacts
        toe, heel = c.toe_point, c.heel_point
        f, df = pos[toe, :2] - pos[heel, :2], vel[toe, :2] - vel[heel, :2]
        yaw = np.arctan2(f[:, 1], f[:, 0])
        yaw_rate = (f[:, 0] * df[:, 1] - f[:, 1] * df[:, 0]) / (f * f).sum(1)
        r = 0
        for s, site in enumerate(lay.sites):
            V = velocity_cone_normals(site.opening_deg, site.sides, yaw[site.foot])
            h = 1e-6
            dV = (velocity_cone_normals(site.opening_deg, site.sides, yaw[site.foot] + h) - V) / h
            dV *= yaw_rate[site.foot]
            i = n_force + s
            rows = V @ J[i]
            lower = (
                -case.stiffness * V @ (pos[i] - qp.contacts.anchor[r])
                - case.damping * V @ vel[i]
                - V @ acc0[i]
                - dV @ vel[i]
            )
            np.testing.assert_allclose(c.cone_rows[r : r + len(V)], rows, atol=1e-9)
            np.testing.assert_allclose(c.cone_lower[r : r + len(V)], lower, atol=1e-4)
            r += len(V)
        assert r == c.n_rows
        # friction generators: the pyramid L(mu) turned with the foot, at their points
        k = case.friction_sides
        for i, foot in enumerate(lay.force_foot):
            L = friction_pyramid(case.mu, k, yaw[foot])
            np.testing.assert_allclose(c.gen_dirs[i * k : (i + 1) * k], L.T, atol=1e-12)
        np.testing.assert_allclose(c.gen_rows, np.einsum("gc,gcv->gv", c.gen_dirs, J[c.gen_point]), atol=1e-9)

    _run(stand, qp, 81, check=check)


def test_contact_switched_off_ramps_its_forces_to_zero(stand):
    qp = stand.qp()
    chk = Checker(stand, qp)
    right = np.array([p.foot == "right" for p in stand.points])
    off_at = 40
    ramp = qp.settings.limits.ramp_off
    right_force = right[qp.contacts.layout.force_points]

    def schedule(k):
        return ~right if k >= off_at else np.ones(len(stand.points), dtype=bool)

    def check(k, q, v, out, active):
        assert out.solved
        assert chk.eom_residual(q, v, out) < 1e-6
        lam = out.lam.reshape(len(right_force), -1)[right_force]
        if k >= off_at:
            remaining = max(0.0, 1.0 - (k - off_at + 1) * DT / ramp)
            assert (lam <= remaining * qp.contacts.max_force + 1e-9).all()
        if (k - off_at + 1) * DT >= ramp:
            assert np.abs(out.forces[right_force]).max() < 1e-9

    outs, _, _ = _run(stand, qp, off_at + int(ramp / DT) + 10, schedule=schedule, check=check)
    assert outs[off_at - 1].forces[right_force, 2].sum() > 10.0  # it carried weight before


def test_the_full_form_asks_for_osqp(stand):
    with pytest.raises(ValueError, match="DAQP needs a positive definite"):
        stand.qp(form="full")


def test_an_infeasible_step_is_retried_without_the_cones(stand):
    legs = np.arange(6, 18)
    qp = stand.qp(bounds=JointAccelBounds(legs, np.full(len(legs), -1e-3), np.full(len(legs), 1e-3)))
    contact = np.array([p.kind == "contact" for p in stand.points])
    q, v = stand.q0.copy(), np.zeros(stand.model.nv)
    # no contact forces allowed, legs locked: the body falls, yet the cones forbid the soles to sink
    qp.reset(q, v, ~contact)
    out = qp.step(q, v, *stand.reference(0.0), ~contact, DT)
    assert out.relaxed == ("velocity_cones",)
    assert out.solved
    np.testing.assert_allclose(out.qdd[2], -9.81, atol=0.1)  # falls freely
    assert np.abs(out.forces).max() == 0.0


def test_full_form_solves_the_same_problem(stand):
    osqp = load_qp_settings("osqp").solver  # DAQP needs a cost on every variable: the torques have none
    cond, full = stand.qp(solver=osqp), stand.qp(form="full", solver=osqp)
    chk = Checker(stand, full)
    (o1, _, _), (o2, _, _) = _run(stand, cond, 30), _run(stand, full, 30)
    q, v = stand.q0.copy(), np.zeros(stand.model.nv)
    assert chk.eom_residual(q, v, o2[0]) < 1e-6
    for a, b in zip(o1, o2, strict=True):
        assert b.solved
        assert np.linalg.norm(a.qdd - b.qdd) < 0.05 * (1.0 + np.linalg.norm(a.qdd))


@pytest.mark.parametrize("case", ["case2", "case3", "case4"])
def test_other_cases_stand_too(stand, case):
    qp = stand.qp(case)
    outs, _, _ = _run(stand, qp, 60)
    assert all(o.solved and not o.relaxed for o in outs)
    assert max(o.cone_violation for o in outs) <= 1e-6
    assert max(o.eom_residual for o in outs) < 1e-6


@pytest.mark.parametrize("case", ["case1", "case2", "case3", "case4"])
def test_points_touching_the_ground_count_as_active(stand, case):
    """Both feet pitched 10 degrees toes-up about their heel edge: the heel rows are on the ground
    and the toe rows about 4 cm up. `touching` flags exactly the layout points within the case's
    touch tolerance (heights from Pinocchio frames, every point of the layout, not only the ones
    the case puts cones on), and a step with every point off in the schedule pushes from the
    touching ones only when asked to."""
    qp = stand.qp(case)
    lay = qp.contacts.layout
    tol = lay.case.touch_tolerance
    heel_x = -0.08
    pivot = pin.SE3(np.eye(3), np.array([heel_x, 0.0, 0.0]))
    pitch = pin.SE3(pin.rpy.rpyToMatrix(0.0, -np.radians(10.0), 0.0), np.zeros(3))
    root = pivot * pitch * pivot.inverse() * pin.XYZQUATToSE3(stand.q0[:7])
    q = stand.q0.copy()
    q[:7] = pin.SE3ToXYZQUAT(root)
    v = np.zeros(stand.model.nv)
    data = stand.model.createData()
    pin.forwardKinematics(stand.model, data, q)
    height = np.array([data.oMi[p.joint].act(p.local)[2] for p in lay.points])
    expected = height < tol
    assert 0 < expected.sum() < len(expected)  # some points down, some up
    assert height[~expected].min() > tol + 0.002  # none near the threshold
    off = np.zeros(len(lay.points), dtype=bool)
    qp.reset(q, v, off)
    qp.compute_terms(q, v)
    np.testing.assert_array_equal(qp.contacts.touching(qp.kin), expected)
    qp.reset(q, v, off)
    assert np.abs(qp.step(q, v, q, v, v, off, DT).forces).max() == 0.0
    qp.reset(q, v, off)
    pushed = np.abs(qp.step(q, v, q, v, v, off, DT, touching=True).forces[:, 2])
    down = expected[lay.force_points]
    assert pushed[down].sum() > 1.0 and pushed[~down].max() == 0.0


def test_semi_implicit_euler_on_the_manifold(stand):
    m = stand.model
    rng = np.random.default_rng(0)
    q = pin.randomConfiguration(m, -np.ones(m.nq), np.ones(m.nq))
    v, a = rng.normal(size=m.nv), rng.normal(size=m.nv)
    q1, v1 = semi_implicit_euler(m, q, v, a, 0.01)
    np.testing.assert_allclose(v1, v + 0.01 * a)
    np.testing.assert_allclose(pin.difference(m, q, q1), 0.01 * v1, atol=1e-12)
    assert abs(np.linalg.norm(q1[3:7]) - 1.0) < 1e-12
    _, vf = substep_frame(m, q, v, lambda q_, v_, i: a, 0.04, 4)
    np.testing.assert_allclose(vf, v + 0.04 * a)


def test_a_pivot_cone_holds_while_its_foot_stands_rolled_on_an_edge(stand):
    """Rolled 15 degrees about its outer edge, the left foot's toe and heel hull centroids rise above
    the touch tolerance while that edge stays on the ground: the pivot cones keep their rows (the
    foot still stands, so it must not slide), while the lifted inner edge's half-spaces have none."""
    qp = stand.qp()
    lay, tol = qp.contacts.layout, qp.contacts.layout.case.touch_tolerance
    data = stand.model.createData()
    pin.forwardKinematics(stand.model, data, stand.q0)
    left, right = (data.oMi[stand.model.getJointId(ANKLES[s])].translation[1] for s in ("left", "right"))
    outward = np.sign(left - right)
    hinge = pin.SE3(pin.rpy.rpyToMatrix(-outward * np.radians(15.0), 0.0, 0.0), np.zeros(3))
    edge = pin.SE3(np.eye(3), np.array([0.0, left + outward * 0.05, 0.0]))
    root = edge * hinge * edge.inverse() * pin.XYZQUATToSE3(stand.q0[:7])
    q = stand.q0.copy()
    q[:7] = pin.SE3ToXYZQUAT(root)
    v = np.zeros(stand.model.nv)
    active = np.ones(len(stand.points), dtype=bool)
    qp.reset(q, v, active)
    qp.step(q, v, q, v, v, active, DT)
    height = qp.kin.motion[:, 2]
    n_force = len(lay.force_points)
    for s, site in enumerate(lay.sites):
        rows = qp.contacts.cone_lower[lay.row_site == s]
        if site.name in ("left_toe", "left_heel"):
            assert height[n_force + s] > tol + 0.005  # the centroid is off the ground ...
            assert np.isfinite(rows).all()  # ... and its cone holds
        elif site.name.startswith("left_b") and outward * (qp.kin.motion[n_force + s, 1] - left) < 0:
            assert height[n_force + s] > tol and np.isinf(rows).all()  # the inner edge is lifted


CENTROIDAL = {"com_weight": 10.0, "com_kp": 50.0, "com_kd": 14.0, "angular_weight": 100.0, "angular_kd": 10.0}


def _momentum_errors(stand: Stand, centroidal: dict) -> tuple[np.ndarray, np.ndarray]:
    """Per step, |a_com - a_d| [m/s^2] and |Ldot - Ldot_d| / m [m^2/s^2] of the QP's result against
    the targets of the centroidal terms (presets/qp/default.toml), both from Pinocchio at (q, v,
    qdd); the physics checks hold at every step."""
    ce = CENTROIDAL
    qp = stand.qp(centroidal=centroidal)
    chk = Checker(stand, qp)
    physics = _physics_check(stand, qp, chk)
    m, d, dr = stand.model, stand.model.createData(), stand.model.createData()
    mass = pin.computeTotalMass(m)
    com_err, ang_err = [], []

    def check(k, q, v, out, active):
        physics(k, q, v, out, active)
        q_r, v_r, a_r = stand.reference(k * DT)
        pin.centerOfMass(m, d, q, v, out.qdd)
        pin.centerOfMass(m, dr, q_r, v_r, a_r)
        # Newton for the whole body: the forces make the centre of mass's acceleration
        assert np.allclose(out.forces.sum(axis=0) / mass + m.gravity.linear, d.acom[0], atol=1e-6)
        want = dr.acom[0] + ce["com_kp"] * (dr.com[0] - d.com[0]) + ce["com_kd"] * (dr.vcom[0] - d.vcom[0])
        com_err.append(np.linalg.norm(d.acom[0] - want))
        rate = pin.computeCentroidalMomentumTimeVariation(m, d, q, v, out.qdd).angular
        h = pin.computeCentroidalMomentum(m, d, q, v).angular
        ref = pin.computeCentroidalMomentumTimeVariation(m, dr, q_r, v_r, a_r)
        target = ref.angular + ce["angular_kd"] * (dr.hg.angular - h)
        ang_err.append(np.linalg.norm(rate - target) / mass)

    _run(stand, qp, 120, check=check)
    return np.array(com_err), np.array(ang_err)


def test_the_centroidal_terms_steer_the_momentum_and_keep_the_physics(stand):
    """On by default (com 30, angular 300), off in the paper's objective (presets/qp/paper.toml);
    the centre of mass's acceleration and the angular momentum's rate come closer to their targets
    (the reference's, with feedback) the more they weigh, while every step stays physical."""
    default, paper = load_qp_settings().centroidal, load_qp_settings("paper").centroidal
    assert (default["com_weight"], default["angular_weight"]) == (30.0, 300.0)
    assert paper["com_weight"] == paper["angular_weight"] == 0.0
    com, ang = [], []
    for w in (0.0, 10.0, 100.0):
        com.append(_momentum_errors(stand, {**CENTROIDAL, "com_weight": w, "angular_weight": 0.0})[0].mean())
        ang.append(_momentum_errors(stand, {**CENTROIDAL, "com_weight": 0.0, "angular_weight": w})[1].mean())
    assert com[0] > com[1] > com[2] and com[2] < 0.5 * com[0], com
    assert ang[0] > ang[1] > ang[2] and ang[2] < 0.5 * ang[0], ang


def test_the_balance_terms_leave_the_cost_matrix_sparse(stand):
    """The terms are costs on 3 variables each, tied to the forces by rows of A (y = R lambda), so
    P gains only their diagonal where costs on the forces themselves made its lambda block dense
    (a step 0.54 -> 0.47-0.51 ms in bench/bench_qp.py); A gains the 6 rows."""
    off = stand.qp(centroidal={**CENTROIDAL, "com_weight": 0.0, "angular_weight": 0.0})
    on = stand.qp(centroidal={**CENTROIDAL, "com_weight": 30.0, "angular_weight": 300.0})
    n_lambda = on.contacts.n_lambda
    assert (on.n, on.m) == (off.n + 6, off.m + 6)
    assert on.P_pattern.nnz == off.P_pattern.nnz + 6
    assert on.A_pattern.nnz == off.A_pattern.nnz + 6 * (n_lambda + 1)


def test_heavy_balance_terms_keep_a_standing_body_standing():
    """bench/bench_qp.py's 46-DOF humanoid, swaying on both feet, with the default's balance terms
    (the centre-of-mass term at weight 30): every step is solved and physical, and the body stays
    where it stood. (The exact polish once met nearly dependent rows here with a change of 28 000
    rad/s^2 for misses of 1e-3, and the body flew off; such a polish is now refused.)"""
    assert load_qp_settings().centroidal["com_weight"] == 30.0
    steps = 600
    r = run(steps, "case1", "condensed", 1 / 120, "default")
    assert r["solved"] == steps and r["relaxed"] == 0
    assert r["eom"] < 1e-6
    assert r["viol"] < 0.01  # [m/s^2] cone rows within OSQP's accuracy where the polish is refused
    assert r["drift"] < 0.01  # [m]


def _point_accelerations(stand: Stand, qp: TrackingQP, q, v, qdd) -> np.ndarray:
    """(Pf, 3) world classical accelerations of the layout's force points (Pinocchio frames)."""
    m, d = stand.model, stand.model.createData()
    pin.forwardKinematics(m, d, q, v, qdd)
    out = []
    for i in qp.contacts.layout.force_points:
        point = qp.contacts.layout.points[i]
        at = pin.SE3(np.eye(3), point.local)
        a, w = at.actInv(d.a[point.joint]), at.actInv(d.v[point.joint])
        out.append(d.oMi[point.joint].rotation @ (a.linear + np.cross(w.angular, w.linear)))
    return np.array(out)


@pytest.mark.parametrize("height", [0.008, 0.002])
def test_a_point_that_pushes_from_the_band_brakes_its_slide(stand, height):
    """Both feet 8 mm up (inside the force band, above the 5 mm touch tolerance, where no velocity
    cone holds them) carrying the body, which moves sideways at 0.2 m/s as its reference does: with
    no slip rows the pushing points keep sliding (no acceleration), with them they brake. At 2 mm
    (within the tolerance, where the cones hold the points) the slip rows do not apply."""
    m = stand.model
    q, v = stand.q0.copy(), np.zeros(m.nv)
    q[2] += height
    v[1] = 0.2  # [m/s] sideways (the sample humanoid's root is not turned: its frame is the world's)
    active = np.ones(len(stand.points), dtype=bool)
    sideways = {}
    for weight in (0.0, 20.0):
        qp = stand.qp(slip_weight=weight, slip_kd=30.0)
        qp.reset(q, v, active)
        qp.step(q, v, q, v, np.zeros(m.nv), active, DT)  # pushes: the next step's slip weights
        out = qp.step(q, v, q, v, np.zeros(m.nv), active, DT)
        assert out.solved and out.eom_residual < 1e-6 and out.cone_violation <= 1e-6
        assert out.forces[:, 2].sum() > 0.5 * 9.81 * pin.computeTotalMass(m)  # the feet carry the body
        sideways[weight] = _point_accelerations(stand, qp, q, v, out.qdd)[:, 1]
    if height > 0.005:
        assert np.abs(sideways[0.0]).max() < 0.05
        assert sideways[20.0].max() < -1.0  # [m/s^2] braking, against -30 * 0.2 asked
    else:
        np.testing.assert_allclose(sideways[20.0], sideways[0.0], atol=1e-6)


def _right_foot_height_accel(stand: Stand, lift_weight: float, q: np.ndarray, q_ref: np.ndarray) -> tuple:
    """One step with the right foot off the schedule, at rest: the right ankle's world vertical
    acceleration [m/s^2] the QP gives, and the one its end-effector row asks (kp times the error)."""
    m, nv = stand.model, stand.model.nv
    qp = stand.qp(lift_weight=lift_weight)
    active = np.array([p.foot == "left" for p in stand.points])
    zero = np.zeros(nv)
    qp.reset(q, zero, active)
    out = qp.step(q, zero, q_ref, zero, zero, active, DT)
    d, frame = m.createData(), stand.end_effectors["right_foot"]
    pin.forwardKinematics(m, d, q, zero, out.qdd)
    got = pin.getFrameClassicalAcceleration(m, d, frame, pin.LOCAL_WORLD_ALIGNED).linear[2]
    dr = m.createData()
    pin.framesForwardKinematics(m, d, q)
    pin.framesForwardKinematics(m, dr, q_ref)
    wanted = load_qp_settings().ee_kp * (dr.oMf[frame].translation[2] - d.oMf[frame].translation[2])
    return got, wanted, out


def test_a_swinging_foot_below_its_target_rises_at_the_lift_weight(stand):
    """A swinging foot lower than its target (a body that sinks drags it over the floor) follows its
    height row at `lift_weight` (100 by default) instead of its own weight: its upward acceleration
    comes much nearer the row's. Above its target the row keeps the foot's own weight (it comes
    down softly): the step is the same at any lift weight. Every step stays physical."""
    assert load_qp_settings().lift_weight == 100.0
    m = stand.model
    bent = stand.q0.copy()
    knee = m.idx_qs[m.getJointId(KNEES[0])]  # the right knee
    bent[knee] += 0.5  # the right foot 5-10 cm up and back
    (own, wanted, _), (lifted, same, out) = (
        _right_foot_height_accel(stand, w, stand.q0, bent) for w in (0.0, 100.0)
    )
    assert wanted == same and wanted > 1.0  # the target is above the foot
    assert abs(lifted - wanted) < 0.5 * abs(own - wanted), (own, lifted, wanted)
    assert out.solved and out.eom_residual < 1e-6
    (down_own, _, a), (down_lifted, _, b) = (
        _right_foot_height_accel(stand, w, bent, stand.q0) for w in (0.0, 100.0)
    )
    assert down_own == down_lifted and np.array_equal(a.qdd, b.qdd)


def test_a_swinging_foot_at_its_target_weighs_the_same_a_nanometre_either_side(stand):
    """Every re-sync starts with the feet exactly at their targets, so the weight of a swinging foot's
    height row must not switch there: a step whose target is a hair above the foot and one whose
    target is a hair below give the same accelerations. (The weight used to jump from the foot's own
    to `lift_weight` as the error crossed zero, and round-off decided which: the kick's re-simulated
    frames after a re-sync then differed between two CPUs' BLAS kernels, 7 re-syncs against 11.)"""
    m, nv = stand.model, stand.model.nv
    knee = m.idx_qs[m.getJointId(KNEES[0])]  # the right knee: flexing it raises the right foot
    bent = stand.q0.copy()
    bent[knee] += 0.5  # the right foot 5-10 cm up: swinging
    v_ref = np.zeros(nv)
    v_ref[m.idx_vs[m.getJointId(KNEES[0])]] = 2.0  # and to rise on: its height row matters
    active = np.array([p.foot == "left" for p in stand.points])
    steps = []
    for sign in (1.0, -1.0):
        q_ref = bent.copy()
        q_ref[knee] += sign * 1e-9  # the target a fraction of a nanometre above (below) the foot
        qp = stand.qp()
        qp.reset(bent, np.zeros(nv), active)
        steps.append(qp.step(bent, np.zeros(nv), q_ref, v_ref, np.zeros(nv), active, DT))
    above, below = steps
    assert above.solved and below.solved
    change = np.abs(above.qdd - below.qdd).max()
    assert change < 1e-5 * np.abs(above.qdd).max(), change


def _foot_yaw_acceleration(stand: Stand, spin: float, share: float) -> tuple[float, object]:
    """One step of the standing body whose reference spins about the vertical at `spin` [rad/s] (its
    planted feet with it), with `spin_yaw_share` = share: the right foot's world yaw acceleration
    [rad/s^2] the QP gives, and the step."""
    m, nv = stand.model, stand.model.nv
    v_ref = np.zeros(nv)
    v_ref[5] = spin  # the root's yaw rate (the sample humanoid's root frame is the world's)
    active = np.ones(len(stand.points), dtype=bool)
    qp = stand.qp(spin_yaw_share=share)
    qp.reset(stand.q0, np.zeros(nv), active)
    out = qp.step(stand.q0, np.zeros(nv), stand.q0, v_ref, np.zeros(nv), active, DT)
    d = m.createData()
    pin.forwardKinematics(m, d, stand.q0, np.zeros(nv), out.qdd)
    frame = stand.end_effectors["right_foot"]
    return pin.getFrameClassicalAcceleration(m, d, frame, pin.LOCAL_WORLD_ALIGNED).angular[2], out


def test_a_planted_foot_spun_fast_keeps_only_a_share_of_its_yaw_row(stand):
    """A planted foot whose reference spins faster than `spin_to` (10 rad/s by default) keeps only
    `spin_yaw_share` of its yaw row's weight: the QP turns it much less towards the row's demand.
    Slower than `spin_from` (6 rad/s) the share changes nothing. Every step stays physical."""
    s = load_qp_settings()
    assert (s.spin_from, s.spin_to, s.spin_yaw_share) == (6.0, 10.0, 0.1)
    slow = [_foot_yaw_acceleration(stand, 3.0, share) for share in (1.0, 0.1)]
    assert np.array_equal(slow[0][1].qdd, slow[1][1].qdd)
    (held, a), (light, b) = (_foot_yaw_acceleration(stand, 12.0, share) for share in (1.0, 0.1))
    for out in (a, b):
        assert out.solved and out.eom_residual < 1e-6 and out.cone_violation <= 1e-6
    assert held > 1.0 and abs(light) < 0.5 * held, (held, light)


def test_spin_rates_out_of_order_are_refused(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('based_on = "default"\n[end_effectors]\nspin_from = 10.0\nspin_to = 6.0\n')
    with pytest.raises(ValueError, match="spin_to"):
        load_qp_settings(bad)
