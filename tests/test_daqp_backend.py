"""The tracking QP's DAQP backend (core/qp_solver.py) against OSQP, on plain QPs and on the QP of a step."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
from bench_qp import build_humanoid, foot_points, sway_reference
from conftest import MOCAP_DIR

from foot_contact_physics.core.contact_cases import build_layout, load_case
from foot_contact_physics.core.integrate import semi_implicit_euler
from foot_contact_physics.core.qp_solver import (
    DAQPSolver,
    FixedPattern,
    QPSolver,
    SolverSettings,
    make_solver,
)
from foot_contact_physics.core.tracking_qp import JointAccelBounds, TrackingQP, load_qp_settings


def random_qp(rng: np.random.Generator, n: int = 12, m: int = 15):
    """A convex QP whose P is a dense block then a diagonal one, with equality and one-sided rows."""
    block = rng.standard_normal((5, 5))
    P = np.diag(rng.uniform(0.5, 2.0, n))
    P[:5, :5] += block @ block.T
    A = rng.standard_normal((m, n)) * (rng.uniform(size=(m, n)) < 0.5)
    x0 = rng.standard_normal(n)
    l, u = A @ x0 - rng.uniform(0.0, 1.0, m), A @ x0 + rng.uniform(0.0, 1.0, m)
    l[:3] = u[:3] = A[:3] @ x0  # equalities
    u[3:6] = np.inf  # one-sided
    return P, rng.standard_normal(n), A, l, u


def solve_with(solver, P, q, A, l, u):
    solver.setup(sp.csc_matrix(np.triu(P)), q, sp.csc_matrix(A), l, u)
    return solver.solve()


def test_daqp_solves_qps_as_osqp_does_and_meets_its_rows_exactly():
    rng = np.random.default_rng(4)
    tight = SolverSettings(eps_abs=1e-10, eps_rel=1e-10, max_iter=100000, polish=True)
    for _ in range(20):
        P, q, A, l, u = random_qp(rng)
        exact = solve_with(DAQPSolver(), P, q, A, l, u)
        reference = solve_with(QPSolver(tight), P, q, A, l, u)
        assert exact.solved and exact.exact and reference.solved
        np.testing.assert_allclose(exact.x, reference.x, atol=1e-6)
        ax = A @ exact.x
        assert np.all(ax >= l - 1e-9) and np.all(ax <= u + 1e-9)
        np.testing.assert_allclose(ax[:3], l[:3], atol=1e-10)  # equalities to round-off


def test_daqp_updates_values_in_place_and_reports_an_infeasible_qp():
    rng = np.random.default_rng(5)
    P, q, A, l, u = random_qp(rng)
    solver = DAQPSolver()
    first = solve_with(solver, P, q, A, l, u)
    P2, q2 = P * 1.5, q - 1.0
    pattern_p, pattern_a = FixedPattern(np.triu(P) != 0, upper=True), FixedPattern(A != 0)
    solver.update(Px=pattern_p.values(np.triu(P2)), Ax=pattern_a.values(2.0 * A), q=q2, l=2.0 * l, u=2.0 * u)
    again = solver.solve()
    fresh = solve_with(DAQPSolver(), P2, q2, 2.0 * A, 2.0 * l, 2.0 * u)
    assert first.solved and again.solved
    np.testing.assert_allclose(again.x, fresh.x, atol=1e-9)
    bad_l = l.copy()
    bad_l[6], u[6] = 1.0, -1.0  # l > u
    infeasible = solve_with(DAQPSolver(), P, q, A, bad_l, u)
    assert not infeasible.solved and not infeasible.exact


def test_the_backend_is_a_preset_choice():
    assert isinstance(make_solver(load_qp_settings("default").solver), DAQPSolver)
    assert isinstance(make_solver(load_qp_settings("osqp").solver), QPSolver)


def test_a_daqp_step_meets_every_row_without_the_polish():
    """The benchmark's swaying humanoid on 8 foot points, 600 steps with DAQP: every step solved
    unrelaxed, the cone rows and joint bounds met to 1e-8 with no projection onto the active set,
    lambda >= 0, and the equation of motion to round-off; the accelerations within 1e-3 of OSQP's at
    tight tolerances (the shipped 1e-4 leaves it up to 0.13 m/s^2 off, then polished onto the rows)."""
    model, ends, hinges = build_humanoid()
    points = foot_points(model)
    layout = build_layout(points, load_case("case1"))
    bounds = JointAccelBounds(hinges, np.full(len(hinges), -300.0), np.full(len(hinges), 300.0))
    plain = load_qp_settings("osqp")
    tight = dataclasses.replace(plain.solver, eps_abs=1e-9, eps_rel=1e-9, max_iter=100000)
    settings = (load_qp_settings("default"), dataclasses.replace(plain, solver=tight))
    qps = [TrackingQP(model, layout, s, ends, bounds) for s in settings]
    q0 = model.referenceConfigurations["standing"]
    q, v = q0.copy(), np.zeros(model.nv)
    active = np.ones(len(points), dtype=bool)
    for qp in qps:
        qp.reset(q, v, active)
    dt = 1.0 / 120
    for k in range(600):
        q_r, v_r, a_r = sway_reference(model, q0, k * dt)
        exact, approximate = (qp.step(q, v, q_r, v_r, a_r, active, dt) for qp in qps)
        assert exact.solved and not exact.relaxed
        assert exact.cone_violation <= 1e-8 and exact.eom_residual < 1e-10
        assert exact.lam.min() >= 0.0
        low, high = bounds.low - 1e-8, bounds.high + 1e-8
        assert np.all(exact.qdd[hinges] >= low) and np.all(exact.qdd[hinges] <= high)
        assert np.abs(exact.qdd - approximate.qdd).max() < 1e-3
        q, v = semi_implicit_euler(model, q, v, exact.qdd, dt)


@pytest.mark.skipif(not (MOCAP_DIR / "bandai_1_walk_normal_001.bvh").exists(), reason="shared mocap absent")
def test_daqp_cleans_a_walk_as_osqp_does(tmp_path: Path):
    """The Bandai walk's first 60 frames: no relaxed step, every cone row met, no re-sync, and the
    same simulated motion as OSQP's to within a millimetre at every joint (before the feet are
    settled, which reads the forces against thresholds: tests/test_foot_settle.py)."""
    from foot_contact_physics.addon.action_io import read_motion
    from foot_contact_physics.addon.scene_import import load_armature
    from foot_contact_physics.core.pipeline import CleanSettings, clean_motion

    motion = read_motion(load_armature(MOCAP_DIR / "bandai_1_walk_normal_001.bvh"))
    results = [
        clean_motion(motion, CleanSettings(simulation=name, frames=(1, 60))) for name in ("default", "osqp")
    ]
    exact, approximate = results
    report = exact.report(metrics=False)
    assert report["relaxed_frames"] == {} and report["resynced_frames"] == []
    assert report["max_cone_violation"] <= 0.0 and report["max_eom_residual"] < 1e-10
    diff = exact.simulation.q - approximate.simulation.q
    assert np.abs(diff[:, :3]).max() < 1e-3 and np.abs(diff[:, 7:]).max() < 1e-2  # metres, radians


def test_a_step_daqp_fails_goes_to_osqp_before_any_constraint_is_relaxed(tmp_path: Path):
    """With DAQP held to one iteration, the steps that need more are solved by OSQP on the same
    problem: none is relaxed, their cone rows and the equation of motion hold as OSQP's always do
    (polished onto the active set), and the frames are listed in the report."""
    from foot_contact_physics.core.pipeline import CleanSettings, clean_motion
    from foot_contact_physics.core.procedural_walk import procedural_walk

    qp = tmp_path / "one_iteration.toml"
    qp.write_text('based_on = "default"\n[solver]\niter_limit = 1\n')
    simulation = tmp_path / "simulation.toml"
    simulation.write_text(f'based_on = "default"\nqp = "{qp}"\n')
    result = clean_motion(procedural_walk(seconds=1.0), CleanSettings(simulation=str(simulation)))
    report = result.report(metrics=False)
    assert report["fallback_frames"] and report["relaxed_frames"] == {} and report["failed_frames"] == []
    assert report["max_cone_violation"] <= 0.0 and report["max_eom_residual"] < 1e-6
    plain = clean_motion(procedural_walk(seconds=1.0), CleanSettings()).report(metrics=False)
    assert plain["fallback_frames"] == []
