"""Mechanism = URDF + phase schedule (contacts, locked joints, motors, ending event), as data.

A schedule file (``robots/phases/<mechanism>.toml``) describes ONE step with the left leg in
stance; after the step's closing event the legs are relabelled by name (``_left`` <-> ``_right``)
so every step starts from the same schedule. Validation names the bad field.

Events (``end.event``):

- ``touch_down`` (target: a toe frame not in contact): the toe reaches z = 0 moving down;
  plastic impact on the new contact set.
- ``take_off`` (target: a toe in contact): that toe's normal ground force reaches zero; no impulse.
- ``knee_lock`` (target: a free knee): the knee reaches straight (0 rad) while extending;
  knee-strike impact, the knee is held straight afterwards.
- ``joint_stop`` (target: a free springy shin): the shin reaches its hard stop (0 m) while
  extending; plastic stop impact, held at the stop afterwards.

An event may name the constraint set its impact holds (``impact_contacts``, ``impact_locked``);
by default it is the next phase's. A toe in contact before the event and not held by its impact
is released by it (it must leave the ground, vz >= 0 after the impact): semi_compass's touch-down
transfers support at once, and a springy leg's stop strike is its take-off (the rear spring
reaches its stop in double support, the strike jerks the light lower shin up, and the toe leaves
the ground; holding the toe would need the ground to pull it).

Locks (a top-level ``[locks]`` table, by joint family so both legs share it): what holds a joint a
phase locks. A **stop** (``{ kind = "stop" }``, the default for a family the table does not name)
is unilateral: the knee's straight stop or a shin's hard stop, it can only push the joint away
from it. A **latch** (``{ kind = "latch", capacity = 10.0 }``, N m on a knee, N on a shin) holds
the joint both ways, a pull up to its capacity: it engages when the joint reaches its stop in a phase that
locks it and releases when the schedule's phase no longer locks it (or when its torque would
exceed the capacity).

Sign convention (:meth:`Lock.force_bounds`): a lock's force is the multiplier of its constraint
row, the generalized force (N m, N) it applies to its joint, + in the joint's + direction. Every
lockable joint has its stop at its lower limit, 0 (knee 0 = straight, + = flexion; shin 0 = full
length, + = compression), and lives above it, so a stop pushes with a force >= 0 (into flexion,
into compression) and a force < 0 is a *pull* (holding a knee from flexing, a lower shin from
sliding up), which only a latch gives: a latch, engaged at its stop, holds a pull up to its
capacity, force >= -capacity, and any push (the stop under it takes that). The gait NLP
(:mod:`biped.control.optimize.rows.locks`), the gait checker
(:func:`biped.control.formats.gait_check.lock_violations`), the rigid plant
(:mod:`biped.dynamics.lock_release`) and the MuJoCo plant (:mod:`biped.dynamics.mujoco_plant`)
all use these bounds.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from biped.robots.generate import MECHANISMS, urdf_path

PHASES_DIR = Path(__file__).with_name("phases")
EVENTS = ("touch_down", "take_off", "knee_lock", "joint_stop")
LOCK_KINDS = ("stop", "latch")
LOCK_FAMILIES = ("knee", "shin")  # the joints a phase may lock: knees (straight stop), springy shins (hard stop)


class ScheduleError(ValueError):
    """A phase schedule is malformed; the message names the bad field."""


def swap_name(name: str) -> str:
    """Relabel the legs: ``hip_left`` <-> ``hip_right``; names without a side are unchanged."""
    if name.endswith("_left"):
        return name[:-5] + "_right"
    if name.endswith("_right"):
        return name[:-6] + "_left"
    return name


@dataclass(frozen=True)
class ConstraintSet:
    """Toes held on the ground (x and z) and joints held fixed."""

    contacts: tuple[str, ...]
    locked: tuple[str, ...]

    def swapped(self) -> "ConstraintSet":
        return ConstraintSet(tuple(swap_name(c) for c in self.contacts), tuple(swap_name(j) for j in self.locked))

    @property
    def rows(self) -> int:
        return 2 * len(self.contacts) + len(self.locked)


@dataclass(frozen=True)
class Lock:
    """What holds a locked joint of one family: a unilateral ``stop`` or a ``latch`` that also holds a
    pull up to ``capacity`` (N m on a knee, N on a shin; None for a stop)."""

    kind: str  # one of LOCK_KINDS
    capacity: float | None = None


    def force_bounds(self) -> tuple[float, float]:
        """(lowest, highest) force the lock can apply to its joint (N m, N; see the module's sign
        convention): a stop [0, inf), a latch [-capacity, inf) (its stop takes the pushes)."""
        if self.kind == "stop":
            return 0.0, math.inf
        assert self.capacity is not None
        return -self.capacity, math.inf

    def violation(self, force: float) -> float:
        """How far ``force`` (N m, N) lies outside :meth:`force_bounds` (0 inside)."""
        lo, hi = self.force_bounds()
        return max(lo - force, force - hi, 0.0)


STOP = Lock("stop")


def joint_family(joint: str) -> str:
    """``knee_left`` -> ``knee``: the joint's name without its side."""
    for side in ("_left", "_right"):
        if joint.endswith(side):
            return joint[: -len(side)]
    return joint


