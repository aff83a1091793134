"""Constrained forward dynamics of one phase, with its ground reaction forces.

Equations of motion of every phase (Pinocchio's CRBA for M, RNEA for h = C v + g):

    M(q) qdd + h(q, v) = tau + f_spring(q, v) + J(q)^T lambda
    J(q) qdd + Jdot(q, v) v = -baumgarte terms (0 by default)

solved as one KKT system. ``tau`` is the full-length generalized torque (N m on hips and knees,
zero elsewhere); ``lambda`` stacks the ground forces on each contact toe (N, world x and z) and
the generalized forces of the locks (N m or N), in the row order of
:mod:`biped.dynamics.constraints`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dgesv as _dgesv
from scipy.linalg.lapack import dgetrf as _dgetrf
from scipy.linalg.lapack import dgetri as _dgetri

from biped.dynamics.constraints import constraint_drift, constraint_jacobian, constraint_residual
from biped.dynamics.model import BipedModel, StateError
from biped.robots.mechanisms import ConstraintSet


class SingularConstraintError(RuntimeError):
    """The KKT matrix of the phase is singular (constraints dependent, e.g. a fully stretched loop)."""


@dataclass(frozen=True)
class PhaseAcceleration:
    qdd: np.ndarray  # m/s^2 and rad/s^2, length nv
    forces: np.ndarray  # constraint multipliers (N for toe rows, N m / N for lock rows)

    def toe_force(self, cset: ConstraintSet, toe: str) -> np.ndarray:
        """Ground force on ``toe`` (N, world x and z)."""
        k = cset.contacts.index(toe)
        return self.forces[2 * k: 2 * k + 2]


def forward_dynamics(
    bm: BipedModel,
    data: pin.Data,
    q: np.ndarray,
    v: np.ndarray,
    tau: np.ndarray,
    cset: ConstraintSet,
    baumgarte: tuple[float, float] | None = None,
    anchors: dict[str, float] | None = None,
) -> PhaseAcceleration:
    """Accelerations and constraint forces of the phase ``cset`` at (q, v) under torque ``tau``.

    ``baumgarte = (kp, kd)`` (1/s^2, 1/s) adds position/velocity stabilization of the
    constraints, which needs ``anchors`` (see :func:`constraint_residual`). Off by default: the
    dynamics are then exact and drift is left to the integrator's tolerance.
    """
    model = bm.model
    M = pin.crba(model, data, q)
    h = pin.nonLinearEffects(model, data, q, v)
    rhs = tau + bm.spring_force(q, v) - h
    if cset.rows == 0:
        return PhaseAcceleration(solve_small(M, rhs), np.zeros(0))
    pin.computeJointJacobians(model, data, q)
    pin.forwardKinematics(model, data, q, v, np.zeros(bm.nv))
    pin.updateFramePlacements(model, data)
    J = constraint_jacobian(bm, data, cset)
    gamma = constraint_drift(bm, data, cset)
    if baumgarte is not None:
        kp, kd = baumgarte
        if anchors is None:
            raise ValueError("baumgarte stabilization needs the constraint anchors")
        gamma = gamma + kd * (J @ v) + kp * constraint_residual(bm, data, q, cset, anchors)
    return _solve_kkt(M, J, rhs, -gamma)


def solve_small(K: np.ndarray, b: np.ndarray) -> np.ndarray:
    """K^-1 b for a small dense K by LAPACK's dgesv (numpy's solve costs ~4x more per call at this
    size, which dominates the phase dynamics). Raises SingularConstraintError when K is singular."""
    _, _, x, info = _dgesv(K, b)
    if info != 0:
        raise SingularConstraintError(f"singular KKT system (LAPACK dgesv info {info}, size {K.shape[0]})")
    return x


def inverse_small(K: np.ndarray) -> np.ndarray:
    """K^-1 for a small dense K by LAPACK's dgetrf + dgetri. Raises SingularConstraintError."""
    lu, piv, info = _dgetrf(K)
    if info == 0:
        inv, info = _dgetri(lu, piv)
    if info != 0:
        raise SingularConstraintError(f"singular KKT system (LAPACK info {info}, size {K.shape[0]})")
    return inv


def _solve_kkt(M: np.ndarray, J: np.ndarray, rhs: np.ndarray, b: np.ndarray) -> PhaseAcceleration:
    n, m = M.shape[0], J.shape[0]
    K = np.zeros((n + m, n + m))
    K[:n, :n] = M
    K[:n, n:] = J.T
    K[n:, :n] = J
    sol = solve_small(K, np.concatenate([rhs, b]))
    if not np.all(np.isfinite(sol)):
        raise SingularConstraintError("KKT solution is not finite")
    # K [qdd; mu] = [rhs; b] gives M qdd = rhs - J^T mu, so lambda = -mu.
    return PhaseAcceleration(sol[:n], -sol[n:])


def check_consistent(
    bm: BipedModel,
    data: pin.Data,
    q: np.ndarray,
    v: np.ndarray,
    cset: ConstraintSet,
    anchors: dict[str, float] | None = None,
    tol_pos: float = 1e-6,
    tol_vel: float = 1e-6,
) -> None:
    """Raise :class:`StateError` if (q, v) violates the set: toes off the ground or moving, locks moving."""
    q, v = bm.check_state(q, v)
    if cset.rows == 0:
        return
    res_anchor = anchors if anchors is not None else {}
    pin.forwardKinematics(bm.model, data, q)
    for toe in cset.contacts:
        z = bm.toe_position(data, q, toe)[1]
        if abs(z) > tol_pos:
            raise StateError(f"{bm.name}: {toe} is in contact but {z:+.3e} m from the ground")
    if anchors is not None:
        res = constraint_residual(bm, data, q, cset, res_anchor)
        if np.max(np.abs(res)) > tol_pos:
            raise StateError(f"{bm.name}: constraint residual {np.max(np.abs(res)):.3e} exceeds {tol_pos}")
    pin.computeJointJacobians(bm.model, data, q)
    pin.updateFramePlacements(bm.model, data)
    Jv = constraint_jacobian(bm, data, cset) @ v
    if np.max(np.abs(Jv)) > tol_vel:
        rows = row_names(cset)
        worst = int(np.argmax(np.abs(Jv)))
        raise StateError(f"{bm.name}: velocity violates {rows[worst]} by {Jv[worst]:+.3e}")


def row_names(cset: ConstraintSet) -> list[str]:
    """Names of the constraint rows, e.g. ``['toe_left.x', 'toe_left.z', 'knee_left']``."""
    names = []
    for toe in cset.contacts:
        names += [f"{toe}.x", f"{toe}.z"]
    return names + list(cset.locked)
