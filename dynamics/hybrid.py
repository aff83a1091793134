"""The hybrid core: modes, transitions, event maps, relabelling and the event / flag records, once.

A walking robot is a hybrid system. Its continuous dynamics are those of the current **mode**: the
phase of the schedule (:mod:`biped.robots.mechanisms`: toes on the ground, locked joints, motors,
the ending event) plus the joints held at a stop inside the phase (``held``: a springy shin at
its hard stop, a knee on its straight stop) and the phase's toes that are off the ground after a
hop (``airborne``). Its discrete transitions are the guards of :mod:`biped.dynamics.events`
crossing zero: the phase's ending event (with its plastic map, :func:`biped.dynamics.impact.event_map`),
a stop strike or release, a landing, a held toe letting go, or a failure flag.

:class:`HybridCore` holds that discrete state and performs every transition. The two integrators
are built over it and own nothing of it:

- :func:`biped.dynamics.replay.simulate`, the adaptive replay simulator (scipy's DOP853 with root
  finding), with *strict* contacts (``unilateral=False``): an impact that would pull a held toe,
  or a held toe whose force reaches zero, is a failure;
- :class:`biped.dynamics.plant.Plant`, the fixed-step plant a controller steps at 1 kHz (RK4),
  with *unilateral* contacts (``unilateral=True``): such a toe lets go and hops until it lands.

Names. Inside the core the state is in *canonical* names: the schedule describes one step with
the left leg in stance, and after each step's closing event the legs are relabelled by name
(``_left`` <-> ``_right``, :meth:`biped.dynamics.model.BipedModel.swap_state`). Every record the
core writes (:class:`Event`, :class:`Flag`) is in *physical* names: on odd steps names, impulse
rows and messages are relabelled back (:meth:`HybridCore.name`, :func:`swap_sides`).

Tolerances live in one :class:`Tolerances` object shared by both integrators.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from biped.dynamics.events import Guard, phase_guards, resting_at_stop
from biped.dynamics.impact import ImpactError, ImpactResult, event_map, lock_map, touch_down_map
from biped.dynamics.model import BipedModel
from biped.dynamics.phase import SingularConstraintError, forward_dynamics
from biped.robots.mechanisms import ConstraintSet, Phase, swap_name


@dataclass(frozen=True)
class Tolerances:
    """Every tolerance of the hybrid system, defined once (both integrators read these).

    - ``impulse_tol`` (N s): a held toe's impulse (touch-down, knee or spring stop strike) down to
      -impulse_tol counts as zero, not as a pull. Behind a free spring a held toe carries only its
      own 0.1 kg lower shin's share: zero by design at a touch-down (its sign is the integration's),
      the lower shin's transverse jerk at the other leg's stop strike (~1e-4 N s per m/s of strike
      rate, of either sign with the geometry). A 1e-4 N s pull lifts that lower shin at 1 mm/s,
      which gravity alone returns in 0.2 ms from 0.05 um up: a hop the rigid-contact model may
      neglect. The gait NLP keeps its strikes' held toes at >= -5e-5 N s
      (``TranscriptionOptions.strike_pull_tol``), inside this.
    - ``rest_tol`` (rad or m, and per s): a phase whose end is a joint's stop (a knee lock, a shin
      stop) starts with that joint held on its stop when it is this close to it and not moving off
      faster than this per second (:func:`biped.dynamics.events.resting_at_stop`; held until its
      stop force would pull, its release). After semi_telescopic's rear stop strike the new swing
      knee, locked through the double support, sat 2.5e-8 rad off its stop at rest in one walk;
      held only within 1e-9 rad, it fell back onto its stop 20 us into the kneed swing and
      "locked", starting a straight swing with its toe on the ground.
    - ``hop_tol`` (m, unilateral contacts only): a released toe whose hop would rise and slide less
      than this before it lands again (its ballistic flight from the post-impact velocity and
      acceleration) is held instead, with its small pull: such a hop lasts microseconds, below
      the plant's step (semi_telescopic's front lower shin at the rear stop strike: 1 nm high,
      17 nm long, 4 us, for a pull of 2.9e-4 N s).
    - ``entry_tol`` (guard units: m, N, rad): how far below zero a guard may start a mode and still
      recover (a just lifted toe at -4e-7 m that moves back up has not crossed).
    - ``look_tol`` (guard units): a change of a guard over the replay's look-ahead step below this
      is roundoff, not a direction.
    - ``take_off_force`` (N) and ``take_off_time`` (s), the replay: a slip of the unloading toe with
      |f_z| below take_off_force, or whose f_z at its current rate reaches zero within
      take_off_time, is its take-off (mu f_z - |f_x| and f_z reach zero together when a toe
      unloads inside the cone).
    - ``take_off_tie`` (s), the plant: a flag within this of the unloading toe's take-off is the
      take-off (the toe is released first, the flags checked again without it).
    - ``max_switches``: stop strikes, releases and phase ends inside one phase (replay) or one
      control period (plant) before the motion counts as chatter.
    """

    impulse_tol: float = 1e-4
    rest_tol: float = 1e-6
    hop_tol: float = 1e-6
    entry_tol: float = 1e-6
    look_tol: float = 1e-14
    take_off_force: float = 1e-6
    take_off_time: float = 1e-3
    take_off_tie: float = 1e-5
    max_switches: int = 40

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            x = getattr(self, f.name)
            if not (isinstance(x, (int, float)) and not math.isnan(x) and x >= 0):
                raise ValueError(f"tolerance {f.name} must be a number >= 0, got {x!r}")
        if not math.isfinite(self.hop_tol):
            raise ValueError(f"hop_tol must be a finite length >= 0, got {self.hop_tol} m")
        if not math.isfinite(self.rest_tol):
            raise ValueError(f"rest_tol must be a finite distance >= 0, got {self.rest_tol} rad / m")


@dataclass
class Event:
    """A discrete transition of the motion (physical names).

    ``kind``: the schedule's events (touch_down, take_off, knee_lock, joint_stop) and the mode
    switches inside a phase (stop_strike, stop_release, hop, land) or a disturbance (push).
    ``impulse`` (N s on toe rows, N m s / N s on lock rows) per row of ``rows``; ``v_minus`` /
    ``v_plus`` the velocity before and after (m/s, rad/s, full length; None where not kept)."""

    t: float  # s
    step: int
    kind: str
    target: str
    phase_before: str
    phase_after: str
    impulse: np.ndarray
    rows: tuple[str, ...]
    energy_loss: float  # J
    v_minus: np.ndarray | None = None
    v_plus: np.ndarray | None = None


@dataclass
class Flag:
    """A failure that ends the motion (physical names): ``name`` e.g. ``slip:toe_right``."""

    t: float  # s
    step: int
    phase: str
    name: str
    message: str


@dataclass
class Measurement:
    """What a plant's sensors give the controller, in physical names.

    ``contacts``: toes touching the ground (foot switches); ``latched``: joints held by a knee
    lock or a shin's hard stop (latch / end-stop switches)."""

    t: float  # s
    q: np.ndarray  # m, rad
    v: np.ndarray  # m/s, rad/s
    contacts: frozenset[str] = field(default_factory=frozenset)
    latched: frozenset[str] = field(default_factory=frozenset)


