"""The whole-body QP (control/wbc.py) by invariants, on every phase of every mechanism.

- On random consistent states the QP's solution satisfies the equations of motion to 1e-8, the
  friction cone and the torque limits, and it *is* the plant's dynamics: the forward dynamics
  under the QP's torque give back the QP's accelerations and ground forces.
- Faults (an impossible contact-force request, a non-finite measurement) end in the fallback torque,
  counted and reported, never an exception.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pinocchio as pin
import pytest
from states import DS_JOINTS, JOINTS, all_phases, double_support_state, model, phase_id, single_support_state

from biped.control.gaitfile import Gait, GaitPhase
from biped.control.reference import GaitReference
from biped.control.wbc import WBCGains, WholeBodyController
from biped.dynamics.constraints import constraint_jacobian
from biped.dynamics.phase import forward_dynamics

PHASES = all_phases()
N_STATES = 4


def random_state(bm, k, rng):
    """A consistent state of phase k inside the joint range: leg joints and rates drawn around the generic
    mid-stride state (a double support's closed front leg may land on a bent-back knee: drawn again)."""
    for _ in range(50):
        q, v = _draw_state(bm, k, rng)
        if np.all(q >= bm.lower_limit) and np.all(q <= bm.upper_limit):
            return q, v
    raise AssertionError(f"no state of {bm.name} phase {k} inside the joint range in 50 draws")


def _draw_state(bm, k, rng):
    cset = bm.mechanism.phases[k].constraints
    rates = {j: float(rng.normal(0.0, 0.5)) for j in ("hip_left", "knee_left", "hip_right", "knee_right")}
    rates.update({j: float(rng.normal(0.0, 0.02)) for j in ("shin_left", "shin_right")})
    if len(cset.contacts) == 1:
        joints = {j: x + (rng.uniform(-0.05, 0.05) if not j.startswith("shin") else 0.0) for j, x in JOINTS.items()}
        return single_support_state(bm, cset, joints, rates)
    joints = {j: x + (rng.uniform(-0.03, 0.03) if not j.startswith("shin") else 0.0) for j, x in DS_JOINTS.items()}
    return double_support_state(bm, cset, joints=joints, rates=rates)


@cache
def constant_reference(name: str) -> GaitReference:
    """A reference that holds one consistent state per phase (the QP does not need a real gait)."""
    bm = model(name)
    rng = np.random.default_rng(7)
    phases = []
    for k, ph in enumerate(bm.mechanism.phases):
        q, v = random_state(bm, k, rng)
        tau = np.zeros(bm.nv)
        tau[[bm.idx(m) for m in ph.motors]] = rng.normal(0.0, 0.5, len(ph.motors))
        phases.append(GaitPhase(ph.name, ph.contacts, ph.locked, np.array([0.01 * k, 0.01 * k + 0.01]),
                                np.vstack([q, q]), np.vstack([v, v]), np.vstack([tau, tau])))
    gait = Gait(bm.name, "", bm.gravity, bm.friction, bm.torque_limit, 0.5, 0.1, 0.2, 1.0, 0.3, 0.0,
                tuple(bm.joint_names), tuple(bm.motors), [], phases)
    return GaitReference(bm, gait)


def controller_in_phase(name: str, k: int, gains: WBCGains | None = None) -> WholeBodyController:
    bm = model(name)
    ctrl = WholeBodyController(bm, constant_reference(name), gains)
    ctrl.tracker.k = k
    return ctrl


@pytest.mark.parametrize("item", PHASES, ids=phase_id)
def test_qp_solution_is_the_constrained_dynamics_inside_the_cone(item):
    name, k = item
    bm = model(name)
    phase = bm.mechanism.phases[k]
    cset = phase.constraints
    ctrl = controller_in_phase(name, k)
    rng = np.random.default_rng(100 + k)
    data = bm.create_data()
    mu = bm.friction
    for _ in range(N_STATES):
        q, v = random_state(bm, k, rng)
        tau = ctrl.compute(0.0, q, v, frozenset(cset.contacts), frozenset(cset.locked))
        info = ctrl.info
        assert info.ok, info.status
        mode = ctrl.modes[(k, ())]
        x = mode.qp.results.x
        nv, nm = bm.nv, mode.nm
        qdd, tau_m, f = x[:nv], x[nv: nv + nm], x[nv + nm:]
        M = pin.crba(bm.model, data, q)
        h = pin.nonLinearEffects(bm.model, data, q, v)
        pin.computeJointJacobians(bm.model, data, q)
        pin.updateFramePlacements(bm.model, data)
        J = constraint_jacobian(bm, data, cset)
        S = np.zeros((nm, nv))
        S[np.arange(nm), [bm.idx(m) for m in phase.motors]] = 1.0
        residual = M @ qdd + h - bm.spring_force(q, v) - S.T @ tau_m - J.T @ f
        assert np.max(np.abs(residual)) < 1e-8
        # the applied torque is the QP's, on the phase's motors only, within the limit
        assert np.allclose(tau[[bm.idx(m) for m in phase.motors]], tau_m, atol=1e-12)
        assert np.max(np.abs(tau)) <= bm.torque_limit * (1 + 1e-9)
        for c in range(len(cset.contacts)):
            fx, fz = f[2 * c], f[2 * c + 1]
            assert fz >= -1e-8 and abs(fx) <= (mu - ctrl.gains.friction_margin) * fz + 1e-8
        # the plant under this torque has the QP's accelerations and forces
        acc = forward_dynamics(bm, data, q, v, tau, cset)
        assert acc.qdd == pytest.approx(qdd, abs=1e-6)
        assert acc.forces == pytest.approx(f, abs=1e-6)


def test_qp_dimensions_are_fixed_per_mode_and_allocated_once():
    bm = model("springy_shin")
    k = [p.name for p in bm.mechanism.phases].index("single_support")
    ctrl = controller_in_phase("springy_shin", k)
    cset = bm.mechanism.phases[k].constraints
    qps = {key: id(m.qp) for key, m in ctrl.modes.items()}
    rng = np.random.default_rng(3)
    for _ in range(3):
        q, v = random_state(bm, k, rng)
        ctrl.compute(0.0, q, v, frozenset(cset.contacts), frozenset(cset.locked))
    assert {key: id(m.qp) for key, m in ctrl.modes.items()} == qps
    # single support of springy_shin: its free stance shin may be held at its stop -> two modes
    assert (k, ()) in ctrl.modes and (k, ("shin_left",)) in ctrl.modes


def test_impossible_force_request_ends_in_the_counted_fallback():
    """A normal force of 10 kN on the stance toe cannot be produced within 10 N m: the QP fails, the
    controller returns the clipped PD fallback, counts it and keeps the solver's status."""
    name, k = "kneed", 0
    bm = model(name)
    cset = bm.mechanism.phases[k].constraints
    ctrl = controller_in_phase(name, k, WBCGains(f_min=1e4))
    q, v = random_state(bm, k, np.random.default_rng(0))
    tau = ctrl.compute(0.0, q, v, frozenset(cset.contacts), frozenset(cset.locked))
    assert not ctrl.info.ok and ctrl.failures == 1
    assert ctrl.info.status != "PROXQP_SOLVED" and sum(ctrl.statuses.values()) == 1
    assert np.all(np.isfinite(tau)) and np.max(np.abs(tau)) <= bm.torque_limit


def test_non_finite_measurement_ends_in_the_fallback():
    name, k = "kneed", 0
    bm = model(name)
    cset = bm.mechanism.phases[k].constraints
    ctrl = controller_in_phase(name, k)
    q, v = random_state(bm, k, np.random.default_rng(0))
    q[2] = np.nan
    tau = ctrl.compute(0.0, q, v, frozenset(cset.contacts), frozenset(cset.locked))
    assert not ctrl.info.ok and ctrl.statuses == {"non-finite measurement": 1}
    assert np.all(tau == 0.0)
