"""A stepping plant for closed-loop control: the hybrid system advanced one control period at a time.

A controller sampled at 1 kHz needs a plant it can step: ``advance(tau, 1e-3)`` holds the torque
(zero-order hold, N m, physical joint names) and integrates the hybrid dynamics of the current
phase with classical RK4 at a finer fixed step (``PlantOptions.dt``, default 0.1 ms). The
project's own pieces do the physics:

- :func:`biped.dynamics.phase.forward_dynamics` (the KKT dynamics with ground forces) is the
  right-hand side, with the current mode's constraint set (the phase's contacts and locks plus
  the springy shins held at their stop), through the plant's own compiled solver per mode
  (:class:`biped.dynamics.phase.PhaseSolver`: the same numbers; the RK4 stages evaluate no guards);
- :func:`biped.dynamics.events.phase_guards` are the guards (end event, failure flags, stop
  strikes and releases). A guard whose sign changes over a substep is located by re-integrating
  that substep with a shorter RK4 step (Illinois root finding on the step length), so events
  happen at their own time, not on the 0.1 ms grid;
- :func:`biped.dynamics.impact.event_map` / :func:`~biped.dynamics.impact.lock_map` /
  :func:`~biped.dynamics.impact.impact_map` are the plastic maps at events, stop strikes and pushes.

As in :func:`biped.dynamics.replay.simulate`, the state inside is in canonical names (stance leg
= left) and the legs are relabelled after each step's closing event; everything the plant takes
or returns (torques, :class:`Measurement`, events) is in *physical* names.

Disturbances: a plant model with scaled link masses (:func:`plant_model`, the controller keeps
the nominal one), a horizontal hip push (:meth:`Plant.push`: a velocity jump that keeps the held
contacts, M (v+ - v-) = P e_x + J^T Lambda, J v+ = 0, releasing a toe the ground would have to
pull, as the impacts do; or a force held on the hip for a while,
:meth:`Plant.set_hip_force`), and a ground step (:class:`Ground`: toe
heights are measured from the ground under the toe). A failure (fall, slip, a pulling toe, a toe
through the ground, a stubbed step edge, an impossible impact) stops the plant with a
:class:`PlantFlag`; it never raises.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from biped.dynamics.contact import FrictionCone
from biped.dynamics.events import Evaluation, Guard, guard_values
from biped.dynamics.hybrid import Event, Flag, HybridCore, Measurement, Tolerances
from biped.dynamics.impact import ImpactError, impact_map, release_pulled_toes
from biped.dynamics.lock_release import lock_guards, release_lock
from biped.dynamics.model import BipedModel, load_model
from biped.dynamics.phase import PhaseSolver, SingularConstraintError, check_consistent
from biped.robots import validate
from biped.robots.mechanisms import Phase, swap_name
from biped.robots.params import RobotParams, load_params
from biped.robots.variants import variant

_PRIORITY = {"flag": 0, "stop": 1, "release": 1, "lock": 1, "land": 1, "end": 2}
# the records of the hybrid core, under the names the plant's users know
PlantEvent = Event
PlantFlag = Flag


@dataclass(frozen=True)
class Ground:
    """Flat ground at z = 0 that rises (or drops, negative height) by ``step_height`` m beyond x = ``step_x`` m."""

    step_x: float = math.inf
    step_height: float = 0.0

    def height(self, x: float) -> float:
        """m, ground height under world x (m)."""
        return self.step_height if x >= self.step_x else 0.0


@dataclass(frozen=True)
class PlantOptions:
    dt: float = 1e-4  # s, RK4 step
    fall_height: float = 0.2  # m above the ground under the hip
    ground: Ground = field(default_factory=Ground)
    event_tol: float = 1e-10  # s, bracket width at which an event time is located
    # An impact (touch-down, knee or spring stop strike) whose plastic map would need a pulling
    # impulse on a held toe releases that toe instead (the unilateral-contact solution,
    # impact.release_pulled_toes): it leaves the ground, and lands again by a touch-down of its own
    # (a "hop"; e.g. semi_telescopic's front lower shin at the rear spring's stop strike), or it
    # was about to take off anyway (a kneed touch-down that lifts the old toe: double support
    # lasts zero time). Likewise inside a phase: a held toe whose normal force reaches zero, other
    # than the phase's own take-off, lets go and hops (e.g. the front toe of a double support after
    # a forward push). False = the replay simulator's rule (an ImpactError or ``toe_lift``, a failure).
    release_pulling_toe: bool = True
    # the hybrid system's tolerances (impulse_tol, rest_tol, hop_tol, ...): biped.dynamics.hybrid.Tolerances
    tol: Tolerances = field(default_factory=Tolerances)

    def __post_init__(self) -> None:
        validate.positive("plant dt", self.dt, "s")
        validate.number("fall_height", self.fall_height, "m")
        validate.positive("event_tol", self.event_tol, "s")


def plant_model(mechanism: str, params: RobotParams | None = None, mass_scale: float = 1.0) -> BipedModel:
    """The plant's model: the mechanism built from ``params`` (default TARMER) with link masses x ``mass_scale``."""
    params = params if params is not None else load_params()
    return load_model(mechanism, variant(params, mass_scale=mass_scale))


