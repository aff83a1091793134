"""Derivatives of a phase's constrained forward dynamics with respect to the state and torque.

The phase dynamics (see :mod:`biped.dynamics.phase`) are the KKT system

    RNEA(q, v, qdd) = tau + f_spring(q, v) + J(q)^T lambda,     c(q, v, qdd) = J qdd + Jdot v = 0

where c stacks the toes' classical accelerations (world x and z) and the locked joints'
accelerations. Differentiating both at the solution (qdd, lambda) with respect to a variable
theta (q, v or tau) gives one linear system with the same KKT matrix:

    [M  -J^T] [dqdd   ]   [d tau + d f_spring + d(J^T) lambda - dRNEA/dtheta]
    [J    0 ] [dlambda] = [-dc/dtheta (qdd held)                              ]

The pieces come from Pinocchio's analytic derivatives: ``computeRNEADerivatives`` at
a = qdd (the mass matrix's and the bias forces' dependence on q and v) and
``getPointClassicAccelerationDerivatives`` after ``computeForwardKinematicsDerivatives`` (the
toes' classical acceleration). The ground forces enter the RNEA derivatives as external forces;
Pinocchio holds those fixed in the joint frames, while a ground force is fixed in the world, so
the term of its direction turning in the joint frame, J_j^T (d f_j / dq) with
d f_j / dq_i = -omega_i x f_j (omega_i: column i of the joint's local angular Jacobian), is
added in closed form. Everything is analytic; ``tests/test_derivatives.py`` checks it against
central differences of :func:`biped.dynamics.phase.forward_dynamics` on every phase.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from biped.dynamics.constraints import constraint_jacobian
from biped.dynamics.model import BipedModel
from biped.dynamics.phase import inverse_small
from biped.robots.mechanisms import ConstraintSet

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True)
class DynamicsDerivatives:
    """qdd (nv), lambda (rows) and their derivatives with respect to q, v (nv each) and tau (nv)."""

    qdd: np.ndarray
    forces: np.ndarray
    dqdd_dq: np.ndarray  # (nv, nv) 1/s^2
    dqdd_dv: np.ndarray  # (nv, nv) 1/s
    dqdd_dtau: np.ndarray  # (nv, nv) inverse inertia (kg^-1, kg^-1 m^-2)
    dforces_dq: np.ndarray  # (rows, nv)
    dforces_dv: np.ndarray  # (rows, nv)
    dforces_dtau: np.ndarray  # (rows, nv)


def _cross(a: np.ndarray, B: np.ndarray) -> np.ndarray:
    """a x B[:, i] for every column of B (3, n); numpy's cross costs ~40 us per call here."""
    return np.array([a[1] * B[2] - a[2] * B[1], a[2] * B[0] - a[0] * B[2], a[0] * B[1] - a[1] * B[0]])


def _spring_derivatives(bm: BipedModel) -> tuple[np.ndarray, np.ndarray]:
    dq = np.zeros((bm.nv, bm.nv))
    dv = np.zeros((bm.nv, bm.nv))
    for s in bm.springs:
        dq[s.index, s.index] = -s.stiffness
        dv[s.index, s.index] = -s.damping
    return dq, dv


