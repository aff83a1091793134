"""Gait files, schema ``biped-gait/1``: read, write, validate, and recompute their figures.

A gait file is one periodic step (left leg in stance, as the phase schedules) in JSON::

    schema        "biped-gait/1"
    mechanism     kneed | springy_shin | semi_telescopic | semi_compass
    urdf          path of the URDF, relative to the repository root
    gravity       m/s^2          friction   Coulomb coefficient     torque_limit  N m
    velocity      m/s, stride / period      stride  m, hip advance over the step
    period        s              energy     J, Eq. 11                cot   Eq. 12
    error         2-norm of (relabelled end-of-step state - start state)
    joints        names in Pinocchio's q/v order (all one-DOF)
    actuated      motor joint names
    springs       [{joint, stiffness N/m, rest m, damping N s/m}], force -k (q - rest) - c v
    phases        [{name, contacts, locked, t, q, v, tau}], samples at 1 kHz or finer;
                  tau full length (zero on unactuated joints), linearly interpolated between
                  samples; the first sample of a phase is the state after the event that starts it.

Optional fields are kept as they are (``Gait.extra``: solver info, options, ...); some of them are
read: ``tracking_gains``, {name: number or name}, controller gains (``WBCGains`` fields) the gait was
measured with, which ``biped track`` uses unless ``--gain`` overrides them (a step-ready gait
that needs a stricter QP friction cone says so itself). Its friction margins are fractions of mu
(mu (1 - margin)) when the file says ``"cone_margins": "relative"``, as ``biped optimize
--tracking-gain`` writes; without that field (the files written before) they are absolute
(mu - margin) and :func:`tracking_gains` converts them. ``members`` (written by ``biped optimize
--mass-scales``), [{mass_scale, energy, cot, error, phases}], is validated on load like the
file's own phases: the same gait (shared phase times and motor trajectories) on the robot with
every link mass x mass_scale, its own states and torques; :func:`member_gaits` reads them.
``software`` ({distribution: version}, :mod:`biped.control.formats.provenance`) names the numerical stack
an optimized file was made with; it is kept, not read.

``error`` is measured after the step's closing event map (an impact where the schedule ends with
one), with the legs swapped by name and base_x shifted back by the stride. Everything a file
claims can be recomputed from its samples alone (:func:`recompute`): energy by the trapezoid rule
over the samples, stride from base_x, period from t.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

SCHEMA = "biped-gait/1"
MAX_SAMPLE_DT = 1e-3 + 1e-9  # s


class GaitFileError(ValueError):
    """A gait file is malformed or inconsistent; the message names the bad field."""


@dataclass
class GaitPhase:
    name: str
    contacts: tuple[str, ...]
    locked: tuple[str, ...]
    t: np.ndarray  # (N,) s
    q: np.ndarray  # (N, nv)
    v: np.ndarray  # (N, nv)
    tau: np.ndarray  # (N, nv) N m / N

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name, "contacts": list(self.contacts), "locked": list(self.locked),
            "t": self.t.tolist(), "q": self.q.tolist(), "v": self.v.tolist(), "tau": self.tau.tolist(),
        }


@dataclass
class Gait:
    mechanism: str
    urdf: str
    gravity: float
    friction: float
    torque_limit: float
    velocity: float
    stride: float
    period: float
    energy: float
    cot: float
    error: float
    joints: tuple[str, ...]
    actuated: tuple[str, ...]
    springs: list[dict[str, Any]]
    phases: list[GaitPhase]
    extra: dict[str, Any] = field(default_factory=dict)  # optional fields (solver info, seed, ...)

    def to_dict(self) -> dict[str, Any]:
        d = {
            "schema": SCHEMA, "mechanism": self.mechanism, "urdf": self.urdf, "gravity": self.gravity,
            "friction": self.friction, "torque_limit": self.torque_limit, "velocity": self.velocity,
            "stride": self.stride, "period": self.period, "energy": self.energy, "cot": self.cot,
            "error": self.error, "joints": list(self.joints), "actuated": list(self.actuated),
            "springs": self.springs, "phases": [p.to_dict() for p in self.phases],
        }
        d.update(self.extra)
        return d


_NUMBERS = ("gravity", "friction", "torque_limit", "velocity", "stride", "period", "energy", "cot", "error")
_KNOWN = {"schema", "mechanism", "urdf", "joints", "actuated", "springs", "phases", *_NUMBERS}


def _num(raw: dict, key: str, where: str) -> float:
    if key not in raw:
        raise GaitFileError(f"{where}: {key}: required field is missing")
    x = raw[key]
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        raise GaitFileError(f"{where}: {key}: expected a finite number, got {x!r}")
    return float(x)


def _names(raw: dict, key: str, where: str) -> tuple[str, ...]:
    x = raw.get(key)
    if not isinstance(x, list) or not all(isinstance(n, str) for n in x):
        raise GaitFileError(f"{where}: {key}: expected a list of names")
    return tuple(x)


def _array(raw: dict, key: str, where: str, cols: int | None) -> np.ndarray:
    if key not in raw:
        raise GaitFileError(f"{where}.{key}: required field is missing")
    try:
        a = np.asarray(raw[key], dtype=float)
    except (TypeError, ValueError) as exc:
        raise GaitFileError(f"{where}.{key}: not a numeric array ({exc})") from exc
    want = 1 if cols is None else 2
    if a.ndim != want or (cols is not None and a.shape[1] != cols):
        shape = "(N,)" if cols is None else f"(N, {cols})"
        raise GaitFileError(f"{where}.{key}: expected shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise GaitFileError(f"{where}.{key}: contains NaN or inf")
    return a


def gait_from_dict(raw: Any, source: str = "<dict>") -> Gait:
    """Validate the structure of a parsed gait file (names, shapes, sample spacing, tau on motors)."""
    if not isinstance(raw, dict):
        raise GaitFileError(f"{source}: the top level must be an object")
    if raw.get("schema") != SCHEMA:
        raise GaitFileError(f"{source}: schema: expected {SCHEMA!r}, got {raw.get('schema')!r}")
    for key in ("mechanism", "urdf"):
        if not isinstance(raw.get(key), str) or not raw[key]:
            raise GaitFileError(f"{source}: {key}: required, a non-empty string")
    nums = {k: _num(raw, k, source) for k in _NUMBERS}
    joints = _names(raw, "joints", source)
    actuated = _names(raw, "actuated", source)
    for a in actuated:
        if a not in joints:
            raise GaitFileError(f"{source}: actuated: {a!r} is not in joints")
    springs = raw.get("springs")
    if not isinstance(springs, list):
        raise GaitFileError(f"{source}: springs: expected a list")
    for i, s in enumerate(springs):
        if not isinstance(s, dict) or s.get("joint") not in joints:
            raise GaitFileError(f"{source}: springs[{i}].joint: must name one of the joints")
        for key in ("stiffness", "rest", "damping"):
            _num(s, key, f"{source}: springs[{i}]")
    phases = _phases(raw.get("phases"), source, joints, actuated)
    extra = {k: v for k, v in raw.items() if k not in _KNOWN}
    if "tracking_gains" in extra or "cone_margins" in extra:
        _check_tracking_gains(extra.get("tracking_gains", {}), source, nums["friction"], extra.get("cone_margins"))
    if "members" in extra:
        _check_members(extra["members"], source, joints, actuated, [p.name for p in phases])
    return Gait(raw["mechanism"], raw["urdf"], joints=joints, actuated=actuated, springs=springs,
                phases=phases, extra=extra, **nums)


def _phases(phases_raw: Any, source: str, joints: tuple[str, ...], actuated: tuple[str, ...]) -> list[GaitPhase]:
    """The validated ``phases`` list of a file (or of one of its members), ``source`` naming it in errors."""
    if not isinstance(phases_raw, list) or not phases_raw:
        raise GaitFileError(f"{source}: phases: expected a non-empty list")
    nv = len(joints)
    passive = [i for i, j in enumerate(joints) if j not in actuated]
    phases = []
    t_prev = -math.inf
    for k, ph in enumerate(phases_raw):
        where = f"{source}: phases[{k}]"
        if not isinstance(ph, dict) or not isinstance(ph.get("name"), str):
            raise GaitFileError(f"{where}.name: required, a string")
        where = f"{source}: phases[{k}] ({ph['name']})"
        contacts = _names(ph, "contacts", where)
        locked = _names(ph, "locked", where)
        for j in locked:
            if j not in joints:
                raise GaitFileError(f"{where}.locked: {j!r} is not in joints")
        t = _array(ph, "t", where, None)
        q = _array(ph, "q", where, nv)
        v = _array(ph, "v", where, nv)
        tau = _array(ph, "tau", where, nv)
        if not (len(t) == len(q) == len(v) == len(tau)) or len(t) < 1:
            raise GaitFileError(f"{where}: t, q, v, tau must have the same number (>= 1) of samples")
        dt = np.diff(t)
        if np.any(dt <= 0):
            raise GaitFileError(f"{where}.t: times must increase within a phase")
        if len(dt) and dt.max() > MAX_SAMPLE_DT:
            raise GaitFileError(f"{where}.t: samples {dt.max() * 1e3:.3f} ms apart; at most 1 ms is allowed")
        if t[0] < t_prev - 1e-12:
            raise GaitFileError(f"{where}.t: starts before the previous phase ends")
        t_prev = t[-1]
        if passive and np.any(tau[:, passive] != 0.0):
            raise GaitFileError(f"{where}.tau: nonzero torque on an unactuated joint")
        phases.append(GaitPhase(ph["name"], contacts, locked, t, q, v, tau))
    return phases


def _check_members(members: Any, source: str, joints: tuple[str, ...], actuated: tuple[str, ...],
                   names: list[str]) -> None:
    """``members``: [{mass_scale, energy, cot, error, phases}], the same gait on robots whose link
    masses are x mass_scale (``biped optimize --mass-scales``): numbers finite (mass_scale > 0),
    phases valid and the file's schedule."""
    if not isinstance(members, list):
        raise GaitFileError(f"{source}: members: expected a list of {{mass_scale, energy, cot, error, phases}}")
    seen = set()
    for i, m in enumerate(members):
        where = f"{source}: members[{i}]"
        if not isinstance(m, dict):
            raise GaitFileError(f"{where}: expected an object")
        for key in ("mass_scale", "energy", "cot", "error"):
            _num(m, key, where)
        if not m["mass_scale"] > 0.0 or m["mass_scale"] == 1.0 or m["mass_scale"] in seen:
            raise GaitFileError(f"{where}: mass_scale: expected a scale > 0, not 1 (the file's own gait) "
                                f"and not repeated, got {m['mass_scale']!r}")
        seen.add(m["mass_scale"])
        got = [p.name for p in _phases(m.get("phases"), where, joints, actuated)]
        if got != names:
            raise GaitFileError(f"{where}: phases: {got} are not the file's phases {names}")


