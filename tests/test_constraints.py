"""Constraint kinematics by invariants: J and J-dot v against finite differences, and the
constrained accelerations of every phase satisfying the constraints at acceleration level."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from states import (
    all_phases,
    double_support_state,
    generic_torque,
    impact_events,
    model,
    phase_id,
    phase_state,
    project_velocity,
    single_support_state,
)

from biped.dynamics.constraints import (
    anchors_of,
    constraint_drift,
    constraint_jacobian,
    constraint_residual,
    dof,
    jacobian_at,
    velocity_residual,
)
from biped.dynamics.phase import forward_dynamics, row_names
from biped.robots.mechanisms import ConstraintSet

PHASES = all_phases()
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def all_sets():
    """Every constraint set the schedules use: phase sets and impact sets."""
    out = []
    for m, k in PHASES:
        mech = model(m).mechanism
        out.append((m, k, "phase", mech.phases[k].constraints))
        out.append((m, k, "impact", mech.impact_constraints(k)))
    return out


SETS = all_sets()


def set_id(item):
    m, k, kind, cset = item
    return f"{m}-{model(m).mechanism.phases[k].name}-{kind}"


def positions(bm, data, q, cset):
    """Stacked constraint coordinates: toe (x, z) and locked joint values."""
    zero = {c: 0.0 for c in cset.contacts}
    zero.update({j: 0.0 for j in cset.locked})
    return constraint_residual(bm, data, q, cset, zero)


@pytest.mark.parametrize("item", SETS, ids=set_id)
def test_jacobian_matches_finite_differences(item):
    m, k, _, cset = item
    bm, _, q, _ = phase_state(m, k)
    data = bm.create_data()
    J = jacobian_at(bm, data, q, cset)
    assert J.shape == (cset.rows, bm.nv)
    h = 1e-6
    Jfd = np.zeros_like(J)
    for i in range(bm.nv):
        e = np.zeros(bm.nv)
        e[i] = h
        Jfd[:, i] = (positions(bm, data, q + e, cset) - positions(bm, data, q - e, cset)) / (2 * h)
    assert np.max(np.abs(J - Jfd)) < 1e-8
    # contact rows have the base as identity columns (prismatic x, z base)
    for r in range(len(cset.contacts)):
        assert J[2 * r, bm.idx("base_x")] == pytest.approx(1.0)
        assert J[2 * r + 1, bm.idx("base_z")] == pytest.approx(1.0)
        assert J[2 * r, bm.idx("base_z")] == pytest.approx(0.0, abs=1e-14)


@pytest.mark.parametrize("item", SETS, ids=set_id)
def test_drift_is_time_derivative_of_jacobian(item):
    """gamma = J-dot v equals d/dt (J(q + t v) v) at t = 0 (central differences)."""
    m, k, _, cset = item
    bm, _, q, v = phase_state(m, k)
    v = v + np.linspace(-0.5, 0.7, bm.nv)  # any v: gamma is defined for all velocities
    data = bm.create_data()
    pin.forwardKinematics(bm.model, data, q, v, np.zeros(bm.nv))
    pin.updateFramePlacements(bm.model, data)
    gamma = constraint_drift(bm, data, cset)
    h = 1e-6
    fd = (jacobian_at(bm, data, q + h * v, cset) @ v - jacobian_at(bm, data, q - h * v, cset) @ v) / (2 * h)
    assert np.max(np.abs(gamma - fd)) < 1e-7
    assert np.all(gamma[2 * len(cset.contacts):] == 0.0)
    assert np.max(np.abs(gamma)) > 1e-3  # not trivially zero


@pytest.mark.parametrize("item", PHASES, ids=phase_id)
def test_consistent_state_has_zero_residuals(item):
    m, k = item
    bm, cset, q, v = phase_state(m, k)
    data = bm.create_data()
    anchors = anchors_of(bm, data, q, cset)
    assert set(anchors) == set(cset.contacts) | set(cset.locked)
    assert np.max(np.abs(constraint_residual(bm, data, q, cset, anchors))) < 1e-12
    assert np.max(np.abs(velocity_residual(bm, data, q, v, cset))) < 1e-12
    for toe in cset.contacts:
        assert abs(bm.toe_position(data, q, toe)[1]) < 1e-12
    # moving a leg joint moves the stance toe off its anchor: the residual must see it
    q2 = q.copy()
    q2[bm.idx("hip_left")] += 1e-3
    assert np.max(np.abs(constraint_residual(bm, data, q2, cset, anchors))) > 1e-4
    assert len(row_names(cset)) == cset.rows


@pytest.mark.parametrize("item", PHASES, ids=phase_id)
def test_degrees_of_freedom(item):
    m, k = item
    bm, cset, q, _ = phase_state(m, k)
    assert dof(bm, bm.create_data(), q, cset) == bm.nv - 2 * len(cset.contacts) - len(cset.locked)


@pytest.mark.parametrize("item", PHASES, ids=phase_id)
def test_accelerations_satisfy_constraints(item):
    """J qdd + J-dot v = 0: the toe's classical acceleration is zero and locked joints do not move."""
    m, k = item
    bm, cset, q, v = phase_state(m, k)
    phase = bm.mechanism.phases[k]
    data = bm.create_data()
    acc = forward_dynamics(bm, data, q, v, generic_torque(bm, phase), cset)
    scale = 1.0 + np.max(np.abs(acc.qdd))
    assert scale > 2.0  # a real acceleration, not a trivial state
    d2 = bm.create_data()
    pin.forwardKinematics(bm.model, d2, q, v, acc.qdd)
    for toe in cset.contacts:
        a = pin.getFrameClassicalAcceleration(bm.model, d2, bm.toe_frame[toe], LWA).linear
        assert abs(a[0]) < 1e-10 * scale and abs(a[2]) < 1e-10 * scale
    for j in cset.locked:
        assert abs(acc.qdd[bm.idx(j)]) < 1e-10 * scale


