"""Timing helpers of the benches: the machine's reference workload, medians of repeated calls.

This VM's speed varies from day to day (and within a day) by up to 2x for the same code: every
bench prints :func:`reference_workload` first, the median time of one ``crba + nonLinearEffects +
computeJointJacobians + forwardKinematics`` on the kneed model at a fixed state (us), so that
timings of different days are read against it (compare ratios measured in one run).
"""

from __future__ import annotations

import time
import timeit
from typing import Callable

import numpy as np


def reference_workload(repeats: int = 20000) -> float:
    """us, the median over 20 batches of one crba + nonLinearEffects + computeJointJacobians +
    forwardKinematics on the kneed model at a fixed state (the machine's speed, for comparison)."""
    import pinocchio as pin

    from biped.dynamics.model import load_model

    bm = load_model("kneed")
    model, data = bm.model, bm.create_data()
    rng = np.random.default_rng(0)
    q, v = rng.uniform(-0.3, 0.3, bm.nv), rng.uniform(-1.0, 1.0, bm.nv)
    z = np.zeros(bm.nv)
    batches = []
    for _ in range(20):
        t0 = time.perf_counter()
        for _ in range(repeats // 20):
            pin.crba(model, data, q)
            pin.nonLinearEffects(model, data, q, v)
            pin.computeJointJacobians(model, data, q)
            pin.forwardKinematics(model, data, q, v, z)
        batches.append((time.perf_counter() - t0) / (repeats // 20) * 1e6)
    return float(np.median(batches))


def median_us(fn: Callable[[], object], repeat: int = 7, number: int = 200) -> float:
    """us per call, the median of ``repeat`` batches of ``number`` calls."""
    times = timeit.repeat(fn, repeat=repeat, number=number)
    return 1e6 * float(np.median(times)) / number


def forward_dynamics_before(bm, data, q, v, tau, cset):
    """(qdd, lambda) by the implementation before the compiled solver (phase.PhaseSolver), kept to
    time the two in one run: a new KKT matrix per call, the set's rows looked up by name."""
    import pinocchio as pin

    from biped.dynamics.constraints import constraint_drift, constraint_jacobian
    from biped.dynamics.phase import solve_small

    model = bm.model
    M = pin.crba(model, data, q)
    h = pin.nonLinearEffects(model, data, q, v)
    rhs = tau + bm.spring_force(q, v) - h
    pin.computeJointJacobians(model, data, q)
    pin.forwardKinematics(model, data, q, v, np.zeros(bm.nv))
    pin.updateFramePlacements(model, data)
    J = constraint_jacobian(bm, data, cset)
    gamma = constraint_drift(bm, data, cset)
    n, m = M.shape[0], J.shape[0]
    K = np.zeros((n + m, n + m))
    K[:n, :n], K[:n, n:], K[n:, :n] = M, J.T, J
    sol = solve_small(K, np.concatenate([rhs, -gamma]))
    if not np.all(np.isfinite(sol)):
        raise ValueError("KKT solution is not finite")
    return sol[:n], -sol[n:]


def impact_map_before(bm, data, q, v_minus, cset):
    """(v+, Lambda, kinetic energies) by the implementation before PhaseSolver.impact (numpy's solve
    on a new KKT matrix), kept to time the two in one run."""
    import pinocchio as pin

    from biped.dynamics.constraints import jacobian_at

    M = pin.crba(bm.model, data, q)
    J = jacobian_at(bm, data, q, cset)
    n, m = bm.nv, cset.rows
    K = np.zeros((n + m, n + m))
    K[:n, :n], K[:n, n:], K[n:, :n] = M, J.T, J
    sol = np.linalg.solve(K, np.concatenate([M @ v_minus, np.zeros(m)]))
    v_plus = sol[:n]
    return v_plus, -sol[n:], 0.5 * float(v_minus @ M @ v_minus), 0.5 * float(v_plus @ M @ v_plus)


def dynamics_call_times(mechanism: str, repeat: int = 7, seed: int = 0) -> list[dict]:
    """Per phase of ``mechanism``, at a generic state (hip 0.42 m up, legs bent 0.1-0.4 rad, random
    rates and torques of the given seed): the median us per call of the raw Pinocchio calls one
    constrained forward-dynamics call needs (crba, nonLinearEffects, computeJointJacobians,
    forwardKinematics(q, v, 0), updateFramePlacements), of ``aba`` (Pinocchio's unconstrained forward
    dynamics, for scale), of :func:`biped.dynamics.phase.forward_dynamics` and of
    :func:`biped.dynamics.impact.impact_map` onto the phase's constraint set, and of the two as they
    were before the compiled solver (:func:`forward_dynamics_before`, :func:`impact_map_before`;
    the same numbers bit for bit): [{phase, rows, raw, aba, forward_dynamics, impact_map,
    forward_dynamics_before, impact_map_before}]."""
    import pinocchio as pin

    from biped.dynamics.impact import impact_map
    from biped.dynamics.model import load_model
    from biped.dynamics.phase import forward_dynamics

    bm = load_model(mechanism)
    model, data = bm.model, bm.create_data()
    rng = np.random.default_rng(seed)
    q = np.zeros(bm.nv)
    q[bm.idx("base_z")] = 0.42
    for j in bm.joint_names:
        if j.startswith(("hip_", "knee_")):
            q[bm.idx(j)] = 0.1 + 0.3 * rng.random()
    v = rng.standard_normal(bm.nv)
    tau = np.zeros(bm.nv)
    tau[bm.motor_indices] = rng.standard_normal(len(bm.motors))
    zero = np.zeros(bm.nv)

    def raw():
        pin.crba(model, data, q)
        pin.nonLinearEffects(model, data, q, v)
        pin.computeJointJacobians(model, data, q)
        pin.forwardKinematics(model, data, q, v, zero)
        pin.updateFramePlacements(model, data)

    t_raw = median_us(raw, repeat)
    t_aba = median_us(lambda: pin.aba(model, data, q, v, tau), repeat)
    out = []
    for ph in bm.mechanism.phases:
        cs = ph.constraints
        out.append({"phase": ph.name, "rows": cs.rows, "raw": t_raw, "aba": t_aba,
                    "forward_dynamics": median_us(lambda cs=cs: forward_dynamics(bm, data, q, v, tau, cs), repeat),
                    "impact_map": median_us(lambda cs=cs: impact_map(bm, data, q, v, cs), repeat),
                    "forward_dynamics_before": median_us(
                        lambda cs=cs: forward_dynamics_before(bm, data, q, v, tau, cs), repeat),
                    "impact_map_before": median_us(lambda cs=cs: impact_map_before(bm, data, q, v, cs), repeat)})
    return out


__all__ = ["dynamics_call_times", "forward_dynamics_before", "impact_map_before", "median_us", "reference_workload"]