def member_gaits(gait: Gait) -> list[tuple[float, Gait]]:
    """The file's members (``members``, see :func:`_check_members`) as gaits, by mass scale
    ascending, the file's own gait included as scale 1: [(s, Gait)]. [(1.0, gait)] without members."""
    import dataclasses

    out = [(1.0, gait)]
    for m in gait.extra.get("members", []):
        phases = _phases(m["phases"], "members", gait.joints, gait.actuated)
        extra = {k: v for k, v in gait.extra.items() if k != "members"}
        out.append((float(m["mass_scale"]), dataclasses.replace(
            gait, energy=float(m["energy"]), cot=float(m["cot"]), error=float(m["error"]), phases=phases, extra=extra)))
    return sorted(out, key=lambda sg: sg[0])


def member_record(gait: Gait, scale: float) -> dict[str, Any]:
    """A gait's entry in another file's ``members``: the gait of the robot with masses x ``scale``."""
    return {"mass_scale": float(scale), "energy": gait.energy, "cot": gait.cot, "error": gait.error,
            "phases": [p.to_dict() for p in gait.phases]}


#: ``cone_margins``: how the file's controller margins are meant. "relative" (every file written since the
#: relative convention): fractions of mu, mu (1 - margin). Absent (the files written before): absolute,
#: mu - margin, converted when read (:func:`tracking_gains`).
RELATIVE_CONE_MARGINS = "relative"
#: a file's absolute controller margin -> the relative WBCGains field it becomes (value / friction)
_ABSOLUTE_MARGINS = {"friction_margin": "friction_margin", "impulse_margin": "impulse_friction_margin"}


