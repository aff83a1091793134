"""Event guards of a phase: the event that ends it and the flags that stop a failing walk.

A guard is a scalar function of the phase's evaluated state whose zero crossing (in the given
direction) is the event. Guards read an :class:`Evaluation` (q, v, ground forces, toe
heights), so forces are computed once per integrator call.

Ending events (from the phase schedule):

- ``touch_down``: swing toe height z (m) crosses 0 downward.
- ``take_off``: the toe's normal ground force f_z (N) crosses 0 downward.
- ``knee_lock`` / ``joint_stop``: the joint coordinate (rad / m) crosses its lower limit 0 downward.

Flags (each ends the simulation, marked as a failure):

- ``fall``: hip height below ``fall_height`` (m).
- ``toe_lift``: a toe in contact other than the take-off target gets f_z < 0 (the ground would pull).
- ``slip``: a contact leaves the friction cone, mu f_z - |f_x| < 0.
- ``scuff``: a toe not in contact, and not the touch-down target, goes below the ground.
- ``joint_limit``: a free joint leaves its range (knee over-flexion, a spring bottoming out, hip
  range) unless that crossing is the phase's ending event.

Mode switches inside a phase (a springy shin's hard stop and a knee's straight stop are
unilateral):

- ``stop:<joint>``: a free springy shin reaches its stop (compression 0) or a free knee its
  straight stop (0 rad) while extending, and it is not the phase's ending event; the simulator
  applies a plastic stop strike and holds the joint at the stop (e.g. a stance knee that rests
  straight, which an optimal gait may graze and its replay then reach).
- ``release:<joint>``: the force of a held stop reaches zero (the stop would have to pull); the
  simulator frees the joint again, without an impulse.
- ``land:<toe>``: a toe of the phase's contacts that an impact released (a hop, see
  :func:`biped.dynamics.impact.release_pulled_toes`) reaches the ground again: the stepping plant
  applies its touch-down and puts it back in contact.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from biped.dynamics.model import BipedModel
from biped.robots.mechanisms import Phase


@dataclass
class Evaluation:
    """What the guards need at one (t, x): filled by the simulator."""

    q: np.ndarray
    v: np.ndarray
    forces: dict[str, np.ndarray]  # contact toe -> (f_x, f_z) N
    toe_z: dict[str, float]  # every toe -> height m
    locks: dict[str, float] | None = None  # locked joint -> generalized force of its lock (N m, N)


@dataclass(frozen=True)
class Guard:
    name: str  # e.g. "touch_down:toe_right", "slip:toe_left"
    kind: str  # "end", "flag", "stop", "release" or "land"
    fn: Callable[[Evaluation], float]
    direction: float = -1.0
    message: str = ""


def phase_guards(bm: BipedModel, phase: Phase, fall_height: float, held_stops: tuple[str, ...] = (),
                 airborne: tuple[str, ...] = ()) -> list[Guard]:
    """The ending guard, the failure flags and the stop switches of ``phase``.

    ``airborne``: toes off the ground after a hop (not in ``phase.contacts`` here, the current
    mode's): they get a landing guard instead of the scuff flag.

    ``held_stops`` are shins or knees held at their stop in the current mode (they are also in
    ``phase.locked``); they get a release guard instead of limit guards, and a held joint whose
    stop is the phase's ending event gets no ending guard while held (see :func:`resting_at_stop`).
    """
    guards: list[Guard] = []
    end = phase.end
    if end.kind in ("knee_lock", "joint_stop") and end.target in held_stops:
        pass  # the joint rests on its stop (held): it can only leave it, by its release guard
    elif end.kind == "touch_down":
        guards.append(Guard(f"touch_down:{end.target}", "end", lambda e, t=end.target: e.toe_z[t]))
    elif end.kind == "take_off":
        guards.append(Guard(f"take_off:{end.target}", "end", lambda e, t=end.target: e.forces[t][1]))
    else:
        i = bm.idx(end.target)
        lo = float(bm.lower_limit[i])
        guards.append(Guard(f"{end.kind}:{end.target}", "end", lambda e, i=i, lo=lo: e.q[i] - lo))

    guards.append(Guard("fall", "flag", lambda e, i=bm.idx("base_z"): e.q[i] - fall_height,
                        message=f"hip fell below {fall_height} m"))
    cone = bm.cone
    for toe in phase.contacts:
        if not (end.kind == "take_off" and end.target == toe):
            guards.append(Guard(f"toe_lift:{toe}", "flag", lambda e, t=toe: e.forces[t][1],
                                message=f"{toe} would need a pulling ground force"))
        guards.append(Guard(f"slip:{toe}", "flag", lambda e, t=toe: cone.margin_of(e.forces[t][0], e.forces[t][1]),
                            message=f"{toe} left the friction cone (mu = {cone.mu})"))
    for toe in airborne:
        guards.append(Guard(f"land:{toe}", "land", lambda e, t=toe: e.toe_z[t], message=f"{toe} landed"))
    for toe in bm.toe_frame:
        if toe not in phase.contacts and toe not in airborne and not (end.kind == "touch_down" and end.target == toe):
            guards.append(Guard(f"scuff:{toe}", "flag", lambda e, t=toe: e.toe_z[t],
                                message=f"{toe} went through the ground"))
    for name in held_stops:
        guards.append(Guard(f"release:{name}", "release", lambda e, n=name: e.locks[n],
                            message=f"the stop of {name} would have to pull"))
    stops = {s.joint for s in bm.springs} | {n for n in bm.joint_names if n.startswith("knee_")}
    for j, name in enumerate(bm.joint_names):
        if name.startswith("base_") or name in phase.locked:
            continue
        lo, hi = float(bm.lower_limit[j]), float(bm.upper_limit[j])
        if name in stops and not (end.kind in ("knee_lock", "joint_stop") and end.target == name):
            guards.append(Guard(f"stop:{name}", "stop", lambda e, j=j, lo=lo: e.q[j] - lo,
                                message=f"{name} reached its stop"))
        elif not (end.kind in ("knee_lock", "joint_stop") and end.target == name):
            guards.append(Guard(f"joint_limit:{name}:lower", "flag", lambda e, j=j, lo=lo: e.q[j] - lo,
                                message=f"{name} passed its lower limit {lo}"))
        guards.append(Guard(f"joint_limit:{name}:upper", "flag", lambda e, j=j, hi=hi: hi - e.q[j],
                            message=f"{name} passed its upper limit {hi}"))
    return guards


def guard_values(guards: list[Guard], ev: Evaluation) -> np.ndarray:
    return np.array([g.fn(ev) for g in guards])


def resting_at_stop(bm: BipedModel, phase: Phase, q: np.ndarray, v: np.ndarray, tol: float = 1e-9) -> tuple[str, ...]:
    """The joint whose stop ends ``phase`` (knee lock, shin stop) if it starts the phase resting
    on that stop: at its limit (within ``tol``) and not moving off it. E.g. semi_telescopic's new
    swing knee right after the rear stop strike, straight and still: it is held at its stop from
    the phase start until its stop force would pull (its release), instead of "locking" at once.
    Empty otherwise."""
    end = phase.end
    if end.kind not in ("knee_lock", "joint_stop"):
        return ()
    j = bm.idx(end.target)
    if abs(q[j] - bm.lower_limit[j]) <= tol and v[j] <= tol:
        return (end.target,)
    return ()
