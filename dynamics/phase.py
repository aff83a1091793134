"""Constrained forward dynamics of one phase, with its ground reaction forces.

Equations of motion of every phase (Pinocchio's CRBA for M, RNEA for h = C v + g):

    M(q) qdd + h(q, v) = tau + f_spring(q, v) + J(q)^T lambda
    J(q) qdd + Jdot(q, v) v = -baumgarte terms (0 by default)

solved as one KKT system. ``tau`` is the full-length generalized torque (N m on hips and knees,
zero elsewhere); ``lambda`` stacks the ground forces on each contact toe (N, world x and z) and
the generalized forces of the locks (N m or N), in the row order of
:mod:`biped.dynamics.constraints`.

Without Baumgarte terms the dynamics run on a :class:`PhaseSolver`, the set's indices and KKT
matrix prepared once (one per thread, :func:`phase_solver`; the plant owns its own): the same
Pinocchio calls and floating-point operations as the general path, bit for bit, at a fraction of
its Python cost. The impact maps (:mod:`biped.dynamics.impact`) solve on the same matrix.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dgesv as _dgesv
from scipy.linalg.lapack import dgetrf as _dgetrf
from scipy.linalg.lapack import dgetri as _dgetri

from biped.dynamics.constraints import constraint_drift, constraint_jacobian, constraint_residual
from biped.dynamics.model import BipedModel, StateError
from biped.robots.mechanisms import ConstraintSet

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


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
    if baumgarte is None:
        qdd, forces = phase_solver(bm, cset).solve(data, q, v, tau)
        return PhaseAcceleration(qdd, forces)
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


class PhaseSolver:
    """:func:`forward_dynamics` (without Baumgarte terms) of one model and constraint set, compiled once.

    The frame ids, lock and spring indices and the KKT matrix and right-hand side are prepared at
    construction and reused by every :meth:`solve`, which makes the same Pinocchio calls and the
    same floating-point operations as the general path (the results are equal bit for bit) with no
    per-call lookup and few allocations. A solver holds buffers: one per thread (the plant owns its
    own; :func:`phase_solver` keeps one per thread).
    """

    def __init__(self, bm: BipedModel, cset: ConstraintSet):
        self.model = bm.model
        n, m = bm.nv, cset.rows
        self.n, self.m = n, m
        self.frames = tuple(bm.toe_frame[t] for t in cset.contacts)
        self.spring_idx = np.array([s.index for s in bm.springs], dtype=int)
        self.spring_k = np.array([-s.stiffness for s in bm.springs])  # N/m, with its sign
        self.spring_rest = np.array([s.rest for s in bm.springs])  # m
        self.spring_d = np.array([s.damping for s in bm.springs])  # N s/m
        self._f = np.zeros(n)  # spring force buffer (N)
        self._zero = np.zeros(n)
        K = self.K = np.zeros((n + m, n + m))
        nc = 2 * len(cset.contacts)
        for r, j in enumerate(cset.locked):
            K[n + nc + r, bm.idx(j)] = 1.0
            K[bm.idx(j), n + nc + r] = 1.0
        b = self.b = np.zeros(n + m)
        self._b_impact = np.zeros(n + m)  # [M v-; 0] of an impact
        # views written by each call (slicing costs ~0.2 us each): M, the right-hand side, and per
        # toe its frame, its J rows (x and z), their transposed columns and its -Jdot v rows
        self._KM, self._rhs = K[:n, :n], b[:n]
        self._toes = tuple((fid, K[n + 2 * c: n + 2 * c + 2, :n], K[:n, n + 2 * c: n + 2 * c + 2].T,
                            b[n + 2 * c: n + 2 * c + 2]) for c, fid in enumerate(self.frames))

    def solve(self, data: pin.Data, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(qdd, lambda) at (q, v) under ``tau``: m/s^2 and rad/s^2; N for toe rows, N m or N for
        locks (new arrays). With constraints, ``data`` holds the kinematics at (q, v) with its frame
        placements afterwards."""
        sol = self.solution(data, q, v, tau)
        return sol[: self.n], -sol[self.n:]

    def solution(self, data: pin.Data, q: np.ndarray, v: np.ndarray, tau: np.ndarray,
                 frames: bool = True) -> np.ndarray:
        """The KKT solution [qdd; -lambda] (a new array; see :meth:`solve`). ``frames=False`` leaves
        ``data``'s frame placements as they were (the toes' Jacobians place their own frames: the
        same solution, for a caller that reads no frame)."""
        model = self.model
        M = pin.crba(model, data, q)
        h = pin.nonLinearEffects(model, data, q, v)
        rhs = self._rhs
        if len(self.spring_idx):
            f, i = self._f, self.spring_idx
            f[i] = self.spring_k * (q[i] - self.spring_rest) - self.spring_d * v[i]
            np.add(tau, f, out=rhs)
            np.subtract(rhs, h, out=rhs)
        else:  # tau + 0 - h: the zero spring force changes no bit of a nonzero difference
            np.subtract(tau, h, out=rhs)
        if self.m == 0:
            return solve_small(M, rhs)
        pin.forwardKinematics(model, data, q, v, self._zero)
        pin.computeJointJacobians(model, data)  # from the placements just computed: the same J, one pass less
        if frames:
            pin.updateFramePlacements(model, data)
        self._KM[...] = M
        for fid, rows, cols, gamma in self._toes:
            J = pin.getFrameJacobian(model, data, fid, _LWA)[0:3:2]  # x and z rows
            rows[...] = J
            cols[...] = J
            np.negative(pin.getFrameClassicalAcceleration(model, data, fid, _LWA).linear[0:3:2], out=gamma)
        sol = solve_small(self.K, self.b)
        # finite iff every entry is (|x| < 1e154: accelerations and forces); x.dot(x) costs less than isfinite
        if not math.isfinite(sol.dot(sol)):
            raise SingularConstraintError("KKT solution is not finite")
        # K [qdd; mu] = [rhs; b] gives M qdd = rhs - J^T mu, so lambda = -mu.
        return sol

    def impact(self, data: pin.Data, q: np.ndarray, v_minus: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(M, [v+; -Lambda]) of the plastic impact onto the set at q (the KKT system of
        :func:`biped.dynamics.impact.impact_map`, on this solver's matrix). Raises
        SingularConstraintError."""
        model = self.model
        M = pin.crba(model, data, q)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        self._KM[...] = M
        for fid, rows, cols, _gamma in self._toes:
            J = pin.getFrameJacobian(model, data, fid, _LWA)[0:3:2]
            rows[...] = J
            cols[...] = J
        b = self._b_impact
        np.matmul(M, v_minus, out=b[: self.n])
        return M, solve_small(self.K, b)


_solvers = threading.local()


def phase_solver(bm: BipedModel, cset: ConstraintSet) -> PhaseSolver:
    """This thread's :class:`PhaseSolver` of ``bm`` and ``cset`` (built on first use)."""
    cache = getattr(_solvers, "cache", None)
    if cache is None or len(cache) > 1024:
        cache = _solvers.cache = {}
    key = (id(bm), cset)
    hit = cache.get(key)
    if hit is None or hit[0] is not bm:
        hit = cache[key] = (bm, PhaseSolver(bm, cset))
    return hit[1]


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
