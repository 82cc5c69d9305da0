"""Time the per-step tracking QP by stage on a 46-DOF, 70 kg humanoid with 8 foot contact points.

    uv run python bench/bench_qp.py [--steps 2000] [--repeats 3] [--case case1] [--form condensed]
        [--qp NAME|FILE.toml]

Stages: Pinocchio terms (M, h, J, dJ, point kinematics), QP assembly (contacts, costs, constraint
blocks), solve (the preset's backend, OSQP or DAQP: update in place + warm-started solve, relaxed
retries), recovery (OSQP's solution put onto its active set, forces, torques, residuals) and
integration. The default preset solves with DAQP; `--qp osqp` with OSQP (`--form full` needs it:
the full form's torques have no cost, which DAQP cannot take). The character stands and sways its
upper body and pelvis (a reference that is not physically consistent, so the QP has to work).
Target: <= 0.35 ms/step. Each stage is timed per step; the figures are the best over the repeats
of the per-run medians (the machine's load varies), next to the time of one tiny numpy call on this
machine for comparison.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np
import pinocchio as pin
from machine import machine_line

from foot_contact_physics.core.contact_cases import ContactPoint, build_layout, load_case
from foot_contact_physics.core.integrate import semi_implicit_euler
from foot_contact_physics.core.tracking_qp import JointAccelBounds, TrackingQP, load_qp_settings

ANKLE_HEIGHT = 0.08  # [m]
TOE, HEEL, HALF_WIDTH = 0.20, -0.05, 0.045  # foot plate in the ankle frame [m]


def _composite(*axes: str) -> pin.JointModel:
    joint = pin.JointModelComposite()
    for a in axes:
        joint.addJoint({"x": pin.JointModelRX(), "y": pin.JointModelRY(), "z": pin.JointModelRZ()}[a])
    return joint


def build_humanoid() -> tuple[pin.Model, dict[str, int], np.ndarray]:
    """46 DOF: free root; hips, chest, head, collars, shoulders, wrists 3; back, neck 2; knees, ankles,
    elbows 1. All frames world-aligned at the neutral pose (x forward, z up). Returns the model, the
    end-effector frames by role and the velocity indices of knees and elbows."""
    model = pin.Model()

    def body(parent, joint, name, offset, mass, length):
        jid = model.addJoint(parent, joint, pin.SE3(np.eye(3), np.asarray(offset, float)), name)
        com = np.array([0.0, 0.0, -length / 2]) if length < 0 else np.array([0.0, 0.0, length / 2])
        inertia = pin.Inertia.FromCylinder(mass, 0.05, abs(length) or 0.1)
        model.appendBodyToJoint(jid, pin.Inertia(mass, com, inertia.inertia), pin.SE3.Identity())
        model.addJointFrame(jid)
        return jid

    hip_z = 2 * 0.42 + ANKLE_HEIGHT + 0.05
    root = body(0, pin.JointModelFreeFlyer(), "root", [0, 0, 0], 10.0, 0.15)
    ends = {}
    hinges = []
    for side, y in (("left", 1.0), ("right", -1.0)):
        hip = body(root, pin.JointModelSpherical(), f"{side}_hip", [0, 0.09 * y, -0.05], 8.0, -0.42)
        knee = body(hip, pin.JointModelRY(), f"{side}_knee", [0, 0, -0.42], 3.5, -0.42)
        body(knee, pin.JointModelRY(), f"{side}_ankle", [0, 0, -0.42], 1.2, -0.05)
        ends[f"{side}_foot"] = model.getFrameId(f"{side}_ankle")
        hinges.append(knee)
    back = body(root, _composite("x", "y"), "lower_back", [0, 0, 0.1], 8.0, 0.2)
    chest = body(back, pin.JointModelSpherical(), "chest", [0, 0, 0.2], 15.0, 0.3)
    neck = body(chest, _composite("x", "y"), "neck", [0, 0, 0.3], 1.0, 0.1)
    body(neck, pin.JointModelSpherical(), "head", [0, 0, 0.1], 5.0, 0.2)
    ends["head"] = model.getFrameId("head")
    for side, y in (("left", 1.0), ("right", -1.0)):
        collar = body(chest, pin.JointModelSpherical(), f"{side}_collar", [0, 0.03 * y, 0.25], 0.8, 0.0)
        shoulder = body(collar, pin.JointModelSpherical(), f"{side}_shoulder", [0, 0.15 * y, 0], 2.0, -0.28)
        elbow = body(shoulder, pin.JointModelRY(), f"{side}_elbow", [0, 0, -0.28], 1.3, -0.26)
        body(elbow, pin.JointModelSpherical(), f"{side}_wrist", [0, 0, -0.26], 0.5, -0.08)
        hinges.append(elbow)
    model.lowerPositionLimit[:7] = -1.0
    model.upperPositionLimit[:7] = 1.0
    model.referenceConfigurations["standing"] = _standing(model, hip_z)
    return model, ends, np.array([model.idx_vs[j] for j in hinges])


def _standing(model: pin.Model, hip_z: float) -> np.ndarray:
    q = pin.neutral(model)
    q[2] = hip_z
    return q


def foot_points(model: pin.Model, spacing: float = 0.05) -> list[ContactPoint]:
    """Per foot: 4 contact corners, toe, heel and boundary samples every `spacing` [m]."""
    points = []
    corners = np.array([[HEEL, -HALF_WIDTH], [TOE, -HALF_WIDTH], [TOE, HALF_WIDTH], [HEEL, HALF_WIDTH]])
    for side in ("left", "right"):
        j = model.getJointId(f"{side}_ankle")
        for i, (x, y) in enumerate(corners):
            points.append(ContactPoint(j, [x, y, -ANKLE_HEIGHT], f"{side}_corner{i}", side, "contact"))
        points.append(ContactPoint(j, [TOE, 0, -ANKLE_HEIGHT], f"{side}_toe", side, "toe"))
        points.append(ContactPoint(j, [HEEL, 0, -ANKLE_HEIGHT], f"{side}_heel", side, "heel"))
        for e in range(4):
            a, b = corners[e], corners[(e + 1) % 4]
            n = max(1, round(np.linalg.norm(b - a) / spacing))
            for t in np.arange(n) / n:
                x, y = a + t * (b - a)
                name = f"{side}_edge{e}_{t:.2f}"
                points.append(ContactPoint(j, [x, y, -ANKLE_HEIGHT], name, side, "boundary"))
    return points


def sway_reference(model: pin.Model, q0: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """q_r, v_r, a_r at time t [s]: chest, arms and pelvis height oscillate at 0.5-1 Hz."""
    q_r, v_r, a_r = q0.copy(), np.zeros(model.nv), np.zeros(model.nv)
    w = 2 * np.pi * 0.5
    for name, axis, amp in (("lower_back", 0, 0.15), ("left_elbow", 0, 0.6), ("right_elbow", 0, -0.6)):
        iq, iv = model.idx_qs[model.getJointId(name)] + axis, model.idx_vs[model.getJointId(name)] + axis
        q_r[iq] += amp * np.sin(w * t)
        v_r[iv] += amp * w * np.cos(w * t)
        a_r[iv] -= amp * w * w * np.sin(w * t)
    q_r[2] += 0.02 * np.sin(2 * w * t)
    v_r[2] += 0.02 * 2 * w * np.cos(2 * w * t)
    a_r[2] -= 0.02 * 4 * w * w * np.sin(2 * w * t)
    return q_r, v_r, a_r


def run(
    steps: int, case: str, form: str, dt: float, preset: str = "default"
) -> dict[str, np.ndarray | float]:
    """One simulated run with the QP preset `preset`; per-step stage times [ms] and solver figures."""
    model, ends, hinges = build_humanoid()
    points = foot_points(model)
    layout = build_layout(points, load_case(case))
    settings = dataclasses.replace(load_qp_settings(preset), form=form)
    bounds = JointAccelBounds(hinges, np.full(len(hinges), -300.0), np.full(len(hinges), 300.0))
    qp = TrackingQP(model, layout, settings, ends, bounds)
    q0 = model.referenceConfigurations["standing"]
    q, v = q0.copy(), np.zeros(model.nv)
    active = np.ones(len(points), dtype=bool)
    qp.reset(q, v, active)
    stages = np.zeros((steps, 5))
    iters, solved, relaxed, eom, viol = [], 0, 0, [], []
    clock = time.perf_counter
    for k in range(steps):
        q_r, v_r, a_r = sway_reference(model, q0, k * dt)
        t0 = clock()
        qp.compute_terms(q, v)
        t1 = clock()
        qp.assemble(q, v, q_r, v_r, a_r, active, dt)
        t2 = clock()
        res, rel, it = qp.solve_qp()
        t3 = clock()
        out = qp.recover(q, v, res, rel, it)
        t4 = clock()
        q, v = semi_implicit_euler(model, q, v, out.qdd, dt)
        t5 = clock()
        stages[k] = (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4)
        iters.append(out.iterations)
        solved += out.solved
        relaxed += bool(out.relaxed)
        eom.append(out.eom_residual)
        viol.append(out.cone_violation)
    return {
        "stages": stages[steps // 10 :] * 1e3,
        "iters": np.array(iters),
        "solved": solved,
        "relaxed": relaxed,
        "eom": max(eom),
        "viol": max(viol),
        "drift": float(np.linalg.norm(q[:2] - q0[:2])),
        "sizes": (layout.n_rows, qp.n, qp.m, qp.P_pattern.nnz, qp.A_pattern.nnz),
    }


def numpy_call_us() -> float:
    """[us] of one tiny numpy ufunc call here: the unit most of the step's Python work is made of."""
    a, b = np.ones(3), np.ones(3)
    best = np.inf
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(20000):
            np.add(a, b)
        best = min(best, (time.perf_counter() - t0) / 20000 * 1e6)
    return best