def _check_tracking_gains(gains: Any, source: str, friction: float, cone_margins: Any = None) -> None:
    """``tracking_gains``: gain name -> number or name; the friction margins fractions of mu in [0, 1)
    once read (:func:`tracking_gains`), in the convention ``cone_margins`` names (absent: absolute)."""
    if not isinstance(gains, dict):
        raise GaitFileError(f"{source}: tracking_gains: expected an object of gain name -> number or name")
    if cone_margins not in (None, RELATIVE_CONE_MARGINS):
        raise GaitFileError(f"{source}: cone_margins: expected {RELATIVE_CONE_MARGINS!r} (or no field: the "
                            f"controller margins are absolute, mu - margin), got {cone_margins!r}")
    relative = cone_margins == RELATIVE_CONE_MARGINS
    for name, value in gains.items():
        if isinstance(value, str):
            if name in _ABSOLUTE_MARGINS.values() or (not relative and name in _ABSOLUTE_MARGINS):
                raise GaitFileError(f"{source}: tracking_gains.{name}: expected a number, got {value!r}")
            continue  # a choice (e.g. phase_variable "time"): checked against the gain where used
        if isinstance(value, bool) or not isinstance(value, (int, float)) or math.isnan(value):
            raise GaitFileError(f"{source}: tracking_gains.{name}: expected a number or a name, got {value!r}")
    if relative:
        if "impulse_margin" in gains:
            raise GaitFileError(f"{source}: tracking_gains.impulse_margin: a file with relative cone_margins "
                                f"names it impulse_friction_margin (a fraction of mu)")
        margins = {n: gains[n] for n in _ABSOLUTE_MARGINS.values() if n in gains}
    else:
        if "impulse_friction_margin" in gains:
            raise GaitFileError(f"{source}: tracking_gains.impulse_friction_margin is a relative margin: the "
                                f"file must say \"cone_margins\": {RELATIVE_CONE_MARGINS!r}")
        margins = {n: gains[n] / friction for n in _ABSOLUTE_MARGINS if n in gains}
    for name, margin in margins.items():
        if not (math.isfinite(margin) and 0.0 <= margin < 1.0):
            how = "" if relative else (f" (absolute, mu - {gains[name]!r} with mu {friction!r}: "
                                       f"the file has no cone_margins)")
            raise GaitFileError(f"{source}: tracking_gains.{name}: the cone held is mu (1 - margin), the margin a "
                                f"fraction of mu in [0, 1); got {margin!r}{how}")