@dataclass(frozen=True)
class Event:
    kind: str  # one of EVENTS
    target: str  # toe frame or joint name
    impact: ConstraintSet | None  # explicit impact constraint set, or None = next phase's set


@dataclass(frozen=True)
class Phase:
    name: str
    constraints: ConstraintSet
    motors: tuple[str, ...]
    end: Event
    may_be_empty: bool = False

    @property
    def contacts(self) -> tuple[str, ...]:
        return self.constraints.contacts

    @property
    def locked(self) -> tuple[str, ...]:
        return self.constraints.locked


@dataclass(frozen=True)
class Mechanism:
    """A leg mechanism: its name, URDF path, description and one step's phase schedule."""

    name: str
    description: str
    urdf: Path
    phases: tuple[Phase, ...]
    locks: tuple[tuple[str, Lock], ...] = ()  # (joint family, its lock) as declared; others are stops

    def lock(self, joint: str) -> Lock:
        """The lock of a joint (its family's declaration; a stop when undeclared)."""
        return dict(self.locks).get(joint_family(joint), STOP)

    def latched_joints(self, joint_names: tuple[str, ...]) -> tuple[str, ...]:
        """The joints among ``joint_names`` whose lock is a latch."""
        return tuple(j for j in joint_names if self.lock(j).kind == "latch")

    def next_constraints(self, k: int) -> ConstraintSet:
        """The constraint set that follows phase ``k`` (the next step's first phase, relabelled)."""
        if k + 1 < len(self.phases):
            return self.phases[k + 1].constraints
        return self.phases[0].constraints.swapped()

    def impact_constraints(self, k: int) -> ConstraintSet:
        """The constraint set held by the impact that ends phase ``k``."""
        ev = self.phases[k].end
        return ev.impact if ev.impact is not None else self.next_constraints(k)


def _names(table: dict, key: str, where: str, allowed: tuple[str, ...]) -> tuple[str, ...]:
    if key not in table:
        raise ScheduleError(f"{where}.{key}: required field is missing")
    value = table[key]
    if not isinstance(value, list) or not all(isinstance(x, str) for x in value):
        raise ScheduleError(f"{where}.{key}: expected a list of names, got {value!r}")
    for x in value:
        if x not in allowed:
            raise ScheduleError(f"{where}.{key}: unknown name {x!r}; expected one of {', '.join(allowed)}")
    if len(set(value)) != len(value):
        raise ScheduleError(f"{where}.{key}: repeated name in {value!r}")
    return tuple(value)