def forward_dynamics_derivatives(
    bm: BipedModel, data: pin.Data, q: np.ndarray, v: np.ndarray, tau: np.ndarray, cset: ConstraintSet
) -> DynamicsDerivatives:
    """The phase's accelerations, constraint forces and their derivatives at (q, v, tau).

    Same conventions as :func:`biped.dynamics.phase.forward_dynamics` (no Baumgarte terms):
    ``tau`` is the full-length generalized torque, forces are ordered as the constraint rows.
    """
    model, nv = bm.model, bm.nv
    M = pin.crba(model, data, q)
    h = pin.nonLinearEffects(model, data, q, v)
    rhs = tau + bm.spring_force(q, v) - h
    ks_q, ks_v = _spring_derivatives(bm)
    m = cset.rows
    if m:
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        J = constraint_jacobian(bm, data, cset)
        pin.forwardKinematics(model, data, q, v, np.zeros(nv))
        gamma = np.zeros(m)
        for r, toe in enumerate(cset.contacts):
            a = pin.getFrameClassicalAcceleration(model, data, bm.toe_frame[toe], _LWA).linear
            gamma[2 * r], gamma[2 * r + 1] = a[0], a[2]
        K = np.zeros((nv + m, nv + m))
        K[:nv, :nv] = M
        K[:nv, nv:] = J.T
        K[nv:, :nv] = J
        Kinv = inverse_small(K)
        sol = Kinv @ np.concatenate([rhs, -gamma])
        qdd, lam = sol[:nv], -sol[nv:]
    else:
        Kinv = inverse_small(M)
        qdd, lam = Kinv @ rhs, np.zeros(0)
        J = np.zeros((0, nv))
    # d [RNEA(q, v, qdd) - J^T lambda] / dq, dv: Pinocchio's RNEA derivatives with the ground
    # forces as external forces (which it holds fixed in the joint frames), plus the turning of
    # the world-fixed force direction in those frames
    fext = None
    top_corr = np.zeros((nv, nv))
    if cset.contacts:
        pin.forwardKinematics(model, data, q)
        pin.computeJointJacobians(model, data, q)
        fext = pin.StdVec_Force()
        for _ in range(model.njoints):
            fext.append(pin.Force.Zero())
        for r, toe in enumerate(cset.contacts):
            fr = model.frames[bm.toe_frame[toe]]
            jid = fr.parentJoint
            f_world = np.array([lam[2 * r], 0.0, lam[2 * r + 1]])
            f_loc = data.oMi[jid].rotation.T @ f_world
            arm = fr.placement.translation
            fext[jid] = fext[jid] + pin.Force(f_loc, _cross(arm, f_loc[:, None])[:, 0])
            Jl = pin.getJointJacobian(model, data, jid, pin.ReferenceFrame.LOCAL)
            df = _cross(f_loc, Jl[3:])  # d f_loc / dq_i = -omega_i x f_loc   (3, nv)
            dn = _cross(arm, df)
            top_corr -= Jl.T @ np.vstack([df, dn])
        dtau_dq, dtau_dv, _ = pin.computeRNEADerivatives(model, data, q, v, qdd, fext)
    else:
        dtau_dq, dtau_dv, _ = pin.computeRNEADerivatives(model, data, q, v, qdd)
    top_q = ks_q - (dtau_dq + top_corr)
    top_v = ks_v - dtau_dv
    bot_q = np.zeros((m, nv))
    bot_v = np.zeros((m, nv))
    if cset.contacts:
        # toes' classical acceleration at a = qdd (analytic)
        pin.computeForwardKinematicsDerivatives(model, data, q, v, qdd)
        for r, toe in enumerate(cset.contacts):
            fr = model.frames[bm.toe_frame[toe]]
            _, a_dq, a_dv, _ = pin.getPointClassicAccelerationDerivatives(model, data, fr.parentJoint,
                                                                           fr.placement, _LWA)
            bot_q[2 * r], bot_q[2 * r + 1] = a_dq[0], a_dq[2]
            bot_v[2 * r], bot_v[2 * r + 1] = a_dv[0], a_dv[2]
    rhs_cols = np.zeros((nv + m, 3 * nv))
    rhs_cols[:nv, :nv] = top_q
    rhs_cols[nv:, :nv] = -bot_q
    rhs_cols[:nv, nv: 2 * nv] = top_v
    rhs_cols[nv:, nv: 2 * nv] = -bot_v
    rhs_cols[:nv, 2 * nv:] = np.eye(nv)
    d = Kinv @ rhs_cols
    dq_, dl = d[:nv], -d[nv:]
    return DynamicsDerivatives(qdd, lam, dq_[:, :nv], dq_[:, nv: 2 * nv], dq_[:, 2 * nv:],
                               dl[:, :nv], dl[:, nv: 2 * nv], dl[:, 2 * nv:])
