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
         x_dd = -r x_d                                    (a stance toe whose switch is open: a hop)

with a*_j = a_ref + kp (q_ref - q) + kd (v_ref - v) from the re-timed gait reference
(:mod:`biped.control.track.reference`; the hip position is tracked relative to the stance toe, so a
shifted foothold or a ground step moves the hip reference with it). The unactuated base and the
passive springs enter only through the dynamics equality, so the torques are consistent with
them; nothing is assumed fully actuated.

Allocation: one ``proxsuite.proxqp.dense.QP`` per *mode* (phase of the schedule x subset of free
springy shins held at their stop x subset of its contacts off the ground), built with fixed
dimensions when the controller is built and initialized once; each tick updates g, A, b, l, u in place, keeps the Hessian and the
preconditioner, and warm-starts from that mode's previous solution. A QP that does not report
``PROXQP_SOLVED`` (or returns non-finite numbers, or torques over the limit) is never applied:
the controller falls back to a PD law on the reference plus its feed-forward, clipped to the
motor limit, counts the failure and keeps the status.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import proxsuite
from scipy.linalg.lapack import dgesv as _dgesv  # LAPACK directly: numpy's solve costs ~10 us more per call

from biped.control.track.mass_estimate import MassScaleEstimator
from biped.control.track.mass_schedule import MassScheduledReference
from biped.control.track.reference import GaitReference, PhaseTracker
from biped.dynamics.constraints import constraint_drift, constraint_jacobian
from biped.dynamics.impact import impact_map
from biped.dynamics.model import BipedModel
from biped.dynamics.phase import SingularConstraintError
from biped.robots.mechanisms import ConstraintSet, swap_name

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_INF = 1e20
_SOLVED = proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
NON_FINITE_MEASUREMENT = "non-finite measurement"
BAD_SOLUTION = "non-finite or over-limit solution"
#: every status a tick can report: ProxQP's outputs, then the controller's own fallback reasons
STATUSES = tuple(proxsuite.proxqp.QPSolverOutput.__members__) + (NON_FINITE_MEASUREMENT, BAD_SOLUTION)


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
    w_force: float = 0.1  # N^-2, constraint forces close to the gait's (fixes the internal force of a double support)
    f_min: float = 1.0  # N, least normal force on a held toe (the unloading toe may reach 0)
    friction_margin: float = 0.1  # the QP keeps |f_x| <= (mu - margin) f_z: forces drift within a tick
    limit_rate: float = 200.0  # 1/s, knee range barrier (40/s would stop the gaits' fast swing-knee extensions)
    eps_abs: float = 1e-9  # ProxQP absolute tolerance (the dynamics equality holds to this)
    max_iter: int = 300
    impulse_margin: float = 0.02  # the touch-down impulse keeps |L_x| <= (mu - this) L_z (the gaits touch down near mu)
    impulse_horizon: float = 0.0  # s: this close to a predicted touch-down its impulse is kept in the cone (0: off)
    event_horizon: float = 1e-3  # s: a tick whose phase end is predicted this close also keeps the next mode's cone
    cone_lookahead: float = 1.0  # ticks: the cone also holds for the forces drifted this many ticks ahead
    lift_force: float = 0.5  # N, the pull a toe the controller lifts must get in the held dynamics (it leaves at once)
    # N: an unloading toe this light (in the QP's model) is lifted. At 2 N a 10 % lighter plant's
    # real toe force was already near 0 and its toe slid in the double support; 6 N walks it, and
    # the four nominal walks are unchanged (README, "Tracking controller")
    lift_below: float = 6.0
    lift_acceleration: float = 2.0  # m/s^2, least upward acceleration of a toe the controller lifts
    fallback_kp: float = 30.0  # N m/rad, PD of the fallback torque
    fallback_kd: float = 1.0  # N m s/rad
    phase_variable: str = "hip"  # "hip": hip position over the stance toe; "time": time since the phase began
    # s: with the hip phase variable, the phase time lags the time since the phase began by at most
    # this. Unbounded, a hip that stops freezes the reference where it is and the robot can stand
    # still: the step-robust kneed gait on a 10 % lighter plant balanced on its stance toe for 20 s
    # (README, "Tracking controller")
    phase_lag_max: float = 0.05
    # 1/s: a stance toe the plant reports off the ground (its switch open: a hop) gets x_dd = -rate x_d,
    # its sliding velocity driven to zero before it lands (a landing that slides needs an impulse
    # outside the cone); the QP then holds only the toes on the ground. 0: off (the QP assumes the
    # phase's contacts whatever the switches say; the robust kneed gait's -0.5 N s hop then lands
    # sliding, README "Tracking controller")
    landing_rate: float = 100.0
    # 1/s: the controller estimates the plant's mass scale online from each single-support tick's
    # measured velocity change (control/mass_estimate.py, forgetting time constant 1 / rate) and
    # scales its model's M and h by it. 0: off (the model's masses as they are)
    mass_rate: float = 0.0
    mass_sample_every: int = 2  # the estimate samples one tick in this many (README: 10 walked fewer)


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
    margins: int = 3  # margins the solution kept: 3 all, 2 not the impulse cone, 1 nor the next mode's cone, 0 none
    mass_scale: float = 1.0  # the plant's mass scale the model used (WBCGains.mass_rate; 1 when off)