_SIDE = re.compile(r"\b([a-z]+)_(left|right)\b")


def swap_sides(text: str) -> str:
    """The text with every ``name_left`` / ``name_right`` relabelled (guard names and messages)."""
    return _SIDE.sub(lambda m: f"{m.group(1)}_{'right' if m.group(2) == 'left' else 'left'}", text)


def physical_name(step: int, name: str) -> str:
    """A canonical name of step ``step`` in physical names (relabelled on odd steps)."""
    return swap_name(name) if step % 2 else name


def physical_row(step: int, row: str) -> str:
    """A canonical constraint row of step ``step`` ('toe_left.z') in physical names."""
    name, dot, axis = row.partition(".")
    return physical_name(step, name) + dot + axis


def physical_array(bm: BipedModel, step: int, a: np.ndarray) -> np.ndarray:
    """A canonical q- or v-shaped array (or a stack of them) of step ``step`` in physical joint order."""
    a = np.asarray(a)
    return a[..., bm.swap_permutation] if step % 2 else a


class HybridCore:
    """The discrete state of a walking motion and every transition of it (see the module docstring).

    ``k``: the phase index; ``step``: steps begun (odd: legs relabelled); ``held``: joints held at a
    stop inside the phase; ``airborne``: toes of the phase's contacts off the ground (canonical).
    ``unilateral``: contacts let go instead of pulling (the plant) or such an impact is a failure
    (the replay). Operations take and return the canonical state (q, v); a failure sets
    :attr:`failed` (a :class:`Flag`) and leaves the state as it was.
    """

    def __init__(self, bm: BipedModel, data: pin.Data, tol: Tolerances, unilateral: bool, k: int = 0,
                 held: tuple[str, ...] = ()):
        mech = bm.mechanism
        if not 0 <= k < len(mech.phases):
            raise ValueError(f"start_phase must be in [0, {len(mech.phases)})")
        self.bm, self.data, self.tol, self.unilateral = bm, data, tol, unilateral
        self.k, self.step = k, 0
        self.held: tuple[str, ...] = tuple(held)
        # joints the phase locks whose lock let go (a stop that would pull, a latch past its capacity;
        # biped.dynamics.lock_release): free until they strike their stop again
        self.released: tuple[str, ...] = ()
        self.airborne: tuple[str, ...] = ()
        # the last toe let go inside a phase, when (s), how often then
        self._lifted: tuple[str, float, int] | None = None
        self.failed: Flag | None = None
        self.events: list[Event] = []
        self.set_mode()

    # ---- the mode --------------------------------------------------------------------------
    @property
    def phase(self) -> Phase:
        return self.bm.mechanism.phases[self.k]

    @property
    def next_phase_name(self) -> str:
        phases = self.bm.mechanism.phases
        return phases[(self.k + 1) % len(phases)].name

    def set_mode(self) -> None:
        """The mode's constraint set (``mode``) and the phase with it (``mode_phase``) after a change."""
        ph = self.phase
        contacts = tuple(c for c in ph.contacts if c not in self.airborne)
        locked = tuple(j for j in ph.locked if j not in self.released) if self.released else ph.locked
        self.mode = ConstraintSet(contacts, locked + self.held)
        self.mode_phase = ph if self.mode == ph.constraints else dataclasses.replace(ph, constraints=self.mode)

    def guards(self, fall_height: float) -> list[Guard]:
        """The mode's guards (:func:`biped.dynamics.events.phase_guards`); fall_height in m."""
        return phase_guards(self.bm, self.mode_phase, fall_height, self.held, airborne=self.airborne)

    # ---- names -----------------------------------------------------------------------------
    def name(self, name: str) -> str:
        """A canonical name of the current step in physical names."""
        return physical_name(self.step, name)

    def row(self, row: str) -> str:
        """A canonical constraint row ('toe_left.z') in physical names."""
        return physical_row(self.step, row)

    def physical(self, a: np.ndarray) -> np.ndarray:
        """A canonical q- or v-shaped array in physical joint order (a copy)."""
        return np.array(physical_array(self.bm, self.step, a), dtype=float)

    # ---- records ---------------------------------------------------------------------------
    def fail(self, t: float, name: str, message: str, canonical: bool = True) -> None:
        """End the motion with a flag; ``canonical``: name and message are in the step's canonical names."""
        if canonical and self.step % 2:
            name, message = swap_sides(name), swap_sides(message)
        self.failed = Flag(float(t), self.step, self.phase.name, name, message)

    def record(self, t: float, kind: str, target: str, after: str, res: ImpactResult | None = None,
               v_minus: np.ndarray | None = None, v_plus: np.ndarray | None = None) -> Event:
        """Record an event of canonical ``target`` (impulse and energy from ``res``, if any)."""
        impulse = np.asarray(res.impulse, dtype=float).copy() if res is not None else np.zeros(0)
        rows = tuple(self.row(r) for r in res.rows) if res is not None else ()
        loss = float(res.energy_loss) if res is not None else 0.0
        ev = Event(float(t), self.step, kind, self.name(target), self.phase.name, after, impulse, rows, loss,
                   None if v_minus is None else self.physical(v_minus),
                   None if v_plus is None else self.physical(v_plus))
        self.events.append(ev)
        return ev

    # ---- transitions -----------------------------------------------------------------------
    def end_phase(self, t: float, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The phase's ending event at (q, v-): its plastic map (a take-off has none), the toes it
        releases (unilateral contacts), the event record, then the next phase. ``tau``: the
        generalized force held now (N m, N), for the flight of a released toe."""
        bm, mech = self.bm, self.bm.mechanism
        phase = self.phase
        try:
            res = event_map(bm, self.data, self.k, q, v, impulse_tol=self.tol.impulse_tol,
                            release_pulled=self.unilateral, airborne=self.airborne)
            hopped: tuple[str, ...] = ()
            if res is not None:
                cset = mech.impact_constraints(self.k)
                hopped = tuple(c for c in cset.contacts if c not in res.held_toes and c not in self.airborne)
                nxt = mech.phases[(self.k + 1) % len(mech.phases)]
                wrap = self.k + 1 == len(mech.phases)
                # a toe the next phase takes off anyway is released (kneed: zero double support);
                # the others stay airborne unless their hop is negligible
                taken_off = [c for c in hopped if nxt.end.kind == "take_off"
                             and nxt.end.target == (swap_name(c) if wrap else c)]
                if hopped and not taken_off and self.negligible_hop(q, res.v_plus, cset, hopped, tau):
                    res = event_map(bm, self.data, self.k, q, v, impulse_tol=math.inf, airborne=self.airborne)
                    hopped = ()
        except (ImpactError, SingularConstraintError) as exc:
            self.fail(t, f"impact:{phase.end.kind}", str(exc))
            return q, v
        v_plus = v.copy() if res is None else res.v_plus
        self.record(t, phase.end.kind, phase.end.target, self.next_phase_name, res, v, v_plus)
        return self.enter_next_phase(t, q.copy(), v_plus, self.airborne, hopped)

    def enter_next_phase(self, t: float, q: np.ndarray, v: np.ndarray, airborne: tuple[str, ...] = (),
                         hopped: tuple[str, ...] = ()) -> tuple[np.ndarray, np.ndarray]:
        """Advance to the schedule's next phase; after its last one, swap the legs (a new step).

        ``airborne``: toes off the ground after a hop, ``hopped``: toes the ending event's impact
        released (canonical names of the phase being left). Those of the next phase's contacts stay
        airborne until they land (a "hop" event for each new one); a next phase that is an airborne
        toe's take-off ends at once (the toe has already left). A joint that starts the new phase on
        the stop that ends it is held there until it is released (``Tolerances.rest_tol``)."""
        bm = self.bm
        airborne = airborne + hopped
        released = self.released
        while True:
            self.k += 1
            if self.k == len(bm.mechanism.phases):
                q, v = bm.swap_state(q, v)
                self.k = 0
                self.step += 1
                airborne = tuple(swap_name(c) for c in airborne)
                hopped = tuple(swap_name(c) for c in hopped)
                released = tuple(swap_name(j) for j in released)
            phase = self.phase
            self.airborne = tuple(c for c in airborne if c in phase.contacts)
            end = phase.end
            if not (end.kind == "take_off" and end.target in self.airborne):
                break
            self.record(t, "take_off", end.target, self.next_phase_name)
            airborne = self.airborne
        for toe in hopped:
            if toe in self.airborne:
                self.record(t, "hop", toe, self.phase.name)
        self.held = resting_at_stop(bm, self.phase, q, v, tol=self.tol.rest_tol)
        # a released joint the new phase locks stays free until it is back on its stop
        self.released = tuple(j for j in released if j in self.phase.locked
                              and q[bm.idx(j)] - bm.lower_limit[bm.idx(j)] > self.tol.rest_tol)
        self.set_mode()
        return q, v

    def switch_stop(self, t: float, kind: str, joint: str, q: np.ndarray, v: np.ndarray,
                    tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A stop guard (``kind`` "stop": the joint strikes its stop and is held there, a plastic
        lock map) or a release guard ("release": its stop force would pull; freed, no impulse)."""
        if kind == "stop":
            cset = ConstraintSet(self.mode.contacts, self.mode.locked + (joint,))
            bm, data, tol = self.bm, self.data, self.tol
            try:
                res, hopped = self.unilateral_impact(
                    q, cset, tau,
                    lambda: lock_map(bm, data, q, v, cset, joint, impulse_tol=tol.impulse_tol,
                                     release_pulled=self.unilateral),
                    lambda: lock_map(bm, data, q, v, cset, joint, impulse_tol=math.inf))
            except (ImpactError, SingularConstraintError) as exc:
                self.fail(t, f"impact:stop:{joint}", str(exc))
                return q, v
            if joint in self.released:  # back on its stop: the phase's lock holds it again
                self.released = tuple(j for j in self.released if j != joint)
            else:
                self.held = self.held + (joint,)
            self.record(t, "stop_strike", joint, self.phase.name, res, v, res.v_plus)
            v = res.v_plus
            q, v = self.hop(t, hopped, q, v)
        else:
            self.held = tuple(j for j in self.held if j != joint)
            self.record(t, "stop_release", joint, self.phase.name, None, v, v)
        self.set_mode()
        return q, v

    def unilateral_impact(self, q: np.ndarray, cset: ConstraintSet, tau: np.ndarray, released, held):
        """(impact, toes it released): ``released()``, the impact onto ``cset`` that releases pulled
        toes (with unilateral contacts), unless those toes' hop would be negligible
        (:meth:`negligible_hop`): then ``held()``, the impact holding every toe of ``cset`` with its
        small pull, and ()."""
        res = released()
        hopped = tuple(c for c in cset.contacts if c not in res.held_toes)
        if hopped and self.negligible_hop(q, res.v_plus, cset, hopped, tau):
            return held(), ()
        return res, hopped

    def released_toe_motion(self, q: np.ndarray, v: np.ndarray, cset: ConstraintSet, toes: tuple[str, ...],
                            tau: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """(velocity, classical acceleration) of each of ``toes`` (world x, y, z; m/s, m/s^2) at
        (q, v) under the generalized force ``tau``, in the mode ``cset`` without those toes."""
        bm, model, data = self.bm, self.bm.model, self.data
        free = ConstraintSet(tuple(c for c in cset.contacts if c not in toes), cset.locked)
        qdd = forward_dynamics(bm, data, q, v, tau, free).qdd
        pin.forwardKinematics(model, data, q, v, qdd)
        pin.updateFramePlacements(model, data)
        frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        return [(np.array(pin.getFrameVelocity(model, data, bm.toe_frame[c], frame).linear),
                 np.array(pin.getFrameClassicalAcceleration(model, data, bm.toe_frame[c], frame).linear))
                for c in toes]

    def negligible_hop(self, q: np.ndarray, v_plus: np.ndarray, cset: ConstraintSet, toes: tuple[str, ...],
                       tau: np.ndarray) -> bool:
        """Whether each toe an impact released (canonical) would rise and slide less than
        ``Tolerances.hop_tol`` (m) before it lands again: its ballistic flight from the post-impact
        velocity ``v_plus`` and the acceleration of the mode ``cset`` without those toes."""
        for vel, acc in self.released_toe_motion(q, v_plus, cset, toes, tau):
            if acc[2] >= 0.0:
                return False  # nothing brings it down
            t_flight = 2.0 * max(vel[2], 0.0) / -acc[2]
            height = max(vel[2], 0.0) ** 2 / (-2.0 * acc[2])
            slip = abs(vel[0] * t_flight + 0.5 * acc[0] * t_flight ** 2)
            if max(height, slip) > self.tol.hop_tol:
                return False
        return True

    def hop(self, t: float, toes: tuple[str, ...], q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Toes of the current contacts an impact released (canonical): off the ground until they
        land. The phase ends at once if it is the take-off of one of them."""
        for toe in toes:
            self.record(t, "hop", toe, self.phase.name)
        self.airborne = self.airborne + toes
        end = self.phase.end
        if end.kind == "take_off" and end.target in self.airborne:
            self.record(t, "take_off", end.target, self.next_phase_name)
            return self.enter_next_phase(t, q, v, self.airborne)
        return q, v

    def lift(self, t: float, toe: str, message: str, q: np.ndarray, v: np.ndarray, tau: np.ndarray,
             same_instant: float) -> tuple[np.ndarray, np.ndarray]:
        """A held toe (canonical) whose ground force reached zero inside a phase, not the phase's
        own take-off: contacts are unilateral, so it lets go, at rest, and is airborne until it
        lands (a "hop"). It must rise: let go, its vertical acceleration (the phase's mode without
        it) is >= -1e-6 m/s^2 (~0 where its force crossed zero smoothly, > 0 where a torque step
        made it pull), else ``toe_lift``; so does a toe let go three times at the same instant
        (within ``same_instant`` s: it lands again at once; once may be a substep too short to see it rise)."""
        motion = self.released_toe_motion(q, v, self.mode, (toe,), tau)
        acc_z = float(motion[0][1][2])
        last, t0, count = self._lifted or ("", -math.inf, 0)
        count = count + 1 if last == toe and t - t0 <= same_instant else 1
        if acc_z < -1e-6 or count >= 3:
            why = f"let go it would go down ({acc_z:.3g} m/s^2)" if acc_z < -1e-6 else "let go it lands at once"
            self.fail(t, f"toe_lift:{toe}", f"{message}, and {why}: it does not rise")
            return q, v
        self._lifted = (toe, t, count)
        q, v = self.hop(t, (toe,), q, v)
        self.set_mode()
        return q, v

    def land(self, t: float, toe: str, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """An airborne toe (canonical) reaches the ground again: a plastic touch-down onto the
        current contacts plus it, which may in turn release a pulled toe; it must stay in the
        friction cone. Then back to the phase's mode with it on the ground."""
        bm = self.bm
        airborne = tuple(c for c in self.airborne if c != toe)
        cset = ConstraintSet(tuple(c for c in self.phase.contacts if c not in airborne), self.mode.locked)
        try:
            res, held = touch_down_map(bm, self.data, q, v, cset, toe, impulse_tol=self.tol.impulse_tol,
                                       release_pulled=self.unilateral)
        except (ImpactError, SingularConstraintError) as exc:
            self.fail(t, f"impact:land:{toe}", str(exc))
            return q, v
        ratio = bm.cone.ratio(*res.toe_impulse(toe))
        if ratio > bm.cone.held:
            self.fail(t, f"impact:land:{toe}", f"the landing of {toe} needs an impulse outside the friction "
                                               f"cone (|L_x|/L_z = {ratio:.3g}, mu = {bm.friction})")
            return q, v
        self.airborne = airborne
        self.record(t, "land", toe, self.phase.name, res, v, res.v_plus)
        q, v = self.hop(t, tuple(c for c in cset.contacts if c not in held.contacts), q, res.v_plus)
        self.set_mode()
        return q, v


__all__ = ["Event", "Flag", "HybridCore", "Measurement", "Tolerances", "physical_array", "physical_name",
           "physical_row", "swap_sides"]