def tracking_gains(gait: Gait) -> dict[str, float | str]:
    """The controller gains the gait file asks for (``tracking_gains``; {} if none), with the friction
    margins as ``WBCGains`` takes them: fractions of mu. A file without ``"cone_margins": "relative"``
    (written before the relative convention) gives absolute margins, mu - margin: its ``friction_margin``
    is read as friction_margin / friction and its ``impulse_margin`` as ``impulse_friction_margin`` =
    impulse_margin / friction (``friction``: the file's). The names are checked against the controller's
    gains where they are used (:func:`biped.control.track.gains.parse_gains`)."""
    gains = dict(gait.extra.get("tracking_gains", {}))
    if gait.extra.get("cone_margins") == RELATIVE_CONE_MARGINS:
        return gains
    read = {}
    for name, value in gains.items():
        if name in _ABSOLUTE_MARGINS:  # mu - value == mu (1 - value / mu)
            name, value = _ABSOLUTE_MARGINS[name], value / gait.friction
        read[name] = value
    return read


def read_gait(path: str | Path) -> Gait:
    path = Path(path)
    if not path.is_file():
        raise GaitFileError(f"{path}: no such gait file")
    try:
        raw = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise GaitFileError(f"{path}: not valid JSON: {exc}") from exc
    return gait_from_dict(raw, str(path))