def report(steps: int, repeats: int, case: str, form: str, dt: float, preset: str = "default") -> None:
    runs = [run(steps, case, form, dt, preset) for _ in range(repeats)]
    rows, n, m, nnz_p, nnz_a = runs[0]["sizes"]
    print(machine_line())
    print(
        f"46-DOF humanoid, 8 contact points, {rows} cone rows ({case}), form={form}, QP preset {preset}: "
        f"QP n={n} m={m} nnz(P)={nnz_p} nnz(A)={nnz_a}; {steps} steps of {dt * 1e3:.2f} ms, {repeats} runs"
    )
    backend = load_qp_settings(preset).solver.backend.upper()
    names = ("pinocchio terms", "QP assembly", f"solve ({backend})", "recovery", "integration")
    medians = np.array([np.median(r["stages"], axis=0) for r in runs])  # (repeats, stages)
    means = np.array([r["stages"].mean(axis=0) for r in runs])
    best = int(np.argmin(medians.sum(1)))
    print(f"{'stage':18s} {'median ms':>10s} {'mean ms':>9s}   (best run; all runs' medians)")
    for i, name in enumerate(names):
        spread = " ".join(f"{x:.4f}" for x in medians[:, i])
        print(f"{name:18s} {medians[best, i]:10.4f} {means[best, i]:9.4f}   ({spread})")
    total = medians[best].sum()
    print(f"{'total':18s} {total:10.4f} {means[best].sum():9.4f}   -> {1e3 / means[best].sum():.0f} steps/s")
    r = runs[best]
    it = r["iters"]
    print(
        f"{backend} iterations: median {np.median(it):.0f}, mean {it.mean():.1f}, max {it.max()}; "
        f"solved {r['solved']}/{steps}, relaxed {r['relaxed']}/{steps}"
    )
    print(f"EoM residual (relative) max {r['eom']:.1e}; cone rows: worst l_c - row qdd {r['viol']:.2e} m/s^2")
    print(f"root drift after {steps * dt:.1f} s: {r['drift'] * 1e3:.1f} mm")
    print(f"one tiny numpy call here: {numpy_call_us():.2f} us")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--case", default="case1")
    parser.add_argument("--form", default="condensed", choices=("condensed", "full"))
    parser.add_argument("--dt", type=float, default=1 / 120)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--qp", default="default", help="QP preset: a name in presets/qp or a .toml file")
    args = parser.parse_args()
    report(args.steps, args.repeats, args.case, args.form, args.dt, args.qp)


if __name__ == "__main__":
    main()
