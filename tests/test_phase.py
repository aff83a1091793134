"""Constrained forward dynamics of every phase by invariants: the equations of motion recomputed
with Pinocchio, Newton's law for the whole robot, static equilibrium, Pinocchio's own
constrained dynamics as an independent implementation, and the bad-input errors."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.optimize import root
from states import (
    MECHANISMS,
    WEIGHT,
    all_phases,
    double_support_state,
    generic_torque,
    model,
    phase_id,
    phase_state,
    single_support_state,
    zero_torque_budgeted,
)

from biped.dynamics.constraints import anchors_of, constraint_residual, jacobian_at
from biped.dynamics.model import StateError
from biped.dynamics.phase import SingularConstraintError, check_consistent, forward_dynamics
from biped.dynamics.replay import simulate
from biped.robots.mechanisms import ConstraintSet

PHASES = all_phases()
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@pytest.mark.parametrize("item", PHASES, ids=phase_id)
def test_equations_of_motion(item):
    """M qdd + h = tau + f_spring + J^T lambda, with M, h from CRBA/NLE and, independently, RNEA."""
    m, k = item
    bm, cset, q, v = phase_state(m, k)
    tau = generic_torque(bm, bm.mechanism.phases[k])
    data = bm.create_data()
    acc = forward_dynamics(bm, data, q, v, tau, cset)
    assert acc.forces.shape == (cset.rows,)
    d2 = bm.create_data()
    M = pin.crba(bm.model, d2, q)
    assert np.allclose(M, M.T, atol=0)
    h = pin.nonLinearEffects(bm.model, d2, q, v)
    J = jacobian_at(bm, d2, q, cset)
    generalized = tau + bm.spring_force(q, v) + J.T @ acc.forces
    scale = 1.0 + np.max(np.abs(generalized)) + np.max(np.abs(h))
    assert np.max(np.abs(M @ acc.qdd + h - generalized)) < 1e-10 * scale
    rnea = pin.rnea(bm.model, d2, q, v, acc.qdd)
    assert np.max(np.abs(rnea - generalized)) < 1e-10 * scale
    for j in cset.locked:
        assert abs(acc.qdd[bm.idx(j)]) < 1e-10 * (1 + np.max(np.abs(acc.qdd)))


@pytest.mark.parametrize("item", PHASES, ids=phase_id)
@pytest.mark.parametrize("moving", [False, True], ids=["at_rest", "moving"])
def test_newton_linear_momentum(item, moving):
    """Sum of ground forces + weight = m * CoM acceleration, in x and z (the boom only takes a moment)."""
    m, k = item
    bm, cset, q, v = phase_state(m, k)
    if not moving:
        v = np.zeros(bm.nv)
    tau = generic_torque(bm, bm.mechanism.phases[k])
    data = bm.create_data()
    acc = forward_dynamics(bm, data, q, v, tau, cset)
    f = sum(acc.toe_force(cset, toe) for toe in cset.contacts)
    d2 = bm.create_data()
    pin.centerOfMass(bm.model, d2, q, v, acc.qdd)
    acom = d2.acom[0]
    mass = bm.total_mass
    assert mass == pytest.approx(4.076, abs=1e-12)
    assert abs(f[0] - mass * acom[0]) < 1e-9 * WEIGHT
    assert abs(f[1] - mass * bm.gravity - mass * acom[2]) < 1e-9 * WEIGHT
    assert abs(acom[2]) > 1e-3  # the legs accelerate: the force is not simply the weight


def _static_torque(bm, cset, motors, q):
    """Motor torques and constraint forces holding q at rest: g(q) - f_spring(q) = S^T tau + J^T lam.

    Returns (tau_motors, lam, residual of the least-squares fit)."""
    data = bm.create_data()
    g = pin.computeGeneralizedGravity(bm.model, data, q)
    rhs = g - bm.spring_force(q, np.zeros(bm.nv))
    S = np.zeros((bm.nv, len(motors)))
    for i, mo in enumerate(motors):
        S[bm.idx(mo), i] = 1.0
    A = np.hstack([S, jacobian_at(bm, data, q, cset).T])
    x = np.linalg.lstsq(A, rhs, rcond=None)[0]
    return x[: len(motors)], x[len(motors):], A @ x - rhs, A, rhs


def static_state(bm, k):
    """A configuration of phase k where the motors can hold the robot still: when the motors and
    constraints alone cannot balance gravity (springy shins), the free spring compressions are
    solved together with the torques and forces."""
    phase = bm.mechanism.phases[k]
    cset = phase.constraints
    single = len(cset.contacts) == 1

    def place(q, c=None):
        q = q.copy()
        if c is not None:
            q[idx] = c
        if single:  # re-solve the base so that the stance toe stays on the ground
            legs = {n: q[i] for i, n in enumerate(bm.joint_names) if not n.startswith("base_")}
            q, _ = single_support_state(bm, cset, legs, {})
        return q

    q = single_support_state(bm, cset)[0] if single else double_support_state(bm, cset)[0]
    _, _, _, A, _ = _static_torque(bm, cset, phase.motors, q)
    if np.linalg.matrix_rank(A) == bm.nv:
        return q
    shins = [s.joint for s in bm.springs if s.joint not in cset.locked]
    idx = [bm.idx(s) for s in shins]
    assert len(shins) + A.shape[1] == bm.nv, "square system expected"

    def f(u):
        qq = place(q, u[: len(shins)])
        _, _, _, A, rhs = _static_torque(bm, cset, phase.motors, qq)
        return A @ u[len(shins):] - rhs

    x0 = np.linalg.lstsq(A, _static_torque(bm, cset, phase.motors, q)[4], rcond=None)[0]
    sol = root(f, np.concatenate([q[idx], x0]), tol=1e-14)
    assert sol.success, sol.message
    return place(q, sol.x[: len(shins)])


@pytest.mark.parametrize("item", PHASES, ids=phase_id)
def test_static_equilibrium_carries_the_weight(item):
    """With the holding torque and v = 0 the robot does not move and the ground carries exactly
    its weight (4.076 kg * 9.81) with no horizontal force in total."""
    m, k = item
    bm = model(m)
    phase = bm.mechanism.phases[k]
    cset = phase.constraints
    q = static_state(bm, k)
    tau_m, _, fit, _, _ = _static_torque(bm, cset, phase.motors, q)
    assert np.max(np.abs(fit)) < 1e-9
    tau = np.zeros(bm.nv)
    tau[[bm.idx(mo) for mo in phase.motors]] = tau_m
    acc = forward_dynamics(bm, bm.create_data(), q, np.zeros(bm.nv), tau, cset)
    assert np.max(np.abs(acc.qdd)) < 1e-9
    f = sum(acc.toe_force(cset, toe) for toe in cset.contacts)
    assert f[1] == pytest.approx(WEIGHT, rel=1e-10)
    assert abs(f[0]) < 1e-9
    for toe in cset.contacts:
        assert acc.toe_force(cset, toe)[1] > 0 or len(cset.contacts) > 1
    # without the holding torque the robot does not stay still
    acc0 = forward_dynamics(bm, bm.create_data(), q, np.zeros(bm.nv), np.zeros(bm.nv), cset)
    assert np.max(np.abs(acc0.qdd)) > 1e-2


def pinocchio_constrained(bm, q, v, tau, cset):
    """Pinocchio's own constrained dynamics: locked joints removed with buildReducedModel, each
    contact a 3D point contact (its y row is identically zero for the planar robot: the proximal
    solver handles the rank deficiency), springs added to the joint torque."""
    mdl = bm.model
    lock_ids = [mdl.getJointId(j) for j in cset.locked]
    keep = [i for i, n in enumerate(bm.joint_names) if n not in cset.locked]
    rm = pin.buildReducedModel(mdl, lock_ids, q) if lock_ids else mdl
    rm.gravity = mdl.gravity
    cms = pin.StdVec_RigidConstraintModel()
    cds = pin.StdVec_RigidConstraintData()
    for toe in cset.contacts:
        fr = rm.frames[rm.getFrameId(toe)]
        cm = pin.RigidConstraintModel(pin.ContactType.CONTACT_3D, rm, fr.parentJoint, fr.placement, LWA)
        cms.append(cm)
        cds.append(cm.createData())
    rd = rm.createData()
    pin.initConstraintDynamics(rm, rd, cms, cds)
    prox = pin.ProximalSettings(1e-14, 1e-10, 200)
    f = tau + bm.spring_force(q, v)
    qdd = pin.constraintDynamics(rm, rd, q[keep], v[keep], f[keep], cms, cds, prox)
    lam = np.array(rd.lambda_c).reshape(-1, 3)
    return keep, np.array(qdd), lam


@pytest.mark.parametrize("item", PHASES, ids=phase_id)
def test_matches_pinocchio_constraint_dynamics(item):
    m, k = item
    bm, cset, q, v = phase_state(m, k)
    tau = generic_torque(bm, bm.mechanism.phases[k])
    acc = forward_dynamics(bm, bm.create_data(), q, v, tau, cset)
    keep, qdd, lam = pinocchio_constrained(bm, q, v, tau, cset)
    scale = 1.0 + np.max(np.abs(acc.qdd))
    assert np.max(np.abs(acc.qdd[keep] - qdd)) < 1e-8 * scale
    for r, toe in enumerate(cset.contacts):
        np.testing.assert_allclose(acc.toe_force(cset, toe), lam[r, [0, 2]], rtol=0, atol=1e-8 * WEIGHT)
        assert abs(lam[r, 1]) < 1e-8


def test_pinocchio_comparison_can_fail():
    """The comparison sees a wrong spring force (guards the test above against vacuity)."""
    bm = model("springy_shin")
    cset = bm.mechanism.phases[0].constraints
    q, v = single_support_state(bm, cset)
    tau = generic_torque(bm, bm.mechanism.phases[0])
    acc = forward_dynamics(bm, bm.create_data(), q, v, tau, cset)
    keep, qdd, _ = pinocchio_constrained(bm, q, v, tau - bm.spring_force(q, v), cset)
    assert np.max(np.abs(acc.qdd[keep] - qdd)) > 1.0


@pytest.mark.parametrize("item", PHASES, ids=phase_id)
def test_baumgarte_terms(item):
    """With stabilization, J qdd + J-dot v = -kd J v - kp residual, at a state off the constraints."""
    m, k = item
    bm, cset, q, v = phase_state(m, k)
    data = bm.create_data()
    anchors = anchors_of(bm, data, q, cset)
    q2 = q + 1e-3 * np.linspace(-1, 1, bm.nv)
    v2 = v + 0.05 * np.linspace(1, -1, bm.nv)
    kp, kd = 400.0, 40.0
    tau = generic_torque(bm, bm.mechanism.phases[k])
    acc = forward_dynamics(bm, data, q2, v2, tau, cset, baumgarte=(kp, kd), anchors=anchors)
    J = jacobian_at(bm, data, q2, cset)
    res = constraint_residual(bm, data, q2, cset, anchors)
    assert np.max(np.abs(res)) > 1e-4
    d2 = bm.create_data()
    pin.forwardKinematics(bm.model, d2, q2, v2, acc.qdd)
    lhs = []
    for toe in cset.contacts:
        a = pin.getFrameClassicalAcceleration(bm.model, d2, bm.toe_frame[toe], LWA).linear
        lhs += [a[0], a[2]]
    lhs += [acc.qdd[bm.idx(j)] for j in cset.locked]
    np.testing.assert_allclose(np.array(lhs), -kd * (J @ v2) - kp * res, atol=1e-8)
    # at a consistent state the stabilization changes nothing
    a0 = forward_dynamics(bm, data, q, v, tau, cset)
    a1 = forward_dynamics(bm, data, q, v, tau, cset, baumgarte=(kp, kd), anchors=anchors)
    np.testing.assert_allclose(a1.qdd, a0.qdd, atol=1e-8 * (1 + np.max(np.abs(a0.qdd))))
    with pytest.raises(ValueError):
        forward_dynamics(bm, data, q, v, tau, cset, baumgarte=(kp, kd))


def test_dependent_rows_raise_singular_constraint_error():
    bm = model("kneed")
    q, v = single_support_state(bm, bm.mechanism.phases[0].constraints)
    for cset in (ConstraintSet(("toe_left", "toe_left"), ()), ConstraintSet(("toe_left",), ("knee_left", "knee_left"))):
        with pytest.raises(SingularConstraintError):
            forward_dynamics(bm, bm.create_data(), q, v, np.zeros(bm.nv), cset)


# ---- bad input -------------------------------------------------------------------------------

@pytest.mark.parametrize("mech", MECHANISMS)
@pytest.mark.parametrize("which", ["q", "v"])
def test_nan_state_is_a_state_error(mech, which):
    bm = model(mech)
    cset = bm.mechanism.phases[0].constraints
    q, v = single_support_state(bm, cset)
    if which == "q":
        q = q.copy()
        q[bm.idx("hip_right")] = np.nan
    else:
        v = v.copy()
        v[bm.idx("knee_right")] = np.inf
    with pytest.raises(StateError, match="not finite"):
        bm.check_state(q, v)
    with pytest.raises(StateError, match="not finite"):
        simulate(bm, q, v, zero_torque_budgeted(20_000))
    with pytest.raises(StateError):
        check_consistent(bm, bm.create_data(), q, v, cset)


@pytest.mark.parametrize("mech", MECHANISMS)
def test_wrong_size_is_a_state_error(mech):
    bm = model(mech)
    q, v = single_support_state(bm, bm.mechanism.phases[0].constraints)
    with pytest.raises(StateError, match="shape"):
        bm.check_state(q[:-1], v)
    with pytest.raises(StateError, match="shape"):
        simulate(bm, q, v[:-1], zero_torque_budgeted(20_000))


@pytest.mark.parametrize("item", PHASES, ids=phase_id)
def test_state_off_the_constraints_is_a_state_error(item):
    m, k = item
    bm, cset, q, v = phase_state(m, k)
    data = bm.create_data()
    check_consistent(bm, data, q, v, cset)  # the consistent state passes
    lifted = q.copy()
    lifted[bm.idx("base_z")] += 1e-3  # every contact toe 1 mm above the ground
    with pytest.raises(StateError, match="from the ground"):
        check_consistent(bm, data, lifted, v, cset)
    with pytest.raises(StateError):
        simulate(bm, lifted, v, zero_torque_budgeted(20_000), start_phase=k)
    moving = v.copy()
    moving[bm.idx("base_z")] += 1e-3  # the toe moves
    with pytest.raises(StateError, match="velocity violates"):
        check_consistent(bm, data, q, moving, cset)
    with pytest.raises(StateError):
        simulate(bm, q, moving, zero_torque_budgeted(20_000), start_phase=k)
    for j in cset.locked:
        vj = v.copy()
        vj[bm.idx(j)] = 0.01
        with pytest.raises(StateError, match=j):
            check_consistent(bm, data, q, vj, cset)


@pytest.mark.parametrize("item", PHASES, ids=phase_id)
def test_compiled_solver_equals_the_general_path(item):
    """The compiled solver (phase.PhaseSolver, behind forward_dynamics without Baumgarte terms) gives
    the general path's numbers bit for bit: that path with zero gains adds only zeros."""
    m, k = item
    bm, cset, q, v = phase_state(m, k)
    data = bm.create_data()
    rng = np.random.default_rng(k)
    for _ in range(5):
        qq, vv = q + 0.05 * rng.standard_normal(bm.nv), v + rng.standard_normal(bm.nv)
        tau = generic_torque(bm, bm.mechanism.phases[k]) * rng.uniform(0.5, 1.5)
        fast = forward_dynamics(bm, data, qq, vv, tau, cset)
        general = forward_dynamics(bm, data, qq, vv, tau, cset, baumgarte=(0.0, 0.0),
                                   anchors=anchors_of(bm, data, qq, cset))
        assert np.array_equal(fast.qdd, general.qdd) and np.array_equal(fast.forces, general.forces)


def test_phase_solver_is_one_per_thread():
    """A solver holds buffers: each thread gets its own, a thread reuses its own."""
    import threading

    from biped.dynamics.phase import phase_solver

    bm = model("kneed")
    cset = bm.mechanism.phases[0].constraints
    mine = phase_solver(bm, cset)
    assert phase_solver(bm, cset) is mine
    other = []
    th = threading.Thread(target=lambda: other.append(phase_solver(bm, cset)))
    th.start()
    th.join()
    assert other[0] is not mine