def write_gait(gait: Gait, path: str | Path) -> Path:
    """Write the gait file (strict JSON, atomically: :func:`biped.control.formats.jsonio.write_json`)."""
    from biped.control.formats.jsonio import write_json

    return write_json(path, gait.to_dict())


# ---- figures recomputed from the samples ----------------------------------------------------

def stacked(gait: Gait) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """All samples of all phases concatenated: t, q, v, tau."""
    return (np.concatenate([p.t for p in gait.phases]), np.vstack([p.q for p in gait.phases]),
            np.vstack([p.v for p in gait.phases]), np.vstack([p.tau for p in gait.phases]))


def sample_energy(gait: Gait) -> float:
    """J: Eq. 11 by the trapezoid rule over each phase's samples (torque linear between samples)."""
    idx = [gait.joints.index(a) for a in gait.actuated]
    total = 0.0
    for p in gait.phases:
        if len(p.t) < 2:
            continue
        power = np.abs(p.v[:, idx] * p.tau[:, idx])
        total += float(np.sum(0.5 * (power[1:] + power[:-1]) * np.diff(p.t)[:, None]))
    return total


def sample_figures(gait: Gait, mass: float) -> dict[str, float]:
    """Stride, period, velocity, energy and COT as a reader recomputes them from the samples."""
    from biped.dynamics.energy import cost_of_transport

    ix = gait.joints.index("base_x")
    first, last = gait.phases[0], gait.phases[-1]
    stride = float(last.q[-1, ix] - first.q[0, ix])
    period = float(last.t[-1] - first.t[0])
    energy = sample_energy(gait)
    return {
        "stride": stride, "period": period, "velocity": stride / period if period > 0 else float("nan"),
        "energy": energy, "cot": cost_of_transport(energy, mass, gait.gravity, stride) if stride > 0 else float("nan"),
    }


def check_claims(gait: Gait, mass: float, rtol: float = 1e-6) -> None:
    """Raise :class:`GaitFileError` if a claimed figure differs from its recomputation."""
    fig = sample_figures(gait, mass)
    for key, val in fig.items():
        claim = getattr(gait, key)
        if not abs(claim - val) <= rtol * max(1.0, abs(val)):
            raise GaitFileError(f"{key}: the file claims {claim!r} but its samples give {val!r}")


def recompute_error(gait: Gait, bm) -> float:
    """The periodicity error from the samples: needs the mechanism model for the closing event map."""
    from biped.dynamics.periodicity import periodic_error

    if tuple(bm.joint_names) != gait.joints:
        raise GaitFileError(f"joints: the file's order {gait.joints} is not the model's {bm.joint_names}")
    first, last = gait.phases[0], gait.phases[-1]
    stride = sample_figures(gait, bm.total_mass)["stride"]
    return periodic_error(bm, first.q[0], first.v[0], last.q[-1], last.v[-1], stride)


def gait_from_result(bm, result, urdf: str, extra: dict[str, Any] | None = None) -> Gait:
    """A gait file from the first step of a simulation (its samples, torques and figures).

    The figures are recomputed from the samples (trapezoid energy); ``error`` from the closing
    map. Segments that repeat a phase (springy stop modes) are merged, dropping repeated times.
    """
    segs = [s for s in result.segments if s.step == 0]
    if not segs:
        raise GaitFileError("gait_from_result: the result has no samples of step 0")
    phases: list[GaitPhase] = []
    for s in segs:
        if phases and phases[-1].name == s.phase:
            p = phases[-1]
            keep = s.t > p.t[-1]
            p.t = np.concatenate([p.t, s.t[keep]])
            p.q, p.v, p.tau = (np.vstack([p.q, s.q[keep]]), np.vstack([p.v, s.v[keep]]),
                               np.vstack([p.tau, s.tau[keep]]))
        else:
            keep = np.concatenate([[True], np.diff(s.t) > 0])
            phases.append(GaitPhase(s.phase, s.contacts, tuple(j for j in s.locked), s.t[keep], s.q[keep],
                                    s.v[keep], s.tau[keep]))
    # locked lists are the schedule's (stop modes are not part of a phase's definition)
    sched = {p.name: p for p in bm.mechanism.phases}
    for p in phases:
        p.locked = sched[p.name].locked
    return gait_from_samples(bm, phases, urdf, extra)


