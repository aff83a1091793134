"""The whole-body controller: one small dense ProxQP per tick, state in, torque out.

Every control tick (1 kHz) :meth:`WholeBodyController.compute` takes the measured state (physical
names: q in m/rad, v in m/s, rad/s, the foot switches and latches, the time in s) and returns the
motor torques (N m, full length, physical names). It solves

    min  sum_j w_j (qdd_j - a*_j)^2 + w_tau |tau - tau_ff|^2 + w_f |f - f_ref|^2
    over x = (qdd [nv], tau [motors of the phase], f [constraint rows of the mode])
    s.t. M qdd + h - f_spring = S^T tau + J^T f           (equations of motion, nv rows)
         J qdd = -Jdot v                                  (held toes and locked joints stay put)
         f_z >= f_min,  |f_x| <= (mu - margin) f_z        (each held toe; f_min = 0 for the unloading toe)
         |tau| <= tau_max
         qdd_knee in [-2 a v - a^2 q, -2 a v + a^2 (q_max - q)]   (knee range barrier, free knees)

with a*_j = a_ref + kp (q_ref - q) + kd (v_ref - v) from the re-timed gait reference
(:mod:`biped.control.reference`; the hip position is tracked relative to the stance toe, so a
shifted foothold or a ground step moves the hip reference with it). The unactuated base and the
passive springs enter only through the dynamics equality, so the torques are consistent with
them; nothing is assumed fully actuated.

Allocation: one ``proxsuite.proxqp.dense.QP`` per *mode* (phase of the schedule x subset of free
springy shins held at their stop), built with fixed dimensions when the controller is built and
initialized once; each tick updates g, A, b, l, u in place, keeps the Hessian and the
preconditioner, and warm-starts from that mode's previous solution. A QP that does not report
``PROXQP_SOLVED`` (or returns non-finite numbers, or torques over the limit) is never applied:
the controller falls back to a PD law on the reference plus its feed-forward, clipped to the
motor limit, counts the failure and keeps the status.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import proxsuite

from biped.control.reference import GaitReference, PhaseTracker
from biped.dynamics.model import BipedModel
from biped.robots.mechanisms import ConstraintSet, Phase

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_INF = 1e20
_SOLVED = proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED


@dataclass(frozen=True)
class WBCGains:
    """Gains and weights of the QP (SI units)."""

    kp: float = 400.0  # 1/s^2, joint position gain of the acceleration target
    kd: float = 40.0  # 1/s, joint rate gain
    kp_base: float = 400.0  # 1/s^2, hip position (base_x, base_z relative to the stance toe)
    kd_base: float = 40.0  # 1/s
    w_joint: float = 1.0  # weight of a hip/knee acceleration error, (rad/s^2)^-2
    w_base: float = 1.0  # weight of a hip acceleration error, (m/s^2)^-2
    w_spring: float = 0.01  # weight on a springy shin's acceleration (it is passive)
    w_tau: float = 1e-3  # (N m)^-2, torque close to the feed-forward
    w_force: float = 1e-5  # N^-2, constraint forces close to the gait's
    f_min: float = 1.0  # N, least normal force on a held toe (the unloading toe may reach 0)
    friction_margin: float = 0.1  # the QP keeps |f_x| <= (mu - margin) f_z: forces drift within a tick
    limit_rate: float = 40.0  # 1/s, knee range barrier
    eps_abs: float = 1e-9  # ProxQP absolute tolerance (the dynamics equality holds to this)
    max_iter: int = 300
    fallback_kp: float = 30.0  # N m/rad, PD of the fallback torque
    fallback_kd: float = 1.0  # N m s/rad
    phase_variable: str = "hip"  # "hip": hip position over the stance toe; "time": time since the phase began


@dataclass
class TickInfo:
    """What one tick did (canonical names for the QP variables)."""

    k: int  # phase index
    step: int
    ok: bool  # the QP solution was applied
    status: str  # ProxQP status name, or the reason of a fallback
    update_us: float  # building and updating the QP (Pinocchio + numpy + qp.update), us
    solve_us: float  # qp.solve alone, us
    iterations: int
    q_ref: np.ndarray  # canonical reference with the stance-toe offset applied
    forces: np.ndarray  # QP constraint forces of the mode (N, N m); empty on a fallback


class _ModeQP:
    """The fixed-size QP of one mode, with its preallocated matrices."""

    def __init__(self, bm: BipedModel, phase: Phase, held: tuple[str, ...], gains: WBCGains):
        self.phase, self.held = phase, held
        self.cset = ConstraintSet(phase.contacts, phase.locked + held)
        nv = bm.nv
        self.nv, self.nm, self.nf = nv, len(phase.motors), self.cset.rows
        self.nc = len(phase.contacts)
        n = nv + self.nm + self.nf
        self.n, self.neq = n, nv + self.nf
        self.motor_idx = np.array([bm.idx(m) for m in phase.motors], dtype=int)
        self.toe_fids = [bm.toe_frame[t] for t in phase.contacts]
        end = phase.end
        self.free_knees = [bm.idx(j) for j in bm.joint_names if j.startswith("knee_") and j not in self.cset.locked
                           and not (end.kind == "knee_lock" and end.target == j)]
        n_in = 3 * self.nc + self.nm + len(self.free_knees)
        self.n_in = n_in
        # equality A x = b; the -S^T block and the lock rows are constant
        self.A = np.zeros((self.neq, n))
        self.b = np.zeros(self.neq)
        for j, i in enumerate(self.motor_idx):
            self.A[i, nv + j] = -1.0
        f0 = nv + self.nm
        for r, jn in enumerate(self.cset.locked):
            i = bm.idx(jn)
            self.A[nv + 2 * self.nc + r, i] = 1.0
            self.A[i, f0 + 2 * self.nc + r] = -1.0
        # inequalities l <= C x <= u
        self.C = np.zeros((n_in, n))
        self.l = np.full(n_in, -_INF)
        self.u = np.full(n_in, _INF)
        mu = bm.friction - gains.friction_margin
        unloading = end.target if end.kind == "take_off" else None
        for c, toe in enumerate(phase.contacts):
            ix, iz = f0 + 2 * c, f0 + 2 * c + 1
            r = 3 * c
            self.C[r, iz] = 1.0
            self.l[r] = 0.0 if toe == unloading else gains.f_min
            self.C[r + 1, ix], self.C[r + 1, iz] = 1.0, -mu  # f_x - mu f_z <= 0
            self.u[r + 1] = 0.0
            self.C[r + 2, ix], self.C[r + 2, iz] = 1.0, mu  # f_x + mu f_z >= 0
            self.l[r + 2] = 0.0
        r0 = 3 * self.nc
        for j in range(self.nm):
            self.C[r0 + j, nv + j] = 1.0
            self.l[r0 + j], self.u[r0 + j] = -bm.torque_limit, bm.torque_limit
        self.knee_rows = r0 + self.nm
        for r, i in enumerate(self.free_knees):
            self.C[self.knee_rows + r, i] = 1.0
        # cost: constant diagonal Hessian
        w = np.empty(nv)
        for i, jn in enumerate(bm.joint_names):
            w[i] = gains.w_base if jn.startswith("base_") else gains.w_spring if jn.startswith("shin_") else gains.w_joint
        self.wq = w
        self.H = np.diag(np.concatenate([w, np.full(self.nm, gains.w_tau), np.full(self.nf, gains.w_force)]))
        self.g = np.zeros(n)
        self.qp = proxsuite.proxqp.dense.QP(n, self.neq, n_in)
        s = self.qp.settings
        s.eps_abs = gains.eps_abs
        s.eps_rel = 0.0
        s.max_iter = gains.max_iter
        s.verbose = False
        s.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        self.initialized = False


class WholeBodyController:
    """The QP tracking controller of one mechanism on a gait reference. Call :meth:`compute` each tick."""

    def __init__(self, bm: BipedModel, reference: GaitReference, gains: WBCGains | None = None, t0: float = 0.0):
        self.bm, self.ref = bm, reference
        self.gains = gains or WBCGains()
        self.data = bm.create_data()
        self.tracker = PhaseTracker(bm, reference, t0=t0)
        self.modes: dict[tuple[int, tuple[str, ...]], _ModeQP] = {}
        springs = [s.joint for s in bm.springs]
        for k, ph in enumerate(bm.mechanism.phases):
            free = [j for j in springs if j not in ph.locked and not (ph.end.kind == "joint_stop" and ph.end.target == j)]
            for r in range(len(free) + 1):
                for held in itertools.combinations(free, r):
                    self.modes[(k, held)] = _ModeQP(bm, ph, held, self.gains)
        self._free = {k: {j for (kk, held) in self.modes if kk == k for j in held} for k in range(len(bm.mechanism.phases))}
        g = self.gains
        self.kp = np.array([g.kp_base if j.startswith("base_") else g.kp for j in bm.joint_names])
        self.kd = np.array([g.kd_base if j.startswith("base_") else g.kd for j in bm.joint_names])
        self.ix, self.iz = bm.idx("base_x"), bm.idx("base_z")
        self.stance_fid = bm.toe_frame["toe_left"]
        self.P = bm.swap_permutation
        if self.gains.phase_variable not in ("time", "hip"):
            raise ValueError(f"phase_variable must be 'time' or 'hip', got {self.gains.phase_variable!r}")
        self._hip_phase = self.gains.phase_variable == "hip"
        self.failures = 0
        self.statuses: dict[str, int] = {}
        self.last_tau = np.zeros(bm.nv)
        self._zero = np.zeros(bm.nv)
        self.info: TickInfo | None = None
        self.recorded: list | None = None  # set to [] to keep every tick's QP (bench/bench_track.py)

    # ---- the tick -----------------------------------------------------------------------------
    def compute(self, t: float, q: np.ndarray, v: np.ndarray, contacts: frozenset[str],
                latched: frozenset[str]) -> np.ndarray:
        """Motor torques (N m, full length, physical names) for the measured state at time t (s)."""
        t_in = time.perf_counter()
        tr = self.tracker
        tr.update(t, contacts, latched)
        odd = tr.step % 2 == 1
        if odd:
            q, v = q[self.P], v[self.P]
        k = tr.k
        held = tuple(sorted(j for j in tr.canonical(latched) if j in self._free[k]))
        mode = self.modes[(k, held)]
        nv = self.bm.nv
        if not np.isfinite(q @ q + v @ v):
            ref = self.ref.row(k, t - tr.t_start)
            return self._fallback(t_in, mode, k, tr.step, "non-finite measurement", ref[:nv], ref[nv: 2 * nv],
                                  ref[3 * nv: 4 * nv], q, v, odd)
        model, data = self.bm.model, self.data
        M = pin.crba(model, data, q)
        h = pin.nonLinearEffects(model, data, q, v)
        pin.computeJointJacobians(model, data, q)
        pin.forwardKinematics(model, data, q, v, self._zero)
        pin.updateFramePlacements(model, data)
        toe = data.oMf[self.stance_fid].translation
        if self._hip_phase:
            ref = self.ref.row(k, self.ref.phase_time_from_hip(k, q[self.ix] - toe[0]))
        else:
            ref = self.ref.row(k, t - tr.t_start)
        q_ref, v_ref, a_ref, tau_ff = ref[:nv], ref[nv: 2 * nv], ref[2 * nv: 3 * nv], ref[3 * nv: 4 * nv]
        st = self.ref.stance_toe[k]
        q_ref = q_ref.copy()
        q_ref[self.ix] += toe[0] - st[0]
        q_ref[self.iz] += toe[2] - st[1]
        a_star = a_ref + self.kp * (q_ref - q) + self.kd * (v_ref - v)
        A, b = mode.A, mode.b
        A[:nv, :nv] = M
        f0 = nv + mode.nm
        b[:nv] = -h
        for s in self.bm.springs:
            b[s.index] += -s.stiffness * (q[s.index] - s.rest) - s.damping * v[s.index]
        for c, fid in enumerate(mode.toe_fids):
            J6 = pin.getFrameJacobian(model, data, fid, _LWA)
            r = nv + 2 * c
            A[r, :nv] = J6[0]
            A[r + 1, :nv] = J6[2]
            A[:nv, f0 + 2 * c] = -J6[0]
            A[:nv, f0 + 2 * c + 1] = -J6[2]
            acc = pin.getFrameClassicalAcceleration(model, data, fid, _LWA).linear
            b[r] = -acc[0]
            b[r + 1] = -acc[2]
        gvec = mode.g
        gvec[:nv] = -mode.wq * a_star
        gvec[nv:f0] = -self.gains.w_tau * tau_ff[mode.motor_idx]
        fr = ref[4 * nv:]
        gvec[f0: f0 + len(fr)] = -self.gains.w_force * fr
        if mode.free_knees:
            al = self.gains.limit_rate
            kn = mode.free_knees
            qk, vk = q[kn], v[kn]
            mode.l[mode.knee_rows:] = -2.0 * al * vk - al * al * (qk - self.bm.lower_limit[kn])
            mode.u[mode.knee_rows:] = -2.0 * al * vk + al * al * (self.bm.upper_limit[kn] - qk)
        qp = mode.qp
        if not mode.initialized:
            qp.init(mode.H, gvec, A, b, mode.C, mode.l, mode.u)
            mode.initialized = True
        else:
            qp.update(g=gvec, A=A, b=b, l=mode.l, u=mode.u, update_preconditioner=False)
        t_solve = time.perf_counter()
        qp.solve()
        t_done = time.perf_counter()
        res = qp.results
        if self.recorded is not None:
            self.recorded.append(((k, held), mode.H.copy(), gvec.copy(), A.copy(), b.copy(), mode.C.copy(),
                                  mode.l.copy(), mode.u.copy(), res.x.copy(), res.info.status == _SOLVED))
        status = res.info.status
        x = res.x
        tau_m = x[nv:f0]
        lim = self.bm.torque_limit
        if status != _SOLVED or not np.all(np.isfinite(x)) or np.max(np.abs(tau_m), initial=0.0) > lim * (1 + 1e-6):
            reason = status.name if status != _SOLVED else "non-finite or over-limit solution"
            return self._fallback(t_in, mode, k, tr.step, reason, q_ref, v_ref, tau_ff, q, v, odd,
                                  (t_solve - t_in) * 1e6, (t_done - t_solve) * 1e6, int(res.info.iter))
        tau = np.zeros(nv)
        tau[mode.motor_idx] = np.clip(tau_m, -lim, lim)
        out = tau[self.P] if odd else tau
        self.last_tau = out
        self.info = TickInfo(k, tr.step, True, "PROXQP_SOLVED", (t_solve - t_in) * 1e6, (t_done - t_solve) * 1e6,
                             int(res.info.iter), q_ref, x[f0:].copy())
        return out

    def __call__(self, meas) -> np.ndarray:
        """``compute`` on a :class:`biped.dynamics.plant.Measurement`."""
        return self.compute(meas.t, meas.q, meas.v, meas.contacts, meas.latched)

    def _fallback(self, t_in, mode, k, step, reason, q_ref, v_ref, tau_ff, q, v, odd, upd_us=0.0, solve_us=0.0, it=0):
        """The safe torque: PD on the reference plus feed-forward, clipped; counted and recorded."""
        g = self.gains
        tau = np.zeros(self.bm.nv)
        mi = mode.motor_idx
        if np.all(np.isfinite(q)) and np.all(np.isfinite(v)):
            tau[mi] = tau_ff[mi] + g.fallback_kp * (q_ref[mi] - q[mi]) + g.fallback_kd * (v_ref[mi] - v[mi])
        tau = np.clip(tau, -self.bm.torque_limit, self.bm.torque_limit)
        out = tau[self.P] if odd else tau
        self.failures += 1
        self.statuses[reason] = self.statuses.get(reason, 0) + 1
        self.last_tau = out
        self.info = TickInfo(k, step, False, reason, upd_us if upd_us else (time.perf_counter() - t_in) * 1e6,
                             solve_us, it, q_ref, np.zeros(0))
        return out