class Plant:
    """The hybrid system of one mechanism, stepped by a controller. Build from a canonical start state.

    ``q0, v0`` must satisfy phase ``start_phase``'s constraints (otherwise
    :class:`~biped.dynamics.model.StateError`); the first step is step 0, so physical = canonical
    names at the start. The discrete state and every transition (phase ends, stop strikes and
    releases, hops and landings) are the :class:`~biped.dynamics.hybrid.HybridCore`'s
    (``self.core``, unilateral contacts unless ``release_pulling_toe`` is off); the plant integrates
    the continuous dynamics of its mode and locates the guards.
    """

    def __init__(self, bm: BipedModel, q0: np.ndarray, v0: np.ndarray, options: PlantOptions | None = None,
                 start_phase: int = 0, t0: float = 0.0):
        self.bm = bm
        self.opts = options or PlantOptions()
        if not self.opts.dt > 0:
            raise ValueError(f"plant step must be positive, got {self.opts.dt} s")
        mech = bm.mechanism
        if not 0 <= start_phase < len(mech.phases):
            raise ValueError(f"start_phase must be in [0, {len(mech.phases)})")
        q, v = bm.check_state(q0, v0)
        self.data = bm.create_data()
        cset0 = mech.phases[start_phase].constraints
        # the constraints hold on the ground under the stance toe: check them with that height removed
        toe_x = float(bm.toe_position(self.data, q, cset0.contacts[0])[0])
        q_flat = q.copy()
        q_flat[bm.idx("base_z")] -= self.opts.ground.height(toe_x)
        check_consistent(bm, self.data, q_flat, v, cset0)
        n = bm.nv
        self._n = n
        self._x = np.concatenate([q, v, np.zeros(len(bm.motors))])
        self.t = float(t0)
        self.core = HybridCore(bm, self.data, self.opts.tol, self.opts.release_pulling_toe, k=start_phase)
        self.work = np.zeros(len(bm.motors))  # J per physical motor, Eq. 11
        self.max_friction_ratio = 0.0  # largest |f_x| / f_z of a held toe seen so far
        self.hip_force = 0.0  # N, horizontal force on the hip (+ forward): a push of finite duration
        self._tau_physical = np.zeros(n)  # the held torque, physical names (N m)
        self._tau = np.zeros(n)  # the same in canonical names (before the mode's motor mask)
        self._motor_swap = np.array([bm.motors.index(swap_name(m)) for m in bm.motors], dtype=int)
        self._ix, self._iz = bm.idx("base_x"), bm.idx("base_z")
        # live views of the toes' world positions (m): Pinocchio returns data.oMf[fid].translation by
        # reference, so these follow each frame update (looking them up costs ~1 us each)
        self._toe_pos = tuple((toe, self.data.oMf[fid].translation) for toe, fid in bm.toe_frame.items())
        self._solvers: dict = {}  # the mode's compiled dynamics, per constraint set (buffers of this plant)
        self._set_mode()

    # ---- state ------------------------------------------------------------------------------
    @property
    def phase(self) -> Phase:
        return self.core.phase

    @property
    def k(self) -> int:
        """Index of the current phase in the schedule."""
        return self.core.k

    @property
    def step(self) -> int:
        """Steps begun (odd: the legs are relabelled)."""
        return self.core.step

    @property
    def held(self) -> tuple[str, ...]:
        return self.core.held

    @property
    def airborne(self) -> tuple[str, ...]:
        return self.core.airborne

    @property
    def failed(self) -> Flag | None:
        return self.core.failed

    @property
    def events(self) -> list[Event]:
        return self.core.events

    @property
    def q(self) -> np.ndarray:
        """Physical q (m, rad)."""
        return self.core.physical(self._x[: self._n])

    @property
    def v(self) -> np.ndarray:
        """Physical v (m/s, rad/s)."""
        return self.core.physical(self._x[self._n: 2 * self._n])

    def canonical_state(self) -> tuple[np.ndarray, np.ndarray]:
        return self._x[: self._n].copy(), self._x[self._n: 2 * self._n].copy()

    def measure(self) -> Measurement:
        """The sensors now: physical state, toes on the ground, latched joints."""
        mode, name = self.core.mode, self.core.name
        return Measurement(self.t, self.q, self.v, frozenset(name(c) for c in mode.contacts),
                           frozenset(name(j) for j in mode.locked))

    def toe_forces(self) -> dict[str, np.ndarray]:
        """Ground force on each toe in contact (N, world x and z; physical names) at the current state and torque."""
        return {self.core.name(t): f.copy() for t, f in self._ev.forces.items()}

    # ---- stepping ---------------------------------------------------------------------------
    def advance(self, tau: np.ndarray, duration: float) -> list[Event]:
        """Hold ``tau`` (physical, full length, N m; only the current mode's motors act) for ``duration`` s.

        Returns the events of the interval. After a failure the plant stops (``failed`` is set)
        and further calls return ``[]``.
        """
        if self.failed is not None:
            return []
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (self._n,) or not np.all(np.isfinite(tau)):
            raise ValueError(f"{self.bm.name}: torque must be {self._n} finite numbers, got {tau!r}")
        self._tau_physical = tau.copy()
        self._canonical_torque()
        self._ev_refresh()
        n_before = len(self.events)
        t_end = self.t + duration
        switches = 0
        max_switches = self.opts.tol.max_switches
        while self.failed is None and t_end - self.t > 1e-12:
            h = min(self.opts.dt, t_end - self.t)
            if self._substep(h):
                switches += 1
                if switches > max_switches:
                    self.core.fail(self.t, "chatter", f"over {max_switches} mode switches in {duration} s",
                                   canonical=False)
            if self.failed is None:
                self._track_friction()
        return self.events[n_before:]

    def set_hip_force(self, force: float) -> None:
        """Hold a horizontal force on the hip (N, + forward) from now on, until set again (0 ends it)."""
        if not math.isfinite(force):
            raise ValueError(f"hip force must be finite, got {force}")
        self.hip_force = float(force)
        if self.failed is None:
            self._ev_refresh()

    def push(self, impulse: float) -> Event | None:
        """A horizontal impulse on the hip (N s, + forward), keeping the held contacts and locks.

        The velocity jumps as a plastic impact with the generalized impulse ``impulse`` on base_x:
        M (v+ - v-) = P e_x + J^T Lambda, J v+ = 0. Contacts are unilateral (with
        ``PlantOptions.release_pulling_toe``): a held toe whose ground impulse would pull (by more
        than ``Tolerances.impulse_tol``) is released instead, as at a touch-down
        (:func:`~biped.dynamics.impact.release_pulled_toes`), and hops until it lands (a "hop"
        event; a single-support push that lifts the stance toe sends the robot into a flight).
        A held toe whose impulse would leave the friction cone is a failure (``push_slip``: the toe
        would slide); so is a pull with ``release_pulling_toe=False`` (``push_lift``).
        """
        if self.failed is not None:
            return None
        bm, n, core = self.bm, self._n, self.core
        q, v = self._x[:n], self._x[n: 2 * n]
        dv = np.zeros(n)
        dv[self._ix] = impulse
        M = pin.crba(bm.model, self.data, q)
        v_free = v + np.linalg.solve(M, dv)
        tol = self.opts.tol.impulse_tol  # behind a free spring the toe's share is ~0 (the lower shin's)
        cset = core.mode
        try:
            if self.opts.release_pulling_toe:
                res, hopped = core.unilateral_impact(
                    q, cset, self._held_force(),
                    lambda: release_pulled_toes(bm, self.data, q, v_free, cset, impulse_tol=tol),
                    lambda: impact_map(bm, self.data, q, v_free, cset))
            else:
                res, hopped = impact_map(bm, self.data, q, v_free, cset), ()
        except (ImpactError, SingularConstraintError) as exc:
            core.fail(self.t, "push", str(exc), canonical=False)
            return None
        # released toes were pulled; a held one is pulled only where its hop is negligible (accepted)
        pull_tol = math.inf if self.opts.release_pulling_toe else tol
        for toe in res.held_toes:
            lx, lz = res.toe_impulse(toe)
            if lz < -pull_tol:
                core.fail(self.t, "push_lift", f"the push needs a pulling ground impulse {lz:.3g} N s on "
                                               f"{core.name(toe)}", canonical=False)
                return None
            if not bm.cone.contains(lx, lz, tol):
                core.fail(self.t, "push_slip", f"the push needs a ground impulse outside the friction cone on "
                                               f"{core.name(toe)} (|{lx:.3g}| > {bm.friction} x {lz:.3g} N s): "
                                               "the toe would slide", canonical=False)
                return None
        self._x[n: 2 * n] = res.v_plus
        ev = core.record(self.t, "push", "base_x", self.phase.name, res, v_free, res.v_plus)
        if hopped:
            self._set_state(*core.hop(self.t, hopped, q, res.v_plus))
            self._set_mode()
        else:
            self._ev_refresh()
        return ev

    # ---- internals --------------------------------------------------------------------------
    def _set_state(self, q: np.ndarray, v: np.ndarray) -> None:
        n = self._n
        self._x[:n], self._x[n: 2 * n] = q, v

    def _canonical_torque(self) -> None:
        """The held (physical) torque in the current step's canonical names."""
        tau = self._tau_physical
        self._tau = tau[self.bm.swap_permutation] if self.step % 2 else tau.copy()

    def _set_mode(self) -> None:
        self._canonical_torque()  # the legs may just have been relabelled
        self.core.set_mode()
        self._mode = self.core.mode
        # the schedule's locks let go at their declared bounds (biped.dynamics.lock_release)
        self._guards: list[Guard] = self.core.guards(self.opts.fall_height) + lock_guards(self.core)
        self._mask = np.zeros(self._n)
        self._mask[[self.bm.idx(m) for m in self.phase.motors]] = 1.0
        self._motor_mask = self._mask[self.bm.motor_indices]
        solver = self._solvers.get(self._mode)
        if solver is None:
            solver = self._solvers[self._mode] = PhaseSolver(self.bm, self._mode)
        self._solver = solver
        self._ev_refresh()

    def _held_force(self) -> np.ndarray:
        """The generalized force the dynamics sees now: the held torque on the mode's motors and a
        push's hip force (N m, N), as in :meth:`_evaluate`."""
        tau = self._tau * self._mask
        if self.hip_force:
            tau[self._ix] += self.hip_force
        return tau

    def _derivative(self, x: np.ndarray) -> np.ndarray:
        """xdot at the augmented state x under the held torque (an RK4 stage: no guard evaluation)."""
        n = self._n
        v = x[n: 2 * n]
        qdd = self._solver.solution(self.data, x[:n], v, self._tau_held, frames=False)[:n]
        return np.concatenate([v, qdd, np.abs(v[self.bm.motor_indices] * self._tau_motors)])

    def _evaluate(self, x: np.ndarray) -> tuple[np.ndarray, Evaluation]:
        """(xdot, guard evaluation) at the augmented state x under the held torque."""
        bm, n = self.bm, self._n
        q, v = x[:n], x[n: 2 * n]
        qdd, lam = self._solver.solve(self.data, q, v, self._tau_held)
        if self._mode.rows == 0:  # no constraint: the dynamics did not place the frames
            pin.framesForwardKinematics(bm.model, self.data, q)
        ground = self.opts.ground
        toe_z = {}
        for toe, p in self._toe_pos:
            toe_z[toe] = p.item(2) - ground.height(p.item(0))
        mode = self._mode
        forces = {toe: lam[2 * i: 2 * i + 2] for i, toe in enumerate(mode.contacts)}
        nc = 2 * len(mode.contacts)
        locks = {j: float(lam[nc + i]) for i, j in enumerate(mode.locked)}
        q_guard = q.copy()
        q_guard[self._iz] -= ground.height(float(q[self._ix]))
        ev = Evaluation(q_guard, v, forces, toe_z, locks)
        return np.concatenate([v, qdd, np.abs(v[bm.motor_indices] * self._tau_motors)]), ev

    def _ev_refresh(self) -> None:
        # the held generalized force (the hip force is one on base_x, not motor work) and its motor entries
        self._tau_held = self._held_force()
        self._tau_motors = self._tau_held[self.bm.motor_indices]
        self._f0, self._ev = self._evaluate(self._x)
        self._g0 = guard_values(self._guards, self._ev)

    def _rk4(self, x0: np.ndarray, k1: np.ndarray, h: float) -> np.ndarray:
        k2 = self._derivative(x0 + 0.5 * h * k1)
        k3 = self._derivative(x0 + 0.5 * h * k2)
        k4 = self._derivative(x0 + h * k3)
        return x0 + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    def _guard_at(self, x0: np.ndarray, k1: np.ndarray, s: float, i: int) -> float:
        x = self._rk4(x0, k1, s) if s > 0 else x0
        return float(self._guards[i].fn(self._evaluate(x)[1]))

    def _root(self, x0: np.ndarray, k1: np.ndarray, h: float, i: int, g0: float, g1: float) -> float:
        """Step length s in [0, h] at which guard i reaches zero (Illinois regula falsi)."""
        a = 0.0
        if g0 <= 0.0:
            kind = self._guards[i].kind
            if kind == "flag" or (kind != "land" and g0 < -self.opts.tol.entry_tol):
                return 0.0
            # a toe that just hopped starts on the ground (z = 0) and rises for a few microseconds
            # before its spring presses it down again: its landing is the return through zero
            # after the first sample above it (none: it never rose, it lands at once). The same
            # for a joint that starts a phase on its stop moving off it, which its acceleration
            # brings back within the step (a shin at its stop in the air, jerked by a touch-down):
            # it strikes when it returns, not at once, moving out of the stop
            for k in range(1, 40):
                a = h * 0.5 ** k
                g0 = self._guard_at(x0, k1, a, i)
                if g0 > 0.0:
                    break
            else:
                return 0.0
        a, b, ga, gb = a, h, g0, g1
        side = 0
        for _ in range(60):
            if b - a <= self.opts.event_tol:
                break
            s = (a * gb - b * ga) / (gb - ga)
            if not a < s < b:
                s = 0.5 * (a + b)
            gs = self._guard_at(x0, k1, s, i)
            if gs > 0.0:
                a, ga = s, gs
                if side == -1:
                    gb *= 0.5
                side = -1
            else:
                b, gb = s, gs
                if side == 1:
                    ga *= 0.5
                side = 1
        return b

    def _substep(self, h: float) -> bool:
        """One RK4 substep of length h; returns True if an event (mode switch) happened in it."""
        x0, k1, g0 = self._x, self._f0, self._g0
        x1 = self._rk4(x0, k1, h)
        f1, ev1 = self._evaluate(x1)
        g1 = guard_values(self._guards, ev1)
        if np.minimum.reduce(g1) >= 0.0:  # no guard below zero: nothing crossed (the test below needs g1 < 0)
            self._accept(x1, h, f1, ev1, g1)
            return False
        crossed = np.flatnonzero((g1 < -self.opts.tol.entry_tol) | ((g1 < 0.0) & (g1 < g0)))
        if len(crossed) == 0:
            self._accept(x1, h, f1, ev1, g1)
            return False
        roots = [(self._root(x0, k1, h, int(i), float(g0[i]), float(g1[i])), _PRIORITY[self._guards[i].kind], int(i))
                 for i in crossed]
        s, _, i = min(roots)
        hit = self._guards[i]
        end = self.phase.end
        if hit.kind == "flag" and end.kind == "take_off":
            # mu f_z - |f_x| and f_z reach zero together when the toe unloads inside the cone: a
            # cone exit in the last microseconds of unloading is the take-off, not a slip. And a
            # toe that unloads at the same instant as another flag (a torque step at a tick) is
            # released first: the flags are then checked again in the phase without it.
            for s2, _, i2 in roots:
                if self._guards[i2].kind == "end" and s2 - s <= self.opts.tol.take_off_tie:
                    hit = self._guards[i2]
        x = self._rk4(x0, k1, s) if s > 0 else x0.copy()
        f, ev = self._evaluate(x)
        self._accept(x, s, f, ev, guard_values(self._guards, ev))
        if hit.kind == "end" and end.kind == "touch_down":
            z = ev.toe_z[end.target]
            if abs(z) > 1e-6:  # the height jumped through zero: the toe met the step's edge, not its top
                name = self.core.name(end.target)
                self.core.fail(self.t, f"stub:{name}", f"{name} hit the edge of the ground step", canonical=False)
                return True
        n, core = self._n, self.core
        q, v = self._x[:n], self._x[n: 2 * n]
        if hit.kind == "flag" and hit.name.startswith("toe_lift:") and self.opts.release_pulling_toe:
            state = core.lift(self.t, hit.name.split(":", 1)[1], hit.message, q, v, self._held_force(),
                              10 * self.opts.event_tol)
        elif hit.kind == "flag":
            core.fail(self.t, hit.name, hit.message)
            return True
        elif hit.kind == "end":
            state = core.end_phase(self.t, q, v, self._held_force())
        elif hit.kind == "land":
            state = core.land(self.t, hit.name.split(":", 1)[1], q, v)
        elif hit.kind == "lock":
            state = release_lock(core, self.t, hit.name.split(":", 1)[1], q, v)
        else:
            state = core.switch_stop(self.t, hit.kind, hit.name.split(":", 1)[1], q, v, self._held_force())
        if self.failed is None:
            self._set_state(*state)
            self._set_mode()
        return True

    def _accept(self, x, h, f, ev, g) -> None:
        n = self._n
        dw = x[2 * n:] - self._x[2 * n:]
        self.work += dw[self._motor_swap] if self.step % 2 else dw
        x = x.copy()
        x[2 * n:] = 0.0
        # the power entries of f stay valid: they do not depend on the work states
        self._x, self._f0, self._ev, self._g0 = x, f, ev, g
        self.t += h

    def _track_friction(self) -> None:
        mu_ratio = 0.0
        lifting = self.opts.release_pulling_toe  # a toe whose force pulls lets go next (_lift): no grip demand
        for fx, fz in self._ev.forces.values():
            if lifting and fz <= 0.0:
                continue
            r = FrictionCone.ratio_of(fx, fz) if fz > 1e-9 else (0.0 if abs(fx) < 1e-9 else math.inf)
            mu_ratio = max(mu_ratio, r)
        end = self.phase.end
        if end.kind == "take_off":  # the unloading toe's ratio at its last instants is not a grip demand
            fx, fz = self._ev.forces.get(end.target, (0.0, 1.0))
            if fz < 0.05 * self.bm.total_mass * self.bm.gravity:
                others = [abs(f[0]) / f[1] for t, f in self._ev.forces.items() if t != end.target and f[1] > 1e-9]
                mu_ratio = max(others, default=0.0)
        self.max_friction_ratio = max(self.max_friction_ratio, mu_ratio)