def gait_from_samples(bm, phases: list[GaitPhase], urdf: str, extra: dict[str, Any] | None = None) -> Gait:
    """A gait of ``bm`` from its phases' samples; every figure is recomputed from them."""
    g = Gait(
        mechanism=bm.name, urdf=urdf, gravity=bm.gravity, friction=bm.friction, torque_limit=bm.torque_limit,
        velocity=0.0, stride=0.0, period=0.0, energy=0.0, cot=0.0, error=0.0, joints=tuple(bm.joint_names),
        actuated=tuple(bm.motors),
        springs=[{"joint": s.joint, "stiffness": s.stiffness, "rest": s.rest, "damping": s.damping}
                 for s in bm.springs],
        phases=phases, extra=dict(extra or {}),
    )
    for key, val in sample_figures(g, bm.total_mass).items():
        setattr(g, key, val)
    g.error = recompute_error(g, bm)
    return g


# ---- the file's springs against a model's ---------------------------------------------------

def spring_mismatch(bm, gait: Gait) -> str | None:
    """The first field of the file's ``springs`` that differs from the model's, as a message naming
    it (``springs[i].stiffness: ...``), or None when the springs are the model's."""
    mine = [{"joint": s.joint, "stiffness": s.stiffness, "rest": s.rest, "damping": s.damping} for s in bm.springs]
    if len(gait.springs) != len(mine):
        return f"springs: the file has {len(gait.springs)} springs, the {bm.name} model {len(mine)}"
    for i, (theirs, ours) in enumerate(zip(gait.springs, mine)):
        for key, val in ours.items():
            if theirs.get(key) != val:
                unit = {"stiffness": " N/m", "rest": " m", "damping": " N s/m"}.get(key, "")
                return (f"springs[{i}].{key}: the file's {theirs.get(key)!r}{unit} is not the {bm.name} model's "
                        f"{val!r}{unit}")
    return None


def file_stiffness(gait: Gait) -> float | None:
    """N/m, the one stiffness shared by the file's springs (None: no springs); GaitFileError if
    they differ (a model has one springy-shin stiffness for both legs)."""
    ks = {float(s["stiffness"]) for s in gait.springs}
    if len(ks) > 1:
        raise GaitFileError(f"springs[*].stiffness: the file's springs differ ({sorted(ks)} N/m); a model has one")
    return ks.pop() if ks else None


def model_with_stiffness(bm, stiffness: float | None):
    """The model ``bm`` with its springs' stiffness k (N/m): the robot variant with that k
    (:func:`biped.robots.variants.variant`), ``bm``'s phase schedule kept. ``bm`` itself when k is
    None or already its springs'."""
    import dataclasses

    if stiffness is None or all(s.stiffness == float(stiffness) for s in bm.springs):
        return bm
    from biped.dynamics.model import load_model
    from biped.robots.variants import variant

    return dataclasses.replace(load_model(bm.name, variant(bm.params, stiffness=stiffness)), mechanism=bm.mechanism)


def model_for_gait(bm, gait: Gait):
    """The model whose springs are the file's: ``bm``, or ``bm`` with the file's stiffness
    (a co-optimized k). Raises :class:`GaitFileError`, naming the field, when the springs differ
    in anything but their shared stiffness (joints, rest lengths, damping)."""
    k = file_stiffness(gait)
    out = model_with_stiffness(bm, k) if bm.springs else bm
    bad = spring_mismatch(out, gait)
    if bad is not None:
        raise GaitFileError(bad)
    return out