@pytest.mark.parametrize("item", PHASES, ids=phase_id)
def test_velocity_residual_is_second_order_after_explicit_step(item):
    """J(q1) v1 after a Taylor step of size eps is O(eps^2) with the constrained qdd (ratio ~4 when
    halving eps), but only O(eps) with the unconstrained qdd (ratio ~2)."""
    m, k = item
    bm, cset, q, v = phase_state(m, k)
    tau = generic_torque(bm, bm.mechanism.phases[k])
    data = bm.create_data()
    qdd = forward_dynamics(bm, data, q, v, tau, cset).qdd
    M = pin.crba(bm.model, data, q)
    qdd_free = np.linalg.solve(M, tau + bm.spring_force(q, v) - pin.nonLinearEffects(bm.model, data, q, v))

    def res(a, eps):
        q1 = q + eps * v + 0.5 * eps * eps * a
        return np.linalg.norm(velocity_residual(bm, data, q1, v + eps * a, cset))

    eps = 1e-4
    r1, r2 = res(qdd, eps), res(qdd, eps / 2)
    assert 3.5 < r1 / r2 < 4.5
    f1, f2 = res(qdd_free, eps), res(qdd_free, eps / 2)
    assert 1.8 < f1 / f2 < 2.2
    assert r1 < 1e-2 * f1


def test_jacobian_row_order_and_lock_rows():
    bm = model("semi_telescopic")
    cset = ConstraintSet(("toe_right", "toe_left"), ("knee_left", "shin_right"))
    ds = next(p for p in bm.mechanism.phases if len(p.contacts) == 2).constraints
    q, _ = double_support_state(bm, ConstraintSet(ds.contacts, ds.locked + ("shin_left",)))
    data = bm.create_data()
    J = jacobian_at(bm, data, q, cset)
    pin.computeJointJacobians(bm.model, data, q)
    pin.updateFramePlacements(bm.model, data)
    Jr = pin.getFrameJacobian(bm.model, data, bm.toe_frame["toe_right"], LWA)
    Jl = pin.getFrameJacobian(bm.model, data, bm.toe_frame["toe_left"], LWA)
    np.testing.assert_allclose(J[:4], np.vstack([Jr[0], Jr[2], Jl[0], Jl[2]]), atol=1e-14)
    np.testing.assert_array_equal(J[4], np.eye(bm.nv)[bm.idx("knee_left")])
    np.testing.assert_array_equal(J[5], np.eye(bm.nv)[bm.idx("shin_right")])
    assert np.allclose(J, constraint_jacobian(bm, data, cset))
    assert row_names(cset) == ["toe_right.x", "toe_right.z", "toe_left.x", "toe_left.z", "knee_left", "shin_right"]


@pytest.mark.parametrize("item", impact_events(), ids=phase_id)
def test_projected_velocity_is_consistent(item):
    """The helper's projection (used by the other tests) really lands on the constraint manifold."""
    m, k = item
    bm = model(m)
    cset = bm.mechanism.impact_constraints(k)
    q, v = single_support_state(bm, bm.mechanism.phases[k].constraints)
    w = project_velocity(bm, q, v + 0.3, cset)
    assert np.max(np.abs(velocity_residual(bm, bm.create_data(), q, w, cset))) < 1e-12
