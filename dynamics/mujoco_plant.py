"""MuJoCo as a second, independent plant: the same robot, soft contacts, no knowledge of the gait.

:class:`MujocoPlant` has the interface of :class:`biped.dynamics.plant.Plant` (``t``, ``q``, ``v``,
``step``, ``failed``, ``events``, ``work``, ``max_friction_ratio``, ``measure``, ``advance``,
``push``, ``set_hip_force``, ``toe_forces``), so the closed loop (:mod:`biped.control.track.loop`)
drives either. Its physics is MuJoCo's, on the MJCF of :mod:`biped.robots.mjcf` (toe spheres on a
ground plane, soft constraints, elliptic friction cones, RK4 at 0.5 ms by default): none of the
project's rigid-contact machinery (KKT dynamics, plastic impact maps, event guards) is used. The
plant only watches the motion through sensors and follows the schedule with them:

- **foot switches**: a toe's switch closes when its MuJoCo contact carries more than
  ``MujocoOptions.load_threshold`` N normal force, and opens below it, each change held for
  ``debounce`` s before the switch reports it (contact bounces are not steps);
- **stop switches**: a knee or shin at its stop (within ``stop_tol`` rad or m, or through it),
  debounced the same way; an engaged latch reports at once;
- **its own phase tracker** (for ``step``, ``events`` and the latches): a touch-down is the swing
  toe's switch closing with the toe within ``touchdown_height`` of the ground, after the toe was
  seen in the air (switch open and ``air_height`` above the ground) in the phase; a take-off the
  target toe's switch opening; a knee lock or shin stop the target joint reaching its stop after
  it was seen off it. ``step`` counts the schedule's wraps, as the rigid plant does.

Locks (``[locks]`` of the schedule, :class:`biped.robots.mechanisms.Lock`): a *stop* is MuJoCo's
joint limit (unilateral, always there). A *latch* is a joint equality constraint (``latch_<joint>``
in the MJCF), engaged (``data.eq_active``) when its joint reaches the stop in a phase that locks
it and released when the phase no longer locks it. A latch whose pull (its torque below 0, the
sign convention of :meth:`biped.robots.mechanisms.Lock.force_bounds`), averaged over
``latch_window`` s, exceeds its capacity lets go: a ``latch_overload`` **event**, not a flag (the
plant walks on; the folding knee usually ends in a ``fall``); it re-engages at the stop once the
joint has left it by ``10 x stop_tol``. A push is the stop's (the joint limit under the latch):
any push is held.

Flags (:class:`biped.dynamics.hybrid.Flag`, the motion stops): ``fall`` (hip below
``fall_height`` above the ground under it), ``nonfinite`` (a non-finite state or a MuJoCo
instability warning), ``slip:TOE`` (a toe whose switch is closed slid more than ``slip_tol``
horizontally since it first carried load: the sphere centre's travel minus its rolling, radius x
the shin's rotation), ``stalled`` (a phase running past 3 x its expected duration + ``overrun_margin`` s, the
gait's durations in ``phase_durations``; without them past ``max_phase_time``). Joint ranges are
physical limits here, not flags.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import mujoco
import numpy as np

from biped.dynamics.hybrid import Event, Flag, Measurement
from biped.dynamics.model import BipedModel
from biped.dynamics.plant import Ground
from biped.robots.mechanisms import Phase, swap_name
from biped.robots.mjcf import ContactOptions, mjcf_string
from biped.robots.params import RobotParams


@dataclass(frozen=True)
class MujocoOptions:
    """The MuJoCo plant's settings (SI units); the contact model itself is ``contact``."""

    contact: ContactOptions = field(default_factory=ContactOptions)
    fall_height: float = 0.2  # m above the ground under the hip
    ground: Ground = field(default_factory=Ground)
    load_threshold: float = 1.0  # N: a foot switch closes above this normal force (2.5 % of the weight)
    debounce: float = 1e-3  # s: a switch reports a change once it has held this long
    touchdown_height: float = 1e-3  # m: a touch-down needs the toe frame this close to the ground
    air_height: float = 2e-3  # m: a swing toe this high with its switch open was seen in the air
    stop_tol: float = 1e-3  # rad or m: a joint this close to its stop is at it
    slip_tol: float = 5e-3  # m: a loaded toe moving farther than this is a slip (a flag)
    friction_load: float = 0.05  # x weight: a toe's |f_x| / f_z counts in max_friction_ratio above this load
    latch_window: float = 2e-3  # s: a latch lets go when its torque averaged over this exceeds its capacity
    phase_durations: tuple[float, ...] | None = None  # s, the gait's phase durations (the stalled check)
    overrun_margin: float = 0.1  # s
    max_phase_time: float = 3.0  # s, without phase_durations

    def __post_init__(self) -> None:
        for name in ("fall_height", "load_threshold", "debounce", "touchdown_height", "air_height", "stop_tol",
                     "slip_tol", "friction_load", "latch_window", "overrun_margin", "max_phase_time"):
            x = getattr(self, name)
            if not (isinstance(x, (int, float)) and math.isfinite(x) and x >= 0):
                raise ValueError(f"MujocoOptions.{name}: must be a finite number >= 0, got {x!r}")


