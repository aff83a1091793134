"""The whole-body controller: one small dense ProxQP per tick, state in, torque out.

Every control tick (1 kHz) :meth:`WholeBodyController.compute` takes the measured state (physical
names: q in m/rad, v in m/s, rad/s, the foot switches and latches, the time in s) and returns the
motor torques (N m, full length, physical names). It solves

    min  sum_j w_j (qdd_j - a*_j)^2 + w_tau |tau - tau_ff|^2 + w_f |f - f_ref|^2
    over x = (qdd [nv], tau [motors of the phase], f [constraint rows of the mode])
    s.t. M qdd + h - f_spring = S^T tau + J^T f           (equations of motion, nv rows)
         J qdd = -Jdot v                                  (held toes and locked joints stay put)
         f_z >= f_min,  |f_x| <= mu (1 - margin) f_z      (each held toe; f_min = 0 for the unloading toe)
         |tau| <= tau_max
         qdd_knee in [-2 a v - a^2 q, -2 a v + a^2 (q_max - q)]   (knee range barrier, free knees)
         x_dd = -r x_d                                    (a stance toe whose switch is open: a hop)

with a*_j = a_ref + kp (q_ref - q) + kd (v_ref - v) from the re-timed gait reference
(:mod:`biped.control.track.reference`; the hip position is tracked relative to the stance toe, so a
shifted foothold or a ground step moves the hip reference with it). The unactuated base and the
passive springs enter only through the dynamics equality, so the torques are consistent with
them; nothing is assumed fully actuated. The friction margin is a fraction of the robot's mu
(``WBCGains.friction_margin``, :class:`biped.dynamics.contact.FrictionCone`).

Allocation: one ``proxsuite.proxqp.dense.QP`` per *mode* (phase of the schedule x subset of free
springy shins held at their stop x subset of its contacts off the ground), built with fixed
dimensions when the controller is built and initialized once (:class:`biped.control.track.mode_qp.ModeQP`,
its inequality rows in named blocks); each tick updates g, A, b, l, u in place, keeps the Hessian and the
preconditioner, and warm-starts from that mode's previous solution. A QP that does not report
``PROXQP_SOLVED`` (or returns non-finite numbers, or torques over the limit) is never applied:
the controller falls back to a PD law on the reference plus its feed-forward, clipped to the
motor limit, counts the failure and keeps the status.

The gains and their parsing are :mod:`biped.control.track.gains`; they and the mode's QP
(``held_force_map``) are importable from here too.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import proxsuite
from scipy.linalg.lapack import dgesv as _dgesv  # LAPACK directly: numpy's solve costs ~10 us more per call

from biped.control.track.gains import WBCGains, parse_gains
from biped.control.track.mass_estimate import MassScaleEstimator
from biped.control.track.mass_schedule import MassScheduledReference
from biped.control.track.mode_qp import ModeQP, held_force_map
from biped.control.track.reference import GaitReference, PhaseTracker
from biped.dynamics.model import BipedModel

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_INF = 1e20
_SOLVED = proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
NON_FINITE_MEASUREMENT = "non-finite measurement"
BAD_SOLUTION = "non-finite or over-limit solution"
#: a solve that took longer than SOLVE_TIME_CAP (s) is a failure of its tick (the fallback
#: torque), whatever it returned: a 1 kHz controller's answer that late is no answer. ProxQP's
#: iterations are capped too (``WBCGains.max_iter``, ``max_iter_in``). A nominal solve takes
#: 20-100 us: the cap never touches a walk that works. "Took": on the wall clock and in the
#: solving thread's CPU time both, so a simulation that a loaded machine deschedules for half a
#: second is not failed for it (a kneed walk at load average 17 was: 3 such ticks in a row)
SOLVE_TIME_CAP = 0.5
SLOW_SOLVE = "solve over the time cap"
#: every status a tick can report: ProxQP's outputs, then the controller's own fallback reasons
STATUSES = tuple(proxsuite.proxqp.QPSolverOutput.__members__) + (NON_FINITE_MEASUREMENT, BAD_SOLUTION, SLOW_SOLVE)


#: the parts of a tick that :attr:`WholeBodyController.part_stamps` times, between its stamps
PART_NAMES = ("state update (sensors, phase, mode)", "kinematics (Pinocchio)", "QP build and update", "QP solve",
              "output (checks, torque)")


def part_times_us(stamps: list) -> np.ndarray:
    """us per part (columns in the order of PART_NAMES) of each stamped tick (rows)."""
    return np.diff(np.asarray(stamps, dtype=float), axis=1) * 1e6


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
        for name in ("friction_margin", "impulse_friction_margin"):
            margin = getattr(self.gains, name)
            if not (math.isfinite(margin) and 0.0 <= margin < 1.0):
                raise ValueError(f"{name} is a fraction of mu in [0, 1) (the QP holds mu (1 - margin)), got {margin}")
        self.modes: dict[tuple[int, tuple[str, ...]], ModeQP] = {}
        springs = [s.joint for s in bm.springs]
        for k, ph in enumerate(bm.mechanism.phases):
            free = [j for j in springs
                    if j not in ph.locked and not (ph.end.kind == "joint_stop" and ph.end.target == j)]
            for r in range(len(free) + 1):
                for held in itertools.combinations(free, r):
                    self.modes[(k, held)] = ModeQP(bm, k, held, self.gains, reference.rows[k])
        # the same modes with stance toes off the ground (hops), when the gains ask for landing rows
        self._land_rate = float(self.gains.landing_rate)  # 1/s
        if not (math.isfinite(self._land_rate) and self._land_rate >= 0.0):
            raise ValueError(f"landing_rate must be a finite rate >= 0 (1/s), got {self.gains.landing_rate}")
        self.air_modes: dict[tuple[int, tuple[str, ...], tuple[str, ...]], ModeQP] = {}
        if self._land_rate:
            for (k, held) in list(self.modes):
                contacts = bm.mechanism.phases[k].contacts
                for r in range(1, len(contacts) + 1):
                    for air in itertools.combinations(contacts, r):
                        self.air_modes[(k, held, air)] = ModeQP(bm, k, held, self.gains, 0, air)
        self._mode_of: dict[tuple[int, frozenset[str]], ModeQP] = {}
        self._free = {k: {j for (kk, held) in self.modes if kk == k for j in held}
                      for k in range(len(bm.mechanism.phases))}
        g = self.gains
        self.kp = np.array([g.kp_base if j.startswith("base_") else g.kp for j in bm.joint_names])
        self.kd = np.array([g.kd_base if j.startswith("base_") else g.kd for j in bm.joint_names])
        self.ix, self.iz = bm.idx("base_x"), bm.idx("base_z")
        self.nv = bm.nv
        self._lim = float(bm.torque_limit)  # N m
        self._lim_tol = self._lim * (1 + 1e-6)  # N m, the most a solution's torque may reach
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
        # set to [] to keep every solved tick's part times (s, perf_counter stamps): see PART_NAMES
        self.part_stamps: list | None = None
        self.phases = bm.mechanism.phases
        self.control_dt = float(control_dt)  # s, the tick: the torque is held that long
        self.data2 = bm.create_data()  # for the post-event dynamics
        self._prev: tuple | None = None  # (mode, step, tau_m, f) of the last solved tick
        rate = float(self.gains.mass_rate)
        if not (math.isfinite(rate) and rate >= 0.0):
            raise ValueError(f"mass_rate must be a finite rate >= 0 (1/s), got {self.gains.mass_rate}")
        self._mass = (MassScaleEstimator(self.ix, self.iz, rate, self.control_dt, every=self.gains.mass_sample_every)
                      if rate else None)
        self._mass_free: dict[ModeQP, np.ndarray] = {}  # per mode: the free joints (not the base, not locked)
        self._mass_tick: tuple | None = None  # the last solved tick's nominal M, h and canonical v
        self._mass_sample = False  # this tick is one the estimate samples
        self._after: tuple | None = None  # (key, v, tau) of the last tick, for after_tick
        if schedule is not None and self._mass is None:
            raise ValueError("a mass schedule needs the mass estimate (WBCGains.mass_rate > 0)")

    @property
    def mass_scale(self) -> float:
        """The plant's mass scale the controller's model uses (1 without ``mass_rate``)."""
        return self._mass.s if self._mass is not None else 1.0

    def use_reference(self, reference: GaitReference) -> None:
        """Track ``reference`` from now on: another gait of this schedule (a library gait by speed,
        :mod:`biped.control.track.speed_schedule`), set off the tick at a phase's start."""
        self.ref = self.tracker.ref = reference
        self._stance_ref = [st.tolist() for st in reference.stance_toe]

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
            if self.info.ok or self.info.status in (NON_FINITE_MEASUREMENT, SLOW_SOLVE):
                break  # a solve over the time cap is not retried: the tick's time is gone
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
                [i for i, j in enumerate(self.bm.joint_names) if not j.startswith("base_") and j not in locked],
                dtype=int)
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
        stamps = self.part_stamps
        if stamps is not None:
            t_state = time.perf_counter()
        M = pin.crba(model, data, q)
        h = pin.nonLinearEffects(model, data, q, v)
        s_mass = self._mass.s if self._mass is not None else 1.0
        if self._mass_sample:
            M_nom, h_nom = M, h  # Pinocchio's data.M, data.nle: unscaled, read by the estimator at this tick's end
        pin.forwardKinematics(model, data, q, v, self._zero)
        pin.computeJointJacobians(model, data)  # from the placements just computed: the same J, one pass less
        pin.updateFramePlacements(model, data)
        if stamps is not None:
            t_kin = time.perf_counter()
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
        mode.set_knee_bounds(ql, vl, margins >= 1)
        drift = self._force_drift(mode, step)
        t_event = self._event_time(mode, ql, vl) if mode.post_set is not None else _INF
        # the cone holds through the coming tick, or up to the phase's end if that comes first
        ahead = min(self.gains.cone_lookahead, t_event / self.control_dt) if margins >= 1 else 0.0
        mode.set_cone_bounds(drift, ahead)
        lifting = []  # the swing toes still on the ground; isdisjoint first: rarely any (the list costs ~0.5 us)
        if not c_sensed.isdisjoint(mode.swing_toes):
            lifting = [i for i, name in enumerate(mode.swing_toes) if name in c_sensed]
        c_changed = bool(lifting) or mode.lifting
        if c_changed:
            mode.set_lift_rows(self.bm, self.data, lifting, M, mode.b_q, c_sensed, l_sensed)
        if mode.post_set is not None:
            on = margins >= 2 and t_event <= self.gains.event_horizon
            if on or mode.event_on:
                mode.set_event_rows(self.bm, self.data2, q, v, M, self.mass_scale, on)
                c_changed = True
        if mode.airborne:
            mode.set_landing_rows(model, data, margins >= 1)
            c_changed = True
        if mode.new_toe is not None:
            on = margins == 3 and t_event <= self.gains.impulse_horizon
            if on or mode.impulse_on:
                mode.set_impulse_rows(self.bm, self.data, v, M, max(t_event, self.control_dt), on)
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
        c_solve = time.thread_time()
        t_solve = time.perf_counter()
        qp.solve()
        t_done = time.perf_counter()
        # over the cap: by the wall clock and by this thread's CPU time (a simulation descheduled
        # by a loaded machine is not a slow controller; see SOLVE_TIME_CAP)
        slow = t_done - t_solve > SOLVE_TIME_CAP and time.thread_time() - c_solve > SOLVE_TIME_CAP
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
        if (status != _SOLVED or not math.isfinite(x.dot(x)) or peak > self._lim_tol
                or slow):
            reason = (SLOW_SOLVE if slow else status.name if status != _SOLVED
                      else BAD_SOLUTION)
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
        if stamps is not None:
            stamps.append((t_in, t_state, t_kin, t_solve, t_done, time.perf_counter()))
        return out

    def _dynamics_rows(self, mode: ModeQP, q: np.ndarray, v: np.ndarray, M: np.ndarray, h: np.ndarray,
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

    def _force_drift(self, mode: ModeQP, step: int) -> list[float]:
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

    def _event_time(self, mode: ModeQP, q: list[float], v: list[float]) -> float:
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


__all__ = ["BAD_SOLUTION", "NON_FINITE_MEASUREMENT", "STATUSES", "TickInfo", "WBCGains", "WholeBodyController",
           "held_force_map", "parse_gains"]
