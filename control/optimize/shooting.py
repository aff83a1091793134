"""The dynamics pieces of the gait NLP: a phase's constrained dynamics, its RK4 shooting
segments, their analytic derivatives, and the kinematics and event maps its rows evaluate.

:class:`ShootingMixin` is a part of :class:`biped.control.optimize.nlp.GaitNLP`; it needs the
NLP's ``bm``, ``data``, ``opts``, ``phases``, ``nv``, ``nx``, ``motor_idx`` and its stiffness
helpers (``spring_tau``, ``spring_direction``, ``model_stiffness``, ``_spring_index``).

The derivatives are exact: forward sensitivities of the RK4 steps through Pinocchio's analytic
dynamics derivatives (:mod:`biped.dynamics.derivatives`), the stiffness column included (d qdd /
dk is the constrained dynamics' response to the generalized force -(q - rest) on the spring
joints).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Callable

import numpy as np
import pinocchio as pin

from biped.dynamics.derivatives import forward_dynamics_derivatives
from biped.dynamics.impact import impact_map
from biped.dynamics.phase import forward_dynamics

if TYPE_CHECKING:
    from biped.control.optimize.options import TranscriptionOptions
    from biped.dynamics.model import BipedModel
    from biped.robots.mechanisms import Phase


class ShootingMixin:
    """Dynamics, RK4 segments, toe kinematics and event maps of the NLP's phases (N, m, s)."""

    # the NLP's attributes this part reads (set by GaitNLP.__init__)
    bm: BipedModel
    data: pin.Data
    opts: TranscriptionOptions
    phases: tuple[Phase, ...]
    nv: int
    nx: int
    motor_idx: list[np.ndarray]
    model_stiffness: float
    _spring_index: np.ndarray
    spring_tau: Callable[[np.ndarray, float | None], np.ndarray]
    spring_direction: Callable[[np.ndarray], np.ndarray]

    def full_tau(self, p: int, u: np.ndarray) -> np.ndarray:
        tau = np.zeros(self.nv)
        tau[self.motor_idx[p]] = u
        return tau


    def xdot(self, p: int, x: np.ndarray, u: np.ndarray, k: float | None = None) -> np.ndarray:
        """[v, qdd] of phase p at x under motor torques u, the springs of stiffness k (N/m; None:
        the model's)."""
        nv = self.nv
        tau = self.full_tau(p, u) + self.spring_tau(x[:nv], k)
        acc = forward_dynamics(self.bm, self.data, x[:nv], x[nv:], tau, self.phases[p].constraints)
        return np.concatenate([x[nv:], acc.qdd])

    def rk4_segment(self, p: int, x: np.ndarray, u0: np.ndarray, u1: np.ndarray, h: float,
                    inner: list | None = None, k: float | None = None) -> np.ndarray:
        """Integrate one segment of duration h (s) with u linear from u0 to u1 (RK4, substeps),
        the springs of stiffness k (N/m; None: the model's).

        ``inner``, if given, receives the states at the interior substep ends."""
        m = self.opts.substeps
        dt = h / m
        for j in range(m):
            a, b = j / m, (j + 0.5) / m
            c = (j + 1) / m
            ua, ub, uc = u0 + a * (u1 - u0), u0 + b * (u1 - u0), u0 + c * (u1 - u0)
            k1 = self.xdot(p, x, ua, k)
            x2 = x + 0.5 * dt * k1
            k2 = self.xdot(p, x2, ub, k)
            x3 = x + 0.5 * dt * k2
            k3 = self.xdot(p, x3, ub, k)
            x4 = x + dt * k3
            k4 = self.xdot(p, x4, uc, k)
            x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            if inner is not None and j < m - 1:
                inner.append(x)
        return x

    def point_powers(self, p: int, points: list[np.ndarray], u0: np.ndarray, u1: np.ndarray) -> np.ndarray:
        """Motor powers qdot_m u_m (W) at a segment's substep points (start, interior ends, end)."""
        mi, nv = self.motor_idx[p], self.nv
        m = len(points) - 1
        return np.array([xk[nv:][mi] * (u0 + (k / m) * (u1 - u0)) for k, xk in enumerate(points)])

    def _xdot_jac(self, p: int, x: np.ndarray, u: np.ndarray, k: float | None = None):
        """xdot, d xdot / dx (nx, nx), d xdot / du (nx, nm) and the constraint forces with their
        derivatives (rows, nx) and (rows, nm), from Pinocchio's analytic dynamics derivatives.

        With a stiffness k (N/m, see :meth:`spring_tau`) the input derivatives get one more
        column, d / dk (per N/m): the constrained dynamics' response to the generalized force
        -(q - rest) on the spring joints, i.e. d qdd / d tau times :meth:`spring_direction`; and
        d / dq gains that force's own dependence on q, -(k - k_model) on the spring joints."""
        nv = self.nv
        q = x[:nv]
        d = forward_dynamics_derivatives(self.bm, self.data, q, x[nv:], self.full_tau(p, u) + self.spring_tau(q, k),
                                         self.phases[p].constraints)
        mi = self.motor_idx[p]
        dqdd_dq, dforces_dq = d.dqdd_dq, d.dforces_dq
        if k is not None:
            si, dk = self._spring_index, k - self.model_stiffness
            dqdd_dq, dforces_dq = dqdd_dq.copy(), dforces_dq.copy()
            dqdd_dq[:, si] -= dk * d.dqdd_dtau[:, si]
            dforces_dq[:, si] -= dk * d.dforces_dtau[:, si]
            sd = self.spring_direction(q)
            mi_cols = (d.dqdd_dtau[:, mi], d.dqdd_dtau @ sd)
            f_cols = (d.dforces_dtau[:, mi], d.dforces_dtau @ sd)
            qdd_u, forces_u = np.column_stack(mi_cols), np.column_stack(f_cols)
        else:
            qdd_u, forces_u = d.dqdd_dtau[:, mi], d.dforces_dtau[:, mi]
        A = np.zeros((self.nx, self.nx))
        A[:nv, nv:] = np.eye(nv)
        A[nv:, :nv] = dqdd_dq
        A[nv:, nv:] = d.dqdd_dv
        B = np.zeros((self.nx, qdd_u.shape[1]))
        B[nv:] = qdd_u
        Fx = np.hstack([dforces_dq, d.dforces_dv])
        return np.concatenate([x[nv:], d.qdd]), A, B, d.forces, Fx, forces_u

    def forces(self, p: int, x: np.ndarray, u: np.ndarray, k: float | None = None) -> np.ndarray:
        """Constraint forces of phase p (N, N m) at x under u, the springs of stiffness k (N/m)."""
        nv = self.nv
        return forward_dynamics(self.bm, self.data, x[:nv], x[nv:], self.full_tau(p, u) + self.spring_tau(x[:nv], k),
                                self.phases[p].constraints).forces

    def toe_state(self, x: np.ndarray, toe: str) -> tuple[np.ndarray, np.ndarray]:
        """Toe (x, z) position (m) and velocity (m/s)."""
        bm, nv = self.bm, self.nv
        fid = bm.toe_frame[toe]
        pin.forwardKinematics(bm.model, self.data, x[:nv], x[nv:])
        pin.updateFramePlacement(bm.model, self.data, fid)
        pos = self.data.oMf[fid].translation[[0, 2]].copy()
        vel = pin.getFrameVelocity(bm.model, self.data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED).linear[[0, 2]]
        return pos, vel.copy()

    def event_velocity(self, p: int, x: np.ndarray) -> tuple[np.ndarray, object]:
        """v+ of the event that ends phase p (impact map or identity), without admissibility checks."""
        nv = self.nv
        ev = self.phases[p].end
        if ev.kind == "take_off":
            return x[nv:].copy(), None
        cset = self.bm.mechanism.impact_constraints(p)
        res = impact_map(self.bm, self.data, x[:nv], x[nv:], cset)
        return res.v_plus, res

