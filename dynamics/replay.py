"""Hybrid simulator: integrate each phase, detect its events, apply the event maps, swap legs.

One step follows the mechanism's phase schedule (left leg in stance, see
:mod:`biped.robots.mechanisms`). Inside the simulator the state is always in these *canonical*
names (stance = left); after each step's closing event it is relabelled by name. The recorded
trajectory is in *physical* names: step k's arrays are relabelled back when k is odd, so
``hip_left`` always means the same physical leg. ``base_x`` is never shifted.

Phases are integrated by scipy's ``solve_ivp`` (DOP853 by default) with its root-finding event
location; the motor work of Eq. 11 is integrated along as extra states, W_i = int |qdot_i tau_i| dt.

Torques come from a callable ``torque(t, q, v, phase, step) -> tau`` (full-length, N m; canonical
names). Only the phase's motors are applied; the rest are zeroed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import pinocchio as pin
from scipy.integrate import solve_ivp

from biped.dynamics.constraints import anchors_of
from biped.dynamics.events import Evaluation, Guard, guard_values, resting_at_stop
from biped.dynamics.hybrid import Event, Flag, HybridCore, Tolerances, physical_array, physical_name, physical_row
from biped.dynamics.impact import ImpactError
from biped.dynamics.model import BipedModel, StateError
from biped.dynamics.phase import SingularConstraintError, check_consistent, forward_dynamics, row_names
from biped.robots import validate
from biped.robots.mechanisms import Phase, swap_name

TorqueFn = Callable[[float, np.ndarray, np.ndarray, Phase, int], np.ndarray]


def zero_torque(t: float, q: np.ndarray, v: np.ndarray, phase: Phase, step: int) -> np.ndarray:
    """A passive robot: no motor torque."""
    return np.zeros_like(q)


@dataclass(frozen=True)
class SimOptions:
    method: str = "DOP853"
    rtol: float = 1e-10
    atol: float = 1e-10
    max_step: float = 2e-3  # s, so no guard can cross twice unseen inside one integrator step
    sample_dt: float = 1e-3  # s, spacing of the recorded samples (plus each phase's end points)
    fall_height: float = 0.2  # m, hip height below which the robot has fallen
    max_phase_time: float = 3.0  # s, a phase longer than this is flagged as stalled
    baumgarte: tuple[float, float] | None = None  # (kp 1/s^2, kd 1/s) constraint stabilization
    # the hybrid system's tolerances (impulse_tol, rest_tol, ...), shared with the plant
    tol: Tolerances = field(default_factory=Tolerances)

    def __post_init__(self) -> None:
        for name, unit in (("rtol", ""), ("atol", ""), ("max_step", "s"), ("sample_dt", "s"), ("max_phase_time", "s")):
            validate.positive(name, getattr(self, name), unit)
        validate.number("fall_height", self.fall_height, "m")


@dataclass
class Segment:
    """The samples of one phase, in physical joint names."""

    step: int
    phase: str
    contacts: tuple[str, ...]  # physical toe names
    locked: tuple[str, ...]
    rows: tuple[str, ...]  # names of the force columns
    t: np.ndarray  # s, (N,)
    q: np.ndarray  # (N, nv)
    v: np.ndarray  # (N, nv)
    tau: np.ndarray  # (N, nv) applied generalized torque
    forces: np.ndarray  # (N, rows) constraint forces (N, N m)


EventRecord = Event  # the hybrid core's record (biped.dynamics.hybrid.Event)


@dataclass
class SimResult:
    mechanism: str
    joint_names: tuple[str, ...]
    motors: tuple[str, ...]
    friction: float  # the Coulomb coefficient of the simulated robot
    segments: list[Segment] = field(default_factory=list)
    events: list[EventRecord] = field(default_factory=list)
    flags: list[Flag] = field(default_factory=list)
    work: np.ndarray | None = None  # J per motor (physical motor names), Eq. 11 integrated
    steps_completed: int = 0
    q_end: np.ndarray | None = None  # canonical state at the end (after the last map and swap)
    v_end: np.ndarray | None = None
    t_end: float = 0.0

    @property
    def fell(self) -> bool:
        return bool(self.flags)

    @property
    def total_work(self) -> float:
        return float(np.sum(self.work)) if self.work is not None else 0.0

    def stacked(self) -> dict[str, np.ndarray]:
        """All samples of all phases concatenated (t, q, v, tau)."""
        return {
            "t": np.concatenate([s.t for s in self.segments]),
            "q": np.vstack([s.q for s in self.segments]),
            "v": np.vstack([s.v for s in self.segments]),
            "tau": np.vstack([s.tau for s in self.segments]),
        }


class _PhaseODE:
    """Right-hand side and guards of one phase, evaluating the dynamics once per (t, x)."""

    def __init__(self, bm: BipedModel, data: pin.Data, phase: Phase, torque: TorqueFn, step: int,
                 anchors: dict[str, float], opts: SimOptions, guards: list[Guard]):
        self.bm, self.data, self.phase, self.torque, self.step = bm, data, phase, torque, step
        self.anchors, self.opts = anchors, opts
        self.n = bm.nv
        self.mask = np.zeros(bm.nv)
        self.mask[[bm.idx(m) for m in phase.motors]] = 1.0
        self.motor_idx = bm.motor_indices
        self.guards: list[Guard] = guards
        self._key: tuple | None = None
        self._val: tuple | None = None

    def evaluate(self, t: float, x: np.ndarray):
        key = (t, x[: 2 * self.n].tobytes())
        if key == self._key:
            return self._val
        bm, n = self.bm, self.n
        q, v = x[:n], x[n: 2 * n]
        tau = np.asarray(self.torque(t, q, v, self.phase, self.step), dtype=float) * self.mask
        acc = forward_dynamics(bm, self.data, q, v, tau, self.phase.constraints, self.opts.baumgarte, self.anchors)
        if not self.phase.constraints.rows:
            pin.forwardKinematics(bm.model, self.data, q)
            pin.updateFramePlacements(bm.model, self.data)
        forces = {toe: acc.toe_force(self.phase.constraints, toe) for toe in self.phase.contacts}
        toe_z = {toe: float(self.data.oMf[fid].translation[2]) for toe, fid in bm.toe_frame.items()}
        nc = 2 * len(self.phase.contacts)
        locks = {j: float(acc.forces[nc + i]) for i, j in enumerate(self.phase.locked)}
        ev = Evaluation(q, v, forces, toe_z, locks)
        self._key, self._val = key, (tau, acc, ev)
        return self._val

    def rhs(self, t: float, x: np.ndarray) -> np.ndarray:
        tau, acc, _ = self.evaluate(t, x)
        v = x[self.n: 2 * self.n]
        power = np.abs(v[self.motor_idx] * tau[self.motor_idx])
        return np.concatenate([v, acc.qdd, power])

    def event_functions(self):
        fns = []
        for g in self.guards:
            def fn(t, x, g=g):
                return g.fn(self.evaluate(t, x)[2])
            fn.terminal = True
            fn.direction = g.direction
            fns.append(fn)
        return fns

    def lookahead(self, t: float, x: np.ndarray, dt: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
        """Guard values now and after a short second-order step (to see which way they go)."""
        tau, acc, ev0 = self.evaluate(t, x)
        g0 = guard_values(self.guards, ev0)
        n = self.n
        x1 = x.copy()
        x1[:n] = x[:n] + dt * x[n: 2 * n] + 0.5 * dt * dt * acc.qdd
        x1[n: 2 * n] = x[n: 2 * n] + dt * acc.qdd
        g1 = guard_values(self.guards, self.evaluate(t + dt, x1)[2])
        self.evaluate(t, x)  # restore the cache at t
        return g0, g1


def simulate(
    bm: BipedModel,
    q0: np.ndarray,
    v0: np.ndarray,
    torque: TorqueFn = zero_torque,
    steps: int = 1,
    options: SimOptions | None = None,
    t0: float = 0.0,
    start_phase: int = 0,
    progress: Callable[[str], None] | None = None,
    observer: Callable[[Segment], None] | None = None,
) -> SimResult:
    """Simulate ``steps`` steps from the canonical state (q0, v0) at the start of phase ``start_phase``.

    The state must satisfy that phase's constraints (toes on the ground and still, locked joints
    still): otherwise :class:`StateError`. Failures during the walk (falls, slips, a toe that would
    need a pulling force, impossible impacts, joint limits) end the run and are returned in
    ``flags``; they do not raise. ``observer``, if given, is called with each phase's
    :class:`Segment` as soon as it is simulated (e.g. a live view, ``biped simulate --viz``).
    """
    opts = options or SimOptions()
    mech = bm.mechanism
    validate.count("steps", steps)
    if not 0 <= start_phase < len(mech.phases):
        raise ValueError(f"start_phase must be in [0, {len(mech.phases)})")
    q, v = bm.check_state(q0, v0)
    q, v = q.copy(), v.copy()
    data = bm.create_data()
    check_consistent(bm, data, q, v, mech.phases[start_phase].constraints)
    anchors = anchors_of(bm, data, q, mech.phases[start_phase].constraints)
    # a joint that starts the phase on the stop that ends it rests there until it is released
    held = resting_at_stop(bm, mech.phases[start_phase], q, v, tol=opts.tol.rest_tol)
    core = HybridCore(bm, data, opts.tol, unilateral=False, k=start_phase, held=held)
    result = SimResult(bm.name, bm.joint_names, bm.motors, bm.friction)
    work = np.zeros(len(bm.motors))
    no_force = np.zeros(bm.nv)
    t = t0
    while core.step < steps:
        step, k = core.step, core.k
        try:
            segs, t, q, v, w, hit = _run_phase(bm, data, core, torque, anchors, opts, t, q, v)
        except (ImpactError, SingularConstraintError) as exc:
            core.fail(t, "impact:stop", str(exc))
            break
        work += _motor_work_physical(bm, step, w)
        result.segments.extend(segs)
        if observer is not None:
            for seg in segs:
                observer(seg)
        if core.failed is not None:
            break
        if hit is not None:  # a failure flag
            core.fail(t, hit.name, hit.message)
            break
        n_events = len(core.events)
        q_event = q.copy()
        q, v = core.end_phase(t, q, v, no_force)
        if core.failed is not None:
            break
        # the anchors of the next constraint set: kept where held on, new ones where they begin
        nxt = mech.next_constraints(k)
        new_anchors = {kk: val for kk, val in anchors.items() if kk in nxt.contacts or kk in nxt.locked}
        for kk, val in anchors_of(bm, data, q_event, nxt).items():
            new_anchors.setdefault(kk, val)
        anchors = new_anchors if core.step == step else {swap_name(kk): val for kk, val in new_anchors.items()}
        record = core.events[n_events]
        if progress:
            progress(f"step {step} t={t:.4f}s {record.kind}:{record.target}")
        result.steps_completed = core.step
    result.events = core.events
    result.flags = [core.failed] if core.failed is not None else []
    return _finish(result, work, q, v, t)


def _motor_work_physical(bm: BipedModel, step: int, w: np.ndarray) -> np.ndarray:
    if step % 2 == 0:
        return w
    names = [swap_name(m) for m in bm.motors]
    return np.array([w[names.index(m)] for m in bm.motors])


def _finish(result: SimResult, work, q, v, t) -> SimResult:
    result.work = work
    result.q_end, result.v_end, result.t_end = q, v, t
    return result


_PRIORITY = {"flag": 0, "stop": 1, "release": 1, "end": 2}


def _run_phase(bm, data, core: HybridCore, torque, anchors, opts: SimOptions, t0, q0, v0):
    """Integrate the core's phase to its end event or a flag, switching springy and knee stops on
    and off through the core (a phase runs as a sequence of *modes*: its own constraint set plus
    the joints held at their stop at the moment). Returns (segments, t, q, v, work, flag)."""
    n = bm.nv
    phase, step = core.phase, core.step
    segments: list[Segment] = []
    work = np.zeros(len(bm.motors))
    no_force = np.zeros(n)
    t, q, v = t0, q0, v0
    for _ in range(opts.tol.max_switches):
        held = core.held
        mode_anchors = {**anchors, **{j: float(bm.lower_limit[bm.idx(j)]) for j in held}}
        ode = _PhaseODE(bm, data, core.mode_phase, torque, step, mode_anchors, opts, core.guards(opts.fall_height))
        x0 = np.concatenate([q, v, np.zeros(len(bm.motors))])
        hit, t_end, x_end, seg = _integrate_mode(bm, ode, phase, step, opts, t, x0)
        segments.append(seg)
        work += x_end[2 * n:]
        t, q, v = t_end, x_end[:n].copy(), x_end[n: 2 * n].copy()
        if hit is None:
            return segments, t, q, v, work, None
        if hit.kind == "flag":
            return segments, t, q, v, work, hit
        if hit.kind == "end":
            if t == t0 and not phase.may_be_empty and phase.end.kind != "take_off":
                flag = Guard(f"empty_phase:{phase.name}", "flag", lambda e: 0.0,
                             message=f"{phase.name} ended the instant it began ({hit.name})")
                return segments, t, q, v, work, flag
            return segments, t, q, v, work, None
        q, v = core.switch_stop(t, hit.kind, hit.name.split(":", 1)[1], q, v, no_force)
        if core.failed is not None:
            return segments, t, q, v, work, None
    flag = Guard("stop_chatter", "flag", lambda e: 0.0,
                 message=f"over {opts.tol.max_switches} stop switches in {phase.name}")
    return segments, t, q, v, work, flag


def _integrate_mode(bm, ode: _PhaseODE, phase: Phase, step: int, opts: SimOptions, t0: float, x0: np.ndarray):
    """One mode: returns (guard hit or None, t_end, x_end, segment). None = stalled is a flag too."""
    g0, g1 = ode.lookahead(t0, x0)
    tol = 1e-12
    # A guard that starts a hair below zero (within the 1e-6 constraint tolerance, e.g. a just
    # lifted toe at -4e-7 m) but is moving back up has not crossed; anything further below has.
    # (b must fall below a by more than roundoff: at a stop's release the joint's acceleration is
    # ~0, and its second-order look ahead, 0.5 dt^2 qdd ~ 1e-19, would read as re-entering)
    crossed = [g for g, a, b in zip(ode.guards, g0, g1)
               if a < -opts.tol.entry_tol or (a < -1e-9 and b <= a) or (a <= tol and b < a - opts.tol.look_tol)]
    end_now = any(g.kind == "end" for g in crossed)
    if end_now and phase.end.kind == "take_off":
        # A toe that is released at once (its normal force is already <= 0) cannot slip.
        crossed = [g for g in crossed if g.name != f"slip:{phase.end.target}"]
    if crossed:
        hit = min(crossed, key=lambda g: _PRIORITY[g.kind])
        if hit.kind == "end" and phase.end.kind == "touch_down" and g0[0] < -opts.tol.entry_tol:
            raise StateError(f"{bm.name}: {phase.end.target} starts {g0[0]:.3e} m below the ground")
        return hit, t0, x0, _segment(bm, ode, step, [t0], [x0])
    sol = solve_ivp(
        ode.rhs, (t0, t0 + opts.max_phase_time), x0, method=opts.method, rtol=opts.rtol, atol=opts.atol,
        max_step=opts.max_step, events=ode.event_functions(), dense_output=True,
    )
    if sol.status == -1:
        raise RuntimeError(f"{bm.name}: integration failed in {phase.name}: {sol.message}")
    if sol.status == 1:
        hits = [(float(te[0]), _PRIORITY[ode.guards[i].kind], i) for i, te in enumerate(sol.t_events) if len(te)]
        t_end, _, i = min(hits)
        x_end = sol.y_events[i][0]
        hit = ode.guards[i]
        if hit.name == f"slip:{phase.end.target}" and phase.end.kind == "take_off":
            # mu f_z - |f_x| and f_z reach zero together when the toe unloads inside the cone; a
            # cone exit in the last millisecond of a steep unloading is the take-off, not a slip
            # (the tangential impulse left is below mu f_z x 1 ms: ~1e-3 N s for the rigid rear
            # leg of a springy mechanism, whose f_z falls ~2500 N/s into its take-off).
            target = phase.end.target
            fz = ode.evaluate(t_end, x_end)[2].forces[target][1]
            dt = min(1e-5, 0.5 * (t_end - t0)) if t_end > t0 else 0.0
            if dt > 0:
                fz_before = ode.evaluate(t_end - dt, sol.sol(t_end - dt))[2].forces[target][1]
                rate = (fz - fz_before) / dt
            else:
                rate = 0.0
            unloads_now = rate < 0 and fz / -rate <= opts.tol.take_off_time
            if abs(fz) <= opts.tol.take_off_force or unloads_now:
                hit = next(g for g in ode.guards if g.kind == "end")
    else:
        t_end = float(sol.t[-1])
        x_end = sol.y[:, -1]
        hit = Guard("stalled", "flag", lambda e: 0.0, message=f"{phase.name} lasted over {opts.max_phase_time} s")
    ts = _sample_times(t0, t_end, opts.sample_dt)
    xs = [sol.sol(tt) for tt in ts[:-1]] + [x_end]
    xs[0] = x0
    return hit, t_end, x_end, _segment(bm, ode, step, ts, xs)


def _sample_times(t0: float, t1: float, dt: float) -> list[float]:
    k0 = math.floor(t0 / dt + 1e-9) + 1
    k1 = math.ceil(t1 / dt - 1e-9) - 1
    inner = [k * dt for k in range(k0, k1 + 1) if t0 + 1e-12 < k * dt < t1 - 1e-12]
    return [t0] + inner + ([t1] if t1 > t0 else [])


def _segment(bm: BipedModel, ode: _PhaseODE, step: int, ts, xs) -> Segment:
    n = bm.nv
    cset = ode.phase.constraints
    qs, vs, taus, fs = [], [], [], []
    for tt, x in zip(ts, xs):
        tau, acc, _ = ode.evaluate(tt, np.asarray(x))
        qs.append(x[:n])
        vs.append(x[n: 2 * n])
        taus.append(tau)
        fs.append(acc.forces)
    def P(a):
        return physical_array(bm, step, np.asarray(a))

    return Segment(
        step=step, phase=ode.phase.name,
        contacts=tuple(physical_name(step, c) for c in cset.contacts),
        locked=tuple(physical_name(step, j) for j in cset.locked),
        rows=tuple(physical_row(step, r) for r in row_names(cset)),
        t=np.asarray(ts, dtype=float), q=P(np.vstack(qs)), v=P(np.vstack(vs)), tau=P(np.vstack(taus)),
        forces=np.vstack(fs) if cset.rows else np.zeros((len(ts), 0)),
    )