def _locks(raw, joint_names: tuple[str, ...], source: str) -> tuple[tuple[str, Lock], ...]:
    """The ``[locks]`` table: family -> { kind = "stop" | "latch", capacity (latch only, > 0) }."""
    if raw is None:
        return ()
    if not isinstance(raw, dict):
        raise ScheduleError(f"{source}: locks: expected a table of joint families, got {raw!r}")
    families = tuple(f for f in LOCK_FAMILIES if any(joint_family(j) == f for j in joint_names))
    out = []
    for family, decl in raw.items():
        where = f"{source}: locks.{family}"
        if family not in families:
            raise ScheduleError(f"{where}: unknown joint family; expected one of {', '.join(families)}")
        if not isinstance(decl, dict):
            raise ScheduleError(f"{where}: expected a table {{ kind = \"stop\" }} or "
                                f"{{ kind = \"latch\", capacity = ... }}")
        extra = sorted(set(decl) - {"kind", "capacity"})
        if extra:
            raise ScheduleError(f"{where}.{extra[0]}: unknown field")
        kind = decl.get("kind")
        if kind not in LOCK_KINDS:
            raise ScheduleError(f"{where}.kind: expected one of {', '.join(LOCK_KINDS)}, got {kind!r}")
        capacity = decl.get("capacity")
        if kind == "stop":
            if capacity is not None:
                raise ScheduleError(f"{where}.capacity: a stop only pushes, it has no capacity")
        else:
            if capacity is None:
                raise ScheduleError(f"{where}.capacity: required for a latch (N m on a knee, N on a shin)")
            if isinstance(capacity, bool) or not isinstance(capacity, (int, float)) or not math.isfinite(capacity) \
                    or capacity <= 0:
                raise ScheduleError(f"{where}.capacity: expected a finite number > 0, got {capacity!r}")
            capacity = float(capacity)
        out.append((family, Lock(kind, capacity)))
    return tuple(sorted(out))


