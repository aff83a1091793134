"""A stepping plant for closed-loop control: the hybrid system advanced one control period at a time.

A controller sampled at 1 kHz needs a plant it can step: ``advance(tau, 1e-3)`` holds the torque
(zero-order hold, N m, physical joint names) and integrates the hybrid dynamics of the current
phase with classical RK4 at a finer fixed step (``PlantOptions.dt``, default 0.1 ms). The
project's own pieces do the physics:

- :func:`biped.dynamics.phase.forward_dynamics` (the KKT dynamics with ground forces) is the
  right-hand side, with the current mode's constraint set (the phase's contacts and locks plus
  the springy shins held at their stop);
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

import dataclasses
import math
import re
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from biped.dynamics.events import Evaluation, Guard, guard_values, phase_guards, resting_at_stop
from biped.dynamics.impact import ImpactError, event_map, impact_map, lock_map, release_pulled_toes, touch_down_map
from biped.dynamics.model import BipedModel, load_model
from biped.dynamics.phase import SingularConstraintError, check_consistent, forward_dynamics
from biped.robots.mechanisms import ConstraintSet, Phase, swap_name
from biped.robots.params import RobotParams, load_params, params_from_dict

_ENTRY_TOL = 1e-6  # guard units (m, N, rad): how far below zero a guard may start and still recover
_PRIORITY = {"flag": 0, "stop": 1, "release": 1, "land": 1, "end": 2}
_TAKE_OFF_TIE = 1e-5  # s: a slip of the unloading toe this close to its take-off is the take-off
_MAX_SWITCHES = 40  # stop strikes / releases / phase ends inside one advance() before it counts as chatter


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
    # a forward push). False = the simulator's rule (an ImpactError or ``toe_lift``, a failure).
    release_pulling_toe: bool = True
    # N s: a held toe's impulse (touch-down or stop strike) down to -impulse_tol counts as zero, as
    # in SimOptions (a lower shin's hop the model neglects). Behind a springy leg a touch-down's is
    # zero by design (only the new leg's 0.1 kg lower shin is stopped) and the closed loop's drift
    # makes it +-3e-5 N s (a 7 um/s velocity change of the 4 kg robot), not a pull.
    impulse_tol: float = 1e-4
    # m: a released toe whose hop would rise and slide less than this before it lands again (its
    # ballistic flight from the post-impact velocity and acceleration) is held instead, with its
    # small pull: such a hop lasts microseconds, below the plant's step, and the rigid model's
    # landing of a toe sliding a few nm/us would be meaningless (semi_telescopic's front lower
    # shin at the rear stop strike: 1 nm high, 17 nm long, 4 us, for a pull of 2.9e-4 N s)
    hop_tol: float = 1e-6
    # rad (knee) or m (shin), and per s: a phase whose end is a joint's stop (a knee lock, a shin
    # stop) starts with that joint held on its stop when it is this close to it and not moving
    # off faster than this per second (:func:`biped.dynamics.events.resting_at_stop`; held until
    # its stop force would pull, its release). After semi_telescopic's rear stop strike the new
    # swing knee, locked through the double support, sat 2.5e-8 rad off its stop at rest in one
    # walk; held only within 1e-9 rad, it fell back onto its stop 20 us into the kneed swing and
    # "locked", starting a straight swing with its toe on the ground (a gait 1e-8 off the
    # committed one fell at its first touch-down)
    rest_tol: float = 1e-6


@dataclass
class Measurement:
    """What the robot's sensors give the controller, in physical names.

    ``contacts``: toes touching the ground (foot switches); ``latched``: joints held by a knee
    lock or a shin's hard stop (latch / end-stop switches).
    """

    t: float  # s
    q: np.ndarray  # m, rad
    v: np.ndarray  # m/s, rad/s
    contacts: frozenset[str]
    latched: frozenset[str]


@dataclass
class PlantEvent:
    t: float  # s
    step: int
    kind: str  # touch_down, take_off, knee_lock, joint_stop, stop_strike, stop_release, push, hop, land
    target: str  # physical name
    phase_before: str
    phase_after: str
    impulse: list[float]  # N s (toe rows), N m s / N s (lock rows)
    rows: list[str]  # physical row names of the impulse
    energy_loss: float  # J


@dataclass
class PlantFlag:
    t: float  # s
    step: int
    phase: str
    name: str
    message: str


_SIDE = re.compile(r"\b([a-z]+)_(left|right)\b")


def swap_sides(text: str) -> str:
    """The text with every ``name_left`` / ``name_right`` relabelled (guard names and messages are canonical)."""
    return _SIDE.sub(lambda m: f"{m.group(1)}_{'right' if m.group(2) == 'left' else 'left'}", text)


def scaled_params(params: RobotParams, mass_scale: float) -> RobotParams:
    """The same robot with every body's mass and rotational inertia times ``mass_scale`` (uniform density change).

    Lengths, CoM positions, springs, motors and the environment are unchanged. Built through
    :func:`biped.robots.params.params_from_dict`, so the result is validated like a parameter file.
    """
    if not (math.isfinite(mass_scale) and mass_scale > 0.0):
        raise ValueError(f"mass scale must be a positive number, got {mass_scale}")
    raw = params.as_dict()
    for section in ("torso", "thigh", "shin"):
        for key in ("mass", "inertia", "inertia_axial"):
            if key in raw[section]:
                raw[section][key] *= mass_scale
    for key in ("upper_mass", "upper_inertia", "lower_mass", "lower_inertia", "inertia_axial"):
        raw["springy_shin"][key] *= mass_scale
    return params_from_dict(raw, source=f"{params.source} (masses x {mass_scale:g})")


def plant_model(mechanism: str, params: RobotParams | None = None, mass_scale: float = 1.0) -> BipedModel:
    """The plant's model: the mechanism built from ``params`` (default TARMER) with link masses x ``mass_scale``."""
    params = params if params is not None else load_params()
    return load_model(mechanism, params if mass_scale == 1.0 else scaled_params(params, mass_scale))