def held_force_map(M: np.ndarray, J: np.ndarray, gamma: np.ndarray, rhs: np.ndarray,
                   motor_idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Constraint forces as an affine map of the motor torques, f = F tau_m + f0 (N, N m).

    From M qdd = S^T tau_m + J^T f + rhs and J qdd = -gamma (gamma = Jdot v, m/s^2; rhs = spring
    forces - h, N m), with S selecting the joints ``motor_idx``:
    f = -(J M^-1 J^T)^-1 (gamma + J M^-1 (S^T tau_m + rhs)).
    """
    JMi = np.linalg.solve(M, J.T).T  # M is symmetric
    W = JMi @ J.T
    F = -np.linalg.solve(W, JMi[:, motor_idx])
    f0 = -np.linalg.solve(W, gamma + JMi @ rhs)
    return F, f0


class _ModeQP:
    """The fixed-size QP of one mode, with its preallocated matrices."""

    def __init__(self, bm: BipedModel, k: int, held: tuple[str, ...], gains: WBCGains, ref_rows: int | None = None,
                 airborne: tuple[str, ...] = ()):
        """``ref_rows``: the reference's constraint forces of phase k (default: the phase's constraint rows).
        ``airborne``: contacts of the phase that are off the ground (a hop): not held, each with a
        landing row (``WBCGains.landing_rate``); such a mode has no force reference and no event rows."""
        phase = bm.mechanism.phases[k]
        self.phase, self.held, self.airborne = phase, held, airborne
        self.contact_set = frozenset(phase.contacts)
        contacts = tuple(c for c in phase.contacts if c not in airborne)
        self.cset = ConstraintSet(contacts, phase.locked + held)
        nv = bm.nv
        self.nv, self.nm, self.nf = nv, len(phase.motors), self.cset.rows
        self.nc = len(contacts)
        n = nv + self.nm + self.nf
        self.n, self.neq = n, nv + self.nf
        self.motor_idx = np.array([bm.idx(m) for m in phase.motors], dtype=int)
        self.toe_fids = [bm.toe_frame[t] for t in contacts]
        self.motor_idx_odd = np.argsort(bm.swap_permutation)[self.motor_idx]  # where the motors land in tau[P]
        end = phase.end
        self.free_knees = [bm.idx(j) for j in bm.joint_names if j.startswith("knee_") and j not in self.cset.locked
                           and not (end.kind == "knee_lock" and end.target == j)]
        # toes off the ground in this phase: two lift rows each, active only while the toe's switch is
        # still closed (the controller ended the phase before the plant's take-off)
        self.swing_toes = tuple(t for t in bm.toe_frame if t not in phase.contacts)
        self.swing_fids = [bm.toe_frame[t] for t in self.swing_toes]
        # the constraint set after the phase's ending event (not a take-off: the controller lifts the
        # toe itself), and its motors among this phase's: three cone rows per toe on the torques,
        # active in a tick that the event is predicted to fall in
        mech = bm.mechanism
        if end.kind != "take_off" and not airborne:
            last = k + 1 == len(mech.phases)
            nxt = mech.phases[(k + 1) % len(mech.phases)]
            nxt_motors = {swap_name(m) for m in nxt.motors} if last else set(nxt.motors)
            self.post_set: ConstraintSet | None = mech.next_constraints(k)
            self.impact_set = mech.impact_constraints(k)
            self.post_cols = np.array([j for j, m in enumerate(phase.motors) if m in nxt_motors], dtype=int)
            n_post = 3 * len(self.post_set.contacts)
        else:
            self.post_set, n_post = None, 0
        # a touch-down's plastic impulse, predicted from the toe velocity at the contact: three cone
        # rows for the new toe, a no-pull row for each toe the impact holds
        if end.kind == "touch_down" and not airborne:
            self.new_toe = self.impact_set.contacts.index(end.target)
            n_imp = 3 + len(self.impact_set.contacts) - 1
        else:
            self.new_toe, n_imp = None, 0
        self.air_fids = [bm.toe_frame[t] for t in airborne]
        n_in = (3 * self.nc + self.nm + len(self.free_knees) + 2 * len(self.swing_toes) + n_post + n_imp
                + len(airborne))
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
        unloading = end.target if end.kind == "take_off" and end.target in contacts else None
        self.unloading = contacts.index(unloading) if unloading else None
        self.f_floor = np.array([0.0 if toe == unloading else gains.f_min for toe in contacts])
        self.qf_cols = np.r_[0:nv, f0:n]
        for c, toe in enumerate(contacts):
            ix, iz = f0 + 2 * c, f0 + 2 * c + 1
            r = 3 * c
            self.C[r, iz] = 1.0
            self.l[r] = self.f_floor[c]  # constant: the tick only moves the cone rows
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
        # (row, joint, lower, upper limit in rad) as Python ints and floats: the barrier is computed per knee
        self.knees = [(self.knee_rows + r, j, float(bm.lower_limit[j]), float(bm.upper_limit[j]))
                      for r, j in enumerate(self.free_knees)]
        self.lift_rows = self.knee_rows + len(self.free_knees)
        self.lifting = False  # lift rows set at the last update
        self.event_rows = self.lift_rows + 2 * len(self.swing_toes)
        self.event_on = False  # post-event rows set at the last update
        self.impulse_rows = self.event_rows + n_post
        self.impulse_on = False  # touch-down impulse rows set at the last update
        self.landing_rows = self.impulse_rows + n_imp  # one per airborne contact, set every tick
        self.rows_off(self.lift_rows, n_in)

        # cost: constant diagonal Hessian
        w = np.empty(nv)
        for i, jn in enumerate(bm.joint_names):
            w[i] = gains.w_base if jn.startswith("base_") else gains.w_spring if jn.startswith("shin_") else gains.w_joint
        self.wq = w
        self.H = np.diag(np.concatenate([w, np.full(self.nm, gains.w_tau), np.full(self.nf, gains.w_force)]))
        self.g = np.zeros(n)
        # the linear cost from the reference row in two ufuncs: g_q = -w a*, and the motor torques and
        # reference forces at once, g_tf = coef * row[ref_cols] (the same products as elementwise)
        ref_rows = phase.constraints.rows if ref_rows is None else ref_rows
        self.neg_wq = -w
        self.g_q = self.g[:nv]
        self.g_tf = self.g[nv: f0 + ref_rows]
        self.g_coef = np.concatenate([np.full(self.nm, -gains.w_tau), np.full(ref_rows, -gains.w_force)])
        self.ref_cols = np.concatenate([3 * nv + self.motor_idx, 4 * nv + np.arange(ref_rows)])
        # views of the equality rows written each tick (slicing them costs ~0.3 us each): M, the spring
        # and bias forces, the motor columns (-S^T) and per held toe (frame, J rows, -J^T columns as a
        # transposed view, -Jdot v rows)
        self.A_M = self.A[:nv, :nv]
        self.b_q = self.b[:nv]
        self.A_tau = self.A[:, nv: f0]
        self.toe_rows = [(fid, self.A[nv + 2 * c: nv + 2 * c + 2, :nv], self.A[:nv, f0 + 2 * c: f0 + 2 * c + 2].T,
                          self.b[nv + 2 * c: nv + 2 * c + 2]) for c, fid in enumerate(self.toe_fids)]
        # the ending event's frame (touch-down) or joint and its stop (rad, m)
        self.end_fid = bm.toe_frame[end.target] if end.kind == "touch_down" else None
        self.end_joint = None
        if end.kind not in ("touch_down", "take_off"):
            self.end_joint = (bm.idx(end.target), float(bm.lower_limit[bm.idx(end.target)]))
        self.qp = proxsuite.proxqp.dense.QP(n, self.neq, n_in)
        s = self.qp.settings
        s.eps_abs = gains.eps_abs
        s.eps_rel = 0.0
        s.max_iter = gains.max_iter
        s.verbose = False
        s.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        self.warm = True  # the settings ask for a warm start (setting it costs ~3 us: only on a change)
        # ProxQP returns its results and their x by reference, sized once (init and solve write in
        # place): kept, they save ~4 us a tick over qp.results.x
        self.res = self.qp.results
        self.x = self.res.x
        self.initialized = False

    def rows_off(self, r0: int, r1: int) -> None:
        """Inactive optional rows: unbounded, on a unit row (an all-zero row upsets the solver's scaling)."""
        self.C[r0:r1] = 0.0
        self.C[r0:r1, 0] = 1.0
        self.l[r0:r1] = -_INF
        self.u[r0:r1] = _INF


def _a(kind: type) -> str:
    """'a float', 'an int', 'a str' (for error messages)."""
    return f"{'an' if kind.__name__[0] in 'aeiou' else 'a'} {kind.__name__}"


def parse_gains(items: list[str], base: dict | None = None, base_name: str = "tracking_gains"):
    """``WBCGains`` from ``NAME=VALUE`` strings (each value converted to the field's type) over
    ``base`` (a gait file's ``tracking_gains``, :func:`~biped.control.formats.gait.tracking_gains`;
    a bad name or value there is an error naming ``base_name``.NAME)."""
    fields = {f.name: f for f in dataclasses.fields(WBCGains)}
    default = WBCGains()

    def convert(name, raw, what):
        if name not in fields:
            raise ValueError(f"{what}: expected NAME=VALUE with NAME one of {', '.join(fields)}")
        kind = type(getattr(default, name))
        try:
            value = kind(raw)
            if kind is int and float(raw) != value:  # int(100.5) would silently truncate
                raise ValueError
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{what}: {name} takes {_a(kind)}, got {raw!r}") from exc
        return value

    values = {}
    for name, raw in (base or {}).items():  # a file's values: numbers for numbers, names for names
        what = f"{base_name}.{name}"
        if name in fields and isinstance(raw, str) != isinstance(getattr(default, name), str):
            raise ValueError(f"{what}: {name} takes {_a(type(getattr(default, name)))}, got {raw!r}")
        values[name] = convert(name, raw, what)
    for item in items:
        name, eq, raw = item.partition("=")
        values[name] = convert(name if eq else "", raw, f"--gain {item!r}")
    return WBCGains(**values)


class WholeBodyController:
    """The QP tracking controller of one mechanism on a gait reference. Call :meth:`compute` each tick."""

    def __init__(self, bm: BipedModel, reference: GaitReference, gains: WBCGains | None = None, t0: float = 0.0,
                 control_dt: float = 1e-3, start_phase: int = 0, schedule: MassScheduledReference | None = None):
        """``schedule``: the gait's members by mass scale (:mod:`biped.control.track.mass_schedule`), tracked
        at the mass estimate (``WBCGains.mass_rate``) instead of ``reference`` (then its nominal)."""
        self.bm, self.ref = bm, reference
        self._schedule = schedule
        self.gains = gains or WBCGains()
        self.data = bm.create_data()
        self.tracker = PhaseTracker(bm, reference, k=start_phase, t0=t0)  # phase start_phase began at t0 (s)
        self.modes: dict[tuple[int, tuple[str, ...]], _ModeQP] = {}
        springs = [s.joint for s in bm.springs]
        for k, ph in enumerate(bm.mechanism.phases):
            free = [j for j in springs if j not in ph.locked and not (ph.end.kind == "joint_stop" and ph.end.target == j)]
            for r in range(len(free) + 1):
                for held in itertools.combinations(free, r):
                    self.modes[(k, held)] = _ModeQP(bm, k, held, self.gains, reference.rows[k])
        # the same modes with stance toes off the ground (hops), when the gains ask for landing rows
        self._land_rate = float(self.gains.landing_rate)  # 1/s
        if not (math.isfinite(self._land_rate) and self._land_rate >= 0.0):
            raise ValueError(f"landing_rate must be a finite rate >= 0 (1/s), got {self.gains.landing_rate}")
        self.air_modes: dict[tuple[int, tuple[str, ...], tuple[str, ...]], _ModeQP] = {}
        if self._land_rate:
            for (k, held) in list(self.modes):
                contacts = bm.mechanism.phases[k].contacts
                for r in range(1, len(contacts) + 1):
                    for air in itertools.combinations(contacts, r):
                        self.air_modes[(k, held, air)] = _ModeQP(bm, k, held, self.gains, 0, air)
        self._mode_of: dict[tuple[int, frozenset[str]], _ModeQP] = {}
        self._free = {k: {j for (kk, held) in self.modes if kk == k for j in held} for k in range(len(bm.mechanism.phases))}
        g = self.gains
        self.kp = np.array([g.kp_base if j.startswith("base_") else g.kp for j in bm.joint_names])
        self.kd = np.array([g.kd_base if j.startswith("base_") else g.kd for j in bm.joint_names])
        self.ix, self.iz = bm.idx("base_x"), bm.idx("base_z")
        self.nv = bm.nv
        self._lim = float(bm.torque_limit)  # N m
        self._lim_tol = self._lim * (1 + 1e-6)  # N m, the most a solution's torque may reach
        self._mu_qp = bm.friction - self.gains.friction_margin  # the QP's friction cone
        self.stance_fid = bm.toe_frame["toe_left"]
        self.P = bm.swap_permutation
        if self.gains.phase_variable not in ("time", "hip"):
            raise ValueError(f"phase_variable must be 'time' or 'hip', got {self.gains.phase_variable!r}")
        self._hip_phase = self.gains.phase_variable == "hip"
        self._lag_max = float(self.gains.phase_lag_max)
        if not self._lag_max >= 0.0:
            raise ValueError(f"phase_lag_max must be >= 0 s, got {self.gains.phase_lag_max}")
        self.failures = 0
        self.statuses: dict[str, int] = {}
        self.last_tau = np.zeros(bm.nv)
        self._zero = np.zeros(bm.nv)
        self._springs = bool(bm.springs)
        self._e, self._e2 = np.empty(bm.nv), np.empty(bm.nv)  # scratch for a* (each tick, no allocation)
        # live views of the toes' world positions (m): Pinocchio returns data.oMf[fid].translation by
        # reference, so these follow each updateFramePlacements (looking them up costs ~0.5 us each)
        self._toe_pos = {fid: self.data.oMf[fid].translation for fid in bm.toe_frame.values()}
        self._stance_ref = [st.tolist() for st in reference.stance_toe]  # (x, z) per phase, m
        self.info: TickInfo | None = None
        self.recorded: list | None = None  # set to [] to keep every tick's QP (bench/bench_track.py)
        self.phases = bm.mechanism.phases
        self.control_dt = float(control_dt)  # s, the tick: the torque is held that long
        self.data2 = bm.create_data()  # for the post-event dynamics
        self._prev: tuple | None = None  # (mode, step, tau_m, f) of the last solved tick
        rate = float(self.gains.mass_rate)
        if not (math.isfinite(rate) and rate >= 0.0):
            raise ValueError(f"mass_rate must be a finite rate >= 0 (1/s), got {self.gains.mass_rate}")
        self._mass = (MassScaleEstimator(self.ix, self.iz, rate, self.control_dt, every=self.gains.mass_sample_every)
                      if rate else None)
        self._mass_free: dict[_ModeQP, np.ndarray] = {}  # per mode: the free joints (not the base, not locked)
        self._mass_tick: tuple | None = None  # the last solved tick's nominal M, h and canonical v
        self._mass_sample = False  # this tick is one the estimate samples
        self._after: tuple | None = None  # (key, v, tau) of the last tick, for after_tick
        if schedule is not None and self._mass is None:
            raise ValueError("a mass schedule needs the mass estimate (WBCGains.mass_rate > 0)")

    @property
    def mass_scale(self) -> float:
        """The plant's mass scale the controller's model uses (1 without ``mass_rate``)."""
        return self._mass.s if self._mass is not None else 1.0

    @property
    def transitions(self) -> list[tuple[float, int, str, str]]:
        """The phase switches so far: (t in s, step, phase left, cause)."""
        return self.tracker.transitions

    # ---- the tick -----------------------------------------------------------------------------
    def compute(self, t: float, q: np.ndarray, v: np.ndarray, contacts: frozenset[str],
                latched: frozenset[str]) -> np.ndarray:
        """Motor torques (N m, full length, physical names) for the measured state at time t (s)."""
        t_in = time.perf_counter()
        if self._after is not None:  # the last tick's after-work, if the loop did not call after_tick
            self.after_tick()
        tr = self.tracker
        tr.update(t, contacts, latched)
        est = self._mass
        if est is not None:
            self._mass_sample = est.wants()
        out = self._tick(t_in, t, q, v, contacts, latched, margins=3)
        if self._nearly_unloaded(tr) and self.info.status != NON_FINITE_MEASUREMENT:
            # the unloading toe is (nearly) unloaded, or cannot stay in the cone through the tick while
            # it is light: the controller lifts it now, at the tick's start, where the torque steps
            if not self.info.ok:
                self._uncount(self.info.status)
            tr.advance(t, "unloaded")
            out = self._tick(t_in, t, q, v, contacts, latched, margins=3)
        for level in (2, 1, 0):
            # the margins cannot all be kept: solve again without the touch-down impulse's cone, then
            # also without the next mode's cone, then also without the look-ahead and the knee barrier
            if self.info.ok or self.info.status == NON_FINITE_MEASUREMENT:
                break
            self._uncount(self.info.status)
            out = self._tick(t_in, t, q, v, contacts, latched, margins=level)
        if est is not None:
            self._after = ((tr.k, tr.step, contacts, latched), v, out)
        return out

    def after_tick(self) -> None:
        """The work a tick leaves for after its torque is out, in the loop's slack before the next
        measurement (a real robot's loop would run it there too): the mass estimate's update with
        this tick's velocity and its regressor (``WBCGains.mass_rate``; nothing without it). The
        next :meth:`compute` runs it first if the loop did not. The model at a tick uses the
        estimate as of the tick before (the mass scale is slow)."""
        after, self._after = self._after, None
        if after is None:
            return
        key, v, out = after
        est = self._mass
        s = est.update(key, v[self.P] if key[1] % 2 else v)
        if self._schedule is not None:
            ref = self._schedule.at(s)
            if ref is not self.ref:  # the members' blend at the new estimate (cached per 0.0025)
                self.ref = self.tracker.ref = ref
                self._stance_ref = [st.tolist() for st in ref.stance_toe]
        if self._mass_sample:
            self._hold_mass_tick(est, key, out)

    def _hold_mass_tick(self, est: MassScaleEstimator, key: tuple, out: np.ndarray) -> None:
        """Give the estimator this tick's regressor, if the tick is a solved single support."""
        tick, self._mass_tick = self._mass_tick, None
        if not self.info.ok or tick is None:
            est.drop()
            return
        mode, M, h, v, qdd = tick
        if mode.nc != 1 or mode.airborne:
            est.drop()
            return
        free = self._mass_free.get(mode)
        if free is None:
            locked = set(mode.cset.locked)
            free = self._mass_free[mode] = np.array(
                [i for i, j in enumerate(self.bm.joint_names) if not j.startswith("base_") and j not in locked], dtype=int)
        tau = out[self.P] if key[1] % 2 else out  # canonical, as applied (clipped)
        spring = mode.b_q + self.info.mass_scale * h  # b_q = f_spring - s h, s the tick's (not the updated one)
        est.hold(key, M, h, mode.toe_rows[0][1], free, tau, spring, v, qdd)

    def _nearly_unloaded(self, tr: PhaseTracker) -> bool:
        """In a take-off phase, the unloading toe's normal force is at most ``lift_below`` N: in this
        tick's solution, or, when this tick's QP failed, in the last solved tick of the phase."""
        if self.phases[tr.k].end.kind != "take_off":
            return False
        if self.info.ok:
            mode, f = self._prev[0], self.info.forces
        else:
            prev = self._prev
            if prev is None or prev[1] != tr.step or prev[0].phase is not self.phases[tr.k]:
                return False
            mode, f = prev[0], prev[3]
        return mode.unloading is not None and f[2 * mode.unloading + 1] <= self.gains.lift_below

    def _uncount(self, reason: str) -> None:
        """Forget a fallback that a second solve replaces."""
        self.failures -= 1
        self.statuses[reason] -= 1
        if not self.statuses[reason]:
            del self.statuses[reason]

    def _tick(self, t_in: float, t: float, q: np.ndarray, v: np.ndarray, contacts: frozenset[str],
              latched: frozenset[str], margins: int) -> np.ndarray:
        """One QP in the tracker's current phase (see :meth:`compute`)."""
        tr = self.tracker
        step = tr.step
        odd = step % 2 == 1
        if odd:
            q, v = q[self.P], v[self.P]
        k = tr.k
        c_sensed, l_sensed = tr.canonical(contacts), tr.canonical(latched)
        mode = self._mode_of.get((k, l_sensed))
        if mode is None:  # memoized: the sensor sets are few
            held = tuple(sorted(j for j in l_sensed if j in self._free[k]))
            mode = self._mode_of[(k, l_sensed)] = self.modes[(k, held)]
        if self._land_rate and not mode.contact_set <= c_sensed:  # a stance toe's switch is open: a hop
            mode = self.air_modes[(k, mode.held, tuple(c for c in mode.phase.contacts if c not in c_sensed))]
        nv = self.nv
        # finite iff every entry is (|q|, |v| < 1e154); q.dot(q) costs ~0.3 us less than q @ q
        if not math.isfinite(q.dot(q) + v.dot(v)):
            ref = self.ref.row(k, t - tr.t_start)
            return self._fallback(t_in, mode, k, step, NON_FINITE_MEASUREMENT, ref[:nv], ref[nv: 2 * nv],
                                  ref[3 * nv: 4 * nv], q, v, odd)
        model, data = self.bm.model, self.data
        M = pin.crba(model, data, q)
        h = pin.nonLinearEffects(model, data, q, v)
        s_mass = self._mass.s if self._mass is not None else 1.0
        if self._mass_sample:
            M_nom, h_nom = M, h  # Pinocchio's data.M, data.nle: unscaled, read by the estimator at this tick's end
        pin.computeJointJacobians(model, data, q)
        pin.forwardKinematics(model, data, q, v, self._zero)
        pin.updateFramePlacements(model, data)
        # Python floats from here on for the scalar work: numpy scalars cost ~0.1 us per operation
        ql, vl = q.tolist(), v.tolist()
        toe_x, _, toe_z = self._toe_pos[self.stance_fid].tolist()
        if self._hip_phase:
            s_ref = self.ref.phase_time_from_hip(k, ql[self.ix] - toe_x)
            s_ref = max(s_ref, t - tr.t_start - self._lag_max)
        else:
            s_ref = t - tr.t_start
        ref = self.ref.row(k, s_ref)  # a new array: its q part becomes this tick's q_ref in place
        q_ref, v_ref, a_ref = ref[:nv], ref[nv: 2 * nv], ref[2 * nv: 3 * nv]
        st_x, st_z = self._stance_ref[k]
        q_ref[self.ix] += toe_x - st_x
        q_ref[self.iz] += toe_z - st_z
        # a* = a_ref + kp (q_ref - q) + kd (v_ref - v), in the same order, into scratch buffers
        e, e2 = self._e, self._e2
        np.add(a_ref, np.multiply(self.kp, np.subtract(q_ref, q, out=e), out=e), out=e)
        np.add(e, np.multiply(self.kd, np.subtract(v_ref, v, out=e2), out=e2), out=e)
        self._dynamics_rows(mode, q, v, M, h, s_mass)
        if s_mass != 1.0:
            M = mode.A_M  # s M, for the rows below
        f0 = nv + mode.nm
        gvec = mode.g
        np.multiply(mode.neg_wq, e, out=mode.g_q)  # -w a*
        np.multiply(mode.g_coef, ref.take(mode.ref_cols), out=mode.g_tf)  # -w_tau tau_ff, -w_force f_ref
        if s_mass != self.ref.mass_scale:
            # a robot s times heavier needs s times the torques and forces for the same motion (the
            # reference's are for its mass scale: 1, or a scheduled member's)
            mode.g_tf *= s_mass / self.ref.mass_scale
        self._knee_bounds(mode, ql, vl, margins >= 1)
        drift = self._force_drift(mode, step)
        t_event = self._event_time(mode, ql, vl) if mode.post_set is not None else _INF
        # the cone holds through the coming tick, or up to the phase's end if that comes first
        ahead = min(self.gains.cone_lookahead, t_event / self.control_dt) if margins >= 1 else 0.0
        self._cone_bounds(mode, drift, ahead)
        lifting = []  # the swing toes still on the ground; isdisjoint first: rarely any (the list costs ~0.5 us)
        if not c_sensed.isdisjoint(mode.swing_toes):
            lifting = [i for i, name in enumerate(mode.swing_toes) if name in c_sensed]
        c_changed = bool(lifting) or mode.lifting
        if c_changed:
            self._set_lift_rows(mode, lifting, M, mode.b_q, c_sensed, l_sensed)
        if mode.post_set is not None:
            on = margins >= 2 and t_event <= self.gains.event_horizon
            if on or mode.event_on:
                self._set_event_rows(mode, q, v, M, on)
                c_changed = True
        if mode.airborne:
            self._set_landing_rows(mode, margins >= 1)
            c_changed = True
        if mode.new_toe is not None:
            on = margins == 3 and t_event <= self.gains.impulse_horizon
            if on or mode.impulse_on:
                self._set_impulse_rows(mode, v, M, t_event, on)
                c_changed = True
        A, b = mode.A, mode.b
        qp = mode.qp
        if not mode.initialized or margins < 3:
            # the first solve, or a retry (a failed solve leaves no warm start): afresh, from the
            # equality-constrained guess (the guess is chosen at init)
            qp.settings.initial_guess = proxsuite.proxqp.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS
            mode.warm = False
            qp.init(mode.H, gvec, A, b, mode.C, mode.l, mode.u)
            mode.initialized = True
        elif c_changed:
            qp.update(g=gvec, A=A, b=b, C=mode.C, l=mode.l, u=mode.u, update_preconditioner=False)
        else:
            qp.update(g=gvec, A=A, b=b, l=mode.l, u=mode.u, update_preconditioner=False)
        t_solve = time.perf_counter()
        qp.solve()
        t_done = time.perf_counter()
        if not mode.warm:
            qp.settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
            mode.warm = True
        x = mode.x  # this solve's solution: a live view (copy what is kept)
        res_info = mode.res.info
        status = res_info.status
        if self.recorded is not None:
            self.recorded.append(((k, mode.held), mode.H.copy(), gvec.copy(), A.copy(), b.copy(), mode.C.copy(),
                                  mode.l.copy(), mode.u.copy(), x.copy(), status == _SOLVED))
        tau_m = x[nv:f0]
        tl = tau_m.tolist()  # the limit check on Python floats: tau_m.max() and .min() cost ~2.5 us more
        peak = max(max(tl), -min(tl)) if tl else 0.0  # N m, largest |tau_m|
        # x.dot(x) is finite iff every entry is (|x| < 1e154 here: torques, forces and accelerations)
        if status != _SOLVED or not math.isfinite(x.dot(x)) or peak > self._lim_tol:
            reason = status.name if status != _SOLVED else BAD_SOLUTION
            return self._fallback(t_in, mode, k, step, reason, q_ref, v_ref, ref[3 * nv: 4 * nv], q, v, odd,
                                  (t_solve - t_in) * 1e6, (t_done - t_solve) * 1e6, int(res_info.iter))
        self._prev = (mode, step, tau_m.copy(), x[f0:].copy())
        if self._mass_sample:
            self._mass_tick = (mode, M_nom, h_nom, v, x)
        # the torque in physical names in one scatter (tau[motor_idx] = tau_m, then tau[P] on odd steps)
        out = np.zeros(nv)
        lim = self._lim
        if peak > lim:
            tau_m = np.minimum(np.maximum(tau_m, -lim), lim)  # np.clip costs ~5 us more
        # else the clip is the identity: skipped
        out[mode.motor_idx_odd if odd else mode.motor_idx] = tau_m
        self.last_tau = out
        self.info = TickInfo(k, step, True, "PROXQP_SOLVED", (t_solve - t_in) * 1e6, (t_done - t_solve) * 1e6,
                             int(res_info.iter), q_ref, x[f0:].copy(), margins, self.mass_scale)
        return out

    def _dynamics_rows(self, mode: _ModeQP, q: np.ndarray, v: np.ndarray, M: np.ndarray, h: np.ndarray,
                       s: float = 1.0) -> None:
        """The equality rows at the state (canonical): s M qdd - S^T tau - J^T f = f_spring - s h,
        J qdd = -Jdot v (s: the mass scale, WBCGains.mass_rate)."""
        model, data = self.bm.model, self.data
        if s == 1.0:
            mode.A_M[...] = M
        else:
            np.multiply(M, s, out=mode.A_M)
            h = h * s
        # without springs bm.spring_force is a zero vector: the preallocated one saves ~0.5 us
        np.subtract(self.bm.spring_force(q, v) if self._springs else self._zero, h, out=mode.b_q)
        for fid, a_j, a_jt, b_j in mode.toe_rows:
            J = pin.getFrameJacobian(model, data, fid, _LWA)[0:3:2]  # x and z rows
            a_j[...] = J
            np.negative(J, out=a_jt)  # into the transposed view of -J^T: ~0.3 us cheaper than from J.T
            np.negative(pin.getFrameClassicalAcceleration(model, data, fid, _LWA).linear[0:3:2], out=b_j)

    def _knee_bounds(self, mode: _ModeQP, q: list[float], v: list[float], on: bool) -> None:
        """Knee range barrier on the free knees' accelerations (rad/s^2): qdd >= -2 a v - a^2 (q - q_min), and above.

        q (rad) and v (rad/s) as Python lists: per knee on floats, the same operations as elementwise
        on arrays, ~3 us cheaper for the one or two knees.
        """
        if not mode.free_knees:
            return
        lo, up = mode.l, mode.u
        if not on:
            rows = slice(mode.knee_rows, mode.lift_rows)
            lo[rows], up[rows] = -_INF, _INF
            return
        al = self.gains.limit_rate
        c_damp, al2 = -2.0 * al, al * al
        for r, i, q_min, q_max in mode.knees:
            damp = c_damp * v[i]
            lo[r] = damp - al2 * (q[i] - q_min)
            up[r] = damp + al2 * (q_max - q[i])

    def _force_drift(self, mode: _ModeQP, step: int) -> list[float]:
        """How the constraint forces drifted over the last tick under its held torque (N, N m), as Python floats.

        The forces the current state gives with the previous tick's torque (the equality rows
        solved with tau fixed) minus the previous QP's forces; zero after a mode switch. Over the
        coming tick the forces drift about as much: the cone is kept at the tick's end too.
        """
        prev = self._prev
        if prev is None or prev[0] is not mode or prev[1] != step:
            return [0.0] * mode.nf
        rhs = mode.b - mode.A_tau @ prev[2]
        # positional flags (overwrite_a, overwrite_b): keywords cost ~0.3 us more
        _lu, _piv, sol, info = _dgesv(mode.A.take(mode.qf_cols, axis=1), rhs, 1, 1)
        if info != 0:
            return [0.0] * mode.nf
        return (sol[self.nv:] - prev[3]).tolist()

    def _cone_bounds(self, mode: _ModeQP, drift: list[float], ahead: float) -> None:
        """Friction cone on each held toe at the tick's start and at its predicted end, the forces
        drifted ``ahead`` times ``drift`` (N); the normal-force floor rows are constant (set in _ModeQP)."""
        mu = self._mu_qp
        lo, up = mode.l, mode.u
        for c in range(mode.nc):
            dx, dz = drift[2 * c] * ahead, drift[2 * c + 1] * ahead
            r = 3 * c
            up[r + 1] = min(0.0, mu * dz - dx)
            lo[r + 2] = max(0.0, -dx - mu * dz)

    def _set_lift_rows(self, mode: _ModeQP, lifting: list[int], M: np.ndarray, rhs: np.ndarray,
                       contacts: frozenset[str], latched: frozenset[str]) -> None:
        """Lift rows for the swing toes still on the ground (canonical sensor sets); the others off.

        The plant still holds such a toe (with every sensed contact and latch). Its ground force
        there is affine in the torque, f = F tau + f0, from the held KKT system
        (M qdd = S^T tau + J^T f + rhs, J qdd = -Jdot v, rhs = f_spring - h, N m). The force row
        asks f_z <= -lift_force (N): the held toe would pull, so it leaves at the tick's start;
        the acceleration row keeps the free toe's vertical acceleration >= lift_acceleration (m/s^2),
        so it rises.
        """
        r0, nv = mode.lift_rows, self.bm.nv
        mode.rows_off(r0, mode.event_rows)
        mode.lifting = bool(lifting)
        if not lifting:
            return
        bm, data = self.bm, self.data
        held = ConstraintSet(tuple(t for t in bm.toe_frame if t in contacts), tuple(sorted(latched)))
        F, f0 = held_force_map(M, constraint_jacobian(bm, data, held), constraint_drift(bm, data, held), rhs,
                               mode.motor_idx)
        for j in lifting:
            iz = 2 * held.contacts.index(mode.swing_toes[j]) + 1
            r = r0 + 2 * j
            mode.C[r: r + 2] = 0.0
            mode.C[r, nv: nv + mode.nm] = F[iz]
            mode.u[r] = -self.gains.lift_force - f0[iz]
            fid = mode.swing_fids[j]
            mode.C[r + 1, :nv] = pin.getFrameJacobian(bm.model, data, fid, _LWA)[2]
            mode.l[r + 1] = self.gains.lift_acceleration - pin.getFrameClassicalAcceleration(bm.model, data, fid, _LWA).linear[2]

    def _set_landing_rows(self, mode: _ModeQP, on: bool) -> None:
        """Each airborne contact's horizontal acceleration x_dd = -landing_rate x_d (m/s^2): it stops
        sliding before it lands, so its plastic landing stays in the friction cone (or the rows off)."""
        r0, nv, rate = mode.landing_rows, self.nv, self._land_rate
        model, data = self.bm.model, self.data
        for j, fid in enumerate(mode.air_fids):
            r = r0 + j
            if not on:
                mode.rows_off(r, r + 1)
                continue
            vx = pin.getFrameVelocity(model, data, fid, _LWA).linear.item(0)
            drift = pin.getFrameClassicalAcceleration(model, data, fid, _LWA).linear.item(0)  # Jdot v (qdd = 0)
            mode.C[r] = 0.0
            mode.C[r, :nv] = pin.getFrameJacobian(model, data, fid, _LWA)[0]
            mode.l[r] = mode.u[r] = -rate * vx - drift

    def _event_time(self, mode: _ModeQP, q: list[float], v: list[float]) -> float:
        """s until the phase's ending event at the current rates: the target joint reaching its stop,
        or the swing toe reaching the height of the stance toe (the controller knows no terrain map:
        the ground is taken flat at the height it stands on, so a step up it has climbed is seen).
        q, v as Python lists (m, rad; m/s, rad/s)."""
        fid = mode.end_fid
        if fid is not None:  # a touch-down
            gap = self._toe_pos[fid].item(2) - self._toe_pos[self.stance_fid].item(2)
            rate = pin.getFrameVelocity(self.bm.model, self.data, fid, _LWA).linear.item(2)
        else:
            i, stop = mode.end_joint
            gap, rate = q[i] - stop, v[i]
        return gap / -rate if rate < 0.0 else _INF

    def _set_event_rows(self, mode: _ModeQP, q: np.ndarray, v: np.ndarray, M: np.ndarray, on: bool) -> None:
        """Friction cone of the forces after the phase's ending event, under this tick's torque (or off).

        The event may fall inside the tick, and the torque is held through it: the forces of the
        next constraint set, at the post-impact velocity of the event's plastic map, are affine in
        the torque (:func:`held_force_map`); each toe of that set gets f_z >= 0 and
        |f_x| <= (mu - margin) f_z (N).
        """
        r0, r1 = mode.event_rows, mode.impulse_rows
        mode.rows_off(r0, r1)
        mode.event_on = on
        if not on:
            return
        mode.C[r0:r1] = 0.0
        bm, d2, nv = self.bm, self.data2, self.bm.nv
        try:
            v_plus = impact_map(bm, d2, q, v, mode.impact_set).v_plus
        except SingularConstraintError:
            mode.event_on = False
            return
        pin.forwardKinematics(bm.model, d2, q, v_plus, self._zero)
        pin.computeJointJacobians(bm.model, d2, q)
        pin.updateFramePlacements(bm.model, d2)
        rhs = bm.spring_force(q, v_plus) - self.mass_scale * pin.nonLinearEffects(bm.model, d2, q, v_plus)
        post = mode.post_set
        F, f0 = held_force_map(M, constraint_jacobian(bm, d2, post), constraint_drift(bm, d2, post), rhs,
                               mode.motor_idx[mode.post_cols])
        mu = bm.friction - self.gains.friction_margin
        cols = nv + mode.post_cols
        for c in range(len(post.contacts)):
            ix, iz, r = 2 * c, 2 * c + 1, r0 + 3 * c
            mode.C[r, cols] = F[iz]
            mode.l[r] = -f0[iz]
            mode.C[r + 1, cols] = F[ix] - mu * F[iz]
            mode.u[r + 1] = -(f0[ix] - mu * f0[iz])
            mode.C[r + 2, cols] = F[ix] + mu * F[iz]
            mode.l[r + 2] = -(f0[ix] + mu * f0[iz])

    def _set_impulse_rows(self, mode: _ModeQP, v: np.ndarray, M: np.ndarray, t_event: float, on: bool) -> None:
        """The touch-down's impulse at the predicted contact velocity inside the cone (or the rows off).

        The plastic impact onto the impact set (J, at the current configuration) gives
        Lambda = -(J M^-1 J^T)^-1 J v- (N s). With v- = v + T qdd, T the predicted time to the contact
        (at least one tick), Lambda is affine in this tick's accelerations: the new toe's impulse is
        kept in the cone with the friction margin, and no toe the impact holds is pulled.
        """
        r0, r1 = mode.impulse_rows, mode.n_in
        mode.rows_off(r0, r1)
        mode.impulse_on = on
        if not on:
            return
        mode.C[r0:r1] = 0.0
        bm, nv = self.bm, self.bm.nv
        J = constraint_jacobian(bm, self.data, mode.impact_set)
        KJ = np.linalg.solve(J @ np.linalg.solve(M, J.T), J)
        T = max(t_event, self.control_dt)
        lam0, dlam = -KJ @ v, -T * KJ  # Lambda = lam0 + dlam @ qdd
        mu = bm.friction - self.gains.impulse_margin
        n = mode.new_toe
        ix, iz = 2 * n, 2 * n + 1
        mode.C[r0, :nv] = dlam[iz]
        mode.l[r0] = -lam0[iz]
        mode.C[r0 + 1, :nv] = dlam[ix] - mu * dlam[iz]
        mode.u[r0 + 1] = -(lam0[ix] - mu * lam0[iz])
        mode.C[r0 + 2, :nv] = dlam[ix] + mu * dlam[iz]
        mode.l[r0 + 2] = -(lam0[ix] + mu * lam0[iz])
        r = r0 + 3
        for c in range(len(mode.impact_set.contacts)):
            if c != n:
                mode.C[r, :nv] = dlam[2 * c + 1]
                mode.l[r] = -lam0[2 * c + 1]
                r += 1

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
                             solve_us, it, q_ref, np.zeros(0), mass_scale=self.mass_scale)
        return out