def schedule_from_dict(raw: dict, joint_names: tuple[str, ...], toes: tuple[str, ...], source: str) -> Mechanism:
    """Validate a parsed schedule against the model's joint and toe names."""
    mech = raw.get("mechanism")
    if mech not in MECHANISMS:
        raise ScheduleError(f"{source}: mechanism: expected one of {', '.join(MECHANISMS)}, got {mech!r}")
    phases_raw = raw.get("phase")
    if not isinstance(phases_raw, list) or not phases_raw:
        raise ScheduleError(f"{source}: phase: at least one [[phase]] table is required")
    motors_allowed = tuple(n for n in joint_names if n.startswith(("hip_", "knee_")))
    phases = []
    seen = set()
    for i, ph in enumerate(phases_raw):
        where = f"{source}: phase[{i}]"
        if not isinstance(ph, dict):
            raise ScheduleError(f"{where}: must be a table")
        unknown = sorted(set(ph) - {"name", "contacts", "locked", "motors", "end", "may_be_empty"})
        if unknown:
            raise ScheduleError(f"{where}.{unknown[0]}: unknown field")
        name = ph.get("name")
        if not isinstance(name, str) or not name:
            raise ScheduleError(f"{where}.name: required, a non-empty string")
        if name in seen:
            raise ScheduleError(f"{where}.name: phase {name!r} appears twice")
        seen.add(name)
        where = f"{source}: phase {name!r}"
        contacts = _names(ph, "contacts", where, toes)
        if not contacts:
            raise ScheduleError(f"{where}.contacts: a walking phase needs at least one toe on the ground")
        locked = _names(ph, "locked", where, joint_names)
        if any(j.startswith("base_") for j in locked):
            raise ScheduleError(f"{where}.locked: base joints cannot be locked")
        motors = _names(ph, "motors", where, motors_allowed)
        end = ph.get("end")
        if not isinstance(end, dict):
            raise ScheduleError(f"{where}.end: required table {{event, target}}")
        kind = end.get("event")
        if kind not in EVENTS:
            raise ScheduleError(f"{where}.end.event: expected one of {', '.join(EVENTS)}, got {kind!r}")
        target = end.get("target")
        if kind in ("touch_down", "take_off"):
            if target not in toes:
                raise ScheduleError(f"{where}.end.target: {kind} needs a toe ({', '.join(toes)}), got {target!r}")
            if kind == "touch_down" and target in contacts:
                raise ScheduleError(f"{where}.end.target: {target} is already in contact")
            if kind == "take_off" and target not in contacts:
                raise ScheduleError(f"{where}.end.target: {target} is not in contact")
        else:
            prefix = "knee_" if kind == "knee_lock" else "shin_"
            if target not in joint_names or not str(target).startswith(prefix):
                raise ScheduleError(f"{where}.end.target: {kind} needs a {prefix}* joint, got {target!r}")
            if target in locked:
                raise ScheduleError(f"{where}.end.target: {target} is already locked in this phase")
        impact = None
        if "impact_contacts" in end or "impact_locked" in end:
            impact = ConstraintSet(
                _names(end, "impact_contacts", f"{where}.end", toes),
                _names(end, "impact_locked", f"{where}.end", joint_names),
            )
        extra = sorted(set(end) - {"event", "target", "impact_contacts", "impact_locked"})
        if extra:
            raise ScheduleError(f"{where}.end.{extra[0]}: unknown field")
        may_be_empty = ph.get("may_be_empty", False)
        if not isinstance(may_be_empty, bool):
            raise ScheduleError(f"{where}.may_be_empty: expected true or false")
        phases.append(Phase(name, ConstraintSet(contacts, locked), motors, Event(kind, target, impact), may_be_empty))
    description = raw.get("description", "")
    if not isinstance(description, str):
        raise ScheduleError(f"{source}: description: expected a string")
    unknown = sorted(set(raw) - {"mechanism", "description", "phase", "locks"})
    if unknown:
        raise ScheduleError(f"{source}: {unknown[0]}: unknown field")
    m = Mechanism(mech, description, urdf_path(mech), tuple(phases), _locks(raw.get("locks"), joint_names, source))
    # The phase that follows each event must hold what the event creates.
    for k, ph in enumerate(m.phases):
        nxt = m.next_constraints(k)
        ev = ph.end
        where = f"{source}: phase {ph.name!r}.end"
        if ev.kind == "touch_down" and ev.target not in m.impact_constraints(k).contacts:
            raise ScheduleError(f"{where}: the impact set must hold the new contact {ev.target}")
        if ev.kind in ("knee_lock", "joint_stop") and ev.target not in nxt.locked:
            raise ScheduleError(f"{where}: the next phase must lock {ev.target}")
        if ev.kind in ("knee_lock", "joint_stop") and ev.target not in m.impact_constraints(k).locked:
            raise ScheduleError(f"{where}: the impact set must lock {ev.target}")
        if ev.impact is not None:
            for toe in ev.impact.contacts:
                if toe not in ph.contacts and toe != ev.target:
                    raise ScheduleError(f"{where}.impact_contacts: {toe} is not on the ground at this event")
            if not set(ev.impact.contacts) <= set(nxt.contacts):
                extra = sorted(set(ev.impact.contacts) - set(nxt.contacts))
                raise ScheduleError(f"{where}.impact_contacts: the next phase does not hold {extra[0]}")
        if ev.kind == "take_off" and (ev.target in nxt.contacts and k + 1 < len(m.phases)):
            raise ScheduleError(f"{where}: the next phase still holds {ev.target}")
    return m


def load_mechanism(
    name: str, joint_names: tuple[str, ...], toes: tuple[str, ...], path: str | Path | None = None
) -> Mechanism:
    """Read and validate the phase schedule of mechanism ``name`` (default file in robots/phases)."""
    if name not in MECHANISMS:
        raise ScheduleError(f"unknown mechanism {name!r}; choose one of {', '.join(MECHANISMS)}")
    path = Path(path) if path is not None else PHASES_DIR / f"{name}.toml"
    if not path.is_file():
        raise ScheduleError(f"{path}: no such schedule file")
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ScheduleError(f"{path}: not valid TOML: {exc}") from exc
    m = schedule_from_dict(raw, joint_names, toes, str(path))
    if m.name != name:
        raise ScheduleError(f"{path}: mechanism: file is for {m.name!r}, asked for {name!r}")
    return m