class Plant:
    """The hybrid system of one mechanism, stepped by a controller. Build from a canonical start state.

    ``q0, v0`` must satisfy phase ``start_phase``'s constraints (otherwise
    :class:`~biped.dynamics.model.StateError`); the first step is step 0, so physical = canonical
    names at the start.
    """

    def __init__(self, bm: BipedModel, q0: np.ndarray, v0: np.ndarray, options: PlantOptions | None = None,
                 start_phase: int = 0, t0: float = 0.0):
        self.bm = bm
        self.opts = options or PlantOptions()
        if not self.opts.dt > 0:
            raise ValueError(f"plant step must be positive, got {self.opts.dt} s")
        if not (math.isfinite(self.opts.hop_tol) and self.opts.hop_tol >= 0):
            raise ValueError(f"hop_tol must be a finite length >= 0, got {self.opts.hop_tol} m")
        if not (math.isfinite(self.opts.rest_tol) and self.opts.rest_tol >= 0):
            raise ValueError(f"rest_tol must be a finite distance >= 0, got {self.opts.rest_tol} rad / m")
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
        self.step = 0
        self.k = start_phase
        self.held: tuple[str, ...] = ()
        self.airborne: tuple[str, ...] = ()  # toes of the phase's contacts off the ground after a hop (canonical)
        self._lifted: tuple[str, float, int] | None = None  # the last toe let go inside a phase, when (s), how often then
        self.failed: PlantFlag | None = None
        self.events: list[PlantEvent] = []
        self.work = np.zeros(len(bm.motors))  # J per physical motor, Eq. 11
        self.max_friction_ratio = 0.0  # largest |f_x| / f_z of a held toe seen so far
        self.hip_force = 0.0  # N, horizontal force on the hip (+ forward): a push of finite duration
        self._tau_physical = np.zeros(n)  # the held torque, physical names (N m)
        self._tau = np.zeros(n)  # the same in canonical names (before the mode's motor mask)
        self._motor_swap = np.array([bm.motors.index(swap_name(m)) for m in bm.motors], dtype=int)
        self._ix = bm.idx("base_x")
        self._set_mode()

    # ---- state ------------------------------------------------------------------------------
    @property
    def phase(self) -> Phase:
        return self.bm.mechanism.phases[self.k]

    @property
    def q(self) -> np.ndarray:
        """Physical q (m, rad)."""
        return self._physical(self._x[: self._n])

    @property
    def v(self) -> np.ndarray:
        """Physical v (m/s, rad/s)."""
        return self._physical(self._x[self._n: 2 * self._n])

    def canonical_state(self) -> tuple[np.ndarray, np.ndarray]:
        return self._x[: self._n].copy(), self._x[self._n: 2 * self._n].copy()

    def measure(self) -> Measurement:
        """The sensors now: physical state, toes on the ground, latched joints."""
        return Measurement(self.t, self.q, self.v, frozenset(self._name(c) for c in self._mode.contacts),
                           frozenset(self._name(j) for j in self._mode.locked))

    def toe_forces(self) -> dict[str, np.ndarray]:
        """Ground force on each toe in contact (N, world x and z; physical names) at the current state and torque."""
        ev = self._ev
        return {self._name(t): f.copy() for t, f in ev.forces.items()}

    # ---- stepping ---------------------------------------------------------------------------
    def advance(self, tau: np.ndarray, duration: float) -> list[PlantEvent]:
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
        while self.failed is None and t_end - self.t > 1e-12:
            h = min(self.opts.dt, t_end - self.t)
            if self._substep(h):
                switches += 1
                if switches > _MAX_SWITCHES:
                    self._fail("chatter", f"over {_MAX_SWITCHES} mode switches in {duration} s")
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

    def push(self, impulse: float) -> PlantEvent | None:
        """A horizontal impulse on the hip (N s, + forward), keeping the held contacts and locks.

        The velocity jumps as a plastic impact with the generalized impulse ``impulse`` on base_x:
        M (v+ - v-) = P e_x + J^T Lambda, J v+ = 0. Contacts are unilateral (with
        ``PlantOptions.release_pulling_toe``): a held toe whose ground impulse would pull (by more
        than ``PlantOptions.impulse_tol``) is released instead, as at a touch-down
        (:func:`~biped.dynamics.impact.release_pulled_toes`), and hops until it lands (a "hop"
        event; a single-support push that lifts the stance toe sends the robot into a flight).
        A held toe whose impulse would leave the friction cone is a failure (``push_slip``: the toe
        would slide); so is a pull with ``release_pulling_toe=False`` (``push_lift``).
        """
        if self.failed is not None:
            return None
        bm, n = self.bm, self._n
        q, v = self._x[:n], self._x[n: 2 * n]
        dv = np.zeros(n)
        dv[self._ix] = impulse
        M = pin.crba(bm.model, self.data, q)
        v_free = v + np.linalg.solve(M, dv)
        tol = self.opts.impulse_tol  # behind a free spring the toe's share is ~0 (the lower shin's)
        cset = self._mode
        try:
            if self.opts.release_pulling_toe:
                res, hopped = self._unilateral(q, cset, lambda: release_pulled_toes(bm, self.data, q, v_free, cset,
                                                                                    impulse_tol=tol),
                                               lambda: impact_map(bm, self.data, q, v_free, cset))
            else:
                res, hopped = impact_map(bm, self.data, q, v_free, cset), ()
        except (ImpactError, SingularConstraintError) as exc:
            self._fail("push", str(exc))
            return None
        # released toes were pulled; a held one is pulled only where its hop is negligible (accepted)
        pull_tol = math.inf if self.opts.release_pulling_toe else tol
        for toe in res.held_toes:
            lx, lz = res.toe_impulse(toe)
            if lz < -pull_tol:
                self._fail("push_lift", f"the push needs a pulling ground impulse {lz:.3g} N s on {self._name(toe)}")
                return None
            if abs(lx) > bm.friction * max(lz, 0.0) + tol:
                self._fail("push_slip", f"the push needs a ground impulse outside the friction cone on {self._name(toe)} "
                                        f"(|{lx:.3g}| > {bm.friction} x {lz:.3g} N s): the toe would slide")
                return None
        self._x[n: 2 * n] = res.v_plus
        ev = self._record("push", "base_x", self.phase.name, res.impulse, res.rows, res.energy_loss)
        if hopped:
            self._hop(hopped)
            self._set_mode()
        else:
            self._ev_refresh()
        return ev

    # ---- internals --------------------------------------------------------------------------
    def _name(self, name: str) -> str:
        return swap_name(name) if self.step % 2 else name

    def _physical(self, a: np.ndarray) -> np.ndarray:
        return a[self.bm.swap_permutation].copy() if self.step % 2 else a.copy()

    def _canonical_torque(self) -> None:
        """The held (physical) torque in the current step's canonical names."""
        tau = self._tau_physical
        self._tau = tau[self.bm.swap_permutation] if self.step % 2 else tau.copy()

    def _set_mode(self) -> None:
        self._canonical_torque()  # the legs may just have been relabelled
        ph = self.phase
        contacts = tuple(c for c in ph.contacts if c not in self.airborne)
        self._mode = ConstraintSet(contacts, ph.locked + self.held)
        mode_phase = ph if self._mode == ph.constraints else dataclasses.replace(ph, constraints=self._mode)
        self._guards: list[Guard] = phase_guards(self.bm, mode_phase, self.opts.fall_height, self.held,
                                                 airborne=self.airborne)
        self._mask = np.zeros(self._n)
        self._mask[[self.bm.idx(m) for m in ph.motors]] = 1.0
        self._motor_mask = self._mask[self.bm.motor_indices]
        self._ev_refresh()

    def _evaluate(self, x: np.ndarray) -> tuple[np.ndarray, Evaluation]:
        """(xdot, guard evaluation) at the augmented state x under the held torque."""
        bm, n = self.bm, self._n
        q, v = x[:n], x[n: 2 * n]
        tau = self._held_force()  # the hip force is a generalized force on base_x, not motor work
        acc = forward_dynamics(bm, self.data, q, v, tau, self._mode)
        if self._mode.rows == 0:  # no constraint: the dynamics did not place the frames
            pin.framesForwardKinematics(bm.model, self.data, q)
        ground = self.opts.ground
        toe_z = {}
        for toe, fid in bm.toe_frame.items():
            p = self.data.oMf[fid].translation
            toe_z[toe] = float(p[2]) - ground.height(float(p[0]))
        mode = self._mode
        forces = {toe: acc.forces[2 * i: 2 * i + 2] for i, toe in enumerate(mode.contacts)}
        nc = 2 * len(mode.contacts)
        locks = {j: float(acc.forces[nc + i]) for i, j in enumerate(mode.locked)}
        q_guard = q.copy()
        q_guard[bm.idx("base_z")] -= ground.height(float(q[self._ix]))
        ev = Evaluation(q_guard, v, forces, toe_z, locks)
        mi = bm.motor_indices
        power = np.abs(v[mi] * tau[mi])
        return np.concatenate([v, acc.qdd, power]), ev

    def _ev_refresh(self) -> None:
        self._f0, self._ev = self._evaluate(self._x)
        self._g0 = guard_values(self._guards, self._ev)

    def _rk4(self, x0: np.ndarray, k1: np.ndarray, h: float) -> np.ndarray:
        k2 = self._evaluate(x0 + 0.5 * h * k1)[0]
        k3 = self._evaluate(x0 + 0.5 * h * k2)[0]
        k4 = self._evaluate(x0 + h * k3)[0]
        return x0 + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    def _guard_at(self, x0: np.ndarray, k1: np.ndarray, s: float, i: int) -> float:
        x = self._rk4(x0, k1, s) if s > 0 else x0
        return float(self._guards[i].fn(self._evaluate(x)[1]))

    def _root(self, x0: np.ndarray, k1: np.ndarray, h: float, i: int, g0: float, g1: float) -> float:
        """Step length s in [0, h] at which guard i reaches zero (Illinois regula falsi)."""
        a = 0.0
        if g0 <= 0.0:
            kind = self._guards[i].kind
            if kind == "flag" or (kind != "land" and g0 < -_ENTRY_TOL):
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
        crossed = np.flatnonzero((g1 < -_ENTRY_TOL) | ((g1 < 0.0) & (g1 < g0)))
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
                if self._guards[i2].kind == "end" and s2 - s <= _TAKE_OFF_TIE:
                    hit = self._guards[i2]
        x = self._rk4(x0, k1, s) if s > 0 else x0.copy()
        f, ev = self._evaluate(x)
        self._accept(x, s, f, ev, guard_values(self._guards, ev))
        if hit.kind == "end" and end.kind == "touch_down":
            z = ev.toe_z[end.target]
            if abs(z) > 1e-6:  # the height jumped through zero: the toe met the step's edge, not its top
                self._fail(f"stub:{self._name(end.target)}", f"{self._name(end.target)} hit the edge of the ground step")
                return True
        if hit.kind == "flag" and hit.name.startswith("toe_lift:") and self.opts.release_pulling_toe:
            self._lift(hit.name.split(":", 1)[1], hit.message)
        elif hit.kind == "flag":
            self._fail_canonical(hit.name, hit.message)
        elif hit.kind == "end":
            self._end_phase()
        elif hit.kind == "land":
            self._land(hit.name.split(":", 1)[1])
        else:
            self._switch_stop(hit)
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
            r = abs(fx) / fz if fz > 1e-9 else (0.0 if abs(fx) < 1e-9 else math.inf)
            mu_ratio = max(mu_ratio, r)
        end = self.phase.end
        if end.kind == "take_off":  # the unloading toe's ratio at its last instants is not a grip demand
            fx, fz = self._ev.forces.get(end.target, (0.0, 1.0))
            if fz < 0.05 * self.bm.total_mass * self.bm.gravity:
                others = [abs(f[0]) / f[1] for t, f in self._ev.forces.items() if t != end.target and f[1] > 1e-9]
                mu_ratio = max(others, default=0.0)
        self.max_friction_ratio = max(self.max_friction_ratio, mu_ratio)

    def _fail(self, name: str, message: str) -> None:
        self.failed = PlantFlag(self.t, self.step, self.phase.name, name, message)

    def _fail_canonical(self, name: str, message: str) -> None:
        """A failure whose name and message use the step's canonical names: recorded in physical ones."""
        if self.step % 2:
            name, message = swap_sides(name), swap_sides(message)
        self._fail(name, message)

    def _record(self, kind, target, after, impulse, rows, loss) -> PlantEvent:
        def row(r):
            name, dot, axis = r.partition(".")
            return self._name(name) + dot + axis

        ev = PlantEvent(self.t, self.step, kind, self._name(target), self.phase.name, after,
                        [float(x) for x in np.asarray(impulse)], [row(r) for r in rows], float(loss))
        self.events.append(ev)
        return ev

    def _end_phase(self) -> None:
        bm, n, mech = self.bm, self._n, self.bm.mechanism
        phase = self.phase
        q, v = self._x[:n], self._x[n: 2 * n]
        try:
            res = event_map(bm, self.data, self.k, q, v, impulse_tol=self.opts.impulse_tol,
                            release_pulled=self.opts.release_pulling_toe, airborne=self.airborne)
            hopped: tuple[str, ...] = ()
            if res is not None:
                cset = mech.impact_constraints(self.k)
                hopped = tuple(c for c in cset.contacts if c not in res.held_toes and c not in self.airborne)
                nxt = mech.phases[(self.k + 1) % len(mech.phases)]
                wrap = self.k + 1 == len(mech.phases)
                # a toe the next phase takes off anyway is released (kneed: zero double support);
                # the others stay airborne unless their hop is negligible
                taken_off = [t for t in hopped if nxt.end.kind == "take_off"
                             and nxt.end.target == (swap_name(t) if wrap else t)]
                if hopped and not taken_off and self._negligible_hop(q, res.v_plus, cset, hopped):
                    res = event_map(bm, self.data, self.k, q, v, impulse_tol=math.inf, airborne=self.airborne)
                    hopped = ()
        except (ImpactError, SingularConstraintError) as exc:
            self._fail_canonical(f"impact:{phase.end.kind}", str(exc))
            return
        after = mech.phases[(self.k + 1) % len(mech.phases)].name
        if res is None:
            self._record(phase.end.kind, phase.end.target, after, [], [], 0.0)
        else:
            self._x[n: 2 * n] = res.v_plus
            self._record(phase.end.kind, phase.end.target, after, res.impulse, res.rows, res.energy_loss)
        self._enter_next_phase(self.airborne, hopped)

    def _unilateral(self, q: np.ndarray, cset: ConstraintSet, released, held) -> tuple:
        """(impact, toes it released, canonical): ``released()``, the impact onto ``cset`` that
        releases pulled toes, unless those toes' hop would be negligible (:meth:`_negligible_hop`):
        then ``held()``, the impact holding every toe of ``cset`` with its small pull, and ()."""
        res = released()
        hopped = tuple(c for c in cset.contacts if c not in res.held_toes)
        if hopped and self._negligible_hop(q, res.v_plus, cset, hopped):
            return held(), ()
        return res, hopped

    def _held_force(self) -> np.ndarray:
        """The generalized force the dynamics sees now: the held torque on the mode's motors and a
        push's hip force (N m, N), as in :meth:`_evaluate`."""
        tau = self._tau * self._mask
        if self.hip_force:
            tau[self._ix] += self.hip_force
        return tau

    def _released_toe_motion(self, q: np.ndarray, v: np.ndarray, cset: ConstraintSet, toes: tuple[str, ...],
                             tau: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """(velocity, classical acceleration) of each of ``toes`` (world x, y, z; m/s, m/s^2) at
        (q, v) under the generalized force ``tau``, in the mode ``cset`` without those toes."""
        bm, model, data = self.bm, self.bm.model, self.data
        free = ConstraintSet(tuple(c for c in cset.contacts if c not in toes), cset.locked)
        qdd = forward_dynamics(bm, data, q, v, tau, free).qdd
        pin.forwardKinematics(model, data, q, v, qdd)
        pin.updateFramePlacements(model, data)
        frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        return [(np.array(pin.getFrameVelocity(model, data, bm.toe_frame[t], frame).linear),
                 np.array(pin.getFrameClassicalAcceleration(model, data, bm.toe_frame[t], frame).linear)) for t in toes]

    def _negligible_hop(self, q: np.ndarray, v_plus: np.ndarray, cset: ConstraintSet, toes: tuple[str, ...]) -> bool:
        """Whether each toe an impact released (canonical) would rise and slide less than
        ``PlantOptions.hop_tol`` (m) before it lands again: its ballistic flight from the post-impact
        velocity ``v_plus`` and the acceleration of the mode ``cset`` without those toes."""
        for vel, acc in self._released_toe_motion(q, v_plus, cset, toes, self._held_force()):
            if acc[2] >= 0.0:
                return False  # nothing brings it down
            t_flight = 2.0 * max(vel[2], 0.0) / -acc[2]
            height = max(vel[2], 0.0) ** 2 / (-2.0 * acc[2])
            slip = abs(vel[0] * t_flight + 0.5 * acc[0] * t_flight ** 2)
            if max(height, slip) > self.opts.hop_tol:
                return False
        return True

    def _enter_next_phase(self, airborne: tuple[str, ...] = (), hopped: tuple[str, ...] = ()) -> None:
        """Advance to the schedule's next phase; after its last one, swap the legs (a new step).

        ``airborne``: toes off the ground after a hop, ``hopped``: toes the ending event's impact
        released (canonical names of the phase being left). Those of the next phase's contacts stay
        airborne until they land (a "hop" event for each new one); a next phase that is an airborne
        toe's take-off ends at once (the toe has already left).
        """
        bm, n = self.bm, self._n
        airborne = airborne + hopped
        while True:
            self.k += 1
            if self.k == len(bm.mechanism.phases):
                q2, v2 = bm.swap_state(self._x[:n], self._x[n: 2 * n])
                self._x[:n], self._x[n: 2 * n] = q2, v2
                self.k = 0
                self.step += 1
                airborne = tuple(swap_name(t) for t in airborne)
                hopped = tuple(swap_name(t) for t in hopped)
            phase = self.phase
            self.airborne = tuple(t for t in airborne if t in phase.contacts)
            end = phase.end
            if not (end.kind == "take_off" and end.target in self.airborne):
                break
            after = bm.mechanism.phases[(self.k + 1) % len(bm.mechanism.phases)].name
            self._record("take_off", end.target, after, [], [], 0.0)
            airborne = self.airborne
        for toe in hopped:
            if toe in self.airborne:
                self._record("hop", toe, self.phase.name, [], [], 0.0)
        # a joint that starts the phase on the stop that ends it is held there until it is released
        # (within rest_tol: a knee the double support held locked 2.5e-8 rad off its stop rests on it)
        self.held = resting_at_stop(bm, self.phase, self._x[:n], self._x[n: 2 * n], tol=self.opts.rest_tol)
        self._set_mode()

    def _switch_stop(self, hit: Guard) -> None:
        n = self._n
        joint = hit.name.split(":", 1)[1]
        q, v = self._x[:n], self._x[n: 2 * n]
        if hit.kind == "stop":
            cset = ConstraintSet(self._mode.contacts, self._mode.locked + (joint,))
            try:
                res, hopped = self._unilateral(
                    q, cset, lambda: lock_map(self.bm, self.data, q, v, cset, joint, impulse_tol=self.opts.impulse_tol,
                                              release_pulled=self.opts.release_pulling_toe),
                    lambda: lock_map(self.bm, self.data, q, v, cset, joint, impulse_tol=math.inf))
            except (ImpactError, SingularConstraintError) as exc:
                self._fail_canonical(f"impact:stop:{joint}", str(exc))
                return
            self._x[n: 2 * n] = res.v_plus
            self.held = self.held + (joint,)
            self._record("stop_strike", joint, self.phase.name, res.impulse, res.rows, res.energy_loss)
            self._hop(hopped)
        else:
            self.held = tuple(j for j in self.held if j != joint)
            self._record("stop_release", joint, self.phase.name, [], [], 0.0)
        self._set_mode()

    def _hop(self, toes: tuple[str, ...]) -> None:
        """Toes of the current contacts an impact released (canonical): off the ground until they
        land. The phase ends at once if it is the take-off of one of them."""
        for toe in toes:
            self._record("hop", toe, self.phase.name, [], [], 0.0)
        self.airborne = self.airborne + toes
        end = self.phase.end
        if end.kind == "take_off" and end.target in self.airborne:
            self._record("take_off", end.target, self.bm.mechanism.phases[(self.k + 1) % len(self.bm.mechanism.phases)].name,
                         [], [], 0.0)
            self._enter_next_phase(self.airborne)

    def _lift(self, toe: str, message: str) -> None:
        """A held toe (canonical) whose ground force reached zero inside a phase, not the phase's
        own take-off: contacts are unilateral, so it lets go, at rest, and is airborne until it
        lands (a "hop"). It must rise: let go, its vertical acceleration (the phase's mode without
        it) is >= -1e-6 m/s^2 (~0 where its force crossed zero smoothly, > 0 where a torque step
        made it pull), else ``toe_lift``; so does a toe let go three times at the same instant (it
        lands again at once; once may be a substep too short to see it rise)."""
        n = self._n
        motion = self._released_toe_motion(self._x[:n], self._x[n: 2 * n], self._mode, (toe,), self._held_force())
        acc_z = float(motion[0][1][2])
        last, t0, count = self._lifted or ("", -math.inf, 0)
        count = count + 1 if last == toe and self.t - t0 <= 10 * self.opts.event_tol else 1
        if acc_z < -1e-6 or count >= 3:
            why = f"let go it would go down ({acc_z:.3g} m/s^2)" if acc_z < -1e-6 else "let go it lands at once"
            self._fail_canonical(f"toe_lift:{toe}", f"{message}, and {why}: it does not rise")
            return
        self._lifted = (toe, self.t, count)
        self._hop((toe,))
        self._set_mode()

    def _land(self, toe: str) -> None:
        """An airborne toe (canonical) reaches the ground again: a plastic touch-down onto the
        current contacts plus it, which may in turn release a pulled toe; it must stay in the
        friction cone. Then back to the phase's mode with it on the ground."""
        bm, n = self.bm, self._n
        q, v = self._x[:n], self._x[n: 2 * n]
        airborne = tuple(t for t in self.airborne if t != toe)
        cset = ConstraintSet(tuple(c for c in self.phase.contacts if c not in airborne), self._mode.locked)
        try:
            res, held = touch_down_map(bm, self.data, q, v, cset, toe, impulse_tol=self.opts.impulse_tol,
                                       release_pulled=self.opts.release_pulling_toe)
        except (ImpactError, SingularConstraintError) as exc:
            self._fail_canonical(f"impact:land:{toe}", str(exc))
            return
        if res.friction_ratio(toe) > bm.friction:
            self._fail_canonical(f"impact:land:{toe}", f"the landing of {toe} needs an impulse outside the friction "
                                                       f"cone (|L_x|/L_z = {res.friction_ratio(toe):.3g}, mu = {bm.friction})")
            return
        self._x[n: 2 * n] = res.v_plus
        self.airborne = airborne
        self._record("land", toe, self.phase.name, res.impulse, res.rows, res.energy_loss)
        self._hop(tuple(c for c in cset.contacts if c not in held.contacts))
        self._set_mode()