@lru_cache(maxsize=32)
def _compiled(params: RobotParams, mechanism: str, contact: ContactOptions, step: tuple[float, float] | None):
    return mujoco.MjModel.from_xml_string(mjcf_string(params, mechanism, contact, ground_step=step))


class _Switch:
    """A debounced binary sensor: reports a raw change once it has held ``debounce`` s."""

    __slots__ = ("state", "raw", "since")

    def __init__(self, state: bool, t: float):
        self.state, self.raw, self.since = state, state, t

    def update(self, raw: bool, t: float, debounce: float) -> bool:
        """Feed the raw value at time t; True when the reported state changed."""
        if raw != self.raw:
            self.raw, self.since = raw, t
        if raw != self.state and t - self.since >= debounce - 1e-12:
            self.state = raw
            return True
        return False


class MujocoPlant:
    """The robot of ``bm`` in MuJoCo, stepped by a controller (interface of :class:`~biped.dynamics.plant.Plant`).

    Built from a state (physical = canonical names at the start) of phase ``start_phase`` at time
    ``t0`` (s); the model is the MJCF of ``bm.params`` (a mass-scaled plant: a scaled ``bm``)."""

    def __init__(self, bm: BipedModel, q0: np.ndarray, v0: np.ndarray, options: MujocoOptions | None = None,
                 start_phase: int = 0, t0: float = 0.0):
        self.bm = bm
        self.opts = o = options or MujocoOptions()
        mech = bm.mechanism
        if not 0 <= start_phase < len(mech.phases):
            raise ValueError(f"start_phase must be in [0, {len(mech.phases)})")
        q, v = bm.check_state(q0, v0)
        g = o.ground
        step = (float(g.step_x), float(g.step_height)) if math.isfinite(g.step_x) else None
        self.model = m = _compiled(bm.params, bm.name, o.contact, step)
        self.data = d = mujoco.MjData(m)
        names = tuple(m.joint(i).name for i in range(m.njnt))
        if names != bm.joint_names:
            raise ValueError(f"{bm.name}: MJCF joints {names} are not the model's {bm.joint_names}")
        self._mi = np.array([m.actuator(i).trnid[0] for i in range(m.nu)], dtype=int)  # motor -> dof
        if tuple(names[j] for j in self._mi) != bm.motors:
            raise ValueError(f"{bm.name}: MJCF motors do not match {bm.motors}")
        self._ix, self._iz = bm.idx("base_x"), bm.idx("base_z")
        self._toes = tuple(bm.toe_frame)
        self._toe_geom = {m.geom(t).id: t for t in self._toes}
        self._toe_site = {t: m.site(t).id for t in self._toes}
        self._stops = tuple(j for j in bm.joint_names if j.startswith(("knee_", "shin_")))
        self._lo = {j: float(m.jnt_range[bm.idx(j)][0]) for j in self._stops}
        self._eq = {m.equality(i).name[len("latch_"):]: i for i in range(m.neq)}
        self._lower = {j: mech.lock(j).force_bounds()[0] for j in self._eq}  # N m / N: -capacity
        self._latch_hist: dict[str, list[tuple[float, float]]] = {j: [] for j in self._eq}
        self._latch_blocked: set[str] = set()  # let go by an overload: re-engage only after leaving the stop
        # N m / N: the most negative and most positive torque each latch held (its lock torque on the joint)
        self.latch_torque_range = {j: (0.0, 0.0) for j in self._eq}
        self._dirty = False  # a latch toggled: the forward pass must be redone before the next step
        d.qpos[:], d.qvel[:] = q, v
        d.time = float(t0)
        self._dt = float(m.opt.timestep)
        self._radius = float(o.contact.toe_radius)
        self._weight = bm.total_mass * bm.gravity
        self.k, self.step = start_phase, 0
        self.t_phase = float(t0)
        self.failed: Flag | None = None
        self.events: list[Event] = []
        self.work = np.zeros(len(bm.motors))  # J per motor, Eq. 11
        self.max_friction_ratio = 0.0
        self.max_slip = 0.0  # m, the largest slide of a loaded toe (its rolling removed)
        self.hip_force = 0.0
        self._tau = np.zeros(bm.nv)  # the held torque (physical, N m)
        mujoco.mj_forward(m, d)
        contacts = {self.name(c) for c in self.phase.contacts}
        self._foot = {t: _Switch(t in contacts, d.time) for t in self._toes}
        self._stop = {j: _Switch(self._at_stop(j), d.time) for j in self._stops}
        self._anchor = {t: self._unrolled_x(t) for t in contacts}
        self._raw_anchor = dict(self._anchor)
        self._armed = False
        self._forces: dict[str, np.ndarray] = {}
        self._sense_forces()
        self._sync_latches(record=False)
        mujoco.mj_forward(m, d)
        self._power = self._motor_power()

    # ---- state ------------------------------------------------------------------------------
    @property
    def phase(self) -> Phase:
        return self.bm.mechanism.phases[self.k]

    @property
    def t(self) -> float:
        return float(self.data.time)

    @property
    def q(self) -> np.ndarray:
        """Physical q (m, rad): MuJoCo's qpos (no relabelling: the plant lives in physical names)."""
        return np.array(self.data.qpos, dtype=float)

    @property
    def v(self) -> np.ndarray:
        return np.array(self.data.qvel, dtype=float)

    def name(self, canonical: str) -> str:
        """A canonical name of the current step in physical names (relabelled on odd steps)."""
        return swap_name(canonical) if self.step % 2 else canonical

    def latched(self) -> frozenset[str]:
        """Joints held now (physical): engaged latches and debounced stop switches."""
        d = self.data
        held = {j for j, i in self._eq.items() if d.eq_active[i]}
        return frozenset(held | {j for j, s in self._stop.items() if s.state})

    def measure(self) -> Measurement:
        """The sensors now: physical state, closed foot switches, latched joints."""
        return Measurement(self.t, self.q, self.v, frozenset(t for t, s in self._foot.items() if s.state),
                           self.latched())

    def toe_forces(self) -> dict[str, np.ndarray]:
        """Ground force on each toe touching the ground (N, world x and z; physical names)."""
        return {t: f.copy() for t, f in self._forces.items()}

    # ---- stepping ---------------------------------------------------------------------------
    def advance(self, tau: np.ndarray, duration: float) -> list[Event]:
        """Hold ``tau`` (physical, full length, N m; the motors' entries act, clipped to the limit by
        MuJoCo's ctrlrange) for ``duration`` s. Returns the interval's events; [] once failed."""
        if self.failed is not None:
            return []
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (self.bm.nv,) or not np.all(np.isfinite(tau)):
            raise ValueError(f"{self.bm.name}: torque must be {self.bm.nv} finite numbers, got {tau!r}")
        m, d = self.model, self.data
        self._tau = tau.copy()
        self._apply_torque()
        mujoco.mj_forward(m, d)  # the new torque's power and forces at the interval's start
        self._power = self._motor_power()
        n_before = len(self.events)
        n = max(int(round(duration / self._dt)), 1)
        rest = duration - n * self._dt
        for i in range(n):
            self._physics_step(self._dt + (rest if i == n - 1 else 0.0))
            if self.failed is not None:
                break
        return self.events[n_before:]

    def set_hip_force(self, force: float) -> None:
        """Hold a horizontal force on the hip (N, + forward) from now on, until set again (0 ends it)."""
        if not math.isfinite(force):
            raise ValueError(f"hip force must be finite, got {force}")
        self.hip_force = float(force)
        self.data.qfrc_applied[self._ix] = self.hip_force

    def push(self, impulse: float) -> Event | None:
        """A horizontal impulse on the hip (N s, + forward): the free velocity jump M^-1 e_x P on
        ``qvel``; the contacts respond over the following steps (MuJoCo's soft constraints)."""
        if self.failed is not None:
            return None
        m, d = self.model, self.data
        mujoco.mj_forward(m, d)
        rhs = np.zeros((1, m.nv))
        rhs[0, self._ix] = impulse
        dv = np.zeros((1, m.nv))
        mujoco.mj_solveM(m, d, dv, rhs)  # M^-1 e_x P (N s -> m/s, rad/s)
        v_minus = self.v
        d.qvel[:] += dv[0]
        mujoco.mj_forward(m, d)
        self._power = self._motor_power()
        ev = Event(self.t, self.step, "push", "base_x", self.phase.name, self.phase.name, np.array([impulse]),
                   ("base_x",), 0.0, v_minus, self.v)
        self.events.append(ev)
        return ev

    # ---- internals --------------------------------------------------------------------------
    def _apply_torque(self) -> None:
        """The held torque on the motors of the plant's phase (the others are off, as in the rigid plant)."""
        on = {self.name(j) for j in self.phase.motors}
        self.data.ctrl[:] = [self._tau[i] if self.bm.joint_names[i] in on else 0.0 for i in self._mi]

    def _motor_power(self) -> np.ndarray:
        d = self.data
        return np.abs(d.qvel[self._mi] * d.actuator_force)

    def _integrate(self, h: float) -> None:
        m, d = self.model, self.data
        dt = m.opt.timestep
        if h != dt:
            m.opt.timestep = h
        try:
            integ = m.opt.integrator
            if integ == mujoco.mjtIntegrator.mjINT_RK4:
                mujoco.mj_RungeKutta(m, d, 4)
            elif integ == mujoco.mjtIntegrator.mjINT_EULER:
                mujoco.mj_Euler(m, d)
            else:
                mujoco.mj_implicit(m, d)
        finally:
            m.opt.timestep = dt

    def _physics_step(self, h: float) -> None:
        """One MuJoCo step of h s from a state whose forward pass is current, then the sensors."""
        m, d = self.model, self.data
        p0 = self._power
        warn = int(d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number)
        self._integrate(h)
        mujoco.mj_forward(m, d)
        self._power = self._motor_power()
        self.work += 0.5 * h * (p0 + self._power)
        if (not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel)))
                or int(d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number) > warn):
            self._fail("nonfinite", "the MuJoCo state is not finite (or its acceleration was bad)")
            return
        self._sense()

    def _fail(self, name: str, message: str) -> None:
        self.failed = Flag(self.t, self.step, self.phase.name, name, message)

    def _record(self, t: float, kind: str, target: str, before: str, after: str) -> None:
        self.events.append(Event(float(t), self.step, kind, target, before, after, np.zeros(0), (), 0.0))

    def _toe_height(self, toe: str) -> float:
        p = self.data.site_xpos[self._toe_site[toe]]
        return float(p[2]) - self.opts.ground.height(float(p[0]))

    def _unrolled_x(self, toe: str) -> float:
        """m: the toe sphere's centre x minus its rolling, radius x the shin's pitch (knee - hip, about
        +y): constant while the sphere rolls without sliding, so its change is the toe's slide."""
        side = toe[len("toe_"):]
        q = self.data.qpos
        pitch = float(q[self.bm.idx(f"knee_{side}")] - q[self.bm.idx(f"hip_{side}")])
        return float(self.data.site_xpos[self._toe_site[toe]][0]) - self._radius * pitch

    def _at_stop(self, joint: str) -> bool:
        return float(self.data.qpos[self.bm.idx(joint)]) <= self._lo[joint] + self.opts.stop_tol

    def _sense_forces(self) -> None:
        """Toe forces (N, world x and z) from MuJoCo's contacts, rotated from the contact frames."""
        m, d = self.model, self.data
        out: dict[str, np.ndarray] = {}
        f6 = np.zeros(6)
        for i in range(d.ncon):
            c = d.contact[i]
            toe = self._toe_geom.get(int(c.geom2)) or self._toe_geom.get(int(c.geom1))
            if toe is None:
                continue
            mujoco.mj_contactForce(m, d, i, f6)
            f = np.asarray(c.frame).reshape(3, 3).T @ f6[:3]  # the frame's rows are its axes (normal first)
            if toe == self._toe_geom.get(int(c.geom1)):
                f = -f  # the force on geom2 is MuJoCo's: on geom1 it is the opposite
            out[toe] = out.get(toe, np.zeros(2)) + f[[0, 2]]
        self._forces = out

    def _sense(self) -> None:
        """The sensors after a step: forces, switches, flags, then the phase tracker and the latches."""
        o, d, t = self.opts, self.data, self.t
        self._sense_forces()
        for toe, sw in self._foot.items():
            f = self._forces.get(toe)
            raw = f is not None and f[1] > o.load_threshold
            if raw and not sw.raw:
                self._raw_anchor[toe] = self._unrolled_x(toe)  # where the toe first carried load
            if sw.update(raw, t, o.debounce) and sw.state:
                self._anchor[toe] = self._raw_anchor.get(toe, self._unrolled_x(toe))
        for j, sw in self._stop.items():
            sw.update(self._at_stop(j), t, o.debounce)
        # flags
        x = float(d.qpos[self._ix])
        if float(d.qpos[self._iz]) - o.ground.height(x) < o.fall_height:
            self._fail("fall", f"hip fell below {o.fall_height} m")
            return
        for toe, sw in self._foot.items():
            if sw.state and toe in self._anchor:
                slip = abs(self._unrolled_x(toe) - self._anchor[toe])
                self.max_slip = max(self.max_slip, slip)
                if slip > o.slip_tol:
                    self._fail(f"slip:{toe}", f"{toe} slid {slip * 1e3:.2f} mm on the ground (tolerance "
                                              f"{o.slip_tol * 1e3:g} mm)")
                    return
        for fx, fz in self._forces.values():
            if fz > o.friction_load * self._weight:
                self.max_friction_ratio = max(self.max_friction_ratio, abs(fx) / fz)
        self._track_phase()
        if self.failed is None:
            self._sync_latches(record=True)
            self._check_latch_load()
        if self._dirty:  # the constraints changed: the next step starts from their forward pass
            self._dirty = False
            mujoco.mj_forward(self.model, d)
            self._power = self._motor_power()

    def _track_phase(self) -> None:
        """Advance through the phases whose ends the sensors show (once per step at most per phase)."""
        o, t = self.opts, self.t
        for _ in range(len(self.bm.mechanism.phases)):
            end = self.phase.end
            target = self.name(end.target)
            done, t_event = False, t
            if end.kind == "touch_down":
                sw = self._foot[target]
                if not sw.state and not sw.raw and self._toe_height(target) > o.air_height:
                    self._armed = True
                if self._armed and sw.state and self._toe_height(target) <= o.touchdown_height:
                    done, t_event = True, sw.since
            elif end.kind == "take_off":
                sw = self._foot[target]
                done, t_event = not sw.state, (sw.since if not sw.state else t)
            else:
                at = self._at_stop(target)
                if not at:
                    self._armed = True
                done = self._armed and at
            if not done:
                break
            self._next_phase(t_event, end.kind, target)
        # a phase running far past its time
        durations = o.phase_durations
        limit = (3.0 * durations[self.k] + o.overrun_margin) if durations else o.max_phase_time
        if t - self.t_phase > limit:
            self._fail("stalled", f"phase {self.phase.name} lasted {t - self.t_phase:.3f} s (over {limit:.3f} s)")

    def _next_phase(self, t_event: float, kind: str, target: str) -> None:
        mech = self.bm.mechanism
        before = self.phase.name
        k = self.k + 1
        wrap = k == len(mech.phases)
        after = mech.phases[0 if wrap else k].name
        self._record(t_event, kind, target, before, after)
        if wrap:
            k = 0
            self.step += 1
        self.k = k
        self.t_phase = self.t
        self._armed = False
        self._apply_torque()
        self._dirty = True
        self._sync_latches(record=True)

    def _sync_latches(self, record: bool) -> None:
        """Engage the latches of the phase's locked joints that reach their stop; release the others."""
        d = self.data
        locked = {self.name(j) for j in self.phase.locked}
        for j, i in self._eq.items():
            on = bool(d.eq_active[i])
            if on and j not in locked:
                d.eq_active[i] = 0
                self._dirty = True
                self._latch_hist[j].clear()
                if record:
                    self._record(self.t, "latch_release", j, self.phase.name, self.phase.name)
            elif not on and j in locked:
                q = float(d.qpos[self.bm.idx(j)])
                if j in self._latch_blocked:
                    if q > self._lo[j] + 10 * self.opts.stop_tol:
                        self._latch_blocked.discard(j)
                    continue
                if q <= self._lo[j] + self.opts.stop_tol:
                    d.eq_active[i] = 1
                    self._dirty = True
                    if record:
                        self._record(self.t, "latch_engage", j, self.phase.name, self.phase.name)

    def _latch_torques(self) -> dict[str, float]:
        """Each engaged latch's torque on its joint (N m, N; from the equality rows' constraint force)."""
        d = self.data
        out = {}
        by_id = {i: j for j, i in self._eq.items()}
        for r in range(d.nefc):
            if d.efc_type[r] == mujoco.mjtConstraint.mjCNSTR_EQUALITY and int(d.efc_id[r]) in by_id:
                out[by_id[int(d.efc_id[r])]] = float(d.efc_force[r])
        return out

    def _check_latch_load(self) -> None:
        if not self._eq:
            return
        t, w = self.t, self.opts.latch_window
        for j, tq in self._latch_torques().items():
            hist = self._latch_hist[j]
            hist.append((t, tq))
            while hist and hist[0][0] < t - w - 1e-12:
                hist.pop(0)
            lo, hi = self.latch_torque_range[j]
            self.latch_torque_range[j] = (min(lo, tq), max(hi, tq))
            mean = sum(x for _, x in hist) / len(hist)
            lo = self._lower[j]
            if mean < lo and t - hist[0][0] >= w - 1e-9:
                self.data.eq_active[self._eq[j]] = 0
                self._dirty = True
                hist.clear()
                self._latch_blocked.add(j)
                self._record(t, "latch_overload", j, self.phase.name, self.phase.name)


__all__ = ["MujocoOptions", "MujocoPlant"]
